"""Melchiorri, *Control of robot manipulators*: the decentralized-control examples and the
inverse-dynamics example, reproduced with robjax.design, robjax.control and robjax.simulate.

1. Disturbance rejection of the three cascades (slides 27-38) on one DC-motor joint
   Θ/V_A = k_m / (s (1 + s T_m)), designed for the same (δ, ω_n) as experiments/seed_loops.py
   (k_m = 1, T_m = 0.1 s, δ = 0.7, ω_n = 4 rad/s, X_R = 100 for the acceleration cascade):
   the seed's disturbance reduction factors X_R = K_P k_TP, K_P k_TP K_V, K_P k_TP K_V K_A and
   output recovery times T_R = max(T_P | T_m | T_A, 1/(δω_n)), next to the exact
   disturbance-output transfer functions Θ/D' = −k_m s / den of ``design.closed_loop``: for a
   unit step disturbance ∫θ dt = −1/X_R exactly; impulse responses with and without control
   (slide 29: without control the output keeps an offset −k_m).
2. The PI position loop's three T_P cases (slides 23-26), loop k_m K_P (1 + sT_P)/(s²(1 + sT_m)),
   K = k_m K_P k_TP: T_P < T_m unstable for every K (Routh: stable iff T_P > T_m);
   T_P > T_m at low gain: δω_n < 1/T_P < 1/τ; T_P ≫ T_m at high gain: δω_n > 1/τ ≈ 1/T_P and
   δω_n < 1/(2T_m); root loci with the asymptote centroid.
3. State-variable filter example (slides 39-41): k1 = k2 = 10 (ω_nf = 10, δ_f = 0.5) on a
   trapezoidal-velocity position (0 → 24 rad, 3 rad/s, 1.5 rad/s², 10 s: chosen to match the
   slide's axes), without and with position noise ("white noise, amplitude 0.0005", read as
   Simulink band-limited white noise of power 0.0005 sampled every h: σ = sqrt(0.0005/h)).
4. Reference signal compensation (slides 50-53): G = 1/(s + 10), R = 100(s + 10)/(s + 100),
   C_a = none / static 10 / full 10 + s (k_a,p = 10, k_a,v = 1), cubic reference 0 → 500 in
   10 s; the loop in continuous time (RK4, controller in the ODE) and digitally with the
   library laws (TransferFunctionController + ReferenceCompensation, ZOH).
5. Decentralized feed-forward (slides 54-58): the three cascades on a DC motor + gearbox
   (robjax.actuators.dc_motor, K_r = 100) driving a linear joint, with / without the
   feedforward reference Θ'_r, quintic 0 → 2 rad in 2 s.
6. Inverse dynamics example (slide 85): (2 + sin q) q̈ + q̇³ sqrt(1 − 0.5 cos q) + sqrt(1 + q²) = u
   (``plants.scalar_nonlinear``), ComputedTorque with the exact model, k_P = 100, k_D = 14,
   trapezoidal velocity 0 → 90 rad (15 rad/s, 5 rad/s²), control sampled every 0.1 ms (ZOH):
   the residual error is the sample-and-hold error, of the slide's order (±3e-3 rad).

Writes to experiments/out/melchiorri/ (or --out DIR), every file atomically (temp file +
os.replace): cascade_disturbance.png, position_loop_cases.png, state_variable_filter.png,
reference_compensation.png, decentralized_feedforward.png, inverse_dynamics.png, summary.md
(the markdown table, also printed) and summary.json (the same numbers).
Usage: python experiments/melchiorri.py [--out DIR] [--quick]   (--quick: shorter horizons).
"""
from __future__ import annotations

import argparse
import math
import os

from _common import write_summary, save_fig, to_float, poles_of, fmt_poles, timed  # puts the repo root on sys.path

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from robjax import control, design, dynamics, integrators, plants, trajectory  # noqa: E402
from robjax import simulate as sim  # noqa: E402
from robjax.actuators import dc_motor  # noqa: E402
from robjax.control import cascade as casc  # noqa: E402
from robjax.control import reference_compensation as rc  # noqa: E402
from robjax.control.protocol import Measurement, Reference, Sum  # noqa: E402
from robjax.design.siso import controllable_canonical  # noqa: E402
from robjax.metrics import step_info  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "melchiorri")

# 1. cascades (same design as experiments/seed_loops.py)
KM, TM = 1.0, 0.1
DELTA, OMEGA_N, XR_PVA = 0.7, 4.0, 100.0
# 2. T_P cases: (T_P, K = k_m K_P k_TP)
TP_CASES = {"T_P < T_m": (0.05, 20.0), "T_P > T_m (low gain)": (0.2, 10.0),
            "T_P >> T_m (high gain)": (2.0, 5.0)}
TP_LABELS = {"T_P < T_m": r"$T_P < T_m$", "T_P > T_m (low gain)": r"$T_P > T_m$ (low gain)",
             "T_P >> T_m (high gain)": r"$T_P \gg T_m$ (high gain)"}
TP_HORIZON = {"T_P < T_m": 8.0, "T_P > T_m (low gain)": 10.0, "T_P >> T_m (high gain)": 8.0}
# 3. state-variable filter
K1 = K2 = 10.0
SVF_Q1, SVF_V, SVF_A = 24.0, 3.0, 1.5
SVF_H = 1e-3
NOISE_POWER = 5e-4
# 4. reference compensation
RC_H, RC_T, RC_YF, RC_TF = 1e-3, 12.0, 500.0, 10.0
# 5. decentralized feedforward
KR = 100.0
FF_DT, FF_EVERY, FF_QF, FF_TF = 1e-4, 2, 2.0, 2.0
# 6. inverse dynamics
ID_KP, ID_KD = 100.0, 14.0
ID_QF, ID_V, ID_A = 90.0, 15.0, 5.0
ID_H = 1e-4


# ----------------------------------------------------------------------------- helpers


def _pair(ps):
    """(δω_n, ω_n, 1/τ) of a cubic's complex pair and real pole (None if all real)."""
    c = [z for z in ps if abs(z.imag) > 1e-9]
    r = [z for z in ps if abs(z.imag) <= 1e-9]
    if not c:
        return None
    return -c[0].real, abs(c[0]), -r[0].real


# ----------------------------------------------------------------------------- 1. disturbance


def cascade_disturbance(out: str, T: float) -> dict:
    designs = {
        "position (PI)": design.position_loop(DELTA, OMEGA_N, KM, TM),
        "position + velocity": design.position_velocity_loops(DELTA, OMEGA_N, KM, TM),
        "position + velocity + acceleration": design.position_velocity_acceleration_loops(
            DELTA, OMEGA_N, XR_PVA, KM, TM),
    }
    h = 1e-4
    t = np.arange(int(round(T / h))) * h
    tj = jnp.asarray(t)
    res = {}
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.5))
    y_open = np.asarray(design.impulse_response(jnp.array([-KM]), jnp.array([TM, 1.0, 0.0]), tj))
    a0.plot(t, y_open, "k--", lw=1, label=r"no control: $-k_m/(s(1+sT_m))$")
    for i, (name, d) in enumerate(designs.items()):
        tf = design.closed_loop(d, KM, TM)
        num_d, den = np.asarray(tf.num_d), np.asarray(tf.den)
        g = {k: to_float(v) for k, v in d._asdict().items()}
        if name.startswith("position (PI)"):
            xr_seed = g["KP"] * g["kTP"]
            tr_seed = max(g["TP"], 1 / (DELTA * OMEGA_N))
        elif "acceleration" in name:
            xr_seed = g["KP"] * g["kTP"] * g["KV"] * g["KA"]
            tr_seed = max(g["TA"], 1 / (DELTA * OMEGA_N))
        else:
            xr_seed = g["KP"] * g["kTP"] * g["KV"]
            tr_seed = max(TM, 1 / (DELTA * OMEGA_N))
        y_imp = np.asarray(design.impulse_response(jnp.asarray(num_d), jnp.asarray(den), tj))
        y_step = np.asarray(design.step_response(jnp.asarray(num_d), jnp.asarray(den), tj))
        area = float(np.trapezoid(y_step, t))
        peak_i = int(np.argmax(np.abs(y_imp)))
        above = np.nonzero(np.abs(y_imp) > 0.02 * abs(y_imp[peak_i]))[0]
        recovery = float(t[above[-1]]) if len(above) else 0.0
        ps = poles_of(den)
        slowest = 1.0 / min(-z.real for z in ps)
        res[name] = {
            "gains": g, "XR": g["XR"], "TR": g["TR"], "XR_seed_formula": xr_seed, "TR_seed_formula": tr_seed,
            "den": den.tolist(), "num_d": num_d.tolist(), "poles": ps,
            "step_disturbance_integral": area, "minus_inverse_XR": -1.0 / g["XR"],
            "step_disturbance_peak": float(np.min(y_step)), "impulse_peak": float(y_imp[peak_i]),
            "impulse_final": float(y_imp[-1]), "impulse_recovery_2pct_s": recovery,
            "slowest_time_constant_s": slowest,
        }
        a0.plot(t, y_imp, color=f"C{i}", label=f"{name}: $X_R$ = {g['XR']:.3g}, $T_R$ = {g['TR']:.3g} s")
        a1.plot(t, y_step, color=f"C{i}", label=rf"{name}: $\int\theta\,dt$ = {area:.4f} (−1/$X_R$ = {-1 / g['XR']:.4f})")
    a0.axhline(0, color="0.7", lw=0.8)
    a0.set_xlabel("t [s]")
    a0.set_ylabel(r"$\theta$ [rad] per unit impulse of $d'$ [V s]")
    a0.set_title("Impulse disturbance (slide 29): without and with control", fontsize=10)
    a0.legend(fontsize=7)
    a1.axhline(0, color="0.7", lw=0.8)
    a1.set_xlabel("t [s]")
    a1.set_ylabel(r"$\theta$ [rad] per unit step of $d'$ [V]")
    a1.set_title(r"Step disturbance: PI zero at s = 0 removes it, $\int\theta\,dt = -1/X_R$", fontsize=10)
    a1.legend(fontsize=7)
    fig.suptitle(rf"Melchiorri cascades, $k_m$ = {KM:g}, $T_m$ = {TM:g} s, δ = {DELTA}, $ω_n$ = {OMEGA_N:g} rad/s",
                 fontsize=11)
    save_fig(fig, os.path.join(out, "cascade_disturbance.png"))
    res_open = {"impulse_final": float(y_open[-1]), "expected": -KM}
    return {"km": KM, "Tm": TM, "delta": DELTA, "omega_n": OMEGA_N, "XR_pva": XR_PVA, "structures": res,
            "no_control": res_open, "horizon_s": T}


# ----------------------------------------------------------------------------- 2. T_P cases


def position_loop_cases(out: str) -> dict:
    res = {}
    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    Ks = np.geomspace(0.05, 1e4, 800)
    for j, (name, (TP, K)) in enumerate(TP_CASES.items()):
        KP = K / KM
        d = design.PositionLoop(KP=jnp.asarray(KP), TP=jnp.asarray(TP), kTP=jnp.asarray(1.0),
                                tau=jnp.asarray(np.nan), XR=jnp.asarray(KP), TR=jnp.asarray(max(TP, 0.0)))
        tf = design.closed_loop(d, KM, TM)
        den = np.asarray(tf.den)
        ps = poles_of(den)
        rr = design.routh(jnp.asarray(den))
        pr = _pair(ps)
        # root locus of k_m K_P (1 + s T_P)/(s² (1 + s T_m)) in K: den(K) = T_m s³ + s² + K T_P s + K
        locus = np.asarray(design.root_locus(jnp.array([TP, 1.0]), jnp.array([TM, 1.0, 0.0, 0.0]), jnp.asarray(Ks)))
        centroid = 0.5 * (-1.0 / TM + 1.0 / TP)
        hi = [complex(z) for z in locus[-1] if abs(z.imag) > 1e-6]
        max_dwn = float(np.max(np.where(np.abs(locus.imag) > 1e-9, -locus.real, -np.inf)))
        entry = {"TP": TP, "K": K, "KP": KP, "poles": ps, "routh_stable": bool(rr.stable),
                 "routh_n_rhp": int(rr.n_rhp), "stable_iff_TP_gt_Tm": TP > TM,
                 "asymptote_centroid": centroid, "seed_printed_centroid": -0.5 * (1.0 / TP - 1.0 / TM),
                 "high_gain_real_part": hi[0].real if hi else None, "max_delta_omega_n_on_locus": max_dwn,
                 "half_inverse_Tm": 0.5 / TM}
        if pr is not None:
            dwn, wn, inv_tau = pr
            entry.update(delta_omega_n=dwn, omega_n=wn, delta=dwn / wn, inv_tau=inv_tau, inv_TP=1.0 / TP)
            if TP > TM and "low" in name:
                entry["seed_claim"] = "δω_n < 1/T_P < 1/τ"
                entry["seed_claim_holds"] = bool(dwn < 1.0 / TP < inv_tau)
            elif TP > TM:
                entry["seed_claim"] = "δω_n > 1/τ ≈ 1/T_P, δω_n < 1/(2 T_m)"
                entry["seed_claim_holds"] = bool(dwn > inv_tau and abs(inv_tau * TP - 1) < 0.1 and dwn < 0.5 / TM)
            else:
                entry["seed_claim"] = "unstable"
                entry["seed_claim_holds"] = bool(dwn < 0 and not rr.stable)
        hh = TP_HORIZON[name] / 20000
        t = np.arange(20000) * hh
        y = np.asarray(design.step_response(tf.num, tf.den, jnp.asarray(t)))
        if TP > TM:
            si = step_info(jnp.asarray(t), jnp.asarray(y), yfinal=1.0, y0=0.0)
            entry["step"] = {k: to_float(si[k]) for k in ("overshoot", "settling_time", "peak")}
        else:
            entry["step"] = {"max_abs": float(np.max(np.abs(y)))}
        res[name] = entry
        ax = axes[0, j]
        ax.plot(locus.real.ravel(), locus.imag.ravel(), ".", ms=1.5, color="C0")
        ax.plot([0, 0, -1 / TM], [0, 0, 0], "x", color="k", ms=8, label="open-loop poles")
        ax.plot([-1 / TP], [0], "o", mfc="none", color="k", ms=8, label=rf"zero $-1/T_P$ = {-1 / TP:.3g}")
        ax.plot([p.real for p in ps], [p.imag for p in ps], "s", color="C3", ms=6, label=f"K = {K:g}")
        ax.axvline(centroid, color="C2", ls="--", lw=1, label=rf"asymptote $σ_a$ = {centroid:.3g}")
        ax.axvline(0, color="0.6", lw=0.8)
        ax.axhline(0, color="0.6", lw=0.8)
        lim = 2.5 / min(TP, TM)
        ax.set_xlim(-lim, 0.5 * lim)
        ax.set_ylim(-lim, lim)
        ax.set_xlabel("Re s [1/s]")
        ax.set_ylabel("Im s [rad/s]")
        ax.set_title(rf"{TP_LABELS[name]}: $T_P$ = {TP:g} s, $T_m$ = {TM:g} s", fontsize=10)
        ax.legend(fontsize=7, loc="lower left")
        ax = axes[1, j]
        ax.plot(t, y, color="C0")
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(r"$\theta$ [rad] (unit step $\theta_r$)")
        ax.set_title(f"step response, K = {K:g}" + (" (unstable)" if TP < TM else ""), fontsize=10)
    fig.suptitle(r"PI position loop $k_m K_P(1+sT_P)/(s^2(1+sT_m))$, root locus in $K = k_m K_P k_{TP}$ (slides 23-26)",
                 fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "position_loop_cases.png"))
    return {"km": KM, "Tm": TM, "cases": res}


# ----------------------------------------------------------------------------- 3. SVF


def state_variable_filter(out: str, T: float) -> dict:
    ref = trajectory.trapezoidal(jnp.zeros(()), jnp.asarray(SVF_Q1), jnp.asarray(SVF_V), jnp.asarray(SVF_A))
    n = int(round(T / SVF_H))
    t = np.arange(n) * SVF_H
    q, qd, qdd = (np.asarray(x) for x in jax.vmap(ref)(jnp.asarray(t)))
    law = casc.StateVariableFilter(dt=SVF_H)
    gains = casc.StateVariableFilterGains(jnp.asarray(K1), jnp.asarray(K2))
    r0 = Reference(jnp.zeros(1), jnp.zeros(1), jnp.zeros(1))

    @jax.jit
    def run(theta):
        def body(s, xk):
            tk, th = xk
            _, s = law.step(gains, s, Measurement(t=tk, q=th[None], qd=None), r0)
            return s, s[1][0]
        s0 = law.init(gains, Measurement(t=0.0, q=theta[:1], qd=None))
        return jax.lax.scan(body, s0, (jnp.asarray(t), theta))[1]

    sigma = math.sqrt(NOISE_POWER / SVF_H)
    noise = np.asarray(jax.random.normal(jax.random.key(0), (n,)))
    runs = {"clean": np.asarray(run(jnp.asarray(q))),
            "noise": np.asarray(run(jnp.asarray(q + sigma * noise))),
            "noise_literal": np.asarray(run(jnp.asarray(q + NOISE_POWER * noise)))}
    dF, wF = (to_float(v) for v in design.state_variable_filter_damping(K1, K2))
    tb = SVF_V / SVF_A
    first = t < tb
    acc_peak = float(np.max(runs["clean"][first, 2]))
    ov_pred = math.exp(-math.pi * dF / math.sqrt(1 - dF**2))
    e_clean = runs["clean"] - np.stack([q, qd, qdd], 1)
    noise_only = runs["noise"] - runs["clean"]
    lit_only = runs["noise_literal"] - runs["clean"]
    k12 = K1 * K2
    pred = {  # white sampled noise of variance σ² ≈ PSD σ² h: H2 norms of the three outputs
        "position": sigma * math.sqrt(SVF_H * k12**2 / (2 * K1 * k12)),
        "velocity": sigma * math.sqrt(SVF_H * k12**2 / (2 * K1)),
        "acceleration": sigma * k12 / math.sqrt(2.0),  # the direct feedthrough k1 k2 (θ_{k-1} + θ_k)/2
    }
    names = ("position", "velocity", "acceleration")
    res = {
        "k1": K1, "k2": K2, "delta_f": dF, "omega_nf": wF, "h": SVF_H, "noise_power": NOISE_POWER,
        "noise_sigma": sigma,
        "trajectory": {"qf": SVF_Q1, "vmax": SVF_V, "amax": SVF_A, "tf": to_float(ref.tf)},
        "acc_overshoot_pct": 100 * (acc_peak / SVF_A - 1), "acc_overshoot_pct_predicted": 100 * ov_pred,
        "clean_max_abs_error": {k: float(np.max(np.abs(e_clean[:, i]))) for i, k in enumerate(names)},
        "noise_std": {k: float(np.std(noise_only[:, i])) for i, k in enumerate(names)},
        "noise_std_predicted": pred,
        "noise_max_abs_acc": float(np.max(np.abs(runs["noise"][:, 2]))),
        "literal_noise_std": {k: float(np.std(lit_only[:, i])) for i, k in enumerate(names)},
        "horizon_s": T,
    }
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    units = ("[rad]", "[rad/s]", r"[rad/s$^2$]")
    for j, (key, title) in enumerate((("clean", "no noise"),
                                      ("noise", rf"position noise σ = sqrt({NOISE_POWER:g}/h) = {sigma:.3f} rad"))):
        for i, (true, nm) in enumerate(zip((q, qd, qdd), names)):
            ax = axes[i, j]
            ax.plot(t, runs[key][:, i], color="C1", lw=0.8, label="estimated (filter)")
            ax.plot(t, true, "k--", lw=1.2, label="true")
            ax.set_ylabel(f"{nm} {units[i]}")
            if i == 0:
                ax.set_title(title, fontsize=10)
            if i == 2 and j == 0:
                ax.annotate(f"overshoot {res['acc_overshoot_pct']:.1f} %", (tb * 0.3, acc_peak), fontsize=8)
            ax.legend(fontsize=7, loc="upper right")
        axes[2, j].set_xlabel("t [s]")
    fig.suptitle(rf"State-variable filter $k_1 = k_2 = 10$ ($ω_{{nf}}$ = {wF:g} rad/s, $δ_f$ = {dF:g}), "
                 rf"trapezoidal velocity, h = {SVF_H:g} s (slides 40-41)", fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "state_variable_filter.png"))
    return res


# ----------------------------------------------------------------------------- 4. reference compensation

R_NUM, R_DEN = np.array([100.0, 1000.0]), np.array([1.0, 100.0])


def _rc_continuous(ref, ca, steps):
    """ẏ = −10 y + u, u = R(s) e + C_a(y_d, ẏ_d), R in controllable canonical form; RK4."""
    A, B, C, D = controllable_canonical(jnp.asarray(R_NUM), jnp.asarray(R_DEN))

    def f(t, x):
        y, xr = x
        yd, ydd, _ = ref(t)
        e = yd - y
        u = (C @ xr)[0] + D * e + ca[0] * yd + ca[1] * ydd
        return (-10.0 * y + u, A @ xr + B[:, 0] * e)

    def body(x, k):
        t = k * RC_H
        return integrators.ode_step(f, t, x, RC_H, "rk4"), x[0]

    x0 = (jnp.zeros(()), jnp.zeros(A.shape[0]))
    return jax.lax.scan(body, x0, jnp.arange(steps))[1]


def _rc_digital(ref, gains, steps):
    """The library laws on the exact ZOH discretisation of G = 1/(s + 10)."""
    law = Sum((rc.TransferFunctionController(dt=RC_H), rc.ReferenceCompensation()))
    a = math.exp(-10.0 * RC_H)

    def body(c, k):
        y, s = c
        r = Reference(*ref(k * RC_H))
        u, s = law.step(gains, s, Measurement(t=k * RC_H, q=y, qd=None), r)
        return (a * y + (1 - a) / 10.0 * u, s), y

    s0 = law.init(gains, Measurement(t=0.0, q=jnp.zeros(()), qd=None))
    return jax.lax.scan(body, (jnp.zeros(()), s0), jnp.arange(steps))[1]


def reference_compensation(out: str, T: float) -> dict:
    ref = trajectory.cubic(jnp.zeros(()), jnp.asarray(RC_YF), RC_TF)
    steps = int(round(T / RC_H))
    t = np.arange(steps) * RC_H
    yd, ydd, _ = (np.asarray(x) for x in jax.vmap(ref)(jnp.asarray(t)))
    full = rc.reference_compensation_gains([1.0], [1.0, 10.0])
    static = rc.reference_compensation_gains([1.0], [1.0, 10.0], partial=True)
    none = rc.ReferenceCompensationGains(*(jnp.zeros(()),) * 3)
    cont = jax.jit(lambda ca: _rc_continuous(ref, ca, steps))
    dig = jax.jit(lambda g: _rc_digital(ref, g, steps))
    R_g = rc.TransferFunctionGains(jnp.asarray(R_NUM), jnp.asarray(R_DEN))
    res = {"gains_full": [to_float(x) for x in full], "gains_static": [to_float(x) for x in static]}
    # error TF E/Y_d = (1 − C_a G)/(1 + R G): numerator ((s + 10) − C_a(s)) (s + 100)
    curves = {}
    for name, ca in (("none", none), ("static", static), ("full", full)):
        ca_poly = np.array([to_float(ca.kav), to_float(ca.kap)])
        num_e = np.polymul(np.polysub([1.0, 10.0], ca_poly), R_DEN)
        y_c = np.asarray(cont(jnp.asarray([to_float(ca.kap), to_float(ca.kav)])))
        y_d = np.asarray(dig((R_g, ca)))
        e_c, e_d = yd - y_c, yd - y_d
        curves[name] = (y_c, e_c)
        res[name] = {"error_tf_numerator": num_e.tolist(),
                     "continuous": {"max_abs_error": float(np.max(np.abs(e_c))), "final_error": float(e_c[-1])},
                     "digital": {"max_abs_error": float(np.max(np.abs(e_d))), "final_error": float(e_d[-1])}}
    res["ramp_error_prediction"] = float(np.max(ydd) / 20.0)  # E ≈ ẏ_d / 20 for the static C_a
    res.update(reference={"yf": RC_YF, "tf": RC_TF, "profile": "cubic"}, h=RC_H, horizon_s=T)
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    for j, (name, lab) in enumerate((("none", "no $C_a$"), ("static", "static $C_a$ = 10"),
                                     ("full", r"full $C_a = 10 + s$ ($k_{a,p}$ = 10, $k_{a,v}$ = 1)"))):
        y_c, e_c = curves[name]
        axes[0, j].plot(t, yd, "k--", lw=1.2, label=r"reference $y_d$")
        axes[0, j].plot(t, y_c, color="C0", label="output y")
        axes[0, j].set_title(lab, fontsize=10)
        axes[0, j].set_ylabel("y [units of $y_d$]")
        axes[0, j].legend(fontsize=8)
        axes[1, j].plot(t, e_c, color="C3")
        axes[1, j].set_ylabel(r"error $y_d - y$")
        axes[1, j].set_xlabel("t [s]")
        axes[1, j].set_title(f"max |error| = {np.max(np.abs(e_c)):.3g}", fontsize=9)
    fig.suptitle(r"Reference compensation, G = 1/(s + 10), R = 100(s + 10)/(s + 100) (slides 50-53), "
                 "continuous-time loop (RK4, h = 1 ms)", fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "reference_compensation.png"))
    return res


# ----------------------------------------------------------------------------- 5. decentralized FF


def decentralized_feedforward(out: str, T: float) -> dict:
    motor = dc_motor(Kr=KR)
    act = sim.Actuator(jax.tree.map(lambda x: jnp.reshape(x, (1,)), motor))
    plant = plants.single_joint(m=0.0)  # linear joint, M = 0.5, b = 0.1
    jm = design.dc_motor_joint(motor.RA, motor.I, motor.kt, motor.kv, b=motor.b, I_load=plant.M,
                               b_load=plant.b, K_r=KR)
    km, Tm = to_float(jm.km), to_float(jm.Tm)
    k1, k2 = design.state_variable_filter_gains(0.7, 200.0)
    svf = casc.StateVariableFilterGains(k1, k2)
    designs = {
        "position (PI)": (casc.PositionCascade, design.position_loop(0.7, 2.0, km, Tm), {}),
        "position + velocity": (casc.PositionVelocityCascade, design.position_velocity_loops(0.7, 20.0, km, Tm), {}),
        "position + velocity + acceleration": (
            casc.PositionVelocityAccelerationCascade,
            design.position_velocity_acceleration_loops(0.7, 20.0, 4 * 20.0**2 / km, km, Tm), {"filter": svf}),
    }
    ref = trajectory.quintic(jnp.zeros(1), jnp.full(1, FF_QF), FF_TF)
    h = FF_DT * FF_EVERY
    steps = int(round(T / h))
    res = {"km": km, "Tm": Tm, "Kr": KR, "h_control": h, "dt": FF_DT, "reference": {"qf": FF_QF, "tf": FF_TF},
           "structures": {}}
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for i, (name, (cls, g, kw)) in enumerate(designs.items()):
        errs = {}
        for ff in (False, True):
            law = cls(dt=h, Kr=KR, feedforward=ff, model=jm, **kw)
            traj = sim.simulate_jit(plant, law, g, ref, (jnp.zeros(1), jnp.zeros(1)), dt=FF_DT, steps=steps,
                                    control_every=FF_EVERY, actuator=act)
            t = np.asarray(traj.t)
            e = np.asarray(traj.q_ref - traj.q)[:, 0]
            errs[ff] = e
            axes[i].plot(t, e, color="C1" if ff else "C0",
                         label=("with" if ff else "without") + f" feed-forward: max |e| = {np.max(np.abs(e)):.2e} rad")
        res["structures"][name] = {"max_abs_error_without": float(np.max(np.abs(errs[False]))),
                                   "max_abs_error_with": float(np.max(np.abs(errs[True]))),
                                   "ratio": float(np.max(np.abs(errs[True])) / np.max(np.abs(errs[False])))}
        axes[i].set_title(name, fontsize=10)
        axes[i].set_xlabel("t [s]")
        axes[i].set_ylabel(r"tracking error $q_d - q$ [rad]")
        axes[i].legend(fontsize=7, loc="best")
    fig.suptitle(rf"Decentralized feed-forward (slides 54-58): DC motor + gearbox $K_r$ = {KR:g}, "
                 rf"quintic 0 → {FF_QF:g} rad in {FF_TF:g} s, control period {h * 1e3:g} ms", fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "decentralized_feedforward.png"))
    return res


# ----------------------------------------------------------------------------- 6. inverse dynamics


def inverse_dynamics(out: str, T: float) -> dict:
    plant = plants.scalar_nonlinear()
    ref = trajectory.trapezoidal(jnp.zeros(1), jnp.full(1, ID_QF), jnp.full(1, ID_V), jnp.full(1, ID_A))
    law = control.ComputedTorque(plant)
    g = control.PDGains(jnp.asarray(ID_KP), jnp.asarray(ID_KD))
    traj = sim.simulate_jit(plant, law, g, ref, (jnp.zeros(1), jnp.zeros(1)), dt=ID_H, steps=int(round(T / ID_H)))
    qdd = jax.vmap(lambda q, qd, tau: dynamics.forward_dynamics(plant, q, qd, tau))(traj.q, traj.qd, traj.tau)
    t = np.asarray(traj.t)
    e = np.asarray(traj.q_ref - traj.q)[:, 0]
    ed = np.asarray(traj.qd_ref - traj.qd)[:, 0]
    edd = np.asarray(traj.qdd_ref - qdd)[:, 0]
    wn = math.sqrt(ID_KP)
    res = {"kp": ID_KP, "kd": ID_KD, "omega_n": wn, "delta": ID_KD / (2 * wn), "h": ID_H,
           "trajectory": {"qf": ID_QF, "vmax": ID_V, "amax": ID_A, "tf": to_float(ref.tf)},
           "position_error": [float(e.min()), float(e.max())], "velocity_error": [float(ed.min()), float(ed.max())],
           "acceleration_error": [float(edd.min()), float(edd.max())],
           "seed_position_error_axis": [-3e-3, 2e-3], "seed_velocity_error_axis": [-0.04, 0.02],
           "seed_acceleration_error_axis": [-0.2, 0.6],
           "max_abs_torque": float(np.max(np.abs(np.asarray(traj.tau)))), "horizon_s": T}
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    rows = ((np.asarray(traj.q_ref)[:, 0], np.asarray(traj.q)[:, 0], e, "position [rad]", "position error [rad]"),
            (np.asarray(traj.qd_ref)[:, 0], np.asarray(traj.qd)[:, 0], ed, "velocity [rad/s]", "velocity error [rad/s]"),
            (np.asarray(traj.qdd_ref)[:, 0], np.asarray(qdd)[:, 0], edd, r"acceleration [rad/s$^2$]",
             r"acceleration error [rad/s$^2$]"))
    for i, (r, y, err, lab, elab) in enumerate(rows):
        axes[i, 0].plot(t, r, "k--", lw=1.2, label="desired")
        axes[i, 0].plot(t, y, color="C0", lw=0.9, label="actual")
        axes[i, 0].set_ylabel(lab)
        axes[i, 0].legend(fontsize=7)
        axes[i, 1].plot(t, err, color="C3", lw=0.8)
        axes[i, 1].set_ylabel(elab)
    axes[2, 0].set_xlabel("t [s]")
    axes[2, 1].set_xlabel("t [s]")
    fig.suptitle(r"Inverse dynamics control of $(2+\sin q)\ddot q + \dot q^3\sqrt{1-0.5\cos q} + \sqrt{1+q^2} = u$, "
                 rf"$k_P$ = {ID_KP:g}, $k_D$ = {ID_KD:g}, control sampled every {ID_H * 1e3:g} ms (slide 85)",
                 fontsize=11)
    fig.tight_layout()
    save_fig(fig, os.path.join(out, "inverse_dynamics.png"))
    return res


# ----------------------------------------------------------------------------- report


def _table(cd, pc, svf, rcmp, dff, idc) -> str:
    L = ["# Melchiorri: decentralized control and inverse dynamics examples", ""]
    L += [f"## 1. Disturbance rejection of the cascades (k_m = {cd['km']:g}, T_m = {cd['Tm']:g} s, "
          f"δ = {cd['delta']}, ω_n = {cd['omega_n']:g} rad/s)", "",
          "| structure | X_R (seed formula) | X_R (design) | T_R (seed formula) [s] | T_R (design) [s] "
          "| ∫θ dt, unit step d' | −1/X_R | peak θ, unit step d' [rad] | impulse: 2 % recovery [s] "
          "| slowest pole time constant [s] | poles |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in cd["structures"].items():
        L.append(f"| {name} | {s['XR_seed_formula']:.4g} | {s['XR']:.4g} | {s['TR_seed_formula']:.4g} | {s['TR']:.4g} "
                 f"| {s['step_disturbance_integral']:.5f} | {s['minus_inverse_XR']:.5f} | {s['step_disturbance_peak']:.4g} "
                 f"| {s['impulse_recovery_2pct_s']:.3g} | {s['slowest_time_constant_s']:.3g} | {fmt_poles(s['poles'])} |")
    L += ["", f"Without control a unit impulse of d' leaves θ at {cd['no_control']['impulse_final']:.4f} rad "
          f"(seed: −k_m = {cd['no_control']['expected']:g}); with any cascade it returns to 0 (PI zero at s = 0).", ""]
    L += [f"## 2. PI position loop, the three T_P cases (k_m = {pc['km']:g}, T_m = {pc['Tm']:g} s, K = k_m K_P k_TP)", "",
          "| case | T_P [s] | K | poles | Routh stable | seed: stable iff T_P > T_m | δω_n | 1/T_P | 1/τ "
          "| seed claim | holds | asymptote σ_a (ours) | σ_a as printed −½(1/T_P − 1/T_m) | max δω_n on locus "
          "| 1/(2T_m) |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, c in pc["cases"].items():
        L.append(f"| {name} | {c['TP']:g} | {c['K']:g} | {fmt_poles(c['poles'])} | {c['routh_stable']} "
                 f"| {c['stable_iff_TP_gt_Tm']} | {c.get('delta_omega_n', float('nan')):.4g} | {1 / c['TP']:.4g} "
                 f"| {c.get('inv_tau', float('nan')):.4g} | {c.get('seed_claim', '')} | {c.get('seed_claim_holds', '')} "
                 f"| {c['asymptote_centroid']:.4g} | {c['seed_printed_centroid']:.4g} | {c['max_delta_omega_n_on_locus']:.4g} "
                 f"| {c['half_inverse_Tm']:.4g} |")
    L += ["", "σ_a (ours) = (Σ poles − Σ zeros)/2 = −½(1/T_m − 1/T_P), the limit of the complex pair's real part at high "
          "gain; the slide's extraction prints −½[1/T_p − 1/T_m], the opposite sign (a typo: with it the T_P > T_m "
          "locus would leave into the right half-plane).", ""]
    L += [f"## 3. State-variable filter (k1 = k2 = {svf['k1']:g}, h = {svf['h']:g} s; trapezoid 0 → {svf['trajectory']['qf']:g} rad, "
          f"{svf['trajectory']['vmax']:g} rad/s, {svf['trajectory']['amax']:g} rad/s², {svf['trajectory']['tf']:g} s)", "",
          "| quantity | seed | ours |", "|---|---|---|",
          f"| ω_nf = sqrt(k1 k2) [rad/s] | 10 | {svf['omega_nf']:.6g} |",
          f"| δ_f = 0.5 sqrt(k1/k2) | 0.5 | {svf['delta_f']:.6g} |",
          f"| estimated-acceleration overshoot [%] | \"note the overshoot\" (exp(−πδ_f/sqrt(1−δ_f²)) = "
          f"{svf['acc_overshoot_pct_predicted']:.2f}) | {svf['acc_overshoot_pct']:.2f} |",
          f"| max abs velocity / acceleration error, no noise | (curves overlap) | {svf['clean_max_abs_error']['velocity']:.3g} "
          f"rad/s / {svf['clean_max_abs_error']['acceleration']:.3g} rad/s² |",
          f"| noise σ on θ (power {svf['noise_power']:g}, sampled every h) | \"amplitude 0.0005\" | {svf['noise_sigma']:.4g} rad |",
          f"| noise std of θ_f / θ̇_f / θ̈_f: predicted | – | {svf['noise_std_predicted']['position']:.3g} / "
          f"{svf['noise_std_predicted']['velocity']:.3g} / {svf['noise_std_predicted']['acceleration']:.3g} |",
          f"| noise std of θ_f / θ̇_f / θ̈_f: measured | position, velocity usable; acceleration swamped | "
          f"{svf['noise_std']['position']:.3g} / {svf['noise_std']['velocity']:.3g} / {svf['noise_std']['acceleration']:.3g} |",
          f"| max abs estimated acceleration with noise [rad/s²] | axis −400…200 | {svf['noise_max_abs_acc']:.4g} |",
          f"| acceleration noise std if σ = 0.0005 literally | – | {svf['literal_noise_std']['acceleration']:.3g} "
          "(too small to show on the slide's axis) |", ""]
    L += ["## 4. Reference compensation, G = 1/(s + 10), R = 100(s + 10)/(s + 100), cubic 0 → 500 in 10 s", "",
          f"Gains: full C_a = (k_a,p, k_a,v) = ({rcmp['gains_full'][0]:g}, {rcmp['gains_full'][1]:g}) (seed: 10, 1); "
          f"static C_a = {rcmp['gains_static'][0]:g} (seed: 10).", "",
          "| C_a | error TF numerator (s + 10 − C_a)(s + 100) | seed | max abs error, continuous | final error, continuous "
          "| max abs error, digital (ZOH, h = 1 ms) |", "|---|---|---|---|---|---|"]
    seed_rc = {"none": "error up to 250 (y = y_d/2)", "static": "error axis 0…4, y = y_d at rest",
               "full": "perfect tracking (error ~1e-14)"}
    for name in ("none", "static", "full"):
        s = rcmp[name]
        L.append(f"| {name} | {s['error_tf_numerator']} | {seed_rc[name]} | {s['continuous']['max_abs_error']:.4g} "
                 f"| {s['continuous']['final_error']:.3g} | {s['digital']['max_abs_error']:.4g} |")
    L += ["", f"Static C_a: peak error ≈ max ẏ_d / 20 = {rcmp['ramp_error_prediction']:.4g}.", ""]
    L += [f"## 5. Decentralized feed-forward (DC motor, K_r = {dff['Kr']:g}, k_m = {dff['km']:.4g}, T_m = {dff['Tm']:.4g} s; "
          f"quintic 0 → {dff['reference']['qf']:g} rad in {dff['reference']['tf']:g} s; control period {dff['h_control'] * 1e3:g} ms)", "",
          "| structure | max abs error without FF [rad] | with FF [rad] | ratio |", "|---|---|---|---|"]
    for name, s in dff["structures"].items():
        L.append(f"| {name} | {s['max_abs_error_without']:.3e} | {s['max_abs_error_with']:.3e} | {s['ratio']:.2e} |")
    L += ["", "Seed (slide 58, parameters not given): error ±0.06 without, ~2.5e-16 with feed-forward (continuous-time "
          "round-off). Here the residual with FF is the digital (ZOH) implementation error, and for the acceleration "
          "cascade the state-variable filter's lag on θ̇, θ̈.", ""]
    L += [f"## 6. Inverse dynamics example (k_P = {idc['kp']:g}, k_D = {idc['kd']:g}: ω_n = {idc['omega_n']:g} rad/s, "
          f"δ = {idc['delta']:g}; control sampled every {idc['h'] * 1e3:g} ms)", "",
          "| signal | seed (error plot axis) | ours (min, max) |", "|---|---|---|",
          f"| position error [rad] | −3e-3 … 2e-3 | {idc['position_error'][0]:.3e}, {idc['position_error'][1]:.3e} |",
          f"| velocity error [rad/s] | −0.04 … 0.02 | {idc['velocity_error'][0]:.3e}, {idc['velocity_error'][1]:.3e} |",
          f"| acceleration error [rad/s²] | −0.2 … 0.6 | {idc['acceleration_error'][0]:.3g}, {idc['acceleration_error'][1]:.3g} |",
          "", f"Trajectory (chosen to match the slide's axes): trapezoidal velocity 0 → {idc['trajectory']['qf']:g} rad, "
          f"{idc['trajectory']['vmax']:g} rad/s, {idc['trajectory']['amax']:g} rad/s² ({idc['trajectory']['tf']:g} s). "
          "With an exact model the only error source is the sample-and-hold of u; it scales with the control period.", ""]
    return "\n".join(L)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=OUT, help="output folder (default experiments/out/melchiorri)")
    ap.add_argument("--quick", action="store_true", help="shorter horizons")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    T_dist, T_svf, T_rc, T_ff, T_id = (3.0, 10.0, 12.0, 2.5, 10.0) if args.quick else (5.0, 10.0, 12.0, 3.0, 10.0)

    timings = {}
    cd = timed(timings, cascade_disturbance, args.out, T_dist)
    pc = timed(timings, position_loop_cases, args.out)
    svf = timed(timings, state_variable_filter, args.out, T_svf)
    rcmp = timed(timings, reference_compensation, args.out, T_rc)
    dff = timed(timings, decentralized_feedforward, args.out, T_ff)
    idc = timed(timings, inverse_dynamics, args.out, T_id)
    summary = {"quick": args.quick, "timings_s": timings, "cascade_disturbance": cd, "position_loop_cases": pc,
               "state_variable_filter": svf, "reference_compensation": rcmp,
               "decentralized_feedforward": dff, "inverse_dynamics": idc}
    return write_summary(args.out, _table(cd, pc, svf, rcmp, dff, idc), summary)


if __name__ == "__main__":
    main()
