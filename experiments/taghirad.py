"""Taghirad, *Robotics: Mechanics and Control*, ch. 6 "Motion Control": the chapter's worked
example and its controllers, reproduced with robjax.trajectory, robjax.control and robjax.simulate.

1. Cubic example (slide 12): θ0 = 15°, θf = 75°, ω0 = ωf = 0, tf = 3 s; the seed prints
   θ(t) = 15 + 20t² − 4.44t³, θ̇ = 40t − 13.33t², θ̈ = 40 − 26.66t (its numbers truncated to
   two decimals), velocity zero at both ends, acceleration not (``trajectory.cubic``).
2. PID with actuator saturation (slides 24-26) on the independent-joint model
   I_e q̈ + b_e q̇ + g(q) = τ (``plants.single_joint``: I_e = 0.5, b_e = 0.1, m g r = 0.981 N m),
   gains placing the cubic's roots at −4 (K_P = 24, K_D = 5.9, K_I = 32; Routh bound
   K_I < (b_e + K_D) K_P / I_e), unit step, |τ| ≤ 3 N m: no anti-windup vs clamping vs
   back-calculation (K_b = 5) vs unsaturated; and PD's steady-state error e_ss = g/K_P.
3. Multivariable joint-space control on ``plants.planar(2)`` (slides 32-39): PD + FF vs computed
   torque (IDC) vs partial feedback linearisation (PD + ĝ), with the exact model and with a
   model 20 % heavier, a quintic joint motion started 0.1 rad off; with the exact model the IDC
   error obeys ë + K_d ė + K_p e = 0 (critically damped, ω_n = 10 rad/s): e(t) = e0 (1 + ω_n t) e^{−ω_n t}.
4. Computed torque in task space (slides 40-41), ``TaskComputedTorque`` on planar(2): a
   straight-line quintic in x-y started 5 cm off; e_χ obeys ë + K_d ė + K_p e = 0 (ω_n = 5 rad/s, ζ = 1).
5. Robust IDC (slides 44-50), single joint, nominal model 30 % heavier: ρ = 0 (plain IDC) vs
   switching δa = −ρ v/‖v‖ vs boundary layer ε = 0.002 — chattering (sign flips of δa per second,
   torque total variation) vs smooth, and the boundary-layer ultimate bound.
6. Adaptive IDC (slides 51-54), single joint with a wrong model, parameters Φ = (I_e, b_e, m r)
   (regressor [q̈, q̇, g cos q]) estimated from (0.65, 0.2, 0.07), true (0.5, 0.1, 0.1), persistently exciting two-sine reference: parameter convergence
   and the tracking error.

Writes to experiments/out/taghirad/ (or --out DIR), every file atomically (temp file +
os.replace): cubic.png, pid_windup.png, joint_space_laws.png, task_space_ct.png, robust_idc.png,
adaptive_idc.png, summary.md (the markdown table, also printed) and summary.json.
Usage: python experiments/taghirad.py [--out DIR] [--quick]   (--quick: shorter horizons).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os

from _common import write_summary, save_fig, to_float, timed, sines  # puts the repo root on sys.path

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from robjax import control, design, dynamics, plants, trajectory  # noqa: E402
from robjax.control.adaptive import AdaptiveGains, adaptive_inverse_dynamics  # noqa: E402
from robjax.control.robust import RobustGains, robust_inverse_dynamics, ultimate_bound  # noqa: E402
from robjax.control.task_space import TaskComputedTorque, TaskGains  # noqa: E402
from robjax.metrics import step_info  # noqa: E402
from robjax.simulate import simulate_jit  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "taghirad")

# 2. PID + saturation
IE, BE = 0.5, 0.1
PID_POLES = (-4.0, -4.0, -4.0)
LIMIT, KB = 3.0, 5.0
NO_LIMIT = 1e9  # 'unsaturated' runs reuse the saturated law's compiled rollout
PID_DT = 1e-2
# 3. joint-space laws
JS_KP, JS_KD = 100.0, 20.0
JS_Q1 = (1.0, 0.8)
JS_TF, JS_E0, JS_DT = 2.0, 0.1, 1e-3
MASS_ERR = 1.2
# 4. task space
TS_KP, TS_KD = 25.0, 10.0
TS_Q0 = (0.3, 1.2)
TS_MOVE, TS_E0, TS_TF = (-0.3, -0.2), (0.05, -0.03), 2.0
# 5./6. robust, adaptive
RA_DT = 0.002


# ----------------------------------------------------------------------------- helpers


def _trunc(x, digits=2) -> float:
    """Truncate toward zero to ``digits`` decimals (how the seed prints its coefficients)."""
    s = 10**digits
    return math.trunc(x * s) / s


# ----------------------------------------------------------------------------- 1. cubic


def cubic_example(out: str) -> dict:
    ref = trajectory.cubic(jnp.asarray(15.0), jnp.asarray(75.0), 3.0)
    a = [float(x) for x in np.asarray(ref.coefficients())]
    t = np.linspace(0.0, 3.0, 301)
    q, qd, qdd = (np.asarray(x) for x in jax.vmap(ref)(jnp.asarray(t)))
    seed = {"a0": 15.0, "a1": 0.0, "a2": 20.0, "a3": -4.44, "v1": 40.0, "v2": -13.33, "acc0": 40.0, "acc1": -26.66}
    ours = {"a0": a[0], "a1": a[1], "a2": a[2], "a3": a[3], "v1": 2 * a[2], "v2": 3 * a[3], "acc0": 2 * a[2],
            "acc1": 6 * a[3]}
    res = {"coefficients": a, "seed": seed, "ours": ours,
           "ours_truncated_2dp": {k: _trunc(v) for k, v in ours.items()},
           "theta_end": [float(q[0]), float(q[-1])], "velocity_end": [float(qd[0]), float(qd[-1])],
           "acceleration_end": [float(qdd[0]), float(qdd[-1])], "theta_mid": float(q[150]),
           "max_velocity": float(qd.max()), "t_max_velocity": float(t[np.argmax(qd)])}
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, y, lab, title in zip(axes, (q, qd, qdd), ("θ [deg]", "θ̇ [deg/s]", "θ̈ [deg/s²]"),
                                 (rf"θ = 15 + {a[2]:.4g} t² {a[3]:+.4g} t³", rf"θ̇ = {2 * a[2]:.4g} t {3 * a[3]:+.4g} t²",
                                  rf"θ̈ = {2 * a[2]:.4g} {6 * a[3]:+.4g} t")):
        ax.plot(t, y, color="C0")
        ax.axhline(0, color="0.7", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(lab)
        ax.set_title(title, fontsize=10)
    axes[1].plot([0, 3], [0, 0], "o", color="C3", label="zero velocity at the ends")
    axes[2].plot([0, 3], [qdd[0], qdd[-1]], "o", color="C3", label="non-zero acceleration at the ends")
    axes[1].legend(fontsize=8)
    axes[2].legend(fontsize=8)
    fig.suptitle(r"Cubic trajectory $θ_0$ = 15°, $θ_f$ = 75°, $ω_0 = ω_f$ = 0, $t_f$ = 3 s (slide 12)", fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "cubic.png"))
    return res


# ----------------------------------------------------------------------------- 2. PID + windup


def pid_windup(out: str, T: float) -> dict:
    plant = plants.single_joint()
    mgr = to_float(plant.m * plant.g * plant.r)
    g = design.pid_gains(IE, BE, jnp.asarray(PID_POLES))
    kp, ki, kd = to_float(g.kp), to_float(g.ki), to_float(g.kd)
    ki_max = to_float(design.pid_ki_max(IE, BE, kp, kd))
    ref = trajectory.setpoint(jnp.ones(1))
    x0 = (jnp.zeros(1), jnp.zeros(1))
    steps = int(round(T / PID_DT))
    cases = {"unsaturated": (control.pid(limit=NO_LIMIT), g),
             "saturated, no anti-windup": (control.pid(limit=LIMIT), g),
             "saturated, clamping": (control.pid(limit=LIMIT, anti_windup="clamping"), g),
             "saturated, back-calculation": (control.pid(limit=LIMIT, anti_windup="back_calculation"),
                                             g._replace(kb=jnp.asarray(KB)))}
    res = {"Ie": IE, "be": BE, "mgr": mgr, "gains": {"kp": kp, "ki": ki, "kd": kd, "kb": KB}, "limit": LIMIT,
           "ki_max_routh": ki_max, "ki_max_formula": (BE + kd) * kp / IE, "cases": {}}
    fig, (a0, a1, a2) = plt.subplots(1, 3, figsize=(15, 4))
    for i, (name, (law, gg)) in enumerate(cases.items()):
        tr = simulate_jit(plant, law, gg, ref, x0, dt=PID_DT, steps=steps)
        t, q = np.asarray(tr.t), np.asarray(tr.q[:, 0])
        si = step_info(jnp.asarray(t), jnp.asarray(q), yfinal=1.0, y0=0.0)
        res["cases"][name] = {"overshoot_pct": to_float(si["overshoot"]), "settling_time_2pct": to_float(si["settling_time"]),
                              "max_abs_integral": float(np.max(np.abs(np.asarray(tr.log)))),
                              "final_error": float(1.0 - q[-1]),
                              "max_abs_tau": float(np.max(np.abs(np.asarray(tr.tau))))}
        ls = "--" if name == "unsaturated" else "-"
        a0.plot(t, q, ls, color=f"C{i}", label=name)
        a1.plot(t, np.asarray(tr.tau[:, 0]), ls, color=f"C{i}", label=name)
        a2.plot(t, np.asarray(tr.log[:, 0]), ls, color=f"C{i}", label=name)
    a0.axhline(1.0, color="0.6", lw=0.8)
    a0.set_ylabel("q [rad]")
    a0.set_title(f"unit step, PID poles at {PID_POLES[0]:g} (K_P = {kp:g}, K_I = {ki:g}, K_D = {kd:g})", fontsize=10)
    a1.set_ylabel("applied torque τ [N m]")
    a1.set_ylim(-1.5 * LIMIT, 2.5 * LIMIT)
    a1.set_title(f"actuator limit |τ| ≤ {LIMIT:g} N m (unsaturated run: axis clipped)", fontsize=10)
    a2.set_ylabel(r"integral action $K_I\int e\,dt$ [N m]")
    a2.set_title("integrator windup", fontsize=10)
    for ax in (a0, a1, a2):
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7)
    fig.suptitle(r"PID with saturation on $I_e\ddot q + b_e\dot q + mgr\cos q = τ$ ($I_e$ = 0.5, $b_e$ = 0.1, "
                 "mgr = 0.981 N m), slides 24-26", fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "pid_windup.png"))
    # PD steady-state error e_ss = g_i / k_p (slide 22), g_i the gravity torque at rest
    pd = simulate_jit(plant, control.pid(limit=NO_LIMIT), g._replace(ki=jnp.asarray(0.0)), ref, x0, dt=PID_DT,
                      steps=steps)  # PD = PID with K_I = 0
    q_ss = float(pd.q[-1, 0])
    res["pd_steady_state"] = {"e_ss": 1.0 - q_ss, "g_over_kp": mgr * math.cos(q_ss) / kp}
    res["horizon_s"] = T
    return res


# ----------------------------------------------------------------------------- 3. joint space


def joint_space_laws(out: str, T: float) -> dict:
    plant = plants.planar(2)
    heavy = dataclasses.replace(plant, mass=MASS_ERR * plant.mass)
    ref = trajectory.quintic(jnp.zeros(2), jnp.asarray(JS_Q1), JS_TF)
    x0 = (jnp.full(2, JS_E0), jnp.zeros(2))  # q_d(0) = 0: e(0) = −0.1 rad on both joints
    steps = int(round(T / JS_DT))
    g = control.PDGains(jnp.asarray(JS_KP), jnp.asarray(JS_KD))
    laws = {"PD + FF": control.PDFeedforward, "computed torque (IDC)": control.ComputedTorque,
            "partial feedback linearisation (PD + ĝ)": control.PartialFeedbackLinearization}
    wn = math.sqrt(JS_KP)
    res = {"kp": JS_KP, "kd": JS_KD, "omega_n": wn, "zeta": JS_KD / (2 * wn), "mass_error": MASS_ERR,
           "e0": -JS_E0, "laws": {}}
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
    for i, (name, cls) in enumerate(laws.items()):
        entry = {}
        for j, (mname, model) in enumerate((("exact model", plant), (f"model mass ×{MASS_ERR:g}", heavy))):
            tr = simulate_jit(plant, cls(model), g, ref, x0, dt=JS_DT, steps=steps)
            t = np.asarray(tr.t)
            e = np.asarray(tr.q_ref - tr.q)
            en = np.linalg.norm(e, axis=1)
            late = t >= 0.5
            d = {"max_abs_error": float(np.max(np.abs(e))), "max_error_norm_after_0.5s": float(en[late].max()),
                 "final_error_norm": float(en[-1])}
            if cls is control.ComputedTorque and j == 0:
                e_an = -JS_E0 * (1 + wn * t) * np.exp(-wn * t)
                d["max_dev_from_analytic"] = float(np.max(np.abs(e - e_an[:, None])))
            entry[mname] = d
            axes[j].plot(t, en, color=f"C{i}", label=name)
            axes[j].set_title(mname, fontsize=10)
        res["laws"][name] = entry
    t = np.asarray(tr.t)
    axes[0].plot(t, math.sqrt(2) * JS_E0 * (1 + wn * t) * np.exp(-wn * t), "k:", lw=1.5,
                 label=r"$\|e_0\|(1+ω_n t)e^{-ω_n t}$ (IDC, exact model)")
    for ax in axes:
        ax.set_yscale("log")
        ax.set_ylim(1e-7, 0.5)
        ax.set_xlabel("t [s]")
        ax.axvline(JS_TF, color="0.7", lw=0.8)
        ax.legend(fontsize=7, loc="lower left")
    axes[0].set_ylabel(r"joint error $\|q_d - q\|$ [rad]")
    fig.suptitle(rf"planar(2), quintic 0 → ({JS_Q1[0]:g}, {JS_Q1[1]:g}) rad in {JS_TF:g} s from 0.1 rad off; "
                 rf"$K_p$ = {JS_KP:g}, $K_d$ = {JS_KD:g} (IDC: 1/s², 1/s; PD: N m/rad, N m s/rad), dt = {JS_DT * 1e3:g} ms",
                 fontsize=10)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "joint_space_laws.png"))
    res["horizon_s"] = T
    return res


# ----------------------------------------------------------------------------- 4. task space


def task_space_ct(out: str, T: float) -> dict:
    plant = plants.planar(2)
    q0 = jnp.asarray(TS_Q0)
    x0 = dynamics.forward_kinematics(plant, q0)[:2, 3]
    xs = x0 + jnp.asarray(TS_E0)  # the line starts 5 cm away from the tool
    xf = xs + jnp.asarray(TS_MOVE)
    ref_x = trajectory.quintic(xs, xf, TS_TF)
    law = TaskComputedTorque(plant, ref_x, task="position", rows=(0, 1))
    dt = 1e-3
    steps = int(round(T / dt))
    tr = simulate_jit(plant, law, TaskGains(jnp.asarray(TS_KP), jnp.asarray(TS_KD)), trajectory.setpoint(jnp.zeros(2)),
                      (q0, jnp.zeros(2)), dt=dt, steps=steps)
    t = np.asarray(tr.t)
    e = np.asarray(tr.log)  # x_d − x
    wn = math.sqrt(TS_KP)
    e_an = np.asarray(TS_E0)[None, :] * ((1 + wn * t) * np.exp(-wn * t))[:, None]
    xy = np.asarray(jax.vmap(lambda q: dynamics.forward_kinematics(plant, q)[:2, 3])(tr.q))
    xd = np.asarray(jax.vmap(lambda s: ref_x(s)[0])(jnp.asarray(t)))
    u = np.asarray(TS_MOVE) / np.linalg.norm(TS_MOVE)
    off_line = (xy - np.asarray(xs)) @ np.array([-u[1], u[0]])
    late = t >= 2.0
    res = {"kp": TS_KP, "kd": TS_KD, "omega_n": wn, "zeta": TS_KD / (2 * wn), "e0": list(TS_E0),
           "max_dev_from_analytic": float(np.max(np.abs(e - e_an))),
           "max_task_error_after_2s": float(np.max(np.linalg.norm(e[late], axis=1))),
           "max_distance_from_line_after_2s": float(np.max(np.abs(off_line[late]))), "horizon_s": T}
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.5))
    a0.plot(xd[:, 0], xd[:, 1], "k--", lw=1.5, label=r"desired straight line $χ_d(t)$")
    a0.plot(xy[:, 0], xy[:, 1], color="C0", label="tool path")
    a0.plot(*np.asarray(x0), "o", color="C3", label="start (5 cm off)")
    a0.set_xlabel("x [m]")
    a0.set_ylabel("y [m]")
    a0.set_aspect("equal", adjustable="datalim")
    a0.set_title("tool path in the x-y plane", fontsize=10)
    a0.legend(fontsize=8)
    for k, lab in enumerate(("x", "y")):
        a1.plot(t, e[:, k], color=f"C{k}", label=rf"$e_{lab}$ simulated")
        a1.plot(t, e_an[:, k], ":", color="k", lw=1.5, label=rf"$e_{{{lab},0}}(1+ω_n t)e^{{-ω_n t}}$" if k == 0 else None)
    a1.axhline(0, color="0.7", lw=0.8)
    a1.set_xlabel("t [s]")
    a1.set_ylabel(r"task error $χ_d - χ$ [m]")
    a1.set_title(rf"$\ddot e + K_d \dot e + K_p e = 0$, $K_p$ = {TS_KP:g}, $K_d$ = {TS_KD:g} (max dev {res['max_dev_from_analytic']:.1e} m)",
                 fontsize=10)
    a1.legend(fontsize=8)
    fig.suptitle("Computed torque in task space on planar(2) (slides 40-41), dt = 1 ms", fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "task_space_ct.png"))
    return res


# ----------------------------------------------------------------------------- 5. robust IDC


def robust_idc(out: str, T: float) -> dict:
    plant = plants.single_joint()
    model = plants.single_joint(M=0.5 * 1.3, m=1.3)
    law = robust_inverse_dynamics(model)
    ref = sines([[0.5, 0.2]], [[0.3, 0.6]])
    q0, qd0, _ = ref(0.0)
    steps = int(round(T / RA_DT))
    res = {"model_error": 1.3, "kp": 25.0, "kd": 10.0, "rho": 10.0, "dt": RA_DT, "cases": {}}
    runs = {}
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for i, (name, rho, eps) in enumerate((("IDC (ρ = 0)", 0.0, 0.0), ("switching (ε = 0)", 10.0, 0.0),
                                           ("boundary layer (ε = 0.002)", 10.0, 0.002))):
        g = RobustGains(kp=jnp.asarray(25.0), kd=jnp.asarray(10.0), rho=jnp.asarray(rho), epsilon=jnp.asarray(eps),
                        Q=jnp.asarray(1.0))
        tr = simulate_jit(plant, law, g, ref, (q0, qd0), dt=RA_DT, steps=steps)
        runs[name] = tr
        t = np.asarray(tr.t)
        en = np.linalg.norm(np.concatenate([np.asarray(tr.q - tr.q_ref), np.asarray(tr.qd - tr.qd_ref)], 1), axis=1)
        da = np.asarray(tr.log.delta_a)
        tau = np.asarray(tr.tau)
        half = t >= T / 2
        d = {"rho": rho, "epsilon": eps, "max_error_norm": float(en.max()),
             "max_error_norm_second_half": float(en[half].max()),
             "delta_a_sign_flips_per_s": float(np.sum(np.diff(np.sign(da), axis=0) != 0) / T),
             "torque_total_variation_per_s": float(np.sum(np.abs(np.diff(tau, axis=0))) / T)}
        if eps > 0:
            d["ultimate_bound"] = to_float(ultimate_bound(g.kp, g.kd, g.Q, g.rho, g.epsilon, 1))
        res["cases"][name] = d
        z = 1 if rho > 0 and eps == 0 else 3  # the chattering run behind the smooth ones
        axes[0].plot(t, en, color=f"C{i}", lw=0.9, label=name, zorder=z)
        axes[1].plot(t, tau[:, 0], color=f"C{i}", lw=0.7 if z == 1 else 1.5, label=name, zorder=z)
        axes[2].plot(t, da[:, 0], color=f"C{i}", lw=0.7 if z == 1 else 1.5, label=name, zorder=z)
    bl = res["cases"]["boundary layer (ε = 0.002)"]["ultimate_bound"]
    axes[0].axhline(bl, color="C2", ls="--", lw=1, label=f"boundary-layer ultimate bound {bl:.3g}")
    axes[0].set_yscale("log")
    axes[0].set_ylabel(r"$\|ε\| = \|[\tilde q; \dot{\tilde q}]\|$ [rad, rad/s]")
    axes[0].set_title("tracking error", fontsize=10)
    axes[1].set_ylabel("τ [N m]")
    axes[1].set_title("torque: switching chatters", fontsize=10)
    axes[2].set_ylabel(r"robust term δa [rad/s²]")
    axes[2].set_title(r"δa = −ρ v/max(‖v‖, ε)", fontsize=10)
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7, loc="lower right", framealpha=0.95)
    fig.suptitle(r"Robust IDC on the single joint, nominal model 30 % heavier, $K_p$ = 25, $K_d$ = 10, ρ = 10, "
                 f"dt = {RA_DT * 1e3:g} ms (slides 44-50)", fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "robust_idc.png"))
    res["horizon_s"] = T
    return res


# ----------------------------------------------------------------------------- 6. adaptive IDC


def adaptive_idc(out: str, T: float) -> dict:
    plant = plants.single_joint()
    model = plants.single_joint(M=0.5 * 1.3, m=0.7, b=0.2)
    law = adaptive_inverse_dynamics(model, RA_DT)
    g = AdaptiveGains(kp=jnp.asarray(25.0), kd=jnp.asarray(10.0), gamma=jnp.asarray([0.05] * 3), Q=jnp.asarray(1.0))
    ref = sines([[0.8, 0.4]], [[0.5, 1.3]])
    q0, qd0, _ = ref(0.0)
    steps = int(round(T / RA_DT))
    tr = simulate_jit(plant, law, g, ref, (q0, qd0), dt=RA_DT, steps=steps)
    ct = simulate_jit(plant, control.ComputedTorque(model), control.PDGains(jnp.asarray(25.0), jnp.asarray(10.0)), ref,
                      (q0, qd0), dt=RA_DT, steps=steps)
    t = np.asarray(tr.t)
    th = np.asarray(tr.log)
    theta = np.asarray(dynamics.inertial_parameters(plant))
    e = np.abs(np.asarray(tr.q - tr.q_ref))[:, 0]
    e_ct = np.abs(np.asarray(ct.q - ct.q_ref))[:, 0]
    n1 = int(round(1.0 / RA_DT))
    names = ("I_e [kg m²]", "b_e [N m s]", "m r [kg m]")
    plot_names = (r"$I_e$ [kg m²]", r"$b_e$ [N m s]", r"$m r$ [kg m]")
    res = {"theta_true": theta.tolist(), "theta_initial": th[0].tolist(), "theta_final": th[-1].tolist(),
           "relative_error_initial": (np.abs(th[0] - theta) / theta).tolist(),
           "relative_error_final": (np.abs(th[-1] - theta) / theta).tolist(), "parameter_names": list(names),
           "max_abs_error_first_1s": float(e[:n1].max()), "max_abs_error_last_1s": float(e[-n1:].max()),
           "idc_fixed_model_max_abs_error_last_1s": float(e_ct[-n1:].max()),
           "gains": {"kp": 25.0, "kd": 10.0, "gamma": 0.05, "Q": 1.0}, "dt": RA_DT, "horizon_s": T}
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(13, 4.5))
    for k in range(3):
        a0.plot(t, th[:, k] / theta[k], color=f"C{k}", label=rf"{plot_names[k]}: $\hat Φ/Φ$ (true {theta[k]:.3g})")
    a0.axhline(1.0, color="k", ls="--", lw=1)
    a0.set_xlabel("t [s]")
    a0.set_ylabel(r"estimate / true value $\hat Φ_i / Φ_i$")
    a0.set_title(r"parameter estimates, $Γ^{-1}$ = 20", fontsize=10)
    a0.legend(fontsize=8)
    a1.semilogy(t, e_ct, color="0.5", lw=0.8, label="IDC on the fixed wrong model")
    a1.semilogy(t, e, color="C3", lw=0.8, label="adaptive IDC")
    a1.set_xlabel("t [s]")
    a1.set_ylabel(r"$|q_d - q|$ [rad]")
    a1.set_title("tracking error", fontsize=10)
    a1.legend(fontsize=8)
    fig.suptitle(r"Adaptive IDC on the single joint (slides 51-54), $K_p$ = 25, $K_d$ = 10, two-sine reference, "
                 f"dt = {RA_DT * 1e3:g} ms", fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "adaptive_idc.png"))
    return res


# ----------------------------------------------------------------------------- report


def _table(cu, pw, js, ts, ro, ad) -> str:
    L = ["# Taghirad ch. 6: motion control", ""]
    L += ["## 1. Cubic example (θ0 = 15°, θf = 75°, tf = 3 s)", "",
          "| term | seed | ours | ours truncated to 2 dp |", "|---|---|---|---|"]
    lab = {"a0": "a0 [deg]", "a1": "a1 [deg/s]", "a2": "a2 (t²) [deg/s²]", "a3": "a3 (t³) [deg/s³]",
           "v1": "θ̇: t coefficient", "v2": "θ̇: t² coefficient", "acc0": "θ̈: constant", "acc1": "θ̈: t coefficient"}
    for k, name in lab.items():
        L.append(f"| {name} | {cu['seed'][k]:g} | {cu['ours'][k]:.6g} | {cu['ours_truncated_2dp'][k]:g} |")
    L += ["", f"θ(0), θ(3) = {cu['theta_end'][0]:g}°, {cu['theta_end'][1]:g}°; θ̇(0), θ̇(3) = {cu['velocity_end'][0]:.3g}, "
          f"{cu['velocity_end'][1]:.3g} °/s; θ̈(0), θ̈(3) = {cu['acceleration_end'][0]:.6g}, {cu['acceleration_end'][1]:.6g} °/s² "
          f"(not zero, as the seed notes); peak θ̇ = {cu['max_velocity']:.6g} °/s at t = {cu['t_max_velocity']:g} s. "
          "The seed's −26.66 is −26.666… truncated (rounded: −26.67).", ""]
    gg = pw["gains"]
    L += [f"## 2. PID with saturation (I_e = {pw['Ie']:g}, b_e = {pw['be']:g}, |τ| ≤ {pw['limit']:g} N m; "
          f"K_P = {gg['kp']:g}, K_I = {gg['ki']:g}, K_D = {gg['kd']:g})", "",
          f"Routh bound K_I < (b_e + K_D) K_P / I_e = {pw['ki_max_formula']:.6g} (design.pid_ki_max: {pw['ki_max_routh']:.6g}); "
          f"PD steady-state error e_ss = {pw['pd_steady_state']['e_ss']:.6g} rad vs the seed's g/K_P = "
          f"{pw['pd_steady_state']['g_over_kp']:.6g} rad (g at the rest angle).", "",
          "| case | overshoot [%] | settling 2 % [s] | max abs integral action [N m] | final error [rad] |",
          "|---|---|---|---|---|"]
    for name, c in pw["cases"].items():
        L.append(f"| {name} | {c['overshoot_pct']:.2f} | {c['settling_time_2pct']:.3g} | {c['max_abs_integral']:.3g} "
                 f"| {c['final_error']:.2e} |")
    L += ["", "Seed (slide 26): with saturation \"the output response becomes much slower\" and with integral action "
          "\"actuator windup will result\"; anti-windup (robjax.control.pid) removes the windup overshoot.", ""]
    L += [f"## 3. PD + FF vs computed torque vs partial feedback linearisation (planar(2), K_p = {js['kp']:g}, "
          f"K_d = {js['kd']:g}, e(0) = {js['e0']:g} rad)", "",
          "| law | model | max abs error [rad] | max ‖e‖ after 0.5 s [rad] | final ‖e‖ [rad] |", "|---|---|---|---|---|"]
    for name, ent in js["laws"].items():
        for m, d in ent.items():
            L.append(f"| {name} | {m} | {d['max_abs_error']:.3g} | {d['max_error_norm_after_0.5s']:.3g} "
                     f"| {d['final_error_norm']:.3g} |")
    dev = js["laws"]["computed torque (IDC)"]["exact model"]["max_dev_from_analytic"]
    L += ["", f"IDC with the exact model follows e(t) = e0 (1 + ω_n t) e^(−ω_n t) (ω_n = {js['omega_n']:g}) to {dev:.2e} rad "
          "(seed: ë + K_d ė + K_p e = 0, configuration independent). PD + FF with the exact model also converges "
          "(M_e ë + K_d ė + K_p e = 0, configuration dependent); partial feedback linearisation (PD + ĝ) is only "
          "proved for constant q_d and lags during the motion.", ""]
    L += [f"## 4. Computed torque in task space (planar(2), K_p = {ts['kp']:g}, K_d = {ts['kd']:g}, ω_n = {ts['omega_n']:g}, "
          f"ζ = {ts['zeta']:g})", "", "| quantity | seed | ours |", "|---|---|---|",
          f"| max abs(e_χ − e_χ,0 (1 + ω_n t) e^(−ω_n t)) [m] | 0 (ë + K_d ė + K_p e = 0, linear, decoupled) "
          f"| {ts['max_dev_from_analytic']:.2e} |",
          f"| max ‖e_χ‖ after 2 s [m] | → 0 | {ts['max_task_error_after_2s']:.2e} |",
          f"| max distance from the straight line after 2 s [m] | → 0 | {ts['max_distance_from_line_after_2s']:.2e} |", ""]
    L += [f"## 5. Robust IDC (nominal model ×{ro['model_error']:g}, K_p = {ro['kp']:g}, K_d = {ro['kd']:g}, ρ = {ro['rho']:g})", "",
          "| case | δa sign flips per s | torque total variation per s [N m/s] | max ‖ε‖ | max ‖ε‖, 2nd half |",
          "|---|---|---|---|---|"]
    for name, c in ro["cases"].items():
        L.append(f"| {name} | {c['delta_a_sign_flips_per_s']:.4g} | {c['torque_total_variation_per_s']:.4g} "
                 f"| {c['max_error_norm']:.3g} | {c['max_error_norm_second_half']:.3g} |")
    bl = ro["cases"]["boundary layer (ε = 0.002)"]
    L += ["", f"Boundary-layer ultimate bound sqrt(λmax(P)/λmin(P)) sqrt(ρ ε / (2 λmin(Q))) = {bl['ultimate_bound']:.4g}; "
          "seed: the switching term \"results into chattering\", the boundary layer makes it linear inside ‖v‖ ≤ ε.", ""]
    L += ["## 6. Adaptive IDC (single joint, K_p = 25, K_d = 10, Γ = 0.05, Q = I)", "",
          "| parameter | true | initial estimate | final estimate | relative error initial → final |", "|---|---|---|---|---|"]
    for k, name in enumerate(ad["parameter_names"]):
        L.append(f"| {name} | {ad['theta_true'][k]:.4g} | {ad['theta_initial'][k]:.4g} | {ad['theta_final'][k]:.4g} "
                 f"| {ad['relative_error_initial'][k]:.3f} → {ad['relative_error_final'][k]:.3f} |")
    L += ["", f"max abs(q_d − q): first second {ad['max_abs_error_first_1s']:.3g} rad, last second "
          f"{ad['max_abs_error_last_1s']:.3g} rad (fixed wrong model, plain IDC: {ad['idc_fixed_model_max_abs_error_last_1s']:.3g} rad). "
          "Seed: V̇ = −εᵀQε, so ε → 0; the estimates converge under persistent excitation.", ""]
    return "\n".join(L)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=OUT, help="output folder (default experiments/out/taghirad)")
    ap.add_argument("--quick", action="store_true", help="shorter horizons")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    T_pid, T_js, T_ts, T_ro, T_ad = (10.0, 3.0, 3.0, 3.0, 10.0) if args.quick else (15.0, 4.0, 4.0, 6.0, 20.0)

    timings = {}
    cu = timed(timings, cubic_example, args.out)
    pw = timed(timings, pid_windup, args.out, T_pid)
    js = timed(timings, joint_space_laws, args.out, T_js)
    ts = timed(timings, task_space_ct, args.out, T_ts)
    ro = timed(timings, robust_idc, args.out, T_ro)
    ad = timed(timings, adaptive_idc, args.out, T_ad)
    summary = {"quick": args.quick, "timings_s": timings, "cubic": cu, "pid_windup": pw, "joint_space": js, "task_space": ts,
               "robust": ro, "adaptive": ad}
    return write_summary(args.out, _table(cu, pw, js, ts, ro, ad), summary)


if __name__ == "__main__":
    main()
