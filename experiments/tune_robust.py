"""Robust gain tuning on the RX-60 and the Puma 560 against the best analytic pole placement.

Cases: computed torque with a 30 % wrong model (the law's link masses and inertias x1.3),
PD + gravity (same wrong model) and PID; true plants sampled with payload U(0, m_p) and
link masses x U(0.8, 1.2) (inertias scaled alike); the actuator clips at the torque limit
L, and the hard constraint is worst-case max_t max_i |τ_cmd,i| / L_i <= 1 (the same effort
limit the analytic designs must meet).  Analytic baseline: ζ = 1, sweep ω_n, keep the
feasible design with the lowest training CVaR_0.9 of the RMS error; tuning starts there.
Reported on held-out samples: CVaR_0.9 of RMS error, stable fraction, the constraint, and
(for the first case) gradient vs CMA-ES, random search and Optuna under the same rollout
budget.  ``--small`` runs a tiny version (used by the tests).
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

LIMITS = {"rx60": np.array([60.0, 60.0, 20.0]), "puma560": np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])}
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


def make_problem(robot, kind, wn, *, small):
    plant = rx60() if robot == "rx60" else puma560()
    n = plant.dof
    model = wrong_model(plant)
    q0 = jnp.zeros(n).at[1].set(-0.3)
    qf = q0 + jnp.linspace(0.8, 0.4, n)
    steps = 60 if small else 120
    task = tuning.Task(quintic(q0, qf, 0.8 if small else 1.0), (q0, jnp.zeros(n)))
    spec = unc.Spec(perturbations=(unc.set_uniform("payload_mass", 0.0, PAYLOAD[robot]),
                                   unc.scale("mass", 0.8, 1.2, also=("inertia",))))
    L = jnp.asarray(LIMITS[robot])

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
        constraints=[goals.Constraint(goals.custom("effort_ratio", ratio), 1.0, risk.worst)],
        risk=risk.cvar(0.9), divergence_bound=5.0, name=f"{robot}_{kind}")


def sweep(robot, kind, wns, *, small):
    """Analytic designs over ω_n: training CVaR of RMS and worst effort ratio; the best feasible."""
    from tuning.evaluate import gains_metrics

    rows = []
    p = make_problem(robot, kind, float(wns[0]), small=small)
    model = p.law.model if hasattr(p.law, "model") else wrong_model(p.plant)
    train = p.samples("train")
    for wn in wns:
        tr = gains_metrics(p, design(kind, model, p.equilibrium, float(wn)), *train)
        rows.append(dict(wn=float(wn), train_cvar_rms=tr["goals"]["rms"]["cvar90"],
                         effort_ratio=tr["goals"]["effort_ratio"]["worst"], stable=tr["stable_fraction"]))
    feas = [r for r in rows if r["effort_ratio"] <= 1.0 and r["stable"] == 1.0]
    best = min(feas, key=lambda r: r["train_cvar_rms"]) if feas else min(rows, key=lambda r: r["effort_ratio"])
    return rows, best


def run_case(robot, kind, *, small, iters, baselines=False):
    wns = np.array([3, 5, 8, 12]) if small else np.array([2, 3, 4, 6, 8, 10, 12, 15, 20, 25])
    t0 = time.perf_counter()
    rows, best = sweep(robot, kind, wns, small=small)
    t_sweep = time.perf_counter() - t0
    prob = make_problem(robot, kind, best["wn"], small=small)
    res = tuning.tune(prob, iters=iters, lr=0.03, al_every=10, mu=10.0, evaluate=True)
    v = res.verification
    out = dict(case=prob.name, sweep=rows, best_design=best, sweep_wall_s=t_sweep,
               design_heldout_cvar_rms=v["baseline"]["goals"]["rms"]["cvar90"],
               tuned_heldout_cvar_rms=v["tuned"]["goals"]["rms"]["cvar90"],
               margin_cvar_rms=v["margin"]["rms"]["cvar90"],
               relative_improvement=v["margin"]["rms"]["cvar90"] / v["baseline"]["goals"]["rms"]["cvar90"],
               tuned_stable_fraction=v["tuned"]["stable_fraction"],
               design_stable_fraction=v["baseline"]["stable_fraction"],
               tuned_effort_ratio_worst_heldout=v["tuned"]["goals"]["effort_ratio"]["worst"],
               design_effort_ratio_worst_heldout=v["baseline"]["goals"]["effort_ratio"]["worst"],
               constraint_train=res.constraints, gradient_rollouts=res.solver["rollouts"],
               gradient_wall_s=res.solver["wall_s"], messages=res.messages,
               tuned_gains=[np.asarray(g).tolist() for g in jax.tree.leaves(res.gains)])
    if baselines:
        budget = res.solver["rollouts"]
        from tuning.evaluate import gains_metrics
        comp = {"gradient": dict(rollouts=budget, wall_s=res.solver["wall_s"],
                                 train_loss=res.history[-1]["loss"],
                                 heldout_cvar_rms=out["tuned_heldout_cvar_rms"],
                                 heldout_effort_ratio=out["tuned_effort_ratio_worst_heldout"])}
        target = min(h["loss"] for h in res.history if h["accepted"])
        comp["gradient"]["rollouts_to_target"] = next(
            (h["iteration"] + 1) * prob.n_train for h in res.history if h["loss"] <= target * 1.0 + 1e-12)
        for name, fn in (("cma-es", tuning.baselines.cma_es), ("random", tuning.baselines.random_search),
                         ("optuna", tuning.baselines.optuna_search)):
            kw = dict(popsize=8) if name != "cma-es" else dict(popsize=8, sigma0=0.3)
            if name == "random":
                kw["scale"] = 0.3
            r = fn(prob, budget, **kw)
            hm = gains_metrics(prob, r.gains, *prob.samples("heldout"))
            reach = next((h["rollouts"] for h in r.history if h["loss"] <= target), None)
            comp[name] = dict(rollouts=r.solver["rollouts"], wall_s=r.solver["wall_s"],
                              train_loss=r.history[-1]["loss"], heldout_cvar_rms=hm["goals"]["rms"]["cvar90"],
                              heldout_effort_ratio=hm["goals"]["effort_ratio"]["worst"],
                              rollouts_to_gradient_loss=reach)
        out["baselines"] = comp
    return out, res


def markdown(results):
    lines = ["# Robust tuning vs analytic pole placement (held-out CVaR0.9 of RMS error, rad)", "",
             "| case | best ω_n | design CVaR | tuned CVaR | margin | rel. | stable (tuned) | effort ratio (tuned, worst held-out) | rollouts | wall s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['case']} | {r['best_design']['wn']:g} | {r['design_heldout_cvar_rms']:.4g} | "
                     f"{r['tuned_heldout_cvar_rms']:.4g} | {r['margin_cvar_rms']:.4g} | "
                     f"{100 * r['relative_improvement']:.1f} % | {r['tuned_stable_fraction']:.3f} | "
                     f"{r['tuned_effort_ratio_worst_heldout']:.3f} | {r['gradient_rollouts']} | {r['gradient_wall_s']:.1f} |")
    for r in results:
        if "baselines" in r:
            lines += ["", f"## {r['case']}: same rollout budget", "",
                      "| method | rollouts | wall s | train loss | held-out CVaR | held-out effort ratio | rollouts to gradient's loss |",
                      "|---|---|---|---|---|---|---|"]
            for k, b in r["baselines"].items():
                reach = b.get("rollouts_to_gradient_loss", b.get("rollouts_to_target"))
                lines.append(f"| {k} | {b['rollouts']} | {b['wall_s']:.1f} | {b['train_loss']:.4g} | "
                             f"{b['heldout_cvar_rms']:.4g} | {b.get('heldout_effort_ratio', float('nan')):.3f} | "
                             f"{reach if reach is not None else 'not reached'} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--cases", default="rx60:ct,rx60:pdg,puma560:pid")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    a = ap.parse_args(argv)
    iters = a.iters or (8 if a.small else 40)
    os.makedirs(a.out, exist_ok=True)
    results = []
    tag = "tuning_robust_small" if a.small else "tuning_robust"
    for i, c in enumerate(a.cases.split(",")):
        robot, kind = c.split(":")
        out, res = run_case(robot, kind, small=a.small, iters=iters, baselines=(i == 0))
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
