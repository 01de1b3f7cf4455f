"""``robjax-montecarlo``: the gains of a robjax-tune result on a fresh Monte Carlo sample.

The run's configuration (stored in result.json) rebuilds each controller's problem; one
batch of ``samples`` plants is drawn with key 2*seed + 2 (never a training or held-out key;
the same plants for every controller: common random numbers) and cut into chunks of
``chunk`` samples.  Each chunk's per-sample goals (RMS tracking error, effort), peak error
and divergence flag of every gains set (analytic and tuned, per controller) are computed
with the sample axis split over ``devices`` devices (:mod:`robjax.sharding`; a chunk is
padded to a fixed size so everything compiles once) and written at once to
``out/chunks/chunk_NNNNN.npz`` (temporary file, then ``os.replace``), then the manifest
``out/manifest.json`` records it (``computations`` counts chunk evaluations).  ``--resume``
skips every chunk already on disk; Ctrl-C keeps them (robjax-montecarlo exits 130 saying
so).  At the end: ``summary.json`` (mean, CVaR_α for α in 0.5, 0.9, 0.95, worst, stable
fraction), ``cvar.md`` (that table) and ``histograms.png``.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import time

import numpy as np

from tuning.config import ConfigError, TUNE_SCHEMA, check

ALPHAS = (0.5, 0.9, 0.95)
DEFAULTS = dict(samples=256, chunk=64, devices="all", resume=False, force=False)


def _read_result(path):
    try:
        with open(path) as f:
            d = json.load(f)
    except FileNotFoundError:
        raise ConfigError(f"gains: no such file {path!r}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"gains: cannot read {path!r} ({e})") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"gains: {path!r} is not JSON ({e})") from None
    if not isinstance(d, dict) or d.get("kind") != "robjax-tune result" or "controllers" not in d:
        raise ConfigError(f"gains: {path!r} is not a robjax-tune result.json")
    try:
        d["config"] = check(d["config"], TUNE_SCHEMA)
    except ConfigError as e:
        raise ConfigError(f"gains: the configuration stored in {path!r} is invalid ({e})") from None
    return d


def cvar(x, alpha):
    """Mean of the worst ceil((1 − α) n) values (tuning.risk.cvar's convention)."""
    x = np.sort(np.ravel(np.asarray(x, dtype=float)))[::-1]
    k = max(1, math.ceil(round((1.0 - alpha) * x.size, 9)))
    return float(np.mean(x[:k]))


def _save_npz(path, arrays: dict):
    folder = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".npz")
    with os.fdopen(fd, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _chunk_ok(path, labels):
    try:
        with np.load(path) as z:
            return all(f"{lab}.values" in z.files for lab in labels)
    except Exception:  # noqa: BLE001 - a torn or foreign file: recompute it
        return False


def run(cfg: dict, on_chunk=None) -> dict:
    """Run (or resume) a Monte Carlo study; ``on_chunk(i, path)`` is called after chunk i is
    written.  Returns the summary dict."""
    from tuning.cli import _setup_jax, atomic_write_json, atomic_write_text, build_problem, prepare_out

    cfg = {**DEFAULTS, **cfg}
    res = _read_result(cfg["gains"])
    tcfg = res["config"]
    cfg.setdefault("seed", tcfg["seed"])
    cfg.setdefault("uncertainty", tcfg["uncertainty"])
    if "out" not in cfg:
        cfg["out"] = os.path.join(os.path.dirname(os.path.abspath(cfg["gains"])), "montecarlo")
    out = cfg["out"]
    if cfg["resume"] and cfg["force"]:
        raise ConfigError("resume: --resume and --force exclude each other")
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError(f"out: {out!r} exists and is not a directory")
    with open(cfg["gains"], "rb") as f:
        gains_hash = hashlib.sha256(f.read()).hexdigest()
    ident = dict(gains_sha256=gains_hash, samples=cfg["samples"], chunk=cfg["chunk"], seed=cfg["seed"],
                 uncertainty=cfg["uncertainty"])
    manifest_path = os.path.join(out, "manifest.json")
    manifest = None
    if os.path.exists(manifest_path):
        if cfg["resume"]:
            with open(manifest_path) as f:
                manifest = json.load(f)
            diff = [k for k in ident if manifest["identity"].get(k) != ident[k]]
            if diff:
                raise ConfigError(f"resume: {diff[0]} differs from the study in {out!r} "
                                  f"({manifest['identity'].get(diff[0])!r} there, {ident[diff[0]]!r} now)")
        elif not cfg["force"]:
            raise ConfigError(f"out: {manifest_path!r} exists (use --force to overwrite or --resume to continue)")
    jax, n_devices = _setup_jax(cfg["devices"])

    from robjax import sharding
    from robjax import uncertainty as unc
    from tuning import params as _params
    from tuning.objective import diverged, sample_values_raw
    from tuning.result import decode

    spec_tcfg = tcfg
    problems = {c: build_problem(spec_tcfg, c, n_train=1, n_heldout=1, uncertainty=cfg["uncertainty"])
                for c in res["controllers"]}
    first = next(iter(problems.values()))
    if first.uncertainty is None:
        raise ConfigError("uncertainty: the Monte Carlo study needs a SPEC (got none)")
    prepare_out(out)
    chunk_dir = os.path.join(out, "chunks")
    if cfg["force"] and os.path.isdir(chunk_dir):
        shutil.rmtree(chunk_dir)
    os.makedirs(chunk_dir, exist_ok=True)
    n, size = cfg["samples"], cfg["chunk"]
    n_chunks = math.ceil(n / size)
    mesh = sharding.sample_mesh(n_devices)
    padded_size = math.ceil(size / n_devices) * n_devices
    batch = unc.sample(first.plant, first.uncertainty, jax.random.key(2 * cfg["seed"] + 2), n)

    evals, labels = {}, []
    for c, prob in problems.items():
        sets = {lab: decode(res["controllers"][c][lab]["encoded"]) for lab in ("analytic", "tuned")}
        free = _params.real("full")
        p_all = prob.replace(gains=sets["analytic"], free=free)

        def per_sample(x, plant, p_all=p_all):
            vals, peak = sample_values_raw(p_all, x, plant)
            return vals, peak, diverged(p_all, vals[None], peak[None])[0]

        fn = jax.jit(jax.vmap(per_sample, in_axes=(None, 0)))
        for lab, g in sets.items():
            evals[f"{c}.{lab}"] = (fn, sharding.replicate(_params.init_params(free, g), mesh))
            labels.append(f"{c}.{lab}")
    goal_names = [g.name for g in first.all_goals]
    if manifest is None:
        manifest = dict(identity=ident, config=cfg, n_chunks=n_chunks, labels=labels, goals=goal_names,
                        completed=[], computations=0, wall_s={})
    atomic_write_json(manifest_path, manifest)
    from tqdm.auto import tqdm
    bar = tqdm(total=n_chunks, desc="montecarlo", unit="chunk")
    try:
        for i in range(n_chunks):
            path = os.path.join(chunk_dir, f"chunk_{i:05d}.npz")
            if cfg["resume"] and os.path.exists(path) and _chunk_ok(path, labels):
                if i not in manifest["completed"]:
                    manifest["completed"].append(i)
                bar.update(1)
                continue
            t0 = time.perf_counter()
            lo, hi = i * size, min(n, (i + 1) * size)
            part = jax.tree.map(lambda a: a[lo:hi], batch)
            part, _ = sharding.pad_samples(part, padded_size)
            part = sharding.shard_samples(part, mesh)
            arrays = {}
            for lab, (fn, x) in evals.items():
                vals, peak, bad = fn(x, part)
                arrays[f"{lab}.values"] = np.asarray(vals)[: hi - lo]
                arrays[f"{lab}.peak"] = np.asarray(peak)[: hi - lo]
                arrays[f"{lab}.diverged"] = np.asarray(bad)[: hi - lo]
            arrays["index"] = np.arange(lo, hi)
            _save_npz(path, arrays)
            manifest["completed"] = sorted(set(manifest["completed"]) | {i})
            manifest["computations"] += 1
            manifest["wall_s"][str(i)] = time.perf_counter() - t0
            atomic_write_json(manifest_path, manifest)
            if on_chunk is not None:
                on_chunk(i, path)
            bar.update(1)
    except KeyboardInterrupt:
        # Ctrl-C: every chunk on disk is whole (written atomically); a half-written one goes
        bar.close()
        for name in os.listdir(chunk_dir):
            if name.startswith(".tmp-"):
                os.unlink(os.path.join(chunk_dir, name))
        from tuning.cli import Interrupted
        done = sum(os.path.exists(os.path.join(chunk_dir, f"chunk_{j:05d}.npz")) for j in range(n_chunks))
        raise Interrupted(f"{done} of {n_chunks} chunks in {chunk_dir} are kept: "
                          "rerun with --resume to continue") from None
    bar.close()
    atomic_write_json(manifest_path, manifest)
    summary = summarise(chunk_dir, n_chunks, labels, goal_names, [g.penalty for g in first.all_goals])
    summary["config"] = cfg
    atomic_write_json(os.path.join(out, "summary.json"), summary)
    atomic_write_text(os.path.join(out, "cvar.md"), cvar_table(summary))
    histograms(summary_arrays(chunk_dir, n_chunks, labels), goal_names, os.path.join(out, "histograms.png"))
    print(f"robjax-montecarlo: {n} samples in {n_chunks} chunks -> {out}/summary.json, cvar.md, histograms.png")
    return summary


def summary_arrays(chunk_dir, n_chunks, labels):
    out = {lab: {"values": [], "peak": [], "diverged": []} for lab in labels}
    for i in range(n_chunks):
        with np.load(os.path.join(chunk_dir, f"chunk_{i:05d}.npz")) as z:
            for lab in labels:
                for k in out[lab]:
                    out[lab][k].append(z[f"{lab}.{k}"])
    return {lab: {k: np.concatenate(v) for k, v in d.items()} for lab, d in out.items()}


def summarise(chunk_dir, n_chunks, labels, goal_names, penalties) -> dict:
    arr = summary_arrays(chunk_dir, n_chunks, labels)
    out = {"labels": {}}
    for lab, d in arr.items():
        bad = d["diverged"].astype(bool)
        vals = np.where(bad[:, None], np.asarray(penalties)[None, :], np.nan_to_num(d["values"]))
        goals = {}
        for k, name in enumerate(goal_names):
            v = vals[:, k]
            goals[name] = dict(mean=float(np.mean(v)), worst=float(np.max(v)),
                               **{f"cvar{int(round(a * 100))}": cvar(v, a) for a in ALPHAS})
        out["labels"][lab] = dict(n=int(bad.size), stable_fraction=float(1.0 - np.mean(bad)),
                                  goals=goals, cvar=goals[goal_names[0]]["cvar90"])
    return out


def cvar_table(summary) -> str:
    """Markdown table of the first goal (RMS tracking error) per gains set."""
    labs = summary["labels"]
    goal = next(iter(next(iter(labs.values()))["goals"]))
    cols = ["mean"] + [f"cvar{int(round(a * 100))}" for a in ALPHAS] + ["worst"]
    L = [f"Monte Carlo: {goal} per sample (CVaR_α = mean of the worst (1 − α) fraction)", "",
         "| gains | n | " + " | ".join(c.replace("cvar", "CVaR_0.") for c in cols) + " | stable fraction |",
         "| --- " * (len(cols) + 3) + "|"]
    for lab, d in labs.items():
        g = d["goals"][goal]
        L.append(f"| {lab} | {d['n']} | " + " | ".join(f"{g[c]:.4g}" for c in cols) +
                 f" | {d['stable_fraction']:.3f} |")
    return "\n".join(L) + "\n"


def histograms(arrays, goal_names, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for lab, d in arrays.items():
        ok = ~d["diverged"].astype(bool)
        ax.hist(d["values"][ok, 0], bins=30, alpha=0.5, label=lab)
    ax.set_xlabel(goal_names[0])
    ax.set_ylabel("samples")
    ax.legend(fontsize=7)
    fig.tight_layout()
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".png")
    os.close(fd)
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return path
