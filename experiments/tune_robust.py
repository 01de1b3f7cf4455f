"""Robust gain tuning on the RX-60 and the Puma 560 against the best analytic pole placement.

Cases: computed torque with a 30 % wrong model (the law's link masses and inertias x1.3),
PD + gravity (same wrong model) and PID; true plants sampled with payload U(0, m_p) and
link masses x U(0.8, 1.2) (inertias scaled alike); the actuator clips at the torque limit
L, and the hard constraint is worst-case max_t max_i |τ_cmd,i| / L_i <= 1 (the same effort
limit the analytic designs must meet).  The limit is chosen so that it *binds*: L_i is the
worst training-sample peak |τ_cmd,i| of the ω_n = ``W_LIMIT`` design (so every faster pole
placement exceeds it).  Analytic baseline: ζ = 1, sweep ω_n over a grid, then bisect
between the fastest feasible and the slowest infeasible ω_n (feasible: worst training
effort ratio <= 1, all samples stable) and keep the feasible design with the lowest
training CVaR_0.9 of the RMS error; tuning starts there.  Reported on held-out samples:
CVaR_0.9 of RMS error, stable fraction, effort ratio, the margin, and (for the first case)
gradient vs CMA-ES, random search and Optuna compared on the same held-out soft objective
(no multiplier/penalty terms; constraints reported separately) as rollouts and wall time
(compile excluded, reported apart) to common held-out targets.  ``--small`` runs a tiny
version.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import tuning  # noqa: E402
from robjax import dynamics as dyn  # noqa: E402
from robjax import uncertainty as unc  # noqa: E402
from robjax.control import PID, ComputedTorque, PDGains, PDGravity, PIDGains  # noqa: E402
from robjax.design import computed_torque_gains  # noqa: E402
from robjax.plants import puma560, rx60  # noqa: E402
from robjax.trajectory import quintic  # noqa: E402
from tuning import goals, risk  # noqa: E402

W_LIMIT = 8.0  # rad/s: the analytic design whose worst training peak torque sets the limit
UPPER = [1.0]  # the training bound on worst peak/limit, for designs and tuning alike (--upper)
BACKOFF = [0.01]  # the multiplier iteration aims at UPPER - BACKOFF; feasibility is judged at UPPER (--backoff)
PAYLOAD = {"rx60": 2.0, "puma560": 2.5}


def wrong_model(plant, factor=1.3):
    return dataclasses.replace(plant, mass=plant.mass * factor, inertia=plant.inertia * factor)


def _diag(x):
    return jnp.diag(jnp.asarray(x))


def design(kind, model, q0, wn):
    """ζ = 1 pole placement at ω_n on the law's model (M_ii at q0)."""
    n = q0.shape[0]
    M = jnp.diag(dyn.mass_matrix(model, q0))
    if kind == "ct":
        g = computed_torque_gains(1.0, wn, n)
        return PDGains(g.kp, g.kd)
    if kind == "pdg":
        return PDGains(_diag(M * wn**2), _diag(2 * wn * M))
    # PID: triple pole at -wn: M s^3 + K_D s^2 + K_P s + K_I
    return PIDGains(M * 3 * wn**2, M * wn**3, M * 3 * wn, 0.0)


def law_of(kind, model):
    return {"ct": ComputedTorque(model), "pdg": PDGravity(model), "pid": PID()}[kind]


def make_problem(robot, kind, wn, *, small, limit=None):
    plant = rx60() if robot == "rx60" else puma560()
    n = plant.dof
    model = wrong_model(plant)
    q0 = jnp.zeros(n).at[1].set(-0.3)
    qf = q0 + jnp.linspace(0.8, 0.4, n)
    steps = 60 if small else 100
    task = tuning.Task(quintic(q0, qf, 0.8), (q0, jnp.zeros(n)))
    spec = unc.Spec(perturbations=(unc.set_uniform("payload_mass", 0.0, PAYLOAD[robot]),
                                   unc.scale("mass", 0.8, 1.2, also=("inertia",))))
    L = jnp.full((n,), 1e6) if limit is None else jnp.asarray(limit)

    def ratio(tr, g):
        return jnp.max(jnp.abs(tr.tau_command) / L)

    free = None
    gains = design(kind, model, q0, wn)
    if kind == "pid":
        free = PIDGains(tuning.params.positive(), tuning.params.positive(), tuning.params.positive(),
                        tuning.params.fixed())
    return tuning.Problem(
        plant=plant, law=law_of(kind, model), gains=gains, tasks=task, dt=0.01, steps=steps,
        sim=dict(torque_limit=L), uncertainty=spec, free=free,
        n_train=4 if small else 8, n_heldout=8 if small else 32, key_train=0, key_heldout=1,
        goals=[goals.tracking("rms", risk=risk.cvar(0.9))],
        constraints=[goals.Constraint(goals.custom("effort_ratio", ratio), UPPER[0], risk.worst, backoff=BACKOFF[0])],
        risk=risk.cvar(0.9), divergence_bound=5.0, name=f"{robot}_{kind}")


def effort_limit(robot, kind, *, small):
    """L_i = worst training-sample peak |τ_cmd,i| of the ω_n = W_LIMIT design (no clipping)."""
    from tuning.evaluate import gains_metrics  # noqa: F401
    p = make_problem(robot, kind, W_LIMIT, small=small)
    plants, axes, n = p.samples("train")
    g = design(kind, p.law.model if hasattr(p.law, "model") else wrong_model(p.plant), p.equilibrium, W_LIMIT)

    def peak(pl):
        tr = tuning.objective.rollout(p, pl, g, p.tasks[0])
        return jnp.max(jnp.abs(tr.tau_command), axis=0)
    return np.asarray(jnp.max(jax.jit(jax.vmap(peak, in_axes=(axes,)))(plants), axis=0))


def sweep(robot, kind, wns, limit, *, small, bisect=5):
    """Analytic designs over ω_n at the effort limit: training CVaR of RMS and worst effort
    ratio; bisection on ω_n at the feasibility boundary; the best feasible."""
    from tuning.evaluate import gains_metrics

    rows = []
    p = make_problem(robot, kind, float(wns[0]), small=small, limit=limit)
    model = p.law.model if hasattr(p.law, "model") else wrong_model(p.plant)
    train = p.samples("train")

    def row(wn):
        tr = gains_metrics(p, design(kind, model, p.equilibrium, float(wn)), *train)
        r = dict(wn=float(wn), train_cvar_rms=tr["goals"]["rms"]["cvar90"],
                 effort_ratio=tr["goals"]["effort_ratio"]["worst"], stable=tr["stable_fraction"])
        rows.append(r)
        return r

    ok = lambda r: r["effort_ratio"] <= UPPER[0] and r["stable"] == 1.0  # noqa: E731
    grid = [row(w) for w in wns]
    feas = [r for r in grid if ok(r)]
    if feas:
        lo = max(feas, key=lambda r: r["wn"])["wn"]
        above = [r["wn"] for r in grid if r["wn"] > lo and not ok(r)]
        if above:
            hi = min(above)
            for _ in range(bisect):
                mid = 0.5 * (lo + hi)
                if ok(row(mid)):
                    lo = mid
                else:
                    hi = mid
    feas = [r for r in rows if ok(r)]
    best = min(feas, key=lambda r: r["train_cvar_rms"]) if feas else min(rows, key=lambda r: r["effort_ratio"])
    return sorted(rows, key=lambda r: r["wn"]), best


def run_case(robot, kind, *, small, iters, baselines=False, lrs=(0.03,)):
    wns = np.array([3, 5, 8, 12]) if small else np.array([2, 3, 4, 6, 8, 10, 12, 16, 20, 28, 40, 56, 80, 112])
    t0 = time.perf_counter()
    limit = effort_limit(robot, kind, small=small)
    rows, best = sweep(robot, kind, wns, limit, small=small)
    t_sweep = time.perf_counter() - t0
    prob = make_problem(robot, kind, best["wn"], small=small, limit=limit)
    runs = {lr: tuning.tune(prob, iters=iters, lr=lr, al_every=10, mu=10.0) for lr in lrs}
    lr_best = min(lrs, key=lambda lr: (max(runs[lr].constraints.values(), default=0.0) > 1e-3,
                                       runs[lr].history[-1]["objective"]))
    res = runs[lr_best]
    res = res.replace(verification=tuning.evaluate(prob, res.gains, baseline=prob.gains))
    v = res.verification
    out = dict(case=prob.name, iters=iters, upper=UPPER[0], backoff=BACKOFF[0],
               selected_iteration=res.solver.get("selected_iteration"), torque_limit=np.asarray(limit).tolist(), w_limit=W_LIMIT,
               sweep=rows, best_design=best, sweep_wall_s=t_sweep, lr=lr_best,
               design_heldout_cvar_rms=v["baseline"]["goals"]["rms"]["cvar90"],
               tuned_heldout_cvar_rms=v["tuned"]["goals"]["rms"]["cvar90"],
               margin_cvar_rms=v["margin"]["rms"]["cvar90"],
               relative_improvement=v["margin"]["rms"]["cvar90"] / v["baseline"]["goals"]["rms"]["cvar90"],
               tuned_stable_fraction=v["tuned"]["stable_fraction"],
               design_stable_fraction=v["baseline"]["stable_fraction"],
               tuned_effort_ratio_worst_heldout=v["tuned"]["goals"]["effort_ratio"]["worst"],
               design_effort_ratio_worst_heldout=v["baseline"]["goals"]["effort_ratio"]["worst"],
               constraint_train=res.constraints, gradient_rollouts=res.solver["rollouts"],
               gradient_wall_s=res.solver["wall_s"], gradient_compile_s=res.solver["compile_s"],
               messages=res.messages,
               tuned_gains=[np.asarray(g).tolist() for g in jax.tree.leaves(res.gains)])
    if baselines:
        from tuning.baselines import heldout_curve, reach
        budget = res.solver["rollouts"]
        curves, comp = {}, {}
        for lr, r in runs.items():
            curves[f"gradient (adam lr={lr:g})"] = (heldout_curve(prob, r), r)
        for name, fn in (("cma-es", tuning.baselines.cma_es), ("random", tuning.baselines.random_search),
                         ("optuna", tuning.baselines.optuna_search)):
            kw = dict(popsize=8) if name != "cma-es" else dict(popsize=8, sigma0=0.3)
            if name == "random":
                kw["scale"] = 0.3
            r = fn(prob, budget, **kw)
            curves[name] = (heldout_curve(prob, r), r)
        d0 = v["baseline"]["goals"]["rms"]["cvar90"]
        best_obj = min(min(o for o, c, s in zip(cv["objective"], cv["constraint_max"], cv["stable_fraction"])
                           if c <= 1e-3 and s >= 1.0) if any(c <= 1e-3 for c in cv["constraint_max"]) else d0
                       for cv, _ in curves.values())
        targets = {"50%": d0 - 0.5 * (d0 - best_obj), "90%": d0 - 0.9 * (d0 - best_obj)}
        for name, (cv, r) in curves.items():
            e = dict(rollouts=r.solver["rollouts"], wall_s=r.solver["wall_s"],
                     compile_s=r.solver.get("compile_s"),
                     final_heldout_objective=cv["objective"][-1],
                     final_heldout_constraint=cv["constraint_max"][-1],
                     final_heldout_stable=cv["stable_fraction"][-1])
            for tn, t in targets.items():
                e[f"to_{tn}"] = dict(zip(("rollouts", "wall_s"), reach(cv, t)))
                e[f"to_{tn}_ignoring_heldout_constraint"] = dict(zip(("rollouts", "wall_s"),
                                                                     reach(cv, t, feas_tol=np.inf)))
            comp[name] = e
        out["comparison"] = dict(design_heldout=d0, best_heldout=best_obj, targets=targets, methods=comp,
                                 curves={k: c for k, (c, _) in curves.items()})
    return out, res


def markdown(results):
    its = sorted({r.get("iters", 30) for r in results})
    lines = ["# Robust tuning vs analytic pole placement (held-out CVaR0.9 of RMS error, rad)", "",
             f"Generated by `python experiments/tune_robust.py --iters N --cases ... --tag ...` (N = "
             f"{', '.join(map(str, its))}; parts merged with `--merge`). "
             "Wrong model: the law's link masses and inertias x1.3 (CT, PD+gravity); true plants: payload "
             "U(0, m_p) (RX-60 2 kg, Puma 2.5 kg) and link masses/inertias x U(0.8, 1.2); quintic move over "
             "0.8 s, 100 steps of 10 ms; 8 training / 32 held-out samples (keys 0 / 1); Adam, N iterations (the 'rollouts' column is 8 x N), "
             "augmented Lagrangian (μ = 10, λ update every 10, aiming at u − b with the backoff b in the 'backoff' list below; "
             "the returned gains are the training-feasible iterate of least objective). Hard constraint for *both* the analytic "
             "designs and the tuned gains: worst-case max_t max_i |τ_cmd,i| / L_i <= u on the training samples (the 'train bound' column: 1, or 0.9 to leave room for unseen held-out samples); the actuators clip at L. "
             "Sizes were chosen for a 2-core machine shared with three other jobs (the brief's modest size); "
             "wall times are on that contended machine.", "",
             "| case | train bound | best ω_n | design CVaR | tuned CVaR | margin | rel. | stable (design / tuned) | "
             "worst held-out effort ratio (design / tuned) | train constraint C (tuned) | rollouts | wall s (compile s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['case']} | {r.get('upper', 1.0):g} | {r['best_design']['wn']:.3g} | {r['design_heldout_cvar_rms']:.4g} | "
                     f"{r['tuned_heldout_cvar_rms']:.4g} | {r['margin_cvar_rms']:.4g} | "
                     f"{100 * r['relative_improvement']:.1f} % | {r['design_stable_fraction']:.3f} / {r['tuned_stable_fraction']:.3f} | "
                     f"{r['design_effort_ratio_worst_heldout']:.3f} / {r['tuned_effort_ratio_worst_heldout']:.3f} | "
                     f"{r['constraint_train'].get('effort_ratio', float('nan')):.4f} | {r['gradient_rollouts']} | "
                     f"{r['gradient_wall_s']:.1f} ({r['gradient_compile_s']:.0f}) |")
    lines += ["", "Effort limits (N m; worst training peak of the ω_n = %g design) and the best analytic design's "
              "worst training effort ratio:" % W_LIMIT, ""]
    for r in results:
        lines.append(f"- {r['case']}: L = {[round(x, 2) for x in r['torque_limit']]}, best ω_n = "
                     f"{r['best_design']['wn']:.3g}, train effort ratio {r['best_design']['effort_ratio']:.3f}, "
                     f"held-out design effort ratio {r['design_effort_ratio_worst_heldout']:.3f}; "
                     f"tuned constraint (train) {r['constraint_train']}; backoff {r.get('backoff', 0.0)}, selected "
                     f"iteration {r.get('selected_iteration', 'last')}; lr {r['lr']}; compile {r['gradient_compile_s']:.1f} s")
    for r in results:
        if "comparison" in r:
            c = r["comparison"]
            lines += ["", f"## {r['case']}: gradient vs gradient-free, same held-out soft objective "
                      f"(CVaR0.9 RMS; design {c['design_heldout']:.4g}, best feasible reached {c['best_heldout']:.4g})", "",
                      "Targets: 50 % / 90 % of the best improvement over the design: "
                      + ", ".join(f"{k} = {t:.4g}" for k, t in c["targets"].items()) + ". "
                      "Reached = held-out objective <= target, held-out constraint <= 1e-3, all held-out samples stable. "
                      "Wall time excludes compilation (reported apart).", "",
                      "| method | rollouts used | wall s | compile s | final held-out obj | final held-out constraint | "
                      "rollouts to 50 % | wall s to 50 % | rollouts to 90 % | wall s to 90 % |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
            f = lambda x, p=".1f": "not reached" if x is None else format(x, p)  # noqa: E731
            for k, b in c["methods"].items():
                lines.append(f"| {k} | {b['rollouts']} | {b['wall_s']:.1f} | {b['compile_s']:.1f} | "
                             f"{b['final_heldout_objective']:.4g} | {b['final_heldout_constraint']:.3g} | "
                             f"{f(b['to_50%']['rollouts'], 'd')} | {f(b['to_50%']['wall_s'])} | "
                             f"{f(b['to_90%']['rollouts'], 'd')} | {f(b['to_90%']['wall_s'])} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--cases", default="rx60:ct,rx60:pid,rx60:pdg,puma560:ct,puma560:pdg,puma560:pid")
    ap.add_argument("--lrs", default="0.03,0.1")
    ap.add_argument("--tag", default=None)
    ap.add_argument("--no-baselines", action="store_true")
    ap.add_argument("--upper", type=float, default=1.0)
    ap.add_argument("--backoff", type=float, default=0.01)
    ap.add_argument("--merge", default=None, help="comma-separated tags to merge into tuning_robust.{md,json}")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    a = ap.parse_args(argv)
    iters = a.iters or (8 if a.small else 40)
    UPPER[0] = a.upper
    BACKOFF[0] = a.backoff
    os.makedirs(a.out, exist_ok=True)
    if a.merge:
        results = []
        for t in a.merge.split(","):
            with open(os.path.join(a.out, f"{t}.json")) as f:
                results += json.load(f)
        with open(os.path.join(a.out, "tuning_robust.json"), "w") as f:
            json.dump(results, f, indent=1)
        with open(os.path.join(a.out, "tuning_robust.md"), "w") as f:
            f.write(markdown(results))
        return results
    results = []
    tag = a.tag or ("tuning_robust_small" if a.small else "tuning_robust")
    for i, c in enumerate(a.cases.split(",")):
        robot, kind = c.split(":")
        first = i == 0 and not a.no_baselines
        lrs = tuple(float(x) for x in a.lrs.split(",")) if first else (float(a.lrs.split(",")[0]),)
        out, res = run_case(robot, kind, small=a.small, iters=iters, baselines=first, lrs=lrs)
        results.append(out)
        res.save(os.path.join(a.out, f"{tag}_{robot}_{kind}_result.json"))
        print(json.dumps({k: out[k] for k in ("case", "design_heldout_cvar_rms", "tuned_heldout_cvar_rms",
                                               "tuned_stable_fraction", "tuned_effort_ratio_worst_heldout")}),
              flush=True)
        with open(os.path.join(a.out, f"{tag}.json"), "w") as f:
            json.dump(results, f, indent=1)
        with open(os.path.join(a.out, f"{tag}.md"), "w") as f:
            f.write(markdown(results))
    return results


if __name__ == "__main__":
    main()
