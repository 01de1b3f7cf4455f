"""Gradient (tuning.tune: Adam, L-BFGS) against gradient-free tuning (tuning.baselines: CMA-ES,
random search, Optuna TPE) of the same problem under the same rollout budget.

Problem: RX-60 PID with per-joint K_P, K_I, K_D free (9 gains, log-parametrised; K_b = 0
fixed), started at the analytic design (triple pole at −5 rad/s on the nominal diagonal
inertia, :func:`tuning.defaults.initial_gains`).  True plants: payload U(0, 2) kg and link
masses (and inertias) x U(0.8, 1.2); quintic move from q0 = (0, −0.3, 0) by (0.8, 0.6, 0.4)
rad in 0.8 s; dt = 10 ms, 100 steps (RK4).  Loss (no hard constraints, so every method
minimises the same function): CVaR_0.9 over the training plants of the RMS error (rad) +
5e-5 · CVaR_0.9 of the effort ∫‖τ‖²dt (N² m² s; so raising every gain is not free).  Training: 8 plants (key 0); held-out: 64 plants (key 1).

Every method's incumbents (gradient iterates; the baselines' best-so-far per generation) are
rescored by one compiled function on the *training* plants (the baselines' own batched loss, the
objective they all optimise: same samples, same loss; the script checks that it reproduces each
method's own record) and
on the held-out plants (:func:`tuning.baselines.heldout_curve`).  Budget: the Adam run's
rollouts (iterations x training plants); each baseline gets the same budget in whole
generations of 16 candidates; L-BFGS runs the same number of iterations.  A rollout is one forward closed-loop
simulation of one plant; a gradient iteration counts its n forward rollouts (the backward pass
is paid in wall time, not in rollouts); every L-BFGS line-search trial is one such
iteration (:mod:`tuning.lbfgs`), so its rollouts count them all.  Wall time excludes compilation (each method's
compile time is reported apart).  Targets: the CMA-ES final training loss; the table gives
each method's rollouts and wall time to reach it (first incumbent at or below it).  The
wall-time ratio of one run moves with the machine's load (by up to ~40 % on a shared 2-core
VM), so L-BFGS and CMA-ES are then rerun to the target 5 times each, alternating, and the
ratio of the median times is reported too (:func:`timing_repeats`).

Writes to experiments/out/gradient_vs_gradient_free/ (or --out DIR), every file atomically:
convergence.png (loss against rollouts and against wall time), summary.md (also printed) and
summary.json.  ``--quick``: 4 training / 16 held-out plants, 50 steps of 10 ms, 60 Adam
iterations.  The full run takes a few minutes on 2 contended CPU cores.

``--problem default-pid`` / ``default-computed-torque``: instead, the default ``robjax-tune``
job's problem of that controller (``tuning/configs/default.toml``: RX-60, 16 training / 64
held-out plants, 300 RK4 steps of 5 ms, CVaR_0.9 of the RMS error + 1e-6 CVaR_0.9 of the
effort), same methods and budget rule; written to OUT-default-pid etc.

Usage: python experiments/gradient_vs_gradient_free.py [--out DIR] [--quick] [--iters N] [--problem P]
"""
from __future__ import annotations

import argparse
import json
import os
import time

from _common import write_text, write_json, save_fig  # puts the repo root on sys.path

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import tuning  # noqa: E402
from robjax import plants  # noqa: E402
from robjax import uncertainty as unc  # noqa: E402
from robjax.control import PID, PIDGains  # noqa: E402
from robjax.trajectory import quintic  # noqa: E402
from tuning import baselines, goals, params, risk  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "gradient_vs_gradient_free")
FULL = dict(n_train=8, n_heldout=64, steps=100, iters=600, lr=0.05, lbfgs_iters=None)
QUICK = dict(n_train=4, n_heldout=16, steps=50, iters=60, lr=0.1, lbfgs_iters=None)
EFFORT_WEIGHT = 5e-5  # per N² m² s: 0.08 at the design's quick-run effort (1.6e3 N² m² s)
POP = 16  # every baseline's population: one compiled batched loss for all three
METHODS = ("adam", "lbfgs", "cma-es", "random", "optuna")
LABELS = {"adam": "gradient: Adam", "lbfgs": "gradient: L-BFGS", "cma-es": "CMA-ES",
          "random": "random search", "optuna": "Optuna TPE"}
COLORS = {"adam": "tab:red", "lbfgs": "tab:purple", "cma-es": "tab:blue", "random": "tab:gray",
          "optuna": "tab:green"}


# ----------------------------------------------------------------------------- the problem


PROBLEMS = ("rx60-pid-effort", "default-pid", "default-computed-torque")
TITLES = {"rx60-pid-effort": "RX-60 PID", "default-pid": "default robjax-tune job, PID",
          "default-computed-torque": "default robjax-tune job, computed torque"}


def problem(cfg):
    if cfg.get("problem", PROBLEMS[0]) != PROBLEMS[0]:
        return default_job_problem(cfg["problem"].removeprefix("default-").replace("-", "_"))
    arm = plants.rx60()
    n = arm.dof
    q0 = jnp.zeros(n).at[1].set(-0.3)
    ref = quintic(q0, q0 + jnp.linspace(0.8, 0.4, n), 0.8)
    spec = unc.Spec(perturbations=(unc.set_uniform("payload_mass", 0.0, 2.0),
                                   unc.scale("mass", 0.8, 1.2, also=("inertia",))))
    pos = params.positive()
    return tuning.Problem(plant=arm, law=PID(), tasks=tuning.Task(ref, (q0, jnp.zeros(n))), dt=0.01, steps=cfg["steps"],
                uncertainty=spec, free=PIDGains(pos, pos, pos, params.fixed()), n_train=cfg["n_train"],
                n_heldout=cfg["n_heldout"], key_train=0, key_heldout=1, risk=risk.cvar(0.9),
                divergence_bound=5.0, name="rx60_pid",
                goals=[goals.tracking("rms"), goals.effort(weight=EFFORT_WEIGHT)])


def default_job_problem(controller):
    """The default robjax-tune job's problem of ``controller`` (tuning.cli.build_problem)."""
    from tuning import cli
    from tuning.config import load_tune_config

    return cli.build_problem(load_tune_config(None, {}), controller)


def train_scorer(prob):
    """X (POP, d) -> training loss (POP,): the baselines' own batched, compiled loss (the problem
    has no constraints, so it is the soft objective that every method minimises; reused from
    tuning.baselines' cache so that nothing compiles twice)."""
    flat0, _, batch, _ = baselines._setup(prob)
    return baselines._COMPILED[(id(batch), POP, flat0.size)][1]


def incumbents(prob, res):
    """(X (k, d) flat unconstrained incumbents, own recorded loss (k,), rollouts (k,), wall (k,))."""
    import jax.tree_util as jtu
    treedef = jtu.tree_structure(prob.gains)
    X, own, roll, wall = [], [], [], []
    per = prob.n_train * len(prob.tasks)
    for h in res.history:
        if "x" in h:  # a baseline: best so far
            X.append(np.asarray(h["x"], float))
            own.append(h["objective"])
            roll.append(h["rollouts"])
        else:  # a gradient run: the iterate of that iteration
            X.append(baselines.flat_x(prob, jtu.tree_unflatten(treedef, [jnp.asarray(g) for g in h["gains"]])))
            own.append(h["objective"] if h["accepted"] else np.nan)
            roll.append(h.get("rollouts", (h["iteration"] + 1) * per))  # L-BFGS: its line searches too
        wall.append(h["wall"])
    return np.stack(X), np.asarray(own, float), np.asarray(roll), np.asarray(wall, float)


def score_all(score, X, chunk=POP):
    k = len(X)
    Xp = np.concatenate([X, np.repeat(X[-1:], (-k) % chunk, 0)])
    return np.concatenate([np.asarray(score(jnp.asarray(Xp[i:i + chunk]))) for i in range(0, len(Xp), chunk)])[:k]


def best_so_far(v):
    return np.minimum.accumulate(np.where(np.isfinite(v), v, np.inf))


def first_reach(curve, rollouts, wall, target):
    idx = np.nonzero(curve <= target * (1 + 1e-12))[0]
    if idx.size == 0:
        return None, None
    i = int(idx[0])
    return int(rollouts[i]), float(wall[i])


# ----------------------------------------------------------------------------- run


def run(cfg, log=print):
    t_all = time.perf_counter()
    prob = problem(cfg)
    n_free = params.count(prob.free, prob.gains)
    results = {}
    res = tuning.tune(prob, iters=cfg["iters"], lr=cfg["lr"])
    results["adam"] = res
    budget = res.solver["rollouts"]
    log(f"adam: {res.solver['iterations_run']} iterations, {budget} rollouts, {res.solver['wall_s']:.1f} s "
        f"(+{res.solver['compile_s']:.1f} s compile)")
    results["lbfgs"] = tuning.tune(prob, optimizer="lbfgs", iters=cfg["lbfgs_iters"] or cfg["iters"], lr=1.0)
    log(f"lbfgs: {results['lbfgs'].solver['wall_s']:.1f} s (+{results['lbfgs'].solver['compile_s']:.1f} s compile)"
        + (f"; {results['lbfgs'].messages[-1]}" if results["lbfgs"].messages else ""))
    results["cma-es"] = baselines.cma_es(prob, budget, sigma0=0.3, popsize=POP)
    results["random"] = baselines.random_search(prob, budget, scale=0.3, popsize=POP)
    results["optuna"] = baselines.optuna_search(prob, budget, radius=2.0, popsize=POP)
    for m in ("cma-es", "random", "optuna"):
        r = results[m]
        log(f"{m}: {len(r.history)} generations, {r.solver['rollouts']} rollouts, {r.solver['wall_s']:.1f} s "
            f"(+{r.solver['compile_s']:.1f} s compile)")

    score = train_scorer(prob)
    held, _ = baselines.heldout_scorer(prob)
    curves = {}
    for m, r in results.items():
        X, own, roll, wall = incumbents(prob, r)
        train = score_all(score, X)
        heldout = score_all(lambda Z: held(Z)[0], X)
        stable = score_all(lambda Z: held(Z)[2], X)
        ok = np.isfinite(own)
        mismatch = float(np.max(np.abs(train[ok] - own[ok]) / np.maximum(np.abs(own[ok]), 1e-12))) if ok.any() else 0.0
        # a gradient iterate may be worse than an earlier one: the incumbent is the best so far
        order = best_so_far(train)
        pick = np.array([int(np.argmin(np.where(np.isfinite(train[:i + 1]), train[:i + 1], np.inf)))
                         for i in range(len(train))])
        curves[m] = dict(rollouts=roll.tolist(), wall=wall.tolist(), train=order.tolist(),
                         heldout=heldout[pick].tolist(), heldout_stable=stable[pick].tolist(),
                         record_mismatch=mismatch, compile_s=float(r.solver.get("compile_s", 0.0)),
                         wall_s=float(r.solver["wall_s"]), rollouts_used=int(roll[-1]))
    design = float(score_all(score, baselines.flat_x(prob, prob.gains)[None])[0])
    design_held = float(score_all(lambda Z: held(Z)[0], baselines.flat_x(prob, prob.gains)[None])[0])
    target = curves["cma-es"]["train"][-1]
    table = {}
    for m, c in curves.items():
        r_t, w_t = first_reach(np.asarray(c["train"]), np.asarray(c["rollouts"]), np.asarray(c["wall"]), target)
        table[m] = dict(final_train=c["train"][-1], final_heldout=c["heldout"][-1],
                        final_heldout_stable=c["heldout_stable"][-1], rollouts=c["rollouts_used"],
                        wall_s=c["wall_s"], compile_s=c["compile_s"], rollouts_to_cma=r_t, wall_to_cma_s=w_t,
                        record_mismatch=c["record_mismatch"])
    wc = table["cma-es"]["wall_to_cma_s"]
    for m in ("adam", "lbfgs"):
        w = table[m]["wall_to_cma_s"]
        table[m]["speedup_vs_cma_wall"] = (wc / w) if (w is not None and w > 0 and wc is not None) else None
        table[m]["speedup_vs_cma_wall_incl_compile"] = (
            (wc + table["cma-es"]["compile_s"]) / (w + table[m]["compile_s"]) if w is not None and wc is not None
            else None)
        rr, rc = table[m]["rollouts_to_cma"], table["cma-es"]["rollouts_to_cma"]
        table[m]["speedup_vs_cma_rollouts"] = rc / rr if rr else None
    weights = {g.name: g.weight for g in prob.goals}
    summary = dict(settings=dict(cfg, effort_weight=weights.get("effort", EFFORT_WEIGHT), popsize=POP, n_free=n_free,
                                 budget=budget, dt=prob.dt, plant="rx60", law=type(prob.law).__name__,
                                 n_train=prob.n_train, n_heldout=prob.n_heldout, steps=prob.steps,
                                 title=TITLES[cfg.get("problem", PROBLEMS[0])],
                                 risk_alpha=getattr(prob.risk, "alpha", None)),
                   design_train=design, design_heldout=design_held, target_cma_final_train=target,
                   methods=table, curves=curves, wall_s_total=time.perf_counter() - t_all,
                   tuned_gains={m: {f: np.round(np.asarray(v), 4).tolist() for f, v in r.gains._asdict().items()}
                                for m, r in results.items()})
    summary["targets"] = targets(summary)
    summary["timing_repeats"] = timing_repeats(prob, table, cfg.get("repeats", REPEATS), log)
    return summary


REPEATS = 5


def timing_repeats(prob, table, repeats, log=print) -> dict | None:
    """Wall time to CMA-ES's final loss, L-BFGS and CMA-ES rerun ``repeats`` times each,
    alternating (same seeds, so the same iterates; each run stops at the target): the single
    run's ratio moves with this machine's load, the medians' ratio much less."""
    lb, cma = table["lbfgs"], table["cma-es"]
    if lb["rollouts_to_cma"] is None or repeats < 1:
        return None
    per = prob.n_train * len(prob.tasks)
    k = lb["rollouts_to_cma"] // per  # L-BFGS evaluations to the target
    walls = {"lbfgs": [], "cma-es": []}
    for _ in range(repeats):
        r = tuning.tune(prob, optimizer="lbfgs", iters=k, lr=1.0)
        walls["lbfgs"].append(r.history[-1]["wall"])
        r = baselines.cma_es(prob, cma["rollouts_to_cma"], sigma0=0.3, popsize=POP)
        walls["cma-es"].append(r.history[-1]["wall"])
    med = {m: float(np.median(w)) for m, w in walls.items()}
    out = dict(repeats=repeats, lbfgs_evaluations=k, walls=walls, median=med,
               speedup_median=med["cma-es"] / med["lbfgs"],
               speedup_range=[min(walls["cma-es"]) / max(walls["lbfgs"]), max(walls["cma-es"]) / min(walls["lbfgs"])])
    log(f"timing repeats: L-BFGS {med['lbfgs']:.3f} s, CMA-ES {med['cma-es']:.3f} s (medians of {repeats}): "
        f"{out['speedup_median']:.1f}x")
    return out


def targets(s) -> dict:
    """Rollouts and wall time of each method to 50 % / 90 % / 100 % of CMA-ES's improvement
    over the design (training loss)."""
    d, t = s["design_train"], s["target_cma_final_train"]
    out = {}
    for frac in (0.5, 0.9, 1.0):
        level = d - frac * (d - t)
        row = {}
        for m, c in s["curves"].items():
            r, w = first_reach(np.asarray(c["train"]), np.asarray(c["rollouts"]), np.asarray(c["wall"]), level)
            row[m] = dict(rollouts=r, wall_s=w)
        out[f"{int(frac * 100)}%"] = dict(level=level, methods=row)
    return out


def markdown(s) -> str:
    st = s["settings"]
    f = lambda x, p=".3g": "not reached" if x is None else format(x, p)  # noqa: E731
    L = [f"# Gradient vs gradient-free tuning: {st.get('title', 'RX-60 PID')}, {st['n_free']} gains, "
         f"budget {st['budget']} rollouts", "",
         f"Loss: CVaR_{st.get('risk_alpha') or 0.9:g} over {st['n_train']} training plants of the RMS error (rad) + {st['effort_weight']:g} "
         f"CVaR_0.9 of the effort ∫‖τ‖²dt (N² m² s); baselines' population {st['popsize']}; {st['steps']} steps of {st['dt'] * 1e3:g} ms. Every incumbent is rescored "
         f"on the same training plants (same loss for every method) and on {st['n_heldout']} held-out plants. "
         f"Design: training loss {s['design_train']:.4g}, held-out {s['design_heldout']:.4g}. Target: CMA-ES's final "
         f"training loss {s['target_cma_final_train']:.4g}. Wall time excludes compilation (apart). L-BFGS rollouts "
         "include its line search's loss evaluations.", "",
         "| method | final training loss | final held-out loss | held-out stable | rollouts | wall s | compile s | "
         "rollouts to CMA-ES final | wall s to CMA-ES final | wall speed-up vs CMA-ES (incl. compile) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for m in METHODS:
        t = s["methods"][m]
        sp = ""
        if "speedup_vs_cma_wall" in t:
            sp = (f"{f(t['speedup_vs_cma_wall'], '.1f')}x ({f(t['speedup_vs_cma_wall_incl_compile'], '.2f')}x)"
                  if t["speedup_vs_cma_wall"] is not None else "not reached")
        L.append(f"| {LABELS[m]} | {t['final_train']:.4g} | {t['final_heldout']:.4g} | {t['final_heldout_stable']:.3f} | "
                 f"{t['rollouts']} | {t['wall_s']:.2f} | {t['compile_s']:.1f} | "
                 f"{f(t['rollouts_to_cma'], 'd')} | {f(t['wall_to_cma_s'], '.3f')} | {sp} |")
    L += ["", "Rollouts / wall s (compile excluded) to reach a fraction of CMA-ES's improvement over the design "
          "(training loss):", "",
          "| method | " + " | ".join(f"{k} ({v['level']:.4g})" for k, v in s["targets"].items()) + " |",
          "|---|" + "---|" * len(s["targets"])]
    for m in METHODS:
        cells = []
        for v in s["targets"].values():
            r = v["methods"][m]
            cells.append("not reached" if r["rollouts"] is None else f"{r['rollouts']} / {r['wall_s']:.3g}")
        L.append(f"| {LABELS[m]} | " + " | ".join(cells) + " |")
    rep = s.get("timing_repeats")
    if rep:
        w = rep["walls"]
        L += ["", f"Repeated timing ({rep['repeats']} alternating reruns of each, to the target: L-BFGS "
              f"{rep['lbfgs_evaluations']} evaluations, CMA-ES {s['methods']['cma-es']['rollouts_to_cma']} rollouts): "
              f"L-BFGS median {rep['median']['lbfgs']:.3f} s (range {min(w['lbfgs']):.3f}-{max(w['lbfgs']):.3f}), "
              f"CMA-ES median {rep['median']['cma-es']:.3f} s (range {min(w['cma-es']):.3f}-{max(w['cma-es']):.3f}); "
              f"speed-up of the medians **{rep['speedup_median']:.1f}x** (extremes {rep['speedup_range'][0]:.1f}x-"
              f"{rep['speedup_range'][1]:.1f}x)."]
    L += ["", f"Rescoring check: largest relative difference between a method's own recorded training loss and the "
          f"common rescoring: {max(t['record_mismatch'] for t in s['methods'].values()):.2g}. "
          f"Total wall time {s['wall_s_total']:.0f} s."]
    return "\n".join(L) + "\n"


def figure(s, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    for m in METHODS:
        c = s["curves"][m]
        for ax, x in zip(axes, (np.asarray(c["rollouts"], float), np.maximum(np.asarray(c["wall"], float), 1e-4))):
            ax.step(x, c["train"], where="post", color=COLORS[m], label=LABELS[m], lw=1.6)
    for ax in axes:
        ax.axhline(s["target_cma_final_train"], color="k", ls=":", lw=1, label="CMA-ES final loss")
        ax.axhline(s["design_train"], color="k", ls="--", lw=0.8, label="analytic design")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylabel("training loss (best so far)")
        ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda y, _: f"{y:g}"))
        ax.yaxis.set_minor_formatter(ticker.FuncFormatter(lambda y, _: f"{y:g}"))
        ax.grid(True, which="both", alpha=0.25)
    axes[0].set_xlabel("rollouts (one closed-loop simulation of one plant; L-BFGS: lower bound)")
    axes[1].set_xlabel("wall time excluding compilation (s)")
    axes[0].set_title("loss against rollouts")
    axes[1].set_title("loss against wall time")
    axes[1].legend(fontsize=8, loc="upper right")
    st = s["settings"]
    fig.suptitle(f"{st.get('title', 'RX-60 PID')} ({st['n_free']} gains), {st['n_train']} training plants: gradient vs gradient-free, "
                 f"same loss, same budget ({st['budget']} rollouts)\nloss = CVaR₀.₉ RMS error (rad) + "
                 f"{st['effort_weight']:g} CVaR₀.₉ effort ∫‖τ‖²dt (N² m² s) over the training plants", fontsize=10)
    fig.tight_layout()
    save_fig(fig, path)


def report(s, out):
    """Write ``s`` to OUT/summary.json, its table to summary.md (also printed) and
    convergence.png; return ``s``."""
    write_json(os.path.join(out, "summary.json"), s)
    md = markdown(s)
    write_text(os.path.join(out, "summary.md"), md)
    figure(s, os.path.join(out, "convergence.png"))
    print(md)
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--iters", type=int, default=None, help="Adam iterations (sets the budget)")
    ap.add_argument("--out", default=None, help=f"default {OUT}[-PROBLEM]")
    ap.add_argument("--problem", choices=PROBLEMS, default=PROBLEMS[0])
    ap.add_argument("--report-only", action="store_true",
                    help="rewrite summary.md and convergence.png from OUT/summary.json (no tuning)")
    a = ap.parse_args(argv)
    a.out = a.out or (OUT if a.problem == PROBLEMS[0] else f"{OUT}-{a.problem}")
    if a.report_only:
        with open(os.path.join(a.out, "summary.json")) as f:
            s = json.load(f)
        s["targets"] = targets(s)
        return report(s, a.out)
    cfg = dict(QUICK if a.quick else FULL)
    if a.iters is not None:
        cfg["iters"] = a.iters
    cfg["quick"] = a.quick
    cfg["problem"] = a.problem
    os.makedirs(a.out, exist_ok=True)
    return report(run(cfg, log=lambda m: print(m, flush=True)), a.out)


if __name__ == "__main__":
    main()
