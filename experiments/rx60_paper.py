"""The RX-60 seed paper (computed torque, linear and nonlinear control; IJSET vol. 7, 2019),
reproduced with robjax.design, robjax.control and robjax.simulate on ``robjax.plants.rx60``.

1. The identified model (section III): the paper's printed A, B (eqs. 11-12) and K1, K2
   (eq. 17, poles at -8: Λ1 = 16 I, Λ2 = 64 I) next to ours, from ``design.linearize`` (the
   exact Jacobian of the forward dynamics at θ_eq = 45° x 3) and ``design.equilibrium_design``;
   open-loop eigenvalues (the paper: "always unstable in open loop"), the controllability
   rank (eq. 14: full) and the closed-loop poles of the linearised loop (all at -8).
2. Linear control (eq. 16) ``EquilibriumStateFeedback`` from θ0 = 0 to θ_eq = 45° x 3 (Fig. 2).
3. Nonlinear computed torque (eq. 21) ``ComputedTorque`` 0 -> 10° x 3, poles at -4 (Λ1 = 8 I,
   Λ2 = 16 I), over 10 s (Figs. 4-5), without and with the paper's disturbance (Figs. 6-7):
   "band limited white noise ... 40 % relative to the input signal amplitude ... sample time
   0.1".  Our reading (documented choice): a torque disturbance added to U, per joint of std
   0.4 x max_t |U_i(t)| of the undisturbed run, band-limited by ``simulate.noise(...,
   bandwidth_hz=5)``: the library's first-order band-limited noise with the cut-off
   1 / (2 x 0.1 s) where a noise held over 0.1 s stops being flat (see
   ``robjax.simulate.band_limited_noise``).  Closed-loop poles at θ_des from
   ``design.closed_loop_poles`` (all at -4).
4. The position/velocity/acceleration variant (eq. 22), ``AccelerationFeedbackComputedTorque``
   with the paper's K_A = I.  Its torque depends on the acceleration it causes (an algebraic
   loop).  Simulink solves that loop; so does ``_pva_rollout`` here: the law is affine in the
   measured q̈, τ(q̈) = τ0 + S q̈ (τ0 and S = ∂τ/∂q̈ from the library law itself), and
   M q̈ + n = τ(q̈) + d gives q̈ = (M − S)⁻¹ (τ0 − n + d), integrated by RK4 with the same
   disturbance samples as 3.  The paper's claim "the same curves" as eq. 21 holds without
   disturbance (exact model: the reference model holds exactly); with it the error is driven
   by K_A⁻¹ d = d instead of M⁻¹ d.  The library's sampled version (q̈ by backward
   difference) is also run: for K_A = I it diverges, as its docstring says.
5. The same CT loop with tuned gains: a small ``tuning.tune`` of K_P, K_D (per joint) on the
   disturbed 0 -> 10° task (dt = 0.01 s, training noise key 0) minimising the RMS error with
   the effort ∫‖τ‖² dt held to the analytic design's (``goals.Constraint``), and the gains
   that ``experiments/tune_robust.py`` tuned for its own RX-60 CT task
   (``experiments/results/tuning_robust_part_rx60_rx60_ct_result.json``, ``tuning.load``),
   both compared with the analytic poles-at-−4 design on held-out noise keys (tracking error
   and effort).  The linear loop's K1, K2 are not tuned.

Writes to experiments/out/rx60_paper/ (or --out DIR), every file atomically (temp file +
os.replace): rx60_linear.png, rx60_computed_torque.png, rx60_pva.png, rx60_tuned.png,
summary.md (the markdown table, also printed) and summary.json (the same numbers).
Usage: python experiments/rx60_paper.py [--out DIR] [--quick]   (--quick: shorter linear run,
shorter tuning horizon and fewer iterations; the paper's 10 s CT runs are kept).
"""
from __future__ import annotations

import argparse
import os
import time
import warnings

from _common import ROOT, write_summary, save_fig, to_array  # puts the repo root on sys.path

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import tuning  # noqa: E402
from robjax import design, integrators, metrics  # noqa: E402
from robjax import dynamics as dyn  # noqa: E402
from robjax import trajectory as tj  # noqa: E402
from robjax.control import (AccelerationFeedbackComputedTorque, AccelerationFeedbackGains,  # noqa: E402
                            ComputedTorque, EquilibriumStateFeedback, Measurement, PDGains, Reference)
from robjax.plants import _rx60 as RX  # noqa: E402  (the paper's printed matrices)
from robjax.plants import rx60  # noqa: E402
from robjax.simulate import band_limited_noise, disturbance_key, noise, simulate  # noqa: E402
from tuning.objective import sample_key  # noqa: E402
from tuning import goals  # noqa: E402

OUT = os.path.join(ROOT, "experiments", "out", "rx60_paper")
STORED_CT = os.path.join(ROOT, "experiments", "results", "tuning_robust_part_rx60_rx60_ct_result.json")

POLE_LINEAR, POLE_CT = -8.0, -4.0  # section III and section IV
THETA_DES_DEG = 10.0
T_CT = 10.0  # s, "over a period of 10 seconds"
NOISE_FRACTION = 0.4  # "40 % relative to the input signal amplitude"
NOISE_SAMPLE_TIME = 0.1  # s, "the sample time is equal to 0.1"
BANDWIDTH_HZ = 1.0 / (2.0 * NOISE_SAMPLE_TIME)
DT = 1e-3
DT_TUNE = 1e-2
NOISE_KEY = 0
HELDOUT_KEYS = tuple(range(1, 9))
JOINTS = ("joint 1", "joint 2", "joint 3")


# ----------------------------------------------------------------------------- helpers


def _mat(x) -> list:
    return to_array(x).tolist()


def _poles(p) -> list[complex]:
    return sorted((complex(z) for z in np.asarray(p)), key=lambda z: (z.real, z.imag))


def _fmt_mat(M, digits=4) -> str:
    M = to_array(M)
    return "<br>".join("[" + ", ".join(f"{v:.{digits}f}" for v in row) + "]" for row in M)


def _fmt_poles(ps) -> str:
    return ", ".join(f"{z.real:.6g}" + (f" ± {abs(z.imag):.3g}j" if abs(z.imag) > 1e-6 else "")
                     for z in ps if z.imag >= -1e-6)


def _metrics(t, e, tau) -> dict:
    """RMS of ‖e‖ (rad), ∫‖τ‖² dt and the per-joint peak |τ|."""
    t, e, tau = jnp.asarray(t), jnp.asarray(e), jnp.asarray(tau)
    return {"rms_error_rad": float(metrics.rms_error(t, e)),
            "effort_N2m2s": float(metrics.control_effort(t, tau)),
            "peak_torque_Nm": to_array(jnp.max(jnp.abs(tau), axis=0)).tolist()}


# ----------------------------------------------------------------------------- 1. the model


def model_section(arm) -> dict:
    q_eq = jnp.asarray(RX.THETA_EQ)

    @jax.jit
    def terms(arm):
        lin = design.linearize(arm, q_eq)
        gains = design.equilibrium_design(arm, q_eq, POLE_LINEAR)
        A_cl = design.closed_loop_matrix(arm, EquilibriumStateFeedback(arm, q_eq), gains, q_eq)
        return lin, gains, A_cl, dyn.mass_matrix(arm, q_eq), design.controllability_rank(lin.A, lin.B)

    lin, gains, A_cl, J, rank = terms(arm)
    cl = design.pole_summary(np.linalg.eigvals(to_array(A_cl)))
    A, B = to_array(lin.A), to_array(lin.B)
    K1, K2 = to_array(gains.k1), to_array(gains.k2)
    ol_ours = _poles(np.linalg.eigvals(A))
    ol_paper = _poles(np.linalg.eigvals(RX.PAPER_A))
    lam1, lam2 = design.lambda_from_poles(jnp.asarray(POLE_LINEAR), 3)
    pair = [(0, 1), (1, 0)]
    mask = np.ones((3, 3), bool)
    for ij in pair:
        mask[ij] = False
    return {
        "theta_eq_deg": np.rad2deg(RX.THETA_EQ).tolist(),
        "lambda1": to_array(lam1).tolist(), "lambda2": to_array(lam2).tolist(),
        "paper": {"A": _mat(RX.PAPER_A), "B": _mat(RX.PAPER_B), "K1": _mat(RX.PAPER_K1), "K2": _mat(RX.PAPER_K2)},
        "ours": {"A": A.tolist(), "B": B.tolist(), "K1": K1.tolist(), "K2": K2.tolist(),
                 "J": _mat(J), "u_eq": to_array(lin.u_eq).tolist()},
        "max_abs_diff": {"A": float(np.abs(A - RX.PAPER_A).max()), "B": float(np.abs(B - RX.PAPER_B).max()),
                         "K1": float(np.abs(K1 - RX.PAPER_K1).max()), "K2": float(np.abs(K2 - RX.PAPER_K2).max())},
        # every entry but the paper's asymmetric J12/J21 pair (our J is symmetric: the mean)
        "max_abs_diff_outside_pair": {"K1": float(np.abs(K1 - RX.PAPER_K1)[mask].max()),
                                      "K2": float(np.abs(K2 - RX.PAPER_K2)[mask].max())},
        "controllability_rank": int(rank),
        "open_loop_eigs_ours": ol_ours, "open_loop_eigs_paper": ol_paper,
        "open_loop_unstable": bool(max(z.real for z in ol_ours) > 0),
        "closed_loop_poles": _poles(cl.poles),
        "closed_loop_max_pole_error": float(design.match_poles(cl.poles, np.full(6, POLE_LINEAR))),
        "gains": gains,
    }


# ----------------------------------------------------------------------------- 2. linear control


def linear_section(out: str, arm, gains, T: float) -> dict:
    q_eq = jnp.asarray(RX.THETA_EQ)
    law = EquilibriumStateFeedback(arm, q_eq)
    x0 = (jnp.zeros(3), jnp.zeros(3))
    tr = simulate(arm, law, gains, tj.setpoint(q_eq), x0, dt=DT, duration=T)
    t, q, tau = to_array(tr.t), np.rad2deg(to_array(tr.q)), to_array(tr.tau)
    final = q[-1]
    settle = []
    for j in range(3):  # 2 % of the 45° move
        out_band = np.nonzero(np.abs(q[:, j] - 45.0) > 0.9)[0]
        settle.append(float(t[out_band[-1] + 1]) if out_band.size and out_band[-1] + 1 < len(t) else float("nan"))

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4))
    for j in range(3):
        a0.plot(t, q[:, j], label=rf"$\theta_{j + 1}$")
        a1.plot(t, tau[:, j], label=rf"$U_{j + 1}$")
    a0.axhline(45.0, color="0.6", ls="--", lw=0.8, label=r"$\theta_{eq}$ = 45°")
    a0.set_xlabel("t [s]")
    a0.set_ylabel("joint angle [deg]")
    a0.set_title("Linear control (eq. 16), poles at −8: angular positions (paper Fig. 2)", fontsize=9)
    a0.legend(fontsize=8)
    a1.set_xlabel("t [s]")
    a1.set_ylabel("joint torque U [N m]")
    a1.set_title(r"torques $U = G(\theta_{eq}) + K_1\varphi + K_2\dot\varphi$", fontsize=9)
    a1.legend(fontsize=8)
    save_fig(fig, os.path.join(out, "rx60_linear.png"))
    return {"horizon_s": T, "final_deg": final.tolist(), "max_final_error_deg": float(np.abs(final - 45.0).max()),
            "overshoot_deg": float(np.max(q - 45.0)), "settling_2pct_s": settle,
            "peak_torque_Nm": np.abs(tau).max(0).tolist(), "diverged": bool(tr.diverged)}


# ----------------------------------------------------------------------------- 3. computed torque


def _ct_rollout_fn():
    @jax.jit
    def run(plant, gains, q_des, std):
        return simulate(plant, ComputedTorque(plant), gains, tj.setpoint(q_des), (jnp.zeros(3), jnp.zeros(3)),
                        dt=DT, duration=T_CT, noise=noise(torque_std=std, bandwidth_hz=BANDWIDTH_HZ),
                        key=jax.random.key(NOISE_KEY))
    return run


def _pva_rollout(plant, law, gains, q_des, std, steps):
    """Eq. 22 with its algebraic loop solved exactly at every RK4 stage (module docstring);
    disturbance samples as :func:`simulate` draws them for key ``NOISE_KEY``, held per step."""
    ref = Reference(q_des, jnp.zeros(3), jnp.zeros(3))
    dist = band_limited_noise(disturbance_key(jax.random.key(NOISE_KEY)), 3, steps, DT, std, BANDWIDTH_HZ)
    state0 = law.init(gains, Measurement(t=0.0, q=jnp.zeros(3), qd=jnp.zeros(3)))

    def tau_of(q, qd, qdd):
        return law.step(gains, state0, Measurement(t=0.0, q=q, qd=qd, qdd=qdd), ref)[0]

    def accel_and_tau(q, qd, d):
        z = jnp.zeros(3)
        tau0 = tau_of(q, qd, z)
        S = jax.jacfwd(lambda a: tau_of(q, qd, a))(z)  # the law is affine in q̈
        qdd = jnp.linalg.solve(dyn.mass_matrix(plant, q) - S, tau0 - dyn.bias(plant, q, qd) + d)
        return qdd, tau0 + S @ qdd

    def body(x, d):
        q, qd = x
        _, tau = accel_and_tau(q, qd, d)
        q, qd = integrators.step(lambda q, qd: accel_and_tau(q, qd, d)[0], q, qd, DT, "rk4")
        return (q, qd), (x[0], tau)

    _, (qs, taus) = jax.lax.scan(body, (jnp.zeros(3), jnp.zeros(3)), dist)
    return qs, taus, accel_and_tau


def ct_section(out: str, arm) -> dict:
    q_des = jnp.deg2rad(jnp.full(3, THETA_DES_DEG))
    g = design.computed_torque_gains(1.0, -POLE_CT, n=3)  # ζ = 1, ω_n = 4: Λ1 = 8 I, Λ2 = 16 I
    gains = PDGains(jnp.asarray(g.kp), jnp.asarray(g.kd))
    A_cl = jax.jit(lambda p, g: design.closed_loop_matrix(p, ComputedTorque(p), g, q_des))(arm, gains)
    cl = design.pole_summary(np.linalg.eigvals(to_array(A_cl)))
    run = _ct_rollout_fn()
    clean = run(arm, gains, q_des, jnp.zeros(3))
    amplitude = jnp.max(jnp.abs(clean.tau), axis=0)
    std = NOISE_FRACTION * amplitude
    noisy = run(arm, gains, q_des, std)

    # eq. 22: exact algebraic loop (K_A = I), and the library's sampled law (backward difference)
    pva = AccelerationFeedbackComputedTorque(arm)
    pva_g = AccelerationFeedbackGains(gains.kp, gains.kd, jnp.eye(3))
    steps = int(round(T_CT / DT))
    pva_run = jax.jit(lambda s: _pva_rollout(arm, pva, pva_g, q_des, s, steps)[:2])
    pva_clean_q, pva_clean_tau = pva_run(jnp.zeros(3))
    pva_noisy_q, pva_noisy_tau = pva_run(std)
    accel = _pva_rollout(arm, pva, pva_g, q_des, jnp.zeros(3), 1)[2]
    f_pva = lambda x: jnp.concatenate([x[3:], accel(x[:3], x[3:], jnp.zeros(3))[0]])  # noqa: E731
    pva_poles = _poles(np.linalg.eigvals(to_array(jax.jacfwd(f_pva)(jnp.concatenate([q_des, jnp.zeros(3)])))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the divergence warning is the point
        sampled = simulate(arm, pva, pva_g, tj.setpoint(q_des), (jnp.zeros(3), jnp.zeros(3)), dt=DT, duration=1.0)

    t = to_array(clean.t)
    deg = lambda x: np.rad2deg(to_array(x))  # noqa: E731
    e_clean, e_noisy = to_array(clean.q_ref - clean.q), to_array(noisy.q_ref - noisy.q)
    tail = t >= 5.0  # after the transient: the disturbance-driven error
    res = {
        "theta_des_deg": THETA_DES_DEG, "horizon_s": T_CT, "kp": np.diag(to_array(gains.kp)).tolist(),
        "kd": np.diag(to_array(gains.kd)).tolist(),
        "closed_loop_poles": _poles(cl.poles),
        "closed_loop_max_pole_error": float(design.match_poles(cl.poles, np.full(6, POLE_CT))),
        "disturbance": {"fraction": NOISE_FRACTION, "sample_time_s": NOISE_SAMPLE_TIME,
                        "bandwidth_hz": BANDWIDTH_HZ, "input_amplitude_Nm": to_array(amplitude).tolist(),
                        "std_Nm": to_array(std).tolist(), "key": NOISE_KEY},
        "clean": {"final_deg": deg(clean.q[-1]).tolist(), **_metrics(clean.t, e_clean, clean.tau),
                  "diverged": bool(clean.diverged)},
        "disturbed": {"final_deg": deg(noisy.q[-1]).tolist(), **_metrics(noisy.t, e_noisy, noisy.tau),
                      "tail_rms_error_deg": np.rad2deg(np.sqrt((e_noisy[tail] ** 2).mean(0))).tolist(),
                      "diverged": bool(noisy.diverged)},
        "pva": {
            "ka": "I (paper)", "closed_loop_poles": pva_poles,
            "closed_loop_max_pole_error": float(design.match_poles(np.asarray(pva_poles), np.full(6, POLE_CT))),
            "clean_max_abs_diff_vs_ct_deg": float(np.abs(deg(pva_clean_q) - deg(clean.q)).max()),
            "clean_max_abs_torque_diff_vs_ct_Nm": float(np.abs(to_array(pva_clean_tau) - to_array(clean.tau)).max()),
            "disturbed_max_abs_diff_vs_ct_deg": float(np.abs(deg(pva_noisy_q) - deg(noisy.q)).max()),
            "disturbed_tail_rms_error_deg": np.rad2deg(
                np.sqrt(((to_array(pva_noisy_q) - to_array(q_des))[tail] ** 2).mean(0))).tolist(),
            "sampled_backward_difference_diverged": bool(sampled.diverged),
        },
    }

    fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for j in range(3):
        axs[0, 0].plot(t, deg(clean.q[:, j]), label=rf"$\theta_{j + 1}$")
        axs[0, 1].plot(t, deg(noisy.q[:, j]), label=rf"$\theta_{j + 1}$")
        axs[1, 0].plot(t, to_array(clean.tau[:, j]), label=rf"$U_{j + 1}$")
        axs[1, 1].plot(t, to_array(noisy.tau[:, j]), lw=0.7, label=rf"$U_{j + 1}$")
    for a in axs[0]:
        a.axhline(THETA_DES_DEG, color="0.6", ls="--", lw=0.8, label=r"$\theta_{des}$ = 10°")
        a.set_ylabel("joint angle [deg]")
    for a in axs[1]:
        a.set_ylabel("joint torque U [N m]")
        a.set_xlabel("t [s]")
    fig.suptitle(r"Computed torque (eq. 21), 0 → 10°, poles at −4 ($\Lambda_1 = 8I$, $\Lambda_2 = 16I$)", fontsize=10)
    axs[0, 0].set_title("no disturbance (paper Figs. 4-5)", fontsize=9)
    axs[0, 1].set_title(f"band-limited torque noise ({BANDWIDTH_HZ:g} Hz), std = 40 % of max|U|\n= "
                        f"[{', '.join(f'{v:.2f}' for v in to_array(std))}] N m (paper Figs. 6-7)", fontsize=9)
    for a in axs.ravel():
        a.legend(fontsize=7, loc="best")
    save_fig(fig, os.path.join(out, "rx60_computed_torque.png"))

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for j in range(3):
        a0.plot(t, deg(clean.q[:, j]), color=f"C{j}", lw=2.5, alpha=0.4, label=rf"$\theta_{j + 1}$ eq. 21")
        a0.plot(t, deg(pva_clean_q[:, j]), color=f"C{j}", ls="--", lw=1, label=rf"$\theta_{j + 1}$ eq. 22")
        a1.plot(t, deg(noisy.q[:, j]), color=f"C{j}", lw=1.5, alpha=0.45, label=rf"$\theta_{j + 1}$ eq. 21")
        a1.plot(t, deg(pva_noisy_q[:, j]), color=f"C{j}", ls="--", lw=0.8, label=rf"$\theta_{j + 1}$ eq. 22")
    fig.suptitle(r"Position/velocity feedback (eq. 21, solid) vs position/velocity/acceleration feedback "
                 r"(eq. 22, $K_A = I$, algebraic loop solved; dashed)", fontsize=10)
    a0.set_title("no disturbance: the curves coincide", fontsize=9)
    a1.set_title("with the 40 % band-limited torque disturbance", fontsize=9)
    for a in (a0, a1):
        a.set_xlabel("t [s]")
        a.legend(fontsize=7, ncol=2)
    a0.set_ylabel("joint angle [deg]")
    save_fig(fig, os.path.join(out, "rx60_pva.png"))
    res["_gains"] = gains
    res["_std"] = std
    return res


# ----------------------------------------------------------------------------- 5. tuned gains


def tuned_section(out: str, arm, gains, std, steps: int, iters: int) -> dict:
    q_des = jnp.deg2rad(jnp.full(3, THETA_DES_DEG))
    law = ComputedTorque(arm)
    x0 = (jnp.zeros(3), jnp.zeros(3))
    nz = noise(torque_std=std, bandwidth_hz=BANDWIDTH_HZ)

    @jax.jit
    def evaluate(g, key):
        tr = simulate(arm, law, g, tj.setpoint(q_des), x0, dt=DT_TUNE, steps=steps, noise=nz, key=key)
        e = tr.q_ref - tr.q
        return (metrics.rms_error(tr.t, e), metrics.control_effort(tr.t, tr.tau), jnp.max(jnp.abs(tr.tau)),
                tr.q, tr.tau)

    def heldout(g):
        rows = [evaluate(g, jax.random.key(k)) for k in HELDOUT_KEYS]
        return {"rms_error_rad": float(np.mean([r[0] for r in rows])),
                "effort_N2m2s": float(np.mean([r[1] for r in rows])),
                "peak_torque_Nm": float(np.max([r[2] for r in rows]))}, rows[0]

    task = tuning.Task(tj.setpoint(q_des), x0)
    # the training noise as tune draws it: the problem's key folded with the plant and task
    train_eff = float(evaluate(gains, sample_key(jax.random.key(NOISE_KEY), arm, task))[1])
    problem = tuning.Problem(
        plant=arm, law=law, gains=gains, tasks=task, dt=DT_TUNE, steps=steps,
        sim=dict(noise=nz, key=jax.random.key(NOISE_KEY)), goals=[goals.tracking("rms")],
        constraints=[goals.Constraint(goals.custom("effort_ratio", lambda tr, g: metrics.control_effort(tr.t, tr.tau)
                                                   / train_eff), 1.0)], name="rx60_paper_ct")
    t0 = time.perf_counter()
    result = tuning.tune(problem, iters=iters, lr=0.03)
    wall = time.perf_counter() - t0
    tuned = PDGains(jnp.asarray(result.gains.kp), jnp.asarray(result.gains.kd))
    stored = tuning.load(STORED_CT)
    stored_g = PDGains(jnp.asarray(stored.gains.kp), jnp.asarray(stored.gains.kd))

    rows, first = {}, {}
    for name, g in (("analytic (poles −4)", gains), ("tuned here (equal effort)", tuned),
                    ("tuned by tune_robust (rx60_ct)", stored_g)):
        rows[name], first[name] = heldout(g)
        rows[name]["kp"] = np.diag(to_array(g.kp)).tolist()
        rows[name]["kd"] = np.diag(to_array(g.kd)).tolist()

    t = np.arange(steps) * DT_TUNE
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4))
    for k, (name, r) in enumerate(first.items()):
        err = np.rad2deg(np.linalg.norm(to_array(r[3]) - to_array(q_des), axis=1))
        a0.plot(t, err, color=f"C{k}", lw=1, label=name)
        a1.plot(t, np.linalg.norm(to_array(r[4]), axis=1), color=f"C{k}", lw=0.8, label=name)
    a0.set_yscale("log")
    a0.set_xlabel("t [s]")
    a0.set_ylabel(r"tracking error $\|\theta_{des} - \theta\|$ [deg]")
    a0.set_title(f"Computed torque, 0 → 10°, held-out noise key {HELDOUT_KEYS[0]}", fontsize=9)
    a0.legend(fontsize=7)
    a1.set_yscale("log")
    a1.set_xlabel("t [s]")
    a1.set_ylabel(r"torque norm $\|U\|$ [N m]")
    a1.set_title("effort: analytic vs tuned gains", fontsize=9)
    a1.legend(fontsize=7)
    save_fig(fig, os.path.join(out, "rx60_tuned.png"))
    return {"dt_s": DT_TUNE, "horizon_s": steps * DT_TUNE, "iters": iters, "train_key": NOISE_KEY,
            "heldout_keys": list(HELDOUT_KEYS), "effort_limit_train": train_eff, "tune_wall_s": wall,
            "constraint_at_end": {k: float(v) for k, v in result.constraints.items()},
            "stored_result": os.path.relpath(STORED_CT, ROOT), "rows": rows}


# ----------------------------------------------------------------------------- report


def _table(m: dict, lin: dict, ct: dict, tu: dict) -> str:
    L = ["# RX-60 seed paper: linear and nonlinear computed torque control", ""]
    L += [f"## Identified model at θ_eq = 45° x 3 (poles at −8: Λ1 = {m['lambda1'][0]:g} I, "
          f"Λ2 = {m['lambda2'][0]:g} I)", "",
          "| matrix | paper (printed) | ours (robjax.plants.rx60) | max abs diff |", "|---|---|---|---|"]
    for k in ("K1", "K2"):
        L.append(f"| {k} | {_fmt_mat(m['paper'][k])} | {_fmt_mat(m['ours'][k])} | {m['max_abs_diff'][k]:.4g} "
                 f"(outside the (1,2)/(2,1) pair: {m['max_abs_diff_outside_pair'][k]:.1e}) |")
    for k in ("A", "B"):
        L.append(f"| {k} (rows 4-6) | {_fmt_mat(np.asarray(m['paper'][k])[3:])} | "
                 f"{_fmt_mat(np.asarray(m['ours'][k])[3:])} | {m['max_abs_diff'][k]:.4g} |")
    L += ["", "The paper's J (= −K2/16) is not symmetric in (1,2)/(2,1); a mass matrix is, so ours holds the "
          "pair's mean: that pair is the only difference beyond the printed digits.", ""]
    L += ["| quantity | paper | ours |", "|---|---|---|",
          f"| open-loop eigenvalues of A | {_fmt_poles(m['open_loop_eigs_paper'])} (unstable) | "
          f"{_fmt_poles(m['open_loop_eigs_ours'])} (unstable: {m['open_loop_unstable']}) |",
          f"| rank of Q = (B, AB, ..., A⁵B) | 6 (full) | {m['controllability_rank']} |",
          f"| closed-loop poles, linear law at θ_eq | all −8 | {_fmt_poles(m['closed_loop_poles'])} "
          f"(max error {m['closed_loop_max_pole_error']:.1e}) |",
          f"| closed-loop poles, CT (eq. 21) at θ_des | all −4 | {_fmt_poles(ct['closed_loop_poles'])} "
          f"(max error {ct['closed_loop_max_pole_error']:.1e}) |",
          f"| closed-loop poles, eq. 22 (algebraic loop solved) | — | {_fmt_poles(ct['pva']['closed_loop_poles'])} |",
          ""]
    L += [f"## Simulations (RK4, dt = {DT:g} s)", "",
          "| run | paper | ours |", "|---|---|---|",
          f"| linear 0 → 45°, {lin['horizon_s']:g} s | converges to 45° | final "
          f"[{', '.join(f'{v:.4f}' for v in lin['final_deg'])}]°, overshoot {lin['overshoot_deg']:.2e}°, "
          f"2 % settling [{', '.join(f'{v:.3f}' for v in lin['settling_2pct_s'])}] s, peak |U| "
          f"[{', '.join(f'{v:.1f}' for v in lin['peak_torque_Nm'])}] N m |",
          f"| CT 0 → 10°, 10 s | converges to 10° | final [{', '.join(f'{v:.4f}' for v in ct['clean']['final_deg'])}]°, "
          f"peak |U| [{', '.join(f'{v:.2f}' for v in ct['clean']['peak_torque_Nm'])}] N m, "
          f"effort {ct['clean']['effort_N2m2s']:.4g} N²m²s |",
          f"| CT + 40 % disturbance | reaches the target, noisy | final "
          f"[{', '.join(f'{v:.3f}' for v in ct['disturbed']['final_deg'])}]°, RMS error after 5 s "
          f"[{', '.join(f'{v:.3f}' for v in ct['disturbed']['tail_rms_error_deg'])}]°, noise std "
          f"[{', '.join(f'{v:.2f}' for v in ct['disturbance']['std_Nm'])}] N m |",
          f"| eq. 22 (K_A = I) vs eq. 21, no disturbance | \"the same curves\" | max abs(θ diff) "
          f"{ct['pva']['clean_max_abs_diff_vs_ct_deg']:.2e}°, max abs(U diff) "
          f"{ct['pva']['clean_max_abs_torque_diff_vs_ct_Nm']:.2e} N m |",
          f"| eq. 22 vs eq. 21, with disturbance | \"the same curves\" | max abs(θ diff) "
          f"{ct['pva']['disturbed_max_abs_diff_vs_ct_deg']:.3g}°; eq. 22 RMS error after 5 s "
          f"[{', '.join(f'{v:.3f}' for v in ct['pva']['disturbed_tail_rms_error_deg'])}]° (error driven by "
          "K_A⁻¹ d instead of M⁻¹ d) |",
          f"| eq. 22 sampled (q̈ by backward difference, K_A = I) | — | diverged: "
          f"{ct['pva']['sampled_backward_difference_diverged']} (as the law's docstring predicts) |", ""]
    L += [f"## Computed torque with tuned gains (0 → 10°, 40 % disturbance, dt = {tu['dt_s']:g} s, "
          f"{tu['horizon_s']:g} s; mean over held-out noise keys {tu['heldout_keys'][0]}..{tu['heldout_keys'][-1]})", "",
          "| gains | K_P (diag) | K_D (diag) | RMS error [rad] | effort ∫‖U‖²dt [N²m²s] | peak abs(U) [N m] |",
          "|---|---|---|---|---|---|"]
    for name, r in tu["rows"].items():
        L.append(f"| {name} | {', '.join(f'{v:.4g}' for v in r['kp'])} | {', '.join(f'{v:.4g}' for v in r['kd'])} "
                 f"| {r['rms_error_rad']:.5g} | {r['effort_N2m2s']:.5g} | {r['peak_torque_Nm']:.4g} |")
    L += ["", f"Tuned here: {tu['iters']} Adam iterations of tuning.tune on noise key {tu['train_key']}, RMS error "
          f"minimised with the effort ratio ∫‖U‖²dt / {tu['effort_limit_train']:.5g} (the analytic design's on the "
          f"training key) held <= 1; {tu['tune_wall_s']:.1f} s.  tune_robust's gains were tuned for its own task (quintic move, 30 % "
          "wrong model, ω_n = 20 design), loaded from "
          f"`{tu['stored_result']}`.", ""]
    return "\n".join(L)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=OUT, help="output folder (default experiments/out/rx60_paper)")
    ap.add_argument("--quick", action="store_true", help="short horizons, few tuning iterations")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    T_lin, tune_steps, tune_iters = (2.0, 150, 4) if args.quick else (4.0, 1000, 40)
    t0 = time.perf_counter()

    arm = rx60()
    walls = {}
    m = model_section(arm)
    walls["model"] = time.perf_counter() - t0
    lin = linear_section(args.out, arm, m.pop("gains"), T_lin)
    walls["linear"] = time.perf_counter() - t0 - sum(walls.values())
    ct = ct_section(args.out, arm)
    walls["computed_torque"] = time.perf_counter() - t0 - sum(walls.values())
    tu = tuned_section(args.out, arm, ct.pop("_gains"), ct.pop("_std"), tune_steps, tune_iters)
    walls["tuned"] = time.perf_counter() - t0 - sum(walls.values())
    summary = {"quick": args.quick, "model": m, "linear": lin, "computed_torque": ct, "tuned": tu,
               "wall_s": time.perf_counter() - t0, "section_wall_s": walls}
    return write_summary(args.out, _table(m, lin, ct, tu), summary)


if __name__ == "__main__":
    main()
