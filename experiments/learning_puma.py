"""Learning through differentiable rollouts on the Puma 560: gain schedules and learned
residuals against computed torque, robust and adaptive IDC (issue 11).

Set-up.  True plants: the Puma 560 with a payload U(0, 5) kg (16 held-out plants, key 1;
8 training plants, key 0).  Every law's model is 20 % wrong (link masses and inertias x1.2,
no payload).  Tasks: random quintic moves (start and goal uniform in a box of
configurations, 0.8 s then held, horizon 1 s), 4 training tasks and 8 *unseen* test tasks
from independent keys (:func:`tuning.meta.train_test_tasks`).  Simulation: semi-implicit
Euler at 5 ms, control period 10 ms (zero-order hold), every actuator clipped at the same
L_i = 2 max_t |τ_i| of the true inverse dynamics with the 5 kg payload along the training
tasks (at least 1 N m).  (RK4 at 10 ms is outside its stability region for the Puma's
smoothed Coulomb friction, slope ~330 1/s on joint 1; Euler at 5 ms is inside.)

Rows (all at K_P = 25, K_D = 10, ζ = 1, ω_n = 5, unless tuned):
computed torque on the nominal (wrong) model; robust IDC with textbook ρ = 10, ε = 0.002 and
tuned (ρ, ε); adaptive IDC (q̈_d in the regressor) with textbook Γ = 0.05 and tuned Γ (per
inertial parameter, started from the best of Γ x {1, 10, 100, 1000} on the training set,
since the textbook value diverges on the Puma); a tuned constant-gain CT (K_P, K_D per
joint); a learned gain schedule (RBF on q₂, q₃ over the constant-gain CT, 3 x 3 centres,
K(q) = K_tuned ⊙ exp(f(q)), under the frozen-time stability constraint at sampled
configurations, :mod:`tuning.schedule_goals`); CT + a learned residual torque (MLP
30 -> 32 -> 6 of q, q̇, q_d, q̇_d, q̈_d over the constant-gain CT).  Training loss (tuning.tune,
Adam): CVaR_0.9 over training plants of the task-mean RMS error + 1e-6 CVaR_0.9 of the
effort ∫‖τ‖²dt.  Reported: held-out plants on the training tasks and on the unseen tasks,
mean and CVaR_0.9 over (plant, task) pairs of the RMS error (rad), mean effort (N² m² s)
and the diverged fraction.

Cost: about 15 min on 2 contended CPU cores (8 + 16 plants, 4 + 8 tasks, 100 control
periods, 40 Adam iterations per tuned row; compilation dominates).  ``--quick`` runs the
same pipeline on a planar 2-link arm (payload U(0, 1) kg, 20 periods, 2 + 2 plants,
2 + 2 tasks, 3 iterations) for the tests.  Writes ``summary.json``, ``summary.md``,
``learning.png`` and each tuned row's ``tuning.Result`` (``<row>_result.json``, reloaded
with ``tuning.load`` and checked) to ``--out``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

if os.path.dirname(os.path.abspath(__file__)) not in sys.path:  # loaded by file path (the tests)
    sys.path.append(os.path.dirname(os.path.abspath(__file__)))
from _common import save_fig, write_json, write_text  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import tuning  # noqa: E402
from robjax import control  # noqa: E402
from robjax import dynamics as dyn  # noqa: E402
from robjax import metrics  # noqa: E402
from robjax import uncertainty as unc  # noqa: E402
from robjax.control import ComputedTorque, PDGains  # noqa: E402
from robjax.control.adaptive import AdaptiveGains, adaptive_inverse_dynamics  # noqa: E402
from robjax.control.robust import RobustGains, robust_inverse_dynamics  # noqa: E402
from tuning import goals, meta, params, risk, schedule_goals  # noqa: E402

W_EFFORT = 1e-6
KP, KD = 25.0, 10.0  # ζ = 1, ω_n = 5 (the ch. 6 textbook values of robust / adaptive IDC)
GAMMA_SCAN = (1.0, 10.0, 100.0, 1000.0)


def _robot(name):
    from robjax.plants import planar, puma560

    if name == "puma560":
        return dict(plant=puma560(), payload=5.0, lo=[-0.6, -0.9, -0.3, -0.8, -0.8, -0.8],
                    hi=[0.6, 0.3, 0.9, 0.8, 0.8, 0.8], joints=(1, 2))
    return dict(plant=planar(2), payload=1.0, lo=[-1.0, -1.0], hi=[1.0, 1.0], joints=(0, 1))


SIZES = {
    "full": dict(robot="puma560", steps=100, n_train=8, n_heldout=16, tasks_train=4, tasks_test=8,
                 iters=40, rbf_per_dim=3, hidden=32, n_configs=4, lr=0.05, lr_net=0.05),
    # quick: as many training as held-out plants and tasks, so each law family compiles its
    # evaluation once
    "quick": dict(robot="planar2", steps=20, n_train=2, n_heldout=2, tasks_train=2, tasks_test=2,
                  iters=3, rbf_per_dim=2, hidden=8, n_configs=2, lr=0.05, lr_net=0.05),
}
DT, CONTROL_EVERY = 0.005, 2


def wrong_model(plant, factor=1.2):
    """The laws' model: link masses and inertias x ``factor`` (payload unknown: none)."""
    return dataclasses.replace(plant, mass=plant.mass * factor, inertia=plant.inertia * factor)


def torque_limit(plant, payload, tasks, duration):
    """L_i = 2 max_t |τ_i| of the true inverse dynamics with the heaviest payload (>= 1 N m)."""
    heavy = dataclasses.replace(plant, payload_mass=jnp.asarray(payload, float))
    ts = jnp.linspace(0.0, duration, 201)

    def peak(task):
        tau = jax.vmap(lambda t: dyn.inverse_dynamics(heavy, *task.reference(t)))(ts)
        return jnp.max(jnp.abs(tau), axis=0)

    return jnp.maximum(2.0 * jnp.max(jnp.stack([peak(t) for t in tasks]), axis=0), 1.0)


def _save_result(res, path):
    """Result.save (itself atomic) and reload with tuning.load; the gains must round-trip."""
    res.save(path)
    back = tuning.load(path)
    a, b = jax.tree.leaves(res.gains), jax.tree.leaves(back.gains)
    ok = (jax.tree.structure(res.gains) == jax.tree.structure(back.gains)
          and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b)))
    if not ok:
        raise RuntimeError(f"{path}: gains did not round-trip through tuning.Result")
    return back


def training_objective(m):
    """The tuning loss's soft objective from pair metrics: CVaR_0.9 over plants of the
    task-mean RMS error + W_EFFORT CVaR_0.9 of the task-mean effort."""
    rms = jnp.mean(jnp.asarray(m["rms"]["samples"]), axis=1)
    eff = jnp.mean(jnp.asarray(m["effort"]["samples"]), axis=1)
    return float(metrics.cvar(rms, 0.9) + W_EFFORT * metrics.cvar(eff, 0.9))


def run(size="full", out=None, seed=0):
    cfg = SIZES[size]
    rb = _robot(cfg["robot"])
    plant, n = rb["plant"], rb["plant"].dof
    model = wrong_model(plant)
    duration = cfg["steps"] * DT * CONTROL_EVERY
    train_tasks, test_tasks = meta.train_test_tasks(seed, cfg["tasks_train"], cfg["tasks_test"],
                                                    rb["lo"], rb["hi"], duration)
    L = torque_limit(plant, rb["payload"], train_tasks, duration)
    spec = unc.Spec(perturbations=(unc.set_uniform("payload_mass", 0.0, rb["payload"]),))
    objective = [goals.tracking("rms"), goals.effort(weight=W_EFFORT)]
    t_all = time.perf_counter()

    def problem(law, gains, free, constraints=(), name=""):
        return tuning.Problem(
            plant=plant, law=law, gains=gains, free=free, tasks=train_tasks, dt=DT, steps=cfg["steps"],
            sim=dict(torque_limit=L, integrator="euler", control_every=CONTROL_EVERY), uncertainty=spec,
            n_train=cfg["n_train"], n_heldout=cfg["n_heldout"], key_train=0, key_heldout=1,
            goals=objective, constraints=constraints, risk=risk.cvar(0.9), divergence_bound=5.0, name=name)

    fx = params.fixed()
    g_ct = PDGains(jnp.full(n, KP), jnp.full(n, KD))
    rows, results, timings = {}, {}, {}

    def evaluate(name, prob, gains, t0):
        tr = meta.pair_metrics(prob, gains, train_tasks, "train")
        ho_train = meta.pair_metrics(prob, gains, train_tasks, "heldout")
        ho_test = meta.pair_metrics(prob, gains, test_tasks, "heldout")
        rows[name] = dict(train_objective=training_objective(tr), wall_s=time.perf_counter() - t0)
        for side, m in (("heldout_train_tasks", ho_train), ("heldout_unseen_tasks", ho_test)):
            rows[name][side] = dict(rms_mean=m["rms"]["mean"], rms_cvar90=m["rms"]["cvar90"],
                                    effort_mean=m["effort"]["mean"], effort_cvar90=m["effort"]["cvar90"],
                                    diverged=m["diverged_fraction"])
        print(json.dumps({"row": name, "train_objective": rows[name]["train_objective"],
                          "unseen": rows[name]["heldout_unseen_tasks"]}), flush=True)

    def tuned(name, prob, lr, iters=None):
        t0 = time.perf_counter()
        res = tuning.tune(prob, iters=cfg["iters"] if iters is None else iters, lr=lr)
        if out is not None:
            _save_result(res, os.path.join(out, f"{name}_result.json"))
        results[name] = res
        timings[name] = dict(tune_wall_s=res.solver["wall_s"], compile_s=res.solver["compile_s"],
                             total_s=time.perf_counter() - t0)
        return res

    # 1, 6: computed torque on the nominal model, then its gains tuned (one law family)
    t0 = time.perf_counter()
    p_ct = problem(ComputedTorque(model), g_ct, PDGains(params.positive(), params.positive()), name="ct")
    evaluate("CT, nominal model", p_ct, g_ct, t0)
    t0 = time.perf_counter()
    res_ct = tuned("ct_tuned", p_ct, cfg["lr"] * 2)
    g_const = res_ct.gains
    evaluate("CT, tuned constant K_P, K_D", p_ct, g_const, t0)

    # 2, 3: robust IDC, textbook and tuned (ρ, ε)
    t0 = time.perf_counter()
    g_rob = RobustGains(jnp.full(n, KP), jnp.full(n, KD), jnp.asarray(10.0), jnp.asarray(0.002), jnp.asarray(1.0))
    p_rob = problem(robust_inverse_dynamics(model), g_rob,
                    RobustGains(fx, fx, params.positive("shared"), params.positive("shared"), fx), name="robust")
    evaluate("robust IDC, textbook ρ, ε", p_rob, g_rob, t0)
    t0 = time.perf_counter()
    res_rob = tuned("robust_tuned", p_rob, cfg["lr"] * 2)
    evaluate("robust IDC, tuned ρ, ε", p_rob, res_rob.gains, t0)

    # 4, 5: adaptive IDC, textbook Γ and tuned Γ (from the best scanned multiple on training)
    t0 = time.perf_counter()
    n_par = dyn.inertial_parameters(model).shape[0]
    law_ad = adaptive_inverse_dynamics(model, DT * CONTROL_EVERY, use_desired_acceleration=True)
    mk_ad = lambda s: AdaptiveGains(jnp.full(n, KP), jnp.full(n, KD), jnp.full(n_par, 0.05 * s),  # noqa: E731
                                    jnp.asarray(1.0))
    free_ad = AdaptiveGains(fx, fx, params.positive(), fx)
    p_ad0 = problem(law_ad, mk_ad(1.0), free_ad, name="adaptive")
    evaluate("adaptive IDC, textbook Γ", p_ad0, mk_ad(1.0), t0)
    t0 = time.perf_counter()
    scan = {s: training_objective(meta.pair_metrics(p_ad0, mk_ad(s), train_tasks, "train")) for s in GAMMA_SCAN}
    s_best = min(scan, key=scan.get)
    p_ad = problem(law_ad, mk_ad(s_best), free_ad, name="adaptive_tuned")
    res_ad = tuned("adaptive_tuned", p_ad, cfg["lr"] * 2)
    evaluate("adaptive IDC, tuned Γ", p_ad0, res_ad.gains, t0)

    # 7: learned gain schedule (RBF on the configuration) over the tuned constant-gain CT,
    # under the frozen-time stability constraint at sampled configurations
    t0 = time.perf_counter()
    j = rb["joints"]
    lo, hi = jnp.asarray(rb["lo"]), jnp.asarray(rb["hi"])
    centers = control.grid_centers(lo[jnp.asarray(j)], hi[jnp.asarray(j)], cfg["rbf_per_dim"])
    width = float(jnp.min(hi[jnp.asarray(j)] - lo[jnp.asarray(j)])) / max(cfg["rbf_per_dim"] - 1, 1)
    law_s = control.Scheduled(ComputedTorque(model), variable="q", joints=j, max_log_ratio=2.0)
    g_s = control.ScheduleGains(g_const, control.rbf_schedule(centers, width, 2 * n))
    qs = schedule_goals.sample_configurations(jax.random.key(seed + 7), cfg["n_configs"], lo, hi)
    cons = [goals.Constraint(schedule_goals.frozen_stability(qs, 0.0), 0.0, risk.worst)]
    p_s = problem(law_s, g_s, meta.learnable_free(g_s), cons, name="schedule")
    res_s = tuned("schedule", p_s, cfg["lr"])
    evaluate("CT, learned gain schedule K(q)", p_s, res_s.gains, t0)
    frozen = schedule_goals.frozen_poles(plant, law_s, res_s.gains, qs, dt=DT * CONTROL_EVERY)
    frozen_margin = float(-jnp.max(jnp.real(frozen)))

    # 8: CT + learned residual torque
    t0 = time.perf_counter()
    scale_x = jnp.concatenate([jnp.ones(n), 2.0 * jnp.ones(n), jnp.ones(n), 2.0 * jnp.ones(n), 10.0 * jnp.ones(n)])
    law_r = control.computed_torque_with_residual(model, input_scale=scale_x, output_scale=0.1 * L)
    g_r = (g_const, control.residual_network(jax.random.key(seed + 3), n, (cfg["hidden"],)))
    p_r = problem(law_r, g_r, meta.learnable_free(g_r), name="residual")
    res_r = tuned("residual", p_r, cfg["lr_net"])
    evaluate("CT + learned residual", p_r, res_r.gains, t0)

    summary = dict(
        size=size, robot=cfg["robot"], config=cfg, dt=DT, control_every=CONTROL_EVERY, duration=duration,
        torque_limit=np.asarray(L).tolist(), payload_max=rb["payload"], model_error="links x1.2",
        w_effort=W_EFFORT, gamma_scan={str(k): v for k, v in scan.items()}, gamma_start=s_best,
        frozen_margin_schedule=frozen_margin, rows=rows, timings=timings,
        loss_histories={k: [h["loss"] for h in r.history] for k, r in results.items()},
        messages={k: r.messages for k, r in results.items()},
        tuned_gains={"ct_kp": np.asarray(g_const.kp).tolist(), "ct_kd": np.asarray(g_const.kd).tolist(),
                     "robust_rho": float(res_rob.gains.rho), "robust_epsilon": float(res_rob.gains.epsilon),
                     "adaptive_gamma_range": [float(jnp.min(res_ad.gains.gamma)), float(jnp.max(res_ad.gains.gamma))]},
        wall_s=time.perf_counter() - t_all)
    if out is not None:
        write(summary, out)
    return summary


def markdown(s) -> str:
    c = s["config"]
    lines = [
        f"# Learning through differentiable rollouts: {s['robot']} ({s['size']})", "",
        f"Payload U(0, {s['payload_max']:g}) kg on the true plant; every law's model has its link masses and "
        f"inertias x1.2 and no payload. {c['n_train']} training / {c['n_heldout']} held-out plants (keys 0 / 1); "
        f"{c['tasks_train']} training and {c['tasks_test']} unseen random quintic tasks; {c['steps']} control periods of "
        f"{s['dt'] * s['control_every'] * 1e3:g} ms (Euler at {s['dt'] * 1e3:g} ms); torque limits L = "
        f"{[round(x, 2) for x in s['torque_limit']]} N m for every row; Adam, {c['iters']} iterations per tuned row. "
        f"RMS error in rad, effort ∫‖τ‖²dt in N² m² s; mean and CVaR0.9 over (plant, task) pairs of the held-out plants.",
        "",
        "| law | train objective | held-out, train tasks: RMS mean | CVaR0.9 | effort mean | "
        "held-out, unseen tasks: RMS mean | CVaR0.9 | effort mean | diverged |",
        "|---|---|---|---|---|---|---|---|---|"]
    for name, r in s["rows"].items():
        a, b = r["heldout_train_tasks"], r["heldout_unseen_tasks"]
        lines.append(f"| {name} | {r['train_objective']:.4g} | {a['rms_mean']:.4g} | {a['rms_cvar90']:.4g} | "
                     f"{a['effort_mean']:.4g} | {b['rms_mean']:.4g} | {b['rms_cvar90']:.4g} | {b['effort_mean']:.4g} | "
                     f"{max(a['diverged'], b['diverged']):.2f} |")
    lines += ["", "Adaptive Γ scan (training objective by multiple of 0.05): "
              + ", ".join(f"x{k}: {v:.4g}" for k, v in s["gamma_scan"].items())
              + f"; tuning started at x{s['gamma_start']:g}.",
              f"Learned schedule: smallest frozen-time decay rate at the sampled configurations "
              f"(nominal plant) {s['frozen_margin_schedule']:.4g} 1/s (> 0: every frozen loop stable).",
              f"Tuned: K_P = {[round(x, 2) for x in s['tuned_gains']['ct_kp']]}, "
              f"K_D = {[round(x, 2) for x in s['tuned_gains']['ct_kd']]}, ρ = {s['tuned_gains']['robust_rho']:.4g}, "
              f"ε = {s['tuned_gains']['robust_epsilon']:.4g}, Γ in {[round(x, 4) for x in s['tuned_gains']['adaptive_gamma_range']]}.",
              "", "Wall time per tuned row (s; compile apart): "
              + ", ".join(f"{k} {v['tune_wall_s']:.0f} ({v['compile_s']:.0f})" for k, v in s["timings"].items())
              + f"; whole run {s['wall_s']:.0f} s on a shared 2-core CPU."]
    return "\n".join(lines) + "\n"


def figure(s):
    names = list(s["rows"])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 4.8))
    x = np.arange(len(names))
    for k, (key, label) in enumerate((("rms_mean", "mean"), ("rms_cvar90", "CVaR$_{0.9}$"))):
        a1.bar(x + (k - 0.5) * 0.38, [s["rows"][nm]["heldout_unseen_tasks"][key] for nm in names], 0.38, label=label)
    a1.set_xticks(x, names, rotation=35, ha="right", fontsize=8)
    a1.set_ylabel("RMS tracking error (rad)")
    a1.set_yscale("log")
    a1.set_title("Held-out plants, unseen tasks")
    a1.legend()
    for k, h in s["loss_histories"].items():
        a2.plot(np.arange(len(h)), h, label=k)
    a2.set_xlabel("Adam iteration")
    a2.set_ylabel("training loss (rad, + effort term)")
    a2.set_yscale("log")
    a2.set_title("Training through rollouts")
    a2.legend(fontsize=8)
    fig.suptitle(f"{s['robot']}: payload U(0, {s['payload_max']:g}) kg, 20 % wrong link model")
    return fig


def write(summary, out):
    os.makedirs(out, exist_ok=True)
    write_text(os.path.join(out, "summary.md"), markdown(summary))
    write_json(os.path.join(out, "summary.json"), summary)
    save_fig(figure(summary), os.path.join(out, "learning.png"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny planar-arm version (tests)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "learning_puma"))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    return run("quick" if a.quick else "full", a.out, a.seed)


if __name__ == "__main__":
    main()
