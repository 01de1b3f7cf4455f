"""The Cartesian parallel manipulator chapter's four controllers (section 4, eqs. 40-43),
compared on one trajectory on the analytic model (``robjax.plants.cartesian_parallel``) and
on the MuJoCo closed kinematic chain (``robjax.mjx.parallel``: a translating platform, three
PRRR limbs and three ``<equality><connect>`` loop closures; the shipped
``robjax/models/cartesian_parallel.xml`` is its dt = 1e-4 instance), stepped by MJX.

Laws (robjax.control), each with the analytic model as its own (exact) model:

* PD (eq. 40)                   F = K_P e + K_D ė                          ``PD``
* PD + gravity (eq. 41)         F = K_P e + K_D ė + K(q)                   ``PDGravity``
* PD + feedforward (eq. 42)     F = M(q_d) q̈_d + G(q_d, q̇_d) q̇_d + K(q_d) + K_P e + K_D ė   ``PDFeedforward``
* computed torque (eq. 43)      F = M(q) (q̈_d + K_D ė + K_P e) + G(q, q̇) q̇ + K(q)           ``ComputedTorque``

(``PDGravity`` compensates K(q) at the measured q, the chapter's K(q_d) for its set-point
analysis; on a trajectory the two differ by K's slope times the error.)  Gains: error poles
at ζ = 1, ω_n = ``OMEGA_N``: computed torque K_P = ω_n² I, K_D = 2 ω_n I; the PD family
K_P = M_ii(q0) ω_n², K_D = 2 M_ii(q0) ω_n (``design.pd_gains`` on the diagonal of M at the
start), so all four have the same linearised error dynamics at q0 where M is diagonal-
dominant.  Trajectory: q_d = a (1 − cos 2π f t) per axis (the library's ``sinusoid`` with
phase −π/2 and offset a; at rest at q = 0 at t = 0: the start is on the trajectory), a =
``AMPLITUDE`` m, f = ``FREQ_HZ``.  The seed gives no numbers (its simulation section is
not in the extraction), so what is checked is what its text claims:

* PD: the largest error (no model; gravity on z is fought by K_P alone);
* PD + gravity: asymptotically stable only for constant references: a tracking error remains;
* PD + feedforward: with an exact model and zero initial error "sufficient to maintain zero
  tracking error" (here: the integration error only);
* computed torque: a global linearisation: the error obeys ë + K_D ė + K_P e = 0 exactly.
  Checked from a 5 mm initial error against the closed form e(t) = e0 (1 + ω_n t) e^(−ω_n t)
  (a run of its own, analytic model);
* the chapter's property that M − 2G is skew symmetric (W = M' − 2G), numerically.

Rollouts: one control period of 1 ms (zero-order hold).  Analytic: ``robjax.simulate`` (RK4,
dt = 1 ms).  MJX: the closed chain's 12 joints stepped by ``mjx.step`` (Euler, dt = 0.1 ms,
10 steps per control period); the laws see the three slider coordinates (qpos/qvel of s1,
s2, s3) and their forces drive the three slider motors.  ``robjax.mjx.simulate_mjx`` is not
used: it hands the law every MuJoCo dof, and a closed chain's law acts on a subset.  The four
laws run in one compiled rollout per backend, batched with ``vmap`` over a one-hot choice
(``_OneOf``).  Reported: RMS and peak ‖e‖, effort ∫‖F‖² dt and peak |F|, per law and
backend, the largest MJX − analytic difference, and the closure residual (slider
coordinate − platform coordinate).

Writes to experiments/out/cartesian_parallel/ (or --out DIR), every file atomically (temp
file + os.replace): cp_tracking.png, cp_forces.png, cp_computed_torque_error.png,
summary.md (the markdown table, also printed) and summary.json (the same numbers).
Usage: python experiments/cartesian_parallel.py [--out DIR] [--quick]   (--quick: 1 s horizon
instead of 4 s).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import time
from typing import Any

from _common import write_summary, save_fig, to_array  # puts the repo root on sys.path

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

with contextlib.redirect_stdout(io.StringIO()):  # MuJoCo's "Failed to import warp" lines
    import mujoco  # noqa: E402
    from mujoco import mjx  # noqa: E402

from robjax import design, metrics  # noqa: E402
from robjax import dynamics as dyn  # noqa: E402
from robjax import trajectory as tj  # noqa: E402
from robjax._pytree import pytree_dataclass  # noqa: E402
from robjax.control import (PD, ComputedTorque, ControlLaw, Measurement, PDFeedforward, PDGains,  # noqa: E402
                            PDGravity, Reference)
from robjax.mjx.parallel import cartesian_parallel_mjcf, closed_chain_qpos  # noqa: E402
from robjax.plants import cartesian_parallel  # noqa: E402
from robjax.simulate import simulate  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "cartesian_parallel")

OMEGA_N = 20.0  # rad/s, ζ = 1 for every law
AMPLITUDE = (0.04, 0.03, 0.02)  # m
FREQ_HZ = (0.5, 0.5, 1.0)
E0 = 0.005  # m, initial error of the computed-torque linearity check
DT = 1e-3  # control period and analytic RK4 step
DT_MJX = 1e-4  # MuJoCo Euler step (10 per control period)
LAWS = ("PD", "PD + gravity", "PD + feedforward", "computed torque")
EQS = ("eq. 40", "eq. 41", "eq. 42", "eq. 43")
SLIDERS = np.array([3, 6, 9])  # qpos/qvel of s1, s2, s3 (after the platform's px, py, pz)


# ----------------------------------------------------------------------------- laws


@pytree_dataclass
class _OneOf(ControlLaw):
    """Σ_k w_k law_k: with a one-hot ``w`` it is law k.  ``vmap`` over ``w`` runs the four
    (stateless) laws in one compiled rollout; ``gains`` is a tuple, one entry per law."""

    laws: Any
    w: Any

    def check_gains(self, gains, n):
        for law, g in zip(self.laws, gains):
            law.check_gains(g, n)

    def step(self, gains, state, measurement, reference):
        taus = [law.step(g, state, measurement, reference)[0] for law, g in zip(self.laws, gains)]
        return sum(w * tau for w, tau in zip(self.w, taus)), state


def make_laws(plant, q0):
    M0 = jnp.diag(dyn.mass_matrix(plant, q0))
    pd = design.pd_gains(M0, 0.0, 1.0, OMEGA_N)
    pd = PDGains(jnp.diag(pd.kp), jnp.diag(pd.kd))
    ct = design.computed_torque_gains(1.0, OMEGA_N, n=3)
    ct = PDGains(jnp.asarray(ct.kp), jnp.asarray(ct.kd))
    laws = (PD(), PDGravity(plant), PDFeedforward(plant), ComputedTorque(plant))
    return laws, (pd, pd, pd, ct), to_array(M0)


def reference():
    a = jnp.asarray(AMPLITUDE)
    return tj.sinusoid(a, jnp.asarray(FREQ_HZ), phase=-math.pi / 2, offset=a)


# ----------------------------------------------------------------------------- rollouts


def analytic_rollouts(plant, laws, gains, ref, x0s, steps):
    """vmap over (one-hot law choice, initial state): one compiled ``simulate``."""
    def one(w, q0, qd0):
        return simulate(plant, _OneOf(laws, w), gains, ref, (q0, qd0), dt=DT, steps=steps, integrator="rk4")
    ws, q0s, qd0s = x0s
    return jax.jit(jax.vmap(one))(ws, q0s, qd0s)


def _qvel_of(plant, q, qd, eps=1e-6):
    """Closed-chain qvel (12,) for slider velocity qd: central difference of closed_chain_qpos."""
    return (closed_chain_qpos(plant, q + eps * qd) - closed_chain_qpos(plant, q - eps * qd)) / (2 * eps)


def mjx_rollouts(plant, laws, gains, ref, q0, qd0, steps, n_sub):
    """The closed chain under each law (vmap over the one-hot choice); the law measures the
    sliders and drives the slider motors.  Returns t, q (sliders), qd, tau, q_ref, platform
    position (for the closure residual) per law."""
    m = mujoco.MjModel.from_xml_string(cartesian_parallel_mjcf(plant, timestep=DT_MJX, integrator="Euler"))
    mx = mjx.put_model(m, impl="jax")
    qpos0 = jnp.asarray(closed_chain_qpos(plant, to_array(q0)))
    qvel0 = jnp.asarray(_qvel_of(plant, to_array(q0), to_array(qd0)))
    S = jnp.asarray(SLIDERS)
    d0 = mjx.make_data(mx)

    def one(w):
        law = _OneOf(laws, w)

        def period(carry, k):
            qpos, qvel = carry
            t = k * DT
            r = ref(t)
            meas = Measurement(t=t, q=qpos[S], qd=qvel[S])
            tau, _ = law.step(gains, (), meas, Reference(*r))

            def sub(c, _):
                d = mjx.step(mx, d0.replace(qpos=c[0], qvel=c[1], ctrl=tau))
                return (d.qpos, d.qvel), None

            new, _ = jax.lax.scan(sub, (qpos, qvel), None, length=n_sub)
            return new, (qpos[S], qvel[S], tau, r[0], qpos[:3])

        _, rec = jax.lax.scan(period, (qpos0, qvel0), jnp.arange(steps))
        return rec

    return jax.jit(jax.vmap(one))(jnp.eye(4))


def _row(t, q, q_ref, tau):
    e = jnp.asarray(q_ref) - jnp.asarray(q)
    t, tau = jnp.asarray(t), jnp.asarray(tau)
    return {"rms_error_mm": 1e3 * float(metrics.rms_error(t, e)),
            "peak_error_mm": 1e3 * float(jnp.max(jnp.linalg.norm(e, axis=1))),
            "effort_N2s": float(metrics.control_effort(t, tau)),
            "peak_force_N": float(jnp.max(jnp.abs(tau)))}


def skew_check(plant) -> float:
    """max |W + W^T| / max |W| for W = M' − 2G at a few random states (chapter: W skew)."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(3):
        q, qd = jnp.asarray(rng.uniform(-0.05, 0.05, 3)), jnp.asarray(rng.uniform(-0.5, 0.5, 3))
        Md = jax.jvp(lambda x: dyn.mass_matrix(plant, x), (q,), (qd,))[1]
        W = to_array(Md - 2.0 * plant.chapter_coriolis_matrix(q, qd))
        worst = max(worst, float(np.abs(W + W.T).max() / np.abs(W).max()))
    return worst


# ----------------------------------------------------------------------------- experiment


def run(out: str, T: float) -> dict:
    plant = cartesian_parallel()
    ref = reference()
    steps = int(round(T / DT))
    q0, qd0, _ = ref(0.0)
    q0, qd0 = jnp.asarray(q0), jnp.asarray(qd0)
    laws, gains, M0 = make_laws(plant, q0)
    eye = jnp.eye(4)
    # 4 laws from the trajectory's start + computed torque and PD + FF from a 5 mm error
    ws = jnp.concatenate([eye, eye[jnp.array([3, 2])]])
    q0s = jnp.stack([q0] * 4 + [q0 - E0] * 2)
    qd0s = jnp.stack([qd0] * 6)
    t0 = time.perf_counter()
    an = analytic_rollouts(plant, laws, gains, ref, (ws, q0s, qd0s), steps)
    jax.block_until_ready(an.q)
    wall_an = time.perf_counter() - t0
    t0 = time.perf_counter()
    mq, mqd, mtau, mref, mplat = mjx_rollouts(plant, laws, gains, ref, q0, qd0, steps, int(round(DT / DT_MJX)))
    jax.block_until_ready(mq)
    wall_mjx = time.perf_counter() - t0

    t = to_array(an.t[0])
    rows = {}
    for k, name in enumerate(LAWS):
        a = _row(an.t[k], an.q[k], an.q_ref[k], an.tau[k])
        mj = _row(an.t[k], mq[k], mref[k], mtau[k])
        rows[name] = {
            "equation": EQS[k], "analytic": a, "mjx": mj,
            "max_abs_q_mjx_minus_analytic_mm": 1e3 * float(jnp.max(jnp.abs(mq[k] - an.q[k]))),
            "max_abs_force_mjx_minus_analytic_N": float(jnp.max(jnp.abs(mtau[k] - an.tau[k]))),
            "closure_residual_mm": 1e3 * float(jnp.max(jnp.abs(mq[k] - mplat[k]))),
            "mjx_reference_matches": bool(np.allclose(to_array(mref[k]), to_array(an.q_ref[k]), atol=1e-12)),
        }
    # computed torque from a 5 mm error: closed form of ë + 2ω ė + ω² e = 0 with ė(0) = 0
    closed = E0 * (1.0 + OMEGA_N * t) * np.exp(-OMEGA_N * t)
    e_ct = to_array(an.q_ref[4] - an.q[4])
    e_ff = to_array(an.q_ref[5] - an.q[5])
    ct_check = {
        "e0_mm": 1e3 * E0,
        "max_abs_ct_minus_closed_form_mm": 1e3 * float(np.abs(e_ct - closed[:, None]).max()),
        "max_abs_pdff_minus_closed_form_mm": 1e3 * float(np.abs(e_ff - closed[:, None]).max()),
        "ct_error_at_0.25s_mm": (1e3 * e_ct[int(round(0.25 / DT))]).tolist(),
        "closed_form_at_0.25s_mm": 1e3 * float(closed[int(round(0.25 / DT))]),
    }

    # ------------------------------------------------------------------ figures
    fig, ax = plt.subplots(figsize=(8, 4.5))
    widths = (1.6, 1.6, 3.5, 1.2)  # PD + FF drawn wide: computed torque lies on it
    for k, name in enumerate(LAWS):
        ax.plot(t, 1e3 * np.linalg.norm(to_array(an.q_ref[k] - an.q[k]), axis=1), color=f"C{k}", lw=widths[k],
                alpha=0.6 if k == 2 else 1.0, label=f"{name} ({EQS[k]}), analytic")
        ax.plot(t, 1e3 * np.linalg.norm(to_array(mref[k] - mq[k]), axis=1), color=f"C{k}", ls="--", lw=1,
                label=f"{name}, MJX closed chain")
    ax.set_yscale("log")
    ax.set_ylim(1e-4, None)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"tracking error $\|q_d - q\|$ [mm]")
    ax.set_title(rf"Cartesian parallel manipulator: tracking error, error poles ζ = 1, $ω_n$ = {OMEGA_N:g} rad/s"
                 "\n(PD + feedforward and computed torque coincide; MJX dashed lines hide under the analytic ones "
                 "for PD, PD + gravity)", fontsize=8)
    ax.legend(fontsize=7, ncol=2, loc="center right")
    save_fig(fig, os.path.join(out, "cp_tracking.png"))

    fig, axs = plt.subplots(1, 3, figsize=(13, 4), sharex=True)
    for i, axis in enumerate("xyz"):
        for k, name in enumerate(LAWS):
            axs[i].plot(t, to_array(an.tau[k, :, i]), color=f"C{k}", lw=widths[k], alpha=0.6 if k == 2 else 1.0,
                        label=f"{name}, analytic")
            axs[i].plot(t, to_array(mtau[k, :, i]), color=f"C{k}", ls="--", lw=1, label=f"{name}, MJX")
        axs[i].set_xlabel("t [s]")
        axs[i].set_ylabel(rf"actuator force $F_{axis}$ [N]")
        axs[i].set_title(f"slider {i + 1} (along {axis})", fontsize=9)
    handles, labels = axs[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, ncol=4, loc="lower center", bbox_to_anchor=(0.5, -0.12))
    fig.suptitle("Actuator forces on the trajectory (solid: analytic model, dashed: MJX closed chain; "
                 "PD + feedforward and computed torque coincide)", fontsize=10)
    fig.subplots_adjust(wspace=0.35)
    save_fig(fig, os.path.join(out, "cp_forces.png"))

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.2))
    for i, axis in enumerate("xyz"):
        a0.plot(t, 1e3 * e_ct[:, i], color=f"C{i}", lw=1.2, label=f"computed torque, $e_{axis}$")
        a0.plot(t, 1e3 * e_ff[:, i], color=f"C{i}", ls=":", lw=1.2, label=f"PD + feedforward, $e_{axis}$")
        a1.plot(t, 1e6 * (e_ct[:, i] - closed), color=f"C{i}", lw=1.2, label=f"computed torque, $e_{axis}$")
        a1.plot(t, 1e6 * (e_ff[:, i] - closed), color=f"C{i}", ls=":", lw=1.2, label=f"PD + feedforward, $e_{axis}$")
    a0.plot(t, 1e3 * closed, color="k", ls="--", lw=1, label=r"$e_0 (1 + \omega_n t) e^{-\omega_n t}$")
    for a in (a0, a1):
        a.set_xlim(0, min(T, 0.6))
        a.set_xlabel("t [s]")
        a.legend(fontsize=7)
    a0.set_ylabel(r"tracking error $e = q_d - q$ [mm]")
    a0.set_title(f"From a {1e3 * E0:g} mm initial error on every axis (analytic model)", fontsize=9)
    a1.axhline(0.0, color="0.6", lw=0.8)
    a1.set_ylabel(r"$e(t) - e_0 (1 + \omega_n t) e^{-\omega_n t}$ [µm]")
    a1.set_title(r"deviation from the linear error dynamics $\ddot e + K_D \dot e + K_P e = 0$"
                 "\n(computed torque: the 1 ms zero-order hold only)", fontsize=9)
    save_fig(fig, os.path.join(out, "cp_computed_torque_error.png"))

    return {
        "horizon_s": T, "dt_control_s": DT, "dt_mjx_s": DT_MJX, "omega_n": OMEGA_N,
        "amplitude_m": list(AMPLITUDE), "freq_hz": list(FREQ_HZ),
        "gains": {"pd_family_kp": (M0 * OMEGA_N**2).tolist(), "pd_family_kd": (2 * M0 * OMEGA_N).tolist(),
                  "ct_kp": OMEGA_N**2, "ct_kd": 2 * OMEGA_N, "M_diag_q0": M0.tolist()},
        "plant": {k: float(np.asarray(getattr(plant, k))) for k in "ABCE"},
        "laws": rows, "ct_linear_error": ct_check, "skew_residual": skew_check(plant),
        "wall_s": {"analytic": wall_an, "mjx": wall_mjx},
    }


def _table(r: dict) -> str:
    L = ["# Cartesian parallel manipulator: PD, PD + gravity, PD + feedforward, computed torque", "",
         f"Trajectory q_d = a (1 − cos 2π f t), a = {r['amplitude_m']} m, f = {r['freq_hz']} Hz, "
         f"{r['horizon_s']:g} s from rest on the trajectory; error poles ζ = 1, ω_n = {r['omega_n']:g} rad/s "
         f"(PD family: K_P = M_ii(q0) ω_n² = [{', '.join(f'{v:.4g}' for v in r['gains']['pd_family_kp'])}] N/m); "
         f"control period {r['dt_control_s'] * 1e3:g} ms.  Analytic: RK4; MJX: closed chain, Euler "
         f"{r['dt_mjx_s'] * 1e3:g} ms.", "",
         "| law | seed's claim | RMS error analytic [mm] | RMS error MJX [mm] | peak error analytic / MJX [mm] "
         "| effort ∫‖F‖²dt analytic / MJX [N²s] | peak abs(F) analytic / MJX [N] | max abs(q_MJX − q_analytic) [mm] "
         "| closure residual [mm] |", "|---|---|---|---|---|---|---|---|---|"]
    claims = {"PD": "no model: largest error, \"motor overworks\"",
              "PD + gravity": "stable for set-points only: tracking error remains",
              "PD + feedforward": "exact model, zero initial error: zero tracking error",
              "computed torque": "global linearisation: ë + K_D ė + K_P e = 0"}
    for name, row in r["laws"].items():
        a, m = row["analytic"], row["mjx"]
        L.append(f"| {name} ({row['equation']}) | {claims[name]} | {a['rms_error_mm']:.4g} | {m['rms_error_mm']:.4g} "
                 f"| {a['peak_error_mm']:.4g} / {m['peak_error_mm']:.4g} | {a['effort_N2s']:.5g} / {m['effort_N2s']:.5g} "
                 f"| {a['peak_force_N']:.4g} / {m['peak_force_N']:.4g} | {row['max_abs_q_mjx_minus_analytic_mm']:.3g} "
                 f"| {row['closure_residual_mm']:.2g} |")
    c = r["ct_linear_error"]
    L += ["", "| check | seed | ours |", "|---|---|---|",
          f"| computed torque from e0 = {c['e0_mm']:g} mm vs e0 (1 + ω_n t) e^(−ω_n t) | exact | max abs diff "
          f"{c['max_abs_ct_minus_closed_form_mm']:.2e} mm (PD + feedforward: {c['max_abs_pdff_minus_closed_form_mm']:.3g} mm) |",
          f"| M − 2G skew symmetric | yes | max abs(W + Wᵀ) / max abs(W) = {r['skew_residual']:.1e} |",
          f"| chapter coefficients A, B, C, E | (symbols only) | A = {r['plant']['A']:.4g} kg, B = {r['plant']['B']:.4g} "
          f"kg m², C = {r['plant']['C']:.4g} N m, E = {r['plant']['E']:.4g} N |", "",
          f"Wall time (compile included): analytic {r['wall_s']['analytic']:.1f} s (6 rollouts, one compile), MJX "
          f"{r['wall_s']['mjx']:.1f} s (4 rollouts, one compile).", ""]
    return "\n".join(L)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=OUT, help="output folder (default experiments/out/cartesian_parallel)")
    ap.add_argument("--quick", action="store_true", help="1 s horizon instead of 4 s")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    r = run(args.out, 1.0 if args.quick else 4.0)
    summary = {"quick": args.quick, **r}
    return write_summary(args.out, _table(r), summary)


if __name__ == "__main__":
    main()
