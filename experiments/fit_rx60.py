"""Identify the RX-60 inertial parameters from the seed paper's printed K1, K2.

Seed: rx60-computed-torque-linear-nonlinear.txt, section III.  With Λ1 = 16 I, Λ2 = 64 I,

    K2 = -16 J(theta_eq),        K1 = -64 J(theta_eq) + (dG/dtheta)_eq,     theta_eq = 45° x 3.

The model is :func:`robjax.plants._rx60.rx60_chain`; J is ``robjax.dynamics.mass_matrix`` and
dG/dtheta is ``jax.jacfwd`` of ``robjax.dynamics.gravity``, both at theta_eq.  The loss is

    L(u) = w/2 sum_{K in K1, K2} sum_ij ((K_model - K_printed)_ij / 5e-5)^2 + 1/2 |u|^2,

the first term in units of the printing's half last digit (minimised in the equivalent form
with the asymmetric (1,2)/(2,1) pair replaced by its mean, which drops a constant), the
second a pull to a plausible prior (``PRIOR``: u = 0, spread ``SCALE``) that picks one model
among the many reproducing the seven numbers the paper pins down (six entries of a symmetric
J and dG22; the rest of dG is structurally zero).  The unknowns u (33: per link mass, COM,
three second moments, three axis angles; three armatures) are unconstrained, scaled by the
prior spread ``SCALE``, and map to physically valid values:

* mass m = m0 exp(u_m) > 0;
* centre of mass r_k = lo + (hi - lo) sigmoid(logit((r0 - lo)/(hi - lo)) + u_r), inside the
  link's extent ``COM_BOUNDS``;
* inertia about the centre of mass I = R diag(b + c, a + c, a + b) R^T with (a, b, c) =
  (a0, b0, c0) exp(u_abc) > 0 the second moments of the mass along the principal axes, so the
  triangle inequality holds strictly, and R = expm(skew(u_R));
* armature G^2 Jm = arm0 exp(u_arm) > 0.

Minimised with optax.lbfgs in float64 from u = 0 (the prior), the data weight w raised
1e-10 -> 1e-8 -> ... -> 1e-2 (continuation: the final problem is badly conditioned, ~1e8
between the data and prior curvatures, and each stage starts at the previous optimum);
deterministic, about three minutes on a CPU.  Run from the repository root:

    python experiments/fit_rx60.py      # rewrites robjax/data/rx60_fit.json atomically
"""
from __future__ import annotations

import datetime
import json
import os
import pathlib
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from jax.scipy.linalg import expm  # noqa: E402

from robjax import dynamics  # noqa: E402
from robjax.plants import rx60 as RX  # noqa: E402
from robjax.plants.chain import triangle_inequality_violations  # noqa: E402

OUT = ROOT / "robjax" / "data" / RX.FIT_FILE
PRINT_UNIT = 5e-5  # half of the last printed digit of K1, K2
ITERATIONS = 3000  # per stage, at most
GTOL = 1e-5  # stop a stage when |grad L| < GTOL
# Data weight w per continuation stage; the last one defines the fit.  In print units the data
# curvature is ~1e10 times the prior's, so the stages start with the prior dominating.  The
# final w = 1e-2 already puts every reproducible entry at its rounding floor (raising it to 1
# changes no printed digit and only slows L-BFGS down).
WEIGHTS = (1e-10, 1e-8, 1e-6, 1e-4, 1e-2)

# A plausible RX-60 (total arm mass ~41 kg with the base): turret, upper arm, forearm + wrist.
PRIOR = {
    "mass": [8.0, 10.0, 6.0],
    "com": [[0.0, 0.0, -0.10], [0.18, 0.0, 0.025], [0.0, 0.17, 0.0]],
    # (a, b, c): second moments of mass along the principal axes, I = (b+c, a+c, a+b)
    "second_moments": [[0.02, 0.02, 0.03], [0.10, 0.01, 0.012], [0.004, 0.06, 0.006]],
    "armature": [6.5, 4.5, 0.26],
    "note": "plausible RX-60 values (slender upper arm and forearm, wrist lumped at the forearm "
            "end, armature carrying what the links cannot); a weak prior, not data",
}
BOUNDS = np.asarray(RX.COM_BOUNDS)  # (3 links, 3 axes, lo/hi)
# Prior spread of each unknown (u is scaled by it, so the pull is 1/2 |u|^2): log-mass 0.5,
# COM logit 1, log second moment 1, principal-axis rotation 0.1 rad (slender links keep their
# long axis along the link), log-armature 1.
SCALE = np.concatenate([np.tile([0.5, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1], 3), [1, 1, 1]])


def _skew(w):
    return jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def unpack(u):
    """Unconstrained u (33,) -> (mass, com, inertia, armature), all physically valid."""
    u = u.reshape(-1) * jnp.asarray(SCALE)
    lo, hi = jnp.asarray(BOUNDS[..., 0]), jnp.asarray(BOUNDS[..., 1])
    r0 = jnp.asarray(PRIOR["com"])
    z0 = jnp.log((r0 - lo) / (hi - r0))
    links = u[:30].reshape(3, 10)
    mass = jnp.asarray(PRIOR["mass"]) * jnp.exp(links[:, 0])
    com = lo + (hi - lo) * jax.nn.sigmoid(z0 + links[:, 1:4])
    abc = jnp.asarray(PRIOR["second_moments"]) * jnp.exp(links[:, 4:7])
    principal = jnp.stack([abc[:, 1] + abc[:, 2], abc[:, 0] + abc[:, 2], abc[:, 0] + abc[:, 1]], 1)

    def inertia(p, w):
        R = expm(_skew(w))
        return R @ jnp.diag(p) @ R.T

    Ic = jax.vmap(inertia)(principal, links[:, 7:10])
    armature = jnp.asarray(PRIOR["armature"]) * jnp.exp(u[30:33])
    return mass, com, Ic, armature


def model_terms(u):
    """J(theta_eq) and dG/dtheta at theta_eq from the library's own derivatives."""
    plant = RX.rx60_chain(*unpack(u))
    q = jnp.asarray(RX.THETA_EQ)
    J = dynamics.mass_matrix(plant, q)
    dG = jax.jacfwd(lambda x: dynamics.gravity(plant, x))(q)
    return J, dG


def gains(J, dG):
    return -RX.LAMBDA2 * J + dG, -RX.LAMBDA1 * J


def data_residual(u, K1_target=RX.PAPER_K1, K2_target=RX.PAPER_K2):
    """(K_model - K_target) / PRINT_UNIT over the 18 entries of K1 and K2."""
    K1, K2 = gains(*model_terms(u))
    return jnp.concatenate([(K1 - K1_target).ravel(), (K2 - K2_target).ravel()]) / PRINT_UNIT


# Least squares against the printed pair (a, b) = (K12, K21) equals least squares against their
# mean plus a constant, so the optimiser sees the symmetrised targets (no constant floor).
SYM_K1 = 0.5 * (RX.PAPER_K1 + RX.PAPER_K1.T)
SYM_K2 = 0.5 * (RX.PAPER_K2 + RX.PAPER_K2.T)


def loss(u, weight):
    r = data_residual(u, SYM_K1, SYM_K2)
    return 0.5 * weight * (r @ r) + 0.5 * (u @ u)


def fit(weights=WEIGHTS, iterations=ITERATIONS):
    """L-BFGS on ``loss``, the data weight raised stage by stage (continuation) so that each
    stage starts well conditioned from the last one's optimum."""
    opt = optax.lbfgs(memory_size=20)
    value_and_grad = optax.value_and_grad_from_state(loss)

    @jax.jit
    def step(u, state, weight):
        value, grad = value_and_grad(u, weight, state=state)
        updates, state = opt.update(
            grad, state, u, value=value, grad=grad, value_fn=loss, weight=weight
        )
        return optax.apply_updates(u, updates), state, value, grad

    u = jnp.zeros(33)
    history = []
    for weight in weights:
        state = opt.init(u)
        w = jnp.asarray(weight)
        for k in range(iterations):
            u, state, value, grad = step(u, state, w)
            history.append((weight, float(value)))
            if float(jnp.linalg.norm(grad)) < GTOL:
                break
        print(f"  data weight {weight:g}: {k + 1} iterations, loss {float(value):.9g}, "
              f"|grad| {float(jnp.linalg.norm(grad)):.2g}")
    return u, history


def linearisation(J, dG):
    Jinv = np.linalg.inv(J)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Jinv @ dG, np.zeros((3, 3))]])
    B = np.vstack([np.zeros((3, 3)), Jinv])
    return A, B


def _l(x):
    return np.asarray(x, dtype=float).tolist()


def main():
    u, history = fit()
    mass, com, Ic, arm = (np.asarray(x) for x in unpack(u))
    J, dG = (np.asarray(x) for x in model_terms(u))
    K1, K2 = gains(J, dG)
    A, B = linearisation(J, dG)
    plant = RX.rx60_chain(mass, com, Ic, arm)
    assert triangle_inequality_violations(plant) == []
    r = np.asarray(data_residual(u))
    data_loss = 0.5 * float(r @ r)
    r_sym = np.asarray(data_residual(u, SYM_K1, SYM_K2))
    # the irreducible part: the paper's asymmetric J12 != J21 against a symmetric model
    floor = 0.5 * (np.sum(((SYM_K1 - RX.PAPER_K1) / PRINT_UNIT) ** 2)
                   + np.sum(((SYM_K2 - RX.PAPER_K2) / PRINT_UNIT) ** 2))
    out = {
        "name": "rx60",
        "description": "Staubli RX-60 joints 1-3, wrist held at zero and lumped into link 3; "
                       "inertial parameters identified from the seed paper's printed K1, K2 "
                       "at theta_eq = 45 deg x 3 (see robjax/plants/rx60.py)",
        "provenance": {
            "seed": "rx60-computed-torque-linear-nonlinear.txt (IJSET vol. 7, 2019, pp. 43-47), "
                    "section III: Lambda1 = 16 I, Lambda2 = 64 I, printed K1, K2, A, B",
            "relations": "K2 = -Lambda1 J(theta_eq); K1 = -Lambda2 J(theta_eq) + dG/dtheta",
            "date": datetime.date.today().isoformat(),
            "script": "experiments/fit_rx60.py",
            "method": "optax.lbfgs (float64) from the prior, data-weight continuation; loss = "
                      "w/2 sum ((K_model - K_printed)/5e-5)^2 over the 18 entries of K1, K2 "
                      "+ 1/2 |u|^2 (u scaled by the prior spread); "
                      "J = robjax.dynamics.mass_matrix, dG/dtheta = jax.jacfwd("
                      "robjax.dynamics.gravity); positive masses, second moments and armatures "
                      "by exp, COMs inside COM_BOUNDS by sigmoid, inertia R diag(b+c, a+c, a+b) "
                      "R^T (triangle inequality by construction)",
            "data_weights": list(WEIGHTS),
            "print_unit": PRINT_UNIT,
            "iterations": len(history),
            "loss": history[-1][1],
            "loss_note": "loss = w/2 |r_sym|^2 + 1/2 |u|^2 (final w) with r_sym against "
                         "the symmetrised targets; data_loss = 1/2 |r|^2 against the printed "
                         "K1, K2 = data_loss_sym + data_loss_floor_asymmetric_J12",
            "data_loss": data_loss,
            "data_loss_sym": 0.5 * float(r_sym @ r_sym),
            "data_loss_floor_asymmetric_J12": float(floor),
            "prior_term": 0.5 * float(u @ u),
            "versions": {"jax": jax.__version__, "optax": optax.__version__,
                         "numpy": np.__version__},
        },
        "kinematics": {
            "convention": "modified",
            "alpha": list(RX.ALPHA), "a": list(RX.A), "d": list(RX.D), "offset": list(RX.OFFSET),
            "wrist_centre_in_F3": list(RX.WRIST_CENTRE), "gravity": list(RX.GRAVITY),
        },
        "theta_eq_rad": _l(RX.THETA_EQ),
        "parameters": {
            "mass": _l(mass),
            "com": _l(com),
            "inertia": _l(Ic),
            "armature": _l(arm),
            "units": "kg, m (link frame), kg m^2 about the COM in the link frame, "
                     "kg m^2 joint side (G^2 Jm)",
        },
        "com_bounds": _l(BOUNDS),
        "identifiability": "the data pin 7 numbers (the 6 entries of a symmetric J(theta_eq) "
                           "and dG22) plus structural zeros (dG33 = 0 puts the forearm COM on "
                           "its axis, x_3 = 0); of the 33 unknowns the rest stay near the "
                           "prior.  Link 1's mass and COM do not enter the dynamics (joint 1 "
                           "is vertical): only its inertia about z_1 and the armatures do.  "
                           "J11 = 7.76 and J22 = 6.22 kg m^2 are mostly armature.",
        "prior": dict(PRIOR, scale=_l(SCALE)),
        "paper": {"K1": _l(RX.PAPER_K1), "K2": _l(RX.PAPER_K2),
                  "A": _l(RX.PAPER_A), "B": _l(RX.PAPER_B),
                  "Lambda1": RX.LAMBDA1, "Lambda2": RX.LAMBDA2},
        "implied": {"J": _l(RX.IMPLIED_J), "dG_dtheta": _l(RX.IMPLIED_DG),
                    "note": "J = -K2/16 is not symmetric: J12 = -0.6453/16, J21 = -0.2076/16"},
        "model": {"J": _l(J), "dG_dtheta": _l(dG), "K1": _l(K1), "K2": _l(K2),
                  "A": _l(A), "B": _l(B)},
        "residual": {
            "note": "model - paper, per entry; the (1,2)/(2,1) pair of K1, K2, A, B carries the "
                    "paper's asymmetric J (the model's J is symmetric, the pair's mean)",
            "K1": _l(K1 - RX.PAPER_K1), "K2": _l(K2 - RX.PAPER_K2),
            "A": _l(A - RX.PAPER_A), "B": _l(B - RX.PAPER_B),
            "J": _l(J - RX.IMPLIED_J), "dG_dtheta": _l(dG - RX.IMPLIED_DG),
        },
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=OUT.parent, prefix=".rx60_fit.", suffix=".json")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=1)
            f.write("\n")
        os.chmod(tmp, 0o644)  # mkstemp makes it private; the package data is world-readable
        os.replace(tmp, OUT)
    except BaseException:
        os.unlink(tmp)
        raise
    np.set_printoptions(precision=5, suppress=True)
    print(f"iterations {len(history)}  loss {history[-1][1]:.6g}  data {data_loss:.6g} "
          f"(floor {floor:.6g}, symmetrised {0.5 * float(r_sym @ r_sym):.3g})")
    print("K1 residual\n", K1 - RX.PAPER_K1)
    print("K2 residual\n", K2 - RX.PAPER_K2)
    print("mass", mass, "\ncom\n", com, "\narmature", arm)
    print("principal moments\n", np.linalg.eigvalsh(Ic))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
