"""The seeds' SISO joint loops, reproduced with robjax.design and robjax.simulate.

1. lee-meen408 lecture 10, single joint M θ̈ + b θ̇ + m g r cos θ = τ (M = 0.5, b = 0.1,
   m = 1, r = 0.1, g = 9.81):
   * root locus of the PD loop M s² + (b + k_D) s + k_P as k_D varies with k_P = 9, marking
     the critical-damping k_D = 2 sqrt(k_P M) − b (``pd_critical_kd``);
   * unit-step responses of the lecture's PD vs PID example (k_P = 2.205, k_D = 2, k_I = 1):
     the closed-loop transfer functions
         PD:  k_P / (M s² + (b + k_D) s + k_P)
         PID: (k_P s + k_I) / (M s³ + (b + k_D) s² + k_P s + k_I)
     through ``robjax.design.step_response``, overlaid on ``robjax.simulate`` rollouts of
     ``robjax.control`` laws on ``robjax.plants._single_joint``, where the loop is linear:
     PD + exact gravity compensation (``PDGravity`` with the true plant as model) and
     ``PID`` on the gravity-free joint (m = 0).  For a step, q̇_d = 0, so the derivative
     acts on −θ̇ and adds no zero.  Dashed: plain PD / PID on the joint *with* gravity
     (starting at θ = 0, horizontal), the seed's point: PD leaves a gravity offset, PID
     removes it.
2. PID Routh region: the cubic is stable iff 0 < K_I < (b + K_D) K_P / M (``pid_ki_max``);
   a K_I sweep of the largest real part of its roots crosses zero at the bound, checked by
   ``routh`` on both sides; rollouts at 0.95x and 1.05x the bound (gravity-free) show a
   slowly decaying and a slowly growing oscillation at ω = sqrt(K_P / M).
3. melchiorri "Decentralized position control": the three cascades (position PI;
   position P + velocity PI; position P + velocity P + acceleration PI) designed for the
   same (δ, ω_n) on one DC-motor joint Θ/V_A = k_m / (s (1 + s T_m)), X_R for the third;
   exact closed-loop TFs from ``closed_loop``, their poles and unit-step responses
   (normalised by the DC gain 1/k_TP = 1).

Writes to experiments/out/seed_loops/ (or --out DIR), every file atomically (temp file +
os.replace): pd_root_locus.png, pd_vs_pid_step.png, pid_routh.png, cascade_steps.png,
summary.md (the markdown table, also printed) and summary.json (the same numbers).
Usage: python experiments/seed_loops.py [--out DIR] [--quick]   (--quick: short horizons).
"""
from __future__ import annotations

import argparse
import math
import os

from _common import write_summary, save_fig, to_float, poles_of, fmt_poles  # puts the repo root on sys.path

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from robjax import design  # noqa: E402
from robjax.control import PDGains as CtlPDGains  # noqa: E402
from robjax.control import PDGravity, PID, PD  # noqa: E402
from robjax.control import PIDGains as CtlPIDGains  # noqa: E402
from robjax.metrics import step_info  # noqa: E402
from robjax.plants._single_joint import single_joint  # noqa: E402
from robjax.simulate import simulate  # noqa: E402
from functools import partial  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "seed_loops")

# lecture 10 joint
M, B, MASS, R, G = 0.5, 0.1, 1.0, 0.1, 9.81
KP_LOCUS = 9.0
KP_EX, KD_EX, KI_EX = 2.205, 2.0, 1.0
# melchiorri cascade design (documented choice): a DC-motor joint with k_m = 1/k_v = 1 rad/(V s),
# T_m = 0.1 s; complex poles δ = 0.7, ω_n = 4 rad/s (δω_n = 2.8 < 1/(2T_m) = 5, as the PI
# position loop needs); X_R = 100 for the acceleration cascade (> ω_n²/k_m = 16); unit transducers.
KM, TM = 1.0, 0.1
DELTA, OMEGA_N, XR_PVA = 0.7, 4.0, 100.0
DT = 1e-3


# ----------------------------------------------------------------------------- helpers


def _info(t, y, yfinal=1.0) -> dict:
    d = step_info(jnp.asarray(t), jnp.asarray(y), yfinal=yfinal, y0=0.0)
    return {k: to_float(d[k]) for k in ("overshoot", "settling_time", "rise_time", "peak")}


# ----------------------------------------------------------------------------- rollouts


def _step_ref(t):
    one = jnp.ones(1)
    return one, 0.0 * one, 0.0 * one


@partial(jax.jit, static_argnames=("steps",))
def _rollout_jit(plant, law, gains, steps):
    # the unit-step reference is a Python function, so it is closed over rather than passed to jit
    return simulate(plant, law, gains, _step_ref, (jnp.zeros(1), jnp.zeros(1)), dt=DT, steps=steps,
                    integrator="rk4")


def _rollout(plant, law, gains, duration):
    traj = _rollout_jit(plant, law, gains, steps=int(round(duration / DT)))
    return np.asarray(traj.t), np.asarray(traj.q[:, 0])


# ----------------------------------------------------------------------------- 1. lecture 10


def lecture10(out: str, T: float) -> dict:
    kd_crit = to_float(design.pd_critical_kd(M, B, KP_LOCUS))
    kds = np.concatenate([np.linspace(0.0, 12.0, 601), [kd_crit]])
    # characteristic polynomial M s² + b s + k_P + k_D s: den + k_D num with num = s
    locus = np.asarray(design.root_locus(jnp.array([1.0, 0.0]), jnp.array([M, B, KP_LOCUS]), jnp.asarray(kds)))
    crit_poles = locus[-1]
    zeta_c, wn_c = (to_float(v) for v in design.pd_damping(M, B, KP_LOCUS, kd_crit))

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for j in range(locus.shape[1]):
        ax.plot(locus[:-1, j].real, locus[:-1, j].imag, ".", ms=2, color="C0")
    ax.plot(locus[0].real, locus[0].imag, "x", color="k", ms=8, label=r"$k_D = 0$")
    ax.plot(crit_poles.real, crit_poles.imag, "o", color="C3", ms=9, mfc="none",
            label=rf"critical $k_D = {kd_crit:.4f}$ (double pole at ${crit_poles[0].real:.3f}$)")
    ax.axvline(0, color="0.7", lw=0.8)
    ax.axhline(0, color="0.7", lw=0.8)
    ax.set_xlabel("Re s")
    ax.set_ylabel("Im s")
    ax.set_title(rf"PD root locus in $k_D \in [0, 12]$, $k_P = {KP_LOCUS:g}$, M = {M}, b = {B}")
    ax.legend(fontsize=8, loc="upper left")
    save_fig(fig, os.path.join(out, "pd_root_locus.png"))

    # PD vs PID example
    t = np.arange(int(round(T / DT))) * DT
    num_pd, den_pd = [KP_EX], [M, B + KD_EX, KP_EX]
    num_pid, den_pid = [KP_EX, KI_EX], [M, B + KD_EX, KP_EX, KI_EX]
    y_pd_tf = np.asarray(design.step_response(jnp.asarray(num_pd), jnp.asarray(den_pd), jnp.asarray(t)))
    y_pid_tf = np.asarray(design.step_response(jnp.asarray(num_pid), jnp.asarray(den_pid), jnp.asarray(t)))

    joint = single_joint(M=M, m=MASS, r=R, b=B, g=G)
    joint0 = single_joint(M=M, m=0.0, r=R, b=B, g=G)
    pd_g = CtlPDGains(jnp.asarray(KP_EX), jnp.asarray(KD_EX))
    pid_g = CtlPIDGains(jnp.asarray(KP_EX), jnp.asarray(KI_EX), jnp.asarray(KD_EX))
    ts, y_pd_sim = _rollout(joint, PDGravity(joint), pd_g, T)  # exact gravity cancellation
    _, y_pid_sim = _rollout(joint0, PID(), pid_g, T)  # gravity-free joint
    _, y_pd_grav = _rollout(joint, PD(), pd_g, T)  # plain PD with gravity
    _, y_pid_grav = _rollout(joint, PID(), pid_g, T)  # plain PID with gravity
    assert np.allclose(ts, t)
    err_pd = float(np.max(np.abs(y_pd_sim - y_pd_tf)))
    err_pid = float(np.max(np.abs(y_pid_sim - y_pid_tf)))

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(t, y_pd_tf, color="C0", lw=2.5, alpha=0.5, label="PD: step_response(TF)")
    ax.plot(t, y_pd_sim, color="C0", lw=1, label="PD: simulate, PDGravity (exact g comp.)")
    ax.plot(t, y_pid_tf, color="C1", lw=2.5, alpha=0.5, label="PID: step_response(TF)")
    ax.plot(t, y_pid_sim, color="C1", lw=1, label="PID: simulate, m = 0")
    ax.plot(t, y_pd_grav, "--", color="C0", lw=1, label="PD: simulate, with gravity")
    ax.plot(t, y_pid_grav, "--", color="C1", lw=1, label="PID: simulate, with gravity")
    ax.axhline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$\theta$ [rad] (unit step)")
    ax.set_title(rf"Lecture 10: $k_P = {KP_EX}$, $k_D = {KD_EX:g}$, $k_I = {KI_EX:g}$"
                 rf" (max |TF − sim|: PD {err_pd:.1e}, PID {err_pid:.1e})", fontsize=9)
    ax.legend(fontsize=7)
    save_fig(fig, os.path.join(out, "pd_vs_pid_step.png"))

    return {
        "kp_locus": KP_LOCUS,
        "critical_kd": kd_crit,
        "critical_kd_formula": 2.0 * math.sqrt(M * KP_LOCUS) - B,
        "critical_poles": [[float(z.real), float(z.imag)] for z in crit_poles],
        "critical_zeta": zeta_c,
        "critical_omega_n": wn_c,
        "example": {"kp": KP_EX, "kd": KD_EX, "ki": KI_EX,
                    "pd_zeta": to_float(design.pd_damping(M, B, KP_EX, KD_EX)[0])},
        "pd": {"poles": poles_of(den_pd), "tf": _info(t, y_pd_tf), "sim": _info(t, y_pd_sim),
               "max_abs_tf_minus_sim": err_pd,
               "gravity_final_error": float(1.0 - y_pd_grav[-1])},
        "pid": {"poles": poles_of(den_pid), "tf": _info(t, y_pid_tf), "sim": _info(t, y_pid_sim),
                "max_abs_tf_minus_sim": err_pid,
                "gravity_final_error": float(1.0 - y_pid_grav[-1])},
        "horizon_s": T,
    }


# ----------------------------------------------------------------------------- 2. PID Routh


def routh_region(out: str, T: float) -> dict:
    ki_max = to_float(design.pid_ki_max(M, B, KP_EX, KD_EX))
    kis = np.linspace(0.02 * ki_max, 2.0 * ki_max, 400)
    polys = jax.vmap(lambda ki: design.pid_characteristic_polynomial(M, B, design.PIDGains(KP_EX, ki, KD_EX)))(
        jnp.asarray(kis))
    max_re = np.asarray(jax.vmap(lambda c: jnp.max(jnp.real(design.roots(c))))(polys))
    stable_sweep = np.asarray(design.pid_stable(M, B, design.PIDGains(KP_EX, jnp.asarray(kis), KD_EX)))
    # zero crossing of the max real part, interpolated
    i = int(np.argmax(max_re > 0))
    ki_cross = float(kis[i - 1] - max_re[i - 1] * (kis[i] - kis[i - 1]) / (max_re[i] - max_re[i - 1]))
    sweep_consistent = bool(np.all(stable_sweep == (max_re < 0)))

    cases = {}
    joint0 = single_joint(M=M, m=0.0, r=R, b=B, g=G)
    for name, f in (("inside", 0.95), ("outside", 1.05)):
        ki = f * ki_max
        coeffs = jnp.asarray([M, B + KD_EX, KP_EX, ki])
        rr = design.routh(coeffs)
        ps = poles_of(coeffs)
        ts, y = _rollout(joint0, PID(), CtlPIDGains(jnp.asarray(KP_EX), jnp.asarray(ki), jnp.asarray(KD_EX)), T)
        n4 = len(y) // 4  # envelope of |θ - 1| over [T/4, T/2) and [3T/4, T): < 1 decays, > 1 grows
        early, late = float(np.max(np.abs(1.0 - y[n4:2 * n4]))), float(np.max(np.abs(1.0 - y[3 * n4:])))
        cases[name] = {
            "factor": f, "ki": ki, "poles": ps, "max_real_pole": max(z.real for z in ps),
            "routh_stable": bool(rr.stable), "routh_n_rhp": int(rr.n_rhp),
            "routh_first_column": [float(v) for v in np.asarray(rr.first_column)],
            "pid_stable": bool(design.pid_stable(M, B, design.PIDGains(KP_EX, ki, KD_EX))),
            "envelope_early": early, "envelope_late": late, "envelope_ratio": late / early,
            "envelope_ratio_predicted": math.exp(max(z.real for z in ps) * (ts[3 * n4] - ts[n4])),
            "t": ts, "y": y,
        }

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4))
    a0.plot(kis, max_re, color="C0")
    a0.axhline(0, color="0.6", lw=0.8)
    a0.axvline(ki_max, color="C3", ls="--", label=rf"$(b + k_D) k_P / M = {ki_max:.4f}$")
    for name, c in cases.items():
        a0.plot(c["ki"], c["max_real_pole"], "o", label=f"{c['factor']:g}x bound ({name})")
    a0.set_xlabel(r"$K_I$")
    a0.set_ylabel("max Re(pole)")
    a0.set_title(rf"PID cubic, $k_P = {KP_EX}$, $k_D = {KD_EX:g}$", fontsize=10)
    a0.legend(fontsize=8)
    for name, c in cases.items():
        a1.plot(c["t"], c["y"], lw=1, label=rf"$K_I$ = {c['factor']:g} x bound = {c['ki']:.3f} ({name})")
    a1.axhline(1.0, color="0.6", lw=0.8)
    a1.set_xlabel("t [s]")
    a1.set_ylabel(r"$\theta$ [rad] (unit step, m = 0)")
    a1.set_title("simulate: PID just inside / outside the Routh bound", fontsize=10)
    a1.legend(fontsize=8)
    save_fig(fig, os.path.join(out, "pid_routh.png"))

    for c in cases.values():
        del c["t"], c["y"]
    return {"ki_max": ki_max, "ki_max_formula": (B + KD_EX) * KP_EX / M, "ki_zero_crossing": ki_cross,
            "sweep_matches_pid_stable": sweep_consistent, "cases": cases, "horizon_s": T}


# ----------------------------------------------------------------------------- 3. Melchiorri


def cascades(out: str, T: float) -> dict:
    designs = {
        "position (PI)": design.position_loop(DELTA, OMEGA_N, KM, TM),
        "position + velocity": design.position_velocity_loops(DELTA, OMEGA_N, KM, TM),
        "position + velocity + acceleration": design.position_velocity_acceleration_loops(
            DELTA, OMEGA_N, XR_PVA, KM, TM),
    }
    t = np.arange(int(round(T / 1e-4))) * 1e-4
    res = {}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, d in designs.items():
        tf = design.closed_loop(d, KM, TM)
        num, den = np.asarray(tf.num), np.asarray(tf.den)
        dc = float(num[-1] / den[-1])
        y = np.asarray(design.step_response(jnp.asarray(num), jnp.asarray(den), jnp.asarray(t)))
        res[name] = {
            "gains": {k: to_float(v) for k, v in d._asdict().items()},
            "num": num.tolist(), "den": den.tolist(), "dc_gain": dc,
            "poles": poles_of(den), "zeros": poles_of(num),
            "XR": to_float(d.XR), "TR": to_float(d.TR), "step": _info(t, y, yfinal=dc),
        }
        ax.plot(t, y, label=f"{name}: X_R = {to_float(d.XR):.3g}")
    ax.axhline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$\theta / \theta_r$ (unit step)")
    ax.set_title(rf"Melchiorri cascades, $k_m = {KM:g}$, $T_m = {TM:g}$ s, δ = {DELTA}, $ω_n$ = {OMEGA_N:g} rad/s",
                 fontsize=10)
    ax.legend(fontsize=8)
    save_fig(fig, os.path.join(out, "cascade_steps.png"))
    return {"km": KM, "Tm": TM, "delta": DELTA, "omega_n": OMEGA_N, "XR_pva": XR_PVA,
            "designed_complex_poles": [-DELTA * OMEGA_N, OMEGA_N * math.sqrt(1 - DELTA**2)],
            "structures": res, "horizon_s": T}


# ----------------------------------------------------------------------------- report


def _table(l10: dict, rr: dict, cc: dict) -> str:
    L = ["# Seed SISO loops (lee-meen408 lecture 10; melchiorri cascades)", ""]
    L += ["## Lecture 10 single joint (M = 0.5, b = 0.1)", "", "| quantity | value |", "|---|---|"]
    L += [f"| critical k_D (k_P = {l10['kp_locus']:g}) | {l10['critical_kd']:.6f} |",
          f"| 2 sqrt(k_P M) - b | {l10['critical_kd_formula']:.6f} |",
          f"| critical double pole | {l10['critical_poles'][0][0]:.6f} (ζ = {l10['critical_zeta']:.6f}, "
          f"ω_n = {l10['critical_omega_n']:.6f}) |",
          f"| example PD ζ (k_P = {KP_EX}, k_D = {KD_EX:g}) | {l10['example']['pd_zeta']:.6f} |", ""]
    L += ["| loop | poles | overshoot TF [%] | overshoot sim [%] | settling 2% TF [s] | settling 2% sim [s] "
          "| max abs(TF - sim) | final error with gravity [rad] |", "|---|---|---|---|---|---|---|---|"]
    for k in ("pd", "pid"):
        d = l10[k]
        L.append(f"| {k.upper()} | {fmt_poles(d['poles'])} | {d['tf']['overshoot']:.4f} | {d['sim']['overshoot']:.4f} "
                 f"| {d['tf']['settling_time']:.4f} | {d['sim']['settling_time']:.4f} "
                 f"| {d['max_abs_tf_minus_sim']:.2e} | {d['gravity_final_error']:.4g} |")
    L += ["", f"Horizon {l10['horizon_s']:g} s, dt = {DT:g} s, RK4.  sim: PDGravity (exact gravity compensation) "
          "for PD, PID on the gravity-free joint (m = 0); gravity column: plain PD / PID on the joint with gravity "
          "from θ = 0.", ""]
    L += ["## PID Routh region (k_P = 2.205, k_D = 2)", "", "| quantity | value |", "|---|---|",
          f"| Routh bound K_I,max = (b + k_D) k_P / M | {rr['ki_max']:.6f} |",
          f"| K_I where max Re(pole) crosses 0 (sweep) | {rr['ki_zero_crossing']:.6f} |",
          f"| sweep stability == pid_stable | {rr['sweep_matches_pid_stable']} |", ""]
    L += ["| K_I | poles | Routh stable | RHP roots | max abs(θ - 1), [T/4, T/2) | max abs(θ - 1), [3T/4, T) "
          "| late / early | exp(max Re p · T/2) |", "|---|---|---|---|---|---|---|---|"]
    for name, c in rr["cases"].items():
        L.append(f"| {c['factor']:g} x bound = {c['ki']:.4f} ({name}) | {fmt_poles(c['poles'])} | {c['routh_stable']} "
                 f"| {c['routh_n_rhp']} | {c['envelope_early']:.4g} | {c['envelope_late']:.4g} | {c['envelope_ratio']:.4g} "
                 f"| {c['envelope_ratio_predicted']:.4g} |")
    L += ["", f"Rollouts: gravity-free joint, unit step, horizon {rr['horizon_s']:g} s.", ""]
    L += [f"## Melchiorri cascades (k_m = {cc['km']:g}, T_m = {cc['Tm']:g} s, δ = {cc['delta']}, "
          f"ω_n = {cc['omega_n']:g} rad/s)", "",
          f"Designed complex pair: {cc['designed_complex_poles'][0]:.4g} ± {cc['designed_complex_poles'][1]:.4g}j.", "",
          "| structure | gains | X_R | T_R [s] | poles | zeros | overshoot [%] | settling 2% [s] |",
          "|---|---|---|---|---|---|---|---|"]
    for name, s in cc["structures"].items():
        g = s["gains"]
        gs = ", ".join(f"{k} = {g[k]:.4g}" for k in ("KP", "TP", "KV", "TV", "KA", "TA") if k in g)
        L.append(f"| {name} | {gs} | {s['XR']:.4g} | {s['TR']:.4g} | {fmt_poles(s['poles'])} "
                 f"| {fmt_poles(s['zeros'])} | {s['step']['overshoot']:.3f} | {s['step']['settling_time']:.4f} |")
    L += ["", f"X_R for the acceleration cascade is a design input ({cc['XR_pva']:g}); step responses from "
          "robjax.design.step_response of closed_loop(design, k_m, T_m); overshoot / settling from "
          "robjax.metrics.step_info.", ""]
    return "\n".join(L)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=OUT, help="output folder (default experiments/out/seed_loops)")
    ap.add_argument("--quick", action="store_true", help="short horizons")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    T_l10, T_routh, T_casc = (8.0, 20.0, 2.0) if args.quick else (15.0, 60.0, 3.0)

    l10 = lecture10(args.out, T_l10)
    rr = routh_region(args.out, T_routh)
    cc = cascades(args.out, T_casc)
    summary = {"quick": args.quick, "lecture10": l10, "routh": rr, "cascades": cc}
    return write_summary(args.out, _table(l10, rr, cc), summary)


if __name__ == "__main__":
    main()
