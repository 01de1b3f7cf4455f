"""Monte Carlo robustness of five Puma 560 laws: analytic design against tuned gains.

Plant and task.  True plants: the Puma 560 (Corke's data) with payload U(0, 5) kg, each link
mass (and its inertia tensor) x U(0.8, 1.2), each joint's friction (viscous and Coulomb, one
factor per joint) x log-U(0.5, 2), and Gaussian measurement noise on q and q' with per-sample
levels σ_q ~ U(0, 2e-4) rad, σ_q' ~ U(0, 2e-3) rad/s (``robjax.uncertainty.Spec`` with a
``NoiseRange``; each sample's noise sequence has its own key, folded in from its index, so the
chunking does not change the draws).  Every model-based law carries the *nominal* Puma (no
payload, nominal masses and friction): the uncertainty is its model error.  Task: a quintic
move from q0 = (0, −0.3, 0, 0, 0, 0) by (0.8 … 0.4) rad (joint 1 … 6) in 0.8 s, horizon
1 s at dt = 4 ms (250 control periods, semi-implicit Euler, zero-order hold: 4 ms rather than
2 ms so that 10 000 samples x 10 gains sets fit the time budget); a sample has
diverged when its peak |e| exceeds 2 rad, a state leaves the simulator's bound or a value is
non-finite.

Laws and analytic designs (ζ = 1, ω_n = 5 rad/s, :func:`tuning.defaults.initial_gains`):
PID (triple pole at −ω_n on the nominal diagonal inertia at q0), PD + gravity (K_P = M_ii ω_n²,
K_D = 2ω_n M_ii), computed torque (K_P = ω_n² I, K_D = 2ω_n I), robust IDC (Taghirad ch. 6
textbook K_P = 25, K_D = 10, ρ = 10, ε_b = 0.002, Q = 1) and adaptive IDC (K_P = 25, K_D = 10,
Q = 1, q''_d in the update, the seed's practical option under velocity noise).  The textbook
Γ = 0.05 (per inertial parameter) was made for the single joint; on the Puma it diverges (the
script measures and reports it: ``adaptive_textbook_gamma``), so the design uses the smallest
Γ = 0.05·10^k (k = 0, 1, …) at which every training sample and every plant of a design batch
is stable: one chunk of plants drawn like the Monte Carlo's (noise levels included) from its
own key (2, neither a training nor the Monte Carlo key).  The training plants alone are too
few: Γ = 5 keeps all 16 stable, but 5.3 % of the 10 000 Monte Carlo plants diverge with it
and every tuning step from it diverges a training plant.

Tuned gains: :func:`tuning.tune` (Adam on the log of each gain) on ``--train`` Monte Carlo
plants (key 0; the same horizon; mid-range noise levels, each plant its own realisation,
fixed over the iterations: :func:`tuning.objective.sample_key`),
loss CVaR_0.9 of the RMS error + 0.1 · CVaR_0.9 of the effort ∫‖τ‖²dt relative to the
analytic design's (so that raising every gain is not free).  Tuned: K_P, K_D per joint (and K_I
for PID; ρ, ε_b for robust IDC; one shared Γ for adaptive IDC).  Each tuned Result is saved
to ``OUT/tuned/<law>.json`` and reused by a rerun (same settings).

Monte Carlo.  ``--samples`` plants (key 12345, never a training key; the same plants and noise
for every law and gains set: common random numbers), cut into chunks of ``--chunk``.  The chunk
files follow :mod:`tuning.montecarlo` (``chunks/chunk_NNNNN.npz``: per gains set
``<law>.<analytic|tuned>.values`` = [RMS error (rad), effort (N² m² s)], ``.peak``,
``.diverged``, written atomically, then ``manifest.json`` records it); a rerun with the same
settings skips every chunk already on disk (``--force`` starts over) and the manifest counts
the chunk evaluations (``computations``, and per run ``runs[-1].computed`` / ``reused``).  The
summary is :func:`tuning.montecarlo.summarise` (a diverged sample counts as penalty 1e3 in
mean / CVaR / max; ``stable_fraction`` counts them).

Writes to ``experiments/out/puma_montecarlo/`` (or ``--out DIR``): ``histograms.png`` (RMS
error and effort per law, analytic vs tuned), ``summary.md`` (the CVaR table, also printed),
``summary.json``, ``manifest.json``, ``chunks/``, ``tuned/``.  Sizes: the full run (10 000
samples in 20 chunks of 500, 16 training plants, 30 Adam iterations, all five laws) is meant for
about 25 min on 2 contended CPU cores, most of it compilation (see summary.md for the measured
time); ``--quick``: computed torque only (``--laws`` adds others), 256 samples in 4 chunks,
8 training plants, a 0.3 s move over 0.4 s at dt = 4 ms, 8 iterations (about 1 min of CPU).

Usage: python experiments/puma_montecarlo.py [--samples N] [--chunk N] [--laws a,b] [--quick] [--out DIR]
       [--force]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import time

from _common import write_text, write_json, save_fig  # puts the repo root on sys.path

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import tuning  # noqa: E402
from robjax import metrics, plants  # noqa: E402
from robjax import uncertainty as unc  # noqa: E402
from robjax.control import PID, ComputedTorque, PDGains, PDGravity, PIDGains  # noqa: E402
from robjax.control.adaptive import AdaptiveGains, adaptive_inverse_dynamics  # noqa: E402
from robjax.control.robust import RobustGains, robust_inverse_dynamics  # noqa: E402
from robjax.sharding import pad_samples  # noqa: E402
from robjax.simulate import noise as make_noise  # noqa: E402
from robjax.simulate import simulate  # noqa: E402
from robjax.trajectory import quintic  # noqa: E402
from tuning import goals, params, risk  # noqa: E402
from tuning import montecarlo as mc  # noqa: E402
from tuning.defaults import initial_gains  # noqa: E402
from tuning.objective import sample_key  # noqa: E402
from tuning.result import encode  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "puma_montecarlo")
LAWS = ("pid", "pd_gravity", "computed_torque", "robust_idc", "adaptive_idc")
TITLES = {"pid": "PID", "pd_gravity": "PD + gravity", "computed_torque": "computed torque",
          "robust_idc": "robust IDC", "adaptive_idc": "adaptive IDC"}
GOALS = ("rms", "effort")
UNITS = {"rms": "RMS tracking error (rad)", "effort": "effort ∫‖τ‖²dt (N² m² s)"}
PAYLOAD = (0.0, 5.0)
MASS = (0.8, 1.2)
FRICTION = (0.5, 2.0)
Q_STD, QD_STD = (0.0, 2e-4), (0.0, 2e-3)
DIVERGENCE = 2.0  # rad
EFFORT_WEIGHT = 0.1  # on CVaR_0.9 of effort / the design's
MC_KEY = 12345
TRAIN_KEY, HELDOUT_KEY = 0, 1
DESIGN_KEY = 2  # adaptive IDC's Γ check (module docstring)
FULL = dict(samples=10_000, chunk=500, train=16, iters=30, lr=0.05, dt=0.004, duration=1.0, move=0.8, laws=LAWS)
QUICK = dict(samples=256, chunk=64, train=8, iters=8, lr=0.1, dt=0.004, duration=0.4, move=0.3,
             laws=("computed_torque",))


# ----------------------------------------------------------------------------- set-up


def spec() -> unc.Spec:
    return unc.Spec(perturbations=(
        unc.set_uniform("payload_mass", *PAYLOAD),
        unc.scale("mass", *MASS, also=("inertia",)),
        unc.scale("viscous", *FRICTION, distribution="log_uniform", also=("coulomb",)),
    ), noise=unc.NoiseRange(q_std=Q_STD, qd_std=QD_STD))


def task(cfg):
    n = 6
    q0 = jnp.zeros(n).at[1].set(-0.3)
    qf = q0 + jnp.linspace(0.8, 0.4, n)
    return quintic(q0, qf, cfg["move"]), (q0, jnp.zeros(n))


def steps_of(cfg) -> int:
    return int(round(cfg["duration"] / cfg["dt"]))


def make_law(name, model, dt):
    return {"pid": lambda: PID(), "pd_gravity": lambda: PDGravity(model),
            "computed_torque": lambda: ComputedTorque(model),
            "robust_idc": lambda: robust_inverse_dynamics(model),
            "adaptive_idc": lambda: adaptive_inverse_dynamics(model, dt, use_desired_acceleration=True)}[name]()


def free_mask(name):
    pos, fx = params.positive(), params.fixed()
    if name == "pid":
        return PIDGains(pos, pos, pos, fx)
    if name in ("pd_gravity", "computed_torque"):
        return PDGains(pos, pos)
    if name == "robust_idc":
        return RobustGains(kp=pos, kd=pos, rho=params.positive("shared"), epsilon=params.positive("shared"), Q=fx)
    return AdaptiveGains(kp=pos, kd=pos, gamma=params.positive("shared"), Q=fx)


def sample_metrics(law, gains, plant, nz, key, cfg):
    """(values [RMS error, effort], peak |e|, diverged) of one sample."""
    ref, x0 = task(cfg)
    tr = simulate(plant, law, gains, ref, x0, dt=cfg["dt"], steps=steps_of(cfg), integrator="euler",
                  noise=nz, key=key)
    e = tr.q_ref - tr.q
    vals = jnp.stack([metrics.rms_error(tr.t, e), metrics.control_effort(tr.t, tr.tau)])
    peak = jnp.max(jnp.abs(e))
    bad = tr.diverged | ~jnp.all(jnp.isfinite(vals)) | ~jnp.isfinite(peak) | (peak > DIVERGENCE)
    return vals, peak, bad


def batch_fn(law, cfg):
    """jitted (gains, plants, noises, keys) -> per-sample (values, peak, diverged)."""
    return jax.jit(jax.vmap(lambda g, p, nz, k: sample_metrics(law, g, p, nz, k, cfg), in_axes=(None, 0, 0, 0)))


def training_problem(name, law, gains, cfg, effort_ref):
    ref, x0 = task(cfg)
    mid = make_noise(q_std=0.5 * Q_STD[1], qd_std=0.5 * QD_STD[1])
    scaled_effort = goals.custom("effort_rel", lambda tr, g: metrics.control_effort(tr.t, tr.tau) / effort_ref,
                                 weight=EFFORT_WEIGHT)
    return tuning.Problem(
        plant=plants.puma560(), law=law, gains=gains, free=free_mask(name), tasks=tuning.Task(ref, x0),
        dt=cfg["dt"], steps=steps_of(cfg), sim=dict(integrator="euler", noise=mid, key=jax.random.key(7)),
        uncertainty=unc.Spec(perturbations=spec().perturbations), n_train=cfg["train"], n_heldout=8,
        key_train=TRAIN_KEY, key_heldout=HELDOUT_KEY, goals=[goals.tracking("rms"), scaled_effort],
        risk=risk.cvar(0.9), divergence_bound=DIVERGENCE, name=f"puma560_{name}")


def _training_batch(cfg):
    """The training plants and their noise keys as :func:`tuning.tune` rolls them out (the
    training problem's key folded per plant and task), padded to the chunk size: one compiled shape."""
    arm = plants.puma560()
    n = cfg["train"]
    p = unc.sample(arm, unc.Spec(perturbations=spec().perturbations), jax.random.key(TRAIN_KEY), n)
    mid = make_noise(q_std=0.5 * Q_STD[1], qd_std=0.5 * QD_STD[1])
    nz = jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + jnp.shape(a)), mid)
    train_task, key = tuning.Task(*task(cfg)), jax.random.key(7)
    keys = jax.vmap(lambda pl: sample_key(key, pl, train_task))(p)
    batch = (p, nz, keys)
    return pad_samples(batch, max(cfg["chunk"], n))[0], n


def monte_carlo_draw(key, n):
    """(plants, noise levels, noise keys) of ``n`` plants drawn like the Monte Carlo's from
    ``key`` (each sample's noise key folded in from its index)."""
    s = spec()
    noise_keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.fold_in(key, 0xA015E), i))(jnp.arange(n))
    return unc.sample(plants.puma560(), s, key, n), unc.sample_noise(s, key, n), noise_keys


def analytic_gains(name, law, fn, cfg, train, n_train, log):
    """The law's analytic design (module docstring); adaptive IDC: the smallest Γ stable on
    the training plants and on a design batch."""
    arm = plants.puma560()
    ref, x0 = task(cfg)
    g = initial_gains(arm, law, x0[0])
    if name != "adaptive_idc":
        return g, {}
    design = monte_carlo_draw(jax.random.key(DESIGN_KEY), cfg["chunk"])
    tried, tried_design = {}, {}
    for k in range(7):
        gam = 0.05 * 10.0**k
        gk = g._replace(gamma=jnp.asarray(gam))
        bad = np.asarray(fn(gk, *train)[2])[:n_train]
        bad_design = np.asarray(fn(gk, *design)[2])
        tried[f"{gam:g}"] = float(1.0 - np.mean(bad))
        tried_design[f"{gam:g}"] = float(1.0 - np.mean(bad_design))
        log(f"  adaptive IDC: Γ = {gam:g} -> stable fraction on the training plants {tried[f'{gam:g}']:.3f}, "
            f"on the {bad_design.size} design plants {tried_design[f'{gam:g}']:.4f}")
        if not np.any(bad) and not np.any(bad_design):
            return gk, dict(adaptive_textbook_gamma=0.05, adaptive_gamma_tried=tried,
                            adaptive_gamma_tried_design=tried_design, adaptive_design_gamma=gam)
    raise RuntimeError("adaptive IDC: no Γ up to 5e4 stabilises every training and design sample")


def tuned_gains(name, law, g0, fn, cfg, train, n_train, folder, log):
    """Tune (or reuse the saved Result of the same settings)."""
    path = os.path.join(folder, f"{name}.json")
    ident = _hash(dict(cfg={k: cfg[k] for k in ("train", "iters", "lr", "dt", "duration", "move")},
                       gains=encode(g0), noise_keys="per sample"))
    if os.path.exists(path):
        try:
            res = tuning.load(path)
            if res.extra.get("identity") == ident:
                log(f"  {name}: tuned gains reused from {path}")
                return res, True
        except Exception:  # noqa: BLE001 - a torn or foreign file: tune again
            pass
    vals = np.asarray(fn(g0, *train)[0])[:n_train]
    effort_ref = float(mc.cvar(vals[:, 1], 0.9))
    prob = training_problem(name, law, g0, cfg, effort_ref)
    res = tuning.tune(prob, iters=cfg["iters"], lr=cfg["lr"])
    res = res.replace(extra=dict(identity=ident, effort_ref=effort_ref))
    res.save(path)
    h = res.history
    log(f"  {name}: tuned in {res.solver['wall_s']:.1f} s (+{res.solver['compile_s']:.1f} s compile), "
        f"training loss {h[0]['loss']:.4g} -> {min(x['loss'] for x in h if x['accepted']):.4g}"
        + (f"; {len(res.messages)} message(s): {res.messages[-1]}" if res.messages else ""))
    return res, False


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


# ----------------------------------------------------------------------------- Monte Carlo


def run(cfg, out, *, force=False, log=print) -> dict:
    t_start = time.perf_counter()
    os.makedirs(out, exist_ok=True)
    chunk_dir, tuned_dir = os.path.join(out, "chunks"), os.path.join(out, "tuned")
    manifest_path = os.path.join(out, "manifest.json")
    if force:
        import shutil
        for d in (chunk_dir, tuned_dir):
            if os.path.isdir(d):
                shutil.rmtree(d)
        if os.path.exists(manifest_path):
            os.unlink(manifest_path)
    os.makedirs(chunk_dir, exist_ok=True)
    os.makedirs(tuned_dir, exist_ok=True)

    model = plants.puma560()  # the laws' nominal model
    train, n_train = _training_batch(cfg)
    laws_run = tuple(cfg["laws"])
    laws, fns, gains, notes, tune_info = {}, {}, {}, {}, {}
    t_tune = time.perf_counter()
    for name in laws_run:
        law = make_law(name, model, cfg["dt"])
        fn = batch_fn(law, cfg)
        g0, note = analytic_gains(name, law, fn, cfg, train, n_train, log)
        res, reused = tuned_gains(name, law, g0, fn, cfg, train, n_train, tuned_dir, log)
        laws[name], fns[name] = law, fn
        notes.update(note)
        gains[name] = {"analytic": g0, "tuned": res.gains}
        tune_info[name] = dict(reused=reused, wall_s=res.solver["wall_s"], compile_s=res.solver["compile_s"],
                               iterations=res.solver["iterations_run"], rollouts=res.solver["rollouts"],
                               loss_initial=res.history[0]["loss"],
                               loss_best=min(h["loss"] for h in res.history if h["accepted"]),
                               messages=res.messages,
                               gains_analytic={f: np.round(np.asarray(v), 5).tolist() for f, v in g0._asdict().items()},
                               gains_tuned={f: np.round(np.asarray(v), 5).tolist()
                                            for f, v in res.gains._asdict().items()})
    t_tune = time.perf_counter() - t_tune

    labels = [f"{name}.{side}" for name in laws_run for side in ("analytic", "tuned")]
    n, size = cfg["samples"], cfg["chunk"]
    n_chunks = math.ceil(n / size)
    ident = dict(samples=n, chunk=size, key=MC_KEY, spec=repr(spec()),
                 settings={k: cfg[k] for k in ("dt", "duration", "move")}, laws=list(laws_run),
                 gains=_hash({lab: encode(gains[lab.split(".")[0]][lab.split(".")[1]]) for lab in labels}))
    manifest = None
    if os.path.exists(manifest_path):
        with open(manifest_path) as f:
            manifest = json.load(f)
        if manifest.get("identity") != ident:
            raise SystemExit(f"{manifest_path}: a study with other settings or gains is there "
                             "(use --force to start over, or another --out)")
    if manifest is None:
        manifest = dict(identity=ident, n_chunks=n_chunks, labels=labels, goals=list(GOALS), completed=[],
                        computations=0, wall_s={}, runs=[])
    this_run = dict(computed=[], reused=[])
    manifest["runs"].append(this_run)
    write_json(manifest_path, manifest)

    batch, noises, noise_keys = monte_carlo_draw(jax.random.key(MC_KEY), n)
    t_mc = time.perf_counter()
    for i in range(n_chunks):
        path = os.path.join(chunk_dir, f"chunk_{i:05d}.npz")
        if os.path.exists(path) and mc._chunk_ok(path, labels):
            this_run["reused"].append(i)
            if i not in manifest["completed"]:
                manifest["completed"] = sorted(set(manifest["completed"]) | {i})
            continue
        t0 = time.perf_counter()
        lo, hi = i * size, min(n, (i + 1) * size)
        part = jax.tree.map(lambda a: a[lo:hi], (batch, noises, noise_keys))
        part, _ = pad_samples(part, size)  # one compiled shape for every chunk
        arrays = {"index": np.arange(lo, hi)}
        for name in laws_run:
            for side in ("analytic", "tuned"):
                vals, peak, bad = fns[name](gains[name][side], *part)
                lab = f"{name}.{side}"
                arrays[f"{lab}.values"] = np.asarray(vals)[: hi - lo]
                arrays[f"{lab}.peak"] = np.asarray(peak)[: hi - lo]
                arrays[f"{lab}.diverged"] = np.asarray(bad)[: hi - lo]
        mc._save_npz(path, arrays)
        manifest["completed"] = sorted(set(manifest["completed"]) | {i})
        manifest["computations"] += 1
        manifest["wall_s"][str(i)] = time.perf_counter() - t0
        this_run["computed"].append(i)
        write_json(manifest_path, manifest)
        log(f"  chunk {i + 1}/{n_chunks}: samples {lo}..{hi - 1} in {manifest['wall_s'][str(i)]:.1f} s")
    t_mc = time.perf_counter() - t_mc
    write_json(manifest_path, manifest)

    summary = mc.summarise(chunk_dir, n_chunks, labels, list(GOALS), [1e3, 1e3])
    arrays = mc.summary_arrays(chunk_dir, n_chunks, labels)
    summary.update(
        settings=dict(cfg, laws=list(laws_run), steps=steps_of(cfg), integrator="euler", divergence_peak_error_rad=DIVERGENCE,
                      payload_kg=PAYLOAD, link_mass_factor=MASS, friction_factor_log_uniform=FRICTION,
                      q_noise_std_rad=Q_STD, qd_noise_std_rad_s=QD_STD, mc_key=MC_KEY, train_key=TRAIN_KEY,
                      effort_weight=EFFORT_WEIGHT),
        tuning=tune_info, notes=notes,
        chunks=dict(n=n_chunks, computed_this_run=this_run["computed"], reused_this_run=this_run["reused"],
                    computations_total=manifest["computations"]),
        wall_s=dict(total=time.perf_counter() - t_start, tuning_and_designs=t_tune, monte_carlo=t_mc,
                    per_chunk_mean=float(np.mean(list(manifest["wall_s"].values()))) if manifest["wall_s"] else None))
    write_json(os.path.join(out, "summary.json"), summary)
    md = markdown(summary)
    write_text(os.path.join(out, "summary.md"), md)
    histograms(arrays, summary, os.path.join(out, "histograms.png"))
    print(md)
    return summary


# ----------------------------------------------------------------------------- reports


def markdown(s) -> str:
    st = s["settings"]
    L = [f"# Puma 560 Monte Carlo: analytic design vs tuned gains ({st['samples']} samples)", "",
         f"True plants: payload U{tuple(st['payload_kg'])} kg, link masses and inertias x U{tuple(st['link_mass_factor'])}, "
         f"friction (viscous and Coulomb) x log-U{tuple(st['friction_factor_log_uniform'])}, measurement noise "
         f"σ_q ~ U{tuple(st['q_noise_std_rad'])} rad, σ_q' ~ U{tuple(st['qd_noise_std_rad_s'])} rad/s; laws on the "
         f"nominal model; quintic move in {st['move']} s, horizon {st['duration']} s at dt = {st['dt'] * 1e3:g} ms "
         f"(Euler); diverged: peak |e| > {st['divergence_peak_error_rad']} rad (counted as 1e3 in mean / CVaR / max). "
         f"Tuned: Adam, {st['iters']} iterations, {st['train']} training plants, loss CVaR_0.9(RMS) + "
         f"{st['effort_weight']} CVaR_0.9(effort / design's). CVaR_0.9 = mean of the worst 10 %.", "",
         "| law | gains | RMS error mean (rad) | RMS CVaR_0.9 | RMS max | effort mean (N² m² s) | effort CVaR_0.9 | "
         "effort max | stable fraction |",
         "|---|---|---|---|---|---|---|---|---|"]
    for lab, d in s["labels"].items():
        name, side = lab.split(".")
        r, e = d["goals"]["rms"], d["goals"]["effort"]
        L.append(f"| {TITLES[name]} | {side} | {r['mean']:.4g} | {r['cvar90']:.4g} | {r['worst']:.4g} | "
                 f"{e['mean']:.4g} | {e['cvar90']:.4g} | {e['worst']:.4g} | {d['stable_fraction']:.4f} |")
    L += ["", "| law | tuned / analytic RMS CVaR_0.9 | tuned / analytic effort CVaR_0.9 | training loss "
          "(design → tuned) | tuning wall s (compile s) |", "|---|---|---|---|---|"]
    for name in s["settings"]["laws"]:
        a, t = s["labels"][f"{name}.analytic"]["goals"], s["labels"][f"{name}.tuned"]["goals"]
        ti = s["tuning"][name]
        L.append(f"| {TITLES[name]} | {t['rms']['cvar90'] / a['rms']['cvar90']:.3f} | "
                 f"{t['effort']['cvar90'] / a['effort']['cvar90']:.3f} | {ti['loss_initial']:.4g} → {ti['loss_best']:.4g} | "
                 f"{ti['wall_s']:.0f} ({ti['compile_s']:.0f})" + (" reused" if ti["reused"] else "") + " |")
    n = s.get("notes", {})
    if n:
        L += ["", f"Adaptive IDC: the textbook Γ = {n['adaptive_textbook_gamma']:g} is unstable on the Puma "
              f"(training stable fraction per Γ: {n['adaptive_gamma_tried']}; on the design batch: "
              f"{n.get('adaptive_gamma_tried_design', 'not measured')}); the design uses Γ = "
              f"{n['adaptive_design_gamma']:g}."]
    c, w = s["chunks"], s["wall_s"]
    L += ["", f"Chunks: {c['n']} ({len(c['computed_this_run'])} computed this run, {len(c['reused_this_run'])} "
          f"reused from disk; {c['computations_total']} chunk evaluations in all). Wall time this run: "
          f"{w['total']:.0f} s (designs + tuning {w['tuning_and_designs']:.0f} s, Monte Carlo {w['monte_carlo']:.0f} s)."]
    return "\n".join(L) + "\n"


def histograms(arrays, s, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker

    laws = s["settings"]["laws"]
    fig, axes = plt.subplots(2, len(laws), figsize=(3.4 * len(laws) + 1.0, 6.0), squeeze=False)
    for j, name in enumerate(laws):
        for k, goal in enumerate(GOALS):
            ax = axes[k, j]
            data = {side: arrays[f"{name}.{side}"] for side in ("analytic", "tuned")}
            ok = {side: ~d["diverged"].astype(bool) for side, d in data.items()}
            v = {side: d["values"][ok[side], k] for side, d in data.items()}
            allv = np.concatenate([x for x in v.values() if x.size])
            if allv.size == 0:
                continue
            lo, hi = float(np.min(allv)), float(np.max(allv))
            logx = lo > 0 and hi / lo > 10.0  # log bins only where the values span a decade
            bins = np.geomspace(lo, hi * 1.0001, 40) if logx else np.linspace(lo, hi + 1e-12 * abs(hi), 40)
            for side, color in (("analytic", "tab:blue"), ("tuned", "tab:orange")):
                lab_s = s["labels"][f"{name}.{side}"]
                cv = lab_s["goals"][goal]["cvar90"]
                ax.hist(v[side], bins=bins, alpha=0.55, color=color,
                        label=f"{side} (CVaR₀.₉ {cv:.3g}; stable {lab_s['stable_fraction']:.3f})")
                ax.axvline(cv, color=color, ls="--", lw=1)
            if logx:
                ax.set_xscale("log")
                ax.xaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
                ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda x, _: f"{x:g}"))
                ax.xaxis.set_minor_formatter(ticker.NullFormatter())
            else:
                ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
            ax.set_xlabel(UNITS[goal], fontsize=8)
            if j == 0:
                ax.set_ylabel("samples")
            if k == 0:
                ax.set_title(TITLES[name])
            ax.legend(fontsize=6.5, loc="upper left", framealpha=0.85)
            ax.set_ylim(top=ax.get_ylim()[1] * 1.3)  # room for the legend
            ax.tick_params(labelsize=7)
    st = s["settings"]
    fig.suptitle(f"Puma 560, {st['samples']} Monte Carlo plants: analytic design vs tuned gains\n"
                 f"(payload 0–5 kg, link masses ±20 %, friction ×0.5–2, sensor noise; dashed = CVaR₀.₉; "
                 f"{st['duration']:g} s at dt = {st['dt'] * 1e3:g} ms)", fontsize=10)
    fig.tight_layout()
    save_fig(fig, path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a small, short version (tests)")
    ap.add_argument("--samples", type=int, default=None, help="Monte Carlo samples (default 10000; quick 256)")
    ap.add_argument("--chunk", type=int, default=None, help="samples per chunk file")
    ap.add_argument("--laws", default=None, help=f"comma-separated subset of {','.join(LAWS)} "
                    "(default all; --quick: computed_torque)")
    ap.add_argument("--out", default=OUT)
    ap.add_argument("--force", action="store_true", help="discard chunks and tuned gains in OUT and start over")
    a = ap.parse_args(argv)
    cfg = dict(QUICK if a.quick else FULL)
    if a.samples is not None:
        if a.samples < 1:
            ap.error("--samples must be >= 1")
        cfg["samples"] = a.samples
    if a.laws is not None:
        bad = [x for x in a.laws.split(",") if x not in LAWS]
        if bad:
            ap.error(f"--laws: unknown law {bad[0]!r} (valid: {', '.join(LAWS)})")
        cfg["laws"] = tuple(x for x in LAWS if x in a.laws.split(","))
    if a.chunk is not None:
        cfg["chunk"] = a.chunk
    cfg["chunk"] = min(cfg["chunk"], cfg["samples"])
    cfg["quick"] = a.quick

    def log(msg):
        print(msg, flush=True)
    return run(cfg, a.out, force=a.force, log=log)


if __name__ == "__main__":
    main()
