"""Tuned ρ, ε_b (robust IDC) and Γ (adaptive IDC) against the Taghirad ch. 6 textbook values.

The seeds' single-joint examples (tests/test_control_robust_adaptive.py): the true joint
``single_joint()``; the law's model 30 % wrong (robust: M x1.3, m x1.3; adaptive:
θ̂(0) from M = 0.65, m = 0.7, b = 0.2); K_P = 25, K_D = 10, Q = 1 fixed; textbook ρ = 10,
ε_b = 0.002, Γ = 0.05 per parameter (:mod:`tuning.defaults`, the initial gains).
Robust: dt = 5 ms, 300 steps; adaptive: dt = 2 ms, 500 steps (its finite-difference q'').  True
plants sampled with M, m x U(0.8, 1.2) and b x U(0.5, 2); goal CVaR_0.9 over samples of
RMS error + w ∫τ² (w = 1e-4, so ρ → ∞ is not free) and, for the robust law, a torque
total-variation term (chattering) 1e-4 Σ|Δτ|.  Tuned on 8 training samples, reported on 32
held-out ones: tuned vs textbook.  Writes OUT/tuning_textbook.{md,json} (--out, default
experiments/out/tune_textbook; the kept results are experiments/results/tuning_textbook.*).
"""
from __future__ import annotations

import json
import os
import time

from _common import sines, write_text  # puts the repo root on sys.path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import tuning  # noqa: E402
from robjax import plants  # noqa: E402
from robjax import uncertainty as unc  # noqa: E402
from robjax.control.adaptive import AdaptiveGains, adaptive_inverse_dynamics  # noqa: E402
from robjax.control.robust import RobustGains, robust_inverse_dynamics  # noqa: E402
from tuning import goals, params, risk  # noqa: E402


def on_reference(ref):
    q, qd, _ = ref(0.0)
    return (q, qd)


SPEC = unc.Spec(perturbations=(unc.scale("M", 0.8, 1.2), unc.scale("m", 0.8, 1.2), unc.scale("b", 0.5, 2.0)))


def chattering(tr, g):
    return jnp.sum(jnp.abs(jnp.diff(tr.tau, axis=0)))


def problem(kind, *, dt, steps, n_train, n_heldout):
    plant = plants.single_joint()
    if kind == "robust":
        law = robust_inverse_dynamics(plants.single_joint(M=0.5 * 1.3, m=1.3))
        ref = sines([[0.5, 0.2]], [[0.3, 0.6]])
        fx, pos = params.fixed(), params.positive("shared")
        free = RobustGains(kp=fx, kd=fx, rho=pos, epsilon=pos, Q=fx)
        extra = [goals.custom("chattering", chattering, weight=1e-4)]
    else:
        law = adaptive_inverse_dynamics(plants.single_joint(M=0.5 * 1.3, m=0.7, b=0.2), dt)
        ref = sines([[0.8, 0.4]], [[0.5, 1.3]])
        fx = params.fixed()
        free = AdaptiveGains(kp=fx, kd=fx, gamma=params.positive("per_joint"), Q=fx)
        extra = []
    return tuning.Problem(
        plant=plant, law=law, gains=None, free=free, tasks=tuning.Task(ref, on_reference(ref)), dt=dt,
        steps=steps, uncertainty=SPEC, n_train=n_train, n_heldout=n_heldout, risk=risk.cvar(0.9),
        goals=[goals.tracking("rms"), goals.effort(weight=1e-4)] + extra, name=f"single_joint_{kind}")


def run(kind, *, dt=0.005, steps=300, n_train=8, n_heldout=32, iters=30, lr=0.1):
    prob = problem(kind, dt=dt, steps=steps, n_train=n_train, n_heldout=n_heldout)
    t0 = time.perf_counter()
    res = tuning.tune(prob, iters=iters, lr=lr)
    ver = tuning.evaluate(prob, res.gains, baseline=prob.gains)
    leaves = ("rho", "epsilon") if kind == "robust" else ("gamma",)
    row = dict(case=prob.name, textbook={k: jnp.asarray(getattr(prob.gains, k)).tolist() for k in leaves},
               tuned={k: jnp.asarray(getattr(res.gains, k)).tolist() for k in leaves},
               heldout={side: {g: ver[side]["goals"][g]["cvar90"] for g in ver[side]["goals"]}
                        for side in ("baseline", "tuned")},
               heldout_loss={side: sum(gl.weight * ver[side]["goals"][gl.name]["cvar90"] for gl in prob.goals)
                             for side in ("baseline", "tuned")},
               stable={side: ver[side]["stable_fraction"] for side in ("baseline", "tuned")},
               rms_margin=ver["margin"]["rms"]["cvar90"], iters=iters, lr=lr, dt=dt, steps=steps,
               n_train=n_train, n_heldout=n_heldout, wall_s=time.perf_counter() - t0,
               compile_s=res.solver["compile_s"], messages=res.messages)
    return row, res


def markdown(rows):
    lines = ["# Tuned ρ, ε_b, Γ vs Taghirad ch. 6 textbook values (single joint, held-out CVaR0.9)", "",
             "| case | textbook | tuned | held-out RMS (textbook → tuned) | held-out loss (textbook → tuned) | "
             "stable (tuned) | wall s (compile s) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        f = lambda d: ", ".join(f"{k}={jnp.round(jnp.asarray(v), 4).tolist()}" for k, v in d.items())  # noqa: E731
        lines.append(f"| {r['case']} | {f(r['textbook'])} | {f(r['tuned'])} | "
                     f"{r['heldout']['baseline']['rms']:.4g} → {r['heldout']['tuned']['rms']:.4g} | "
                     f"{r['heldout_loss']['baseline']:.4g} → {r['heldout_loss']['tuned']:.4g} | "
                     f"{r['stable']['tuned']:.3f} | {r['wall_s']:.0f} ({r['compile_s']:.0f}) |")
    return "\n".join(lines) + "\n"


SETTINGS = {"robust": dict(dt=0.005, steps=300),
            # the adaptive law differentiates q' over one period: at 5 ms most samples diverge
            # (first run: 2-4 of 8 training samples), so the textbook example's 2 ms is used
            "adaptive": dict(dt=0.002, steps=500)}


def main(argv=None):
    import argparse
    ap = argparse.ArgumentParser(description="Taghirad's robust (rho, eps) and adaptive (Gamma) IDC: textbook vs tuned")
    ap.add_argument("kinds", nargs="*", choices=["robust", "adaptive"], default=["robust", "adaptive"])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "tune_textbook"),
                    help="output folder (default experiments/out/tune_textbook; the kept results are in experiments/results)")
    args = ap.parse_args(argv)
    kinds = args.kinds or ["robust", "adaptive"]
    out = args.out
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "tuning_textbook.json")
    rows = [r for r in (json.load(open(path)) if os.path.exists(path) else [])
            if r["case"].split("_")[-1] not in kinds]
    for kind in kinds:
        row, _ = run(kind, **SETTINGS[kind])
        rows = [r for r in rows if r["case"] != row["case"]] + [row]
        print(json.dumps({k: row[k] for k in ("case", "textbook", "tuned", "heldout_loss")}), flush=True)
        write_text(os.path.join(out, "tuning_textbook.json"), json.dumps(rows, indent=1))
        write_text(os.path.join(out, "tuning_textbook.md"), markdown(rows))


if __name__ == "__main__":
    main()
