"""Command-line front ends: ``robjax-tune`` and ``robjax-montecarlo`` (issue 12).

``robjax-tune [CONFIG.toml] [flags]`` tunes the gains of each configured controller with
:func:`tuning.tune` against the analytic pole placement (:mod:`tuning.defaults`, built on
robjax.design), verifies both on held-out samples (:func:`tuning.evaluate`) and writes, in
``out`` (default ``out/``)::

    config.toml, config.json       the effective configuration (written first)
    <controller>/checkpoint/       tuning.tune's atomic checkpoints (--resume continues them)
    <controller>/tuning_result.json  the full tuning.Result
    result.json                    analytic and tuned gains, held-out metrics (cvar,
                                   stable_fraction, ...), closed-loop poles, per controller
    report.md, figures/*.png       the report and tuning.plots figures

``robjax-montecarlo --gains out/result.json`` re-evaluates those gains on a fresh sample
(:mod:`tuning.montecarlo`).  Keys and the SPEC grammar: :mod:`tuning.config`.

Compilation: the controllers' executables are compiled side by side in threads before the
first iteration (:func:`precompile`) and kept in XLA's persistent compilation cache
(:func:`compilation_cache_dir`), so a rerun of the same sizes loads them.

A bad configuration, flag, file or output directory exits with status 2 and one line on
stderr naming the key; Ctrl-C exits 130 leaving the last checkpoint.  Every result file is
written atomically (temporary file, then ``os.replace``) and nothing is overwritten
without ``--force``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time

from tuning.config import ConfigError, MONTECARLO_SCHEMA, TUNE_SCHEMA, check, dumps_toml, load_tune_config, to_spec

GOAL = "rms"  # the goal whose held-out statistics are the headline numbers


# ----------------------------------------------------------------------------- helpers
class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line (ConfigError) instead of usage + exit."""

    def error(self, message):
        raise ConfigError(message)


def atomic_write_text(path, text: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, allow_nan=True) + "\n")


def prepare_out(out: str, key: str = "out") -> str:
    """Create ``out`` and check it is a writable directory (ConfigError naming ``key``)."""
    try:
        os.makedirs(out, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise ConfigError(f"{key}: cannot write to {out!r} ({e.strerror or e})") from None
    return out


PLANT_DOF = {"rx60": 3, "single_joint": 1, "planar2": 2, "planar3": 3, "puma560": 6}
"""Joints of each config plant (:func:`make_plant`), known before JAX starts."""


def _tuning_loop_bytes(cfg) -> int | None:
    """The small-loop threshold for this job's training batch (:func:`robjax._xla_flags.tuning_loop_bytes`):
    the samples per device (``devices="all"`` counted as one, as on a CPU) and the plant's joints;
    None (the import-time value) for the MJX backend, whose loops the rule was not sized on."""
    from robjax import _xla_flags

    if cfg["backend"] != "analytic":
        return None
    devices = 1 if cfg["devices"] == "all" else cfg["devices"]
    return _xla_flags.tuning_loop_bytes(-(-cfg["samples"] // devices), PLANT_DOF[cfg["plant"]])


def _setup_jax(devices, loop_bytes=None):
    """float64, and on CPU as many host devices as asked and ``loop_bytes`` as XLA:CPU's
    small-loop threshold (:func:`robjax._xla_flags.set_small_loop_bytes`; both before JAX
    starts); returns (jax, the number of devices the samples are split over: ``"all"`` is every
    local device)."""
    from robjax import _xla_flags
    if loop_bytes is not None:
        _xla_flags.set_small_loop_bytes(loop_bytes)
    if devices != "all" and devices > 1 and "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        # on CPU, host devices can only be made before JAX starts its backend (importing jax
        # does not start one: the tuning package imports it before this runs)
        if not _xla_flags._backend_started():
            os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                                       f" --xla_force_host_platform_device_count={devices}").strip()
    import jax
    jax.config.update("jax_enable_x64", True)
    enable_compilation_cache(jax)
    local = jax.local_device_count()
    if devices == "all":
        return jax, local
    if devices > local:
        raise ConfigError(f"devices: {devices} requested, {local} available")
    return jax, devices


def compilation_cache_dir() -> str | None:
    """Where the command-line jobs keep XLA's persistent compilation cache: the directory
    ``JAX_COMPILATION_CACHE_DIR`` names (JAX's own variable), else ``ROBJAX_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/robjax/xla`` (``~/.cache/robjax/xla``); None when
    ``ROBJAX_COMPILATION_CACHE=0`` turns it off.  The first run of a job compiles; a rerun with
    the same shapes (another seed, more iterations, ``--resume``) loads the executables."""
    if os.environ.get("ROBJAX_COMPILATION_CACHE", "1").strip().lower() in ("0", "off", "false", "no"):
        return None
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    base = os.environ.get("ROBJAX_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "robjax")
    return os.path.join(base, "xla")


def enable_compilation_cache(jax) -> str | None:
    """Point JAX's persistent compilation cache at :func:`compilation_cache_dir` (every
    executable that took over 0.5 s to compile is kept); an unwritable directory only warns."""
    path = compilation_cache_dir()
    if path is None:
        return None
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        print(f"robjax: compilation cache off ({path}: {e.strerror or e})", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return path


def devices_arg(text: str):
    """--devices: "all" or a positive integer."""
    return text if text == "all" else int(text)


def _fail(prog: str, e: Exception) -> int:
    msg = " ".join(str(e).split())  # one line
    print(f"{prog}: error: {msg}", file=sys.stderr)
    return 2


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, carrying the line that says what was kept (raised by :func:`tuning.montecarlo.run`)."""


def _interrupted(prog: str, what: str) -> int:
    """One line on stderr, no traceback; the exit status of a process killed by SIGINT."""
    print(f"{prog}: interrupted; {what}", file=sys.stderr, flush=True)
    return 130


def _tune_kept(cfg) -> str:
    """What a Ctrl-C of robjax-tune leaves (the checkpoints on disk: tuning.tune writes the last
    completed iteration's before it re-raises)."""
    from tuning.solver import CHECKPOINT
    if cfg is None:
        return "nothing was written"
    out = cfg["out"]
    if os.path.exists(os.path.join(out, "result.json")):
        return f"the run had completed: {os.path.join(out, 'result.json')} is written"
    kept = [os.path.join(out, c, "checkpoint") for c in cfg["controller"]
            if os.path.exists(os.path.join(out, c, "checkpoint", CHECKPOINT))]
    if not kept:
        return f"no checkpoint was written yet in {out}: rerun to start over"
    return (f"the checkpoint{'s' if len(kept) > 1 else ''} in {', '.join(kept)} "
            f"{'are' if len(kept) > 1 else 'is'} kept: rerun with --resume to continue")


# ----------------------------------------------------------------------------- building
def make_plant(name: str):
    from robjax import plants
    if name == "rx60":
        return plants.rx60()
    if name == "single_joint":
        return plants.single_joint()
    if name.startswith("planar"):
        return plants.planar(int(name[len("planar"):]))
    if name == "puma560":
        return plants.puma560()
    raise ConfigError(f"plant: unknown plant {name!r}")


def make_law(name: str, model):
    """The control law ``name``; model-based laws carry the *nominal* model (the true plants
    are the perturbed samples)."""
    from robjax import control
    return {"computed_torque": lambda: control.ComputedTorque(model), "pid": control.PID,
            "pd": control.PD, "pd_gravity": lambda: control.PDGravity(model)}[name]()


def _joint_vector(key, v, n):
    import jax.numpy as jnp
    if isinstance(v, list):
        if len(v) != n:
            raise ConfigError(f"{key}: the plant has {n} joints, got {len(v)} values")
        return jnp.asarray(v, dtype=float)
    return jnp.full((n,), float(v))


def mjx_uncertainty(nominal, spec):
    """The problem's uncertainty on the MJX backend: ``(mjx plant, key, n) -> (batch, in_axes)``,
    the MJX models of the analytic samples ``robjax.uncertainty.sample(nominal, spec, key, n)``
    (:func:`robjax.mjx.samples.sample_plants`: the same robots as the analytic backend's).
    A field or noise MJX does not model raises ConfigError."""
    from robjax.mjx.samples import check_spec, sample_plants

    try:
        check_spec(nominal, spec)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{' '.join(str(e).split())} (backend 'mjx')") from None
    return lambda mplant, key, n: sample_plants(mplant, nominal, spec, key, n)


def build_problem(cfg: dict, controller: str, *, n_train=None, n_heldout=None, uncertainty=None):
    """The tuning.Problem of one controller of a robjax-tune configuration (bad values raise
    ConfigError naming the key)."""
    import jax
    import jax.numpy as jnp

    import tuning
    from robjax import trajectory as traj
    from robjax import uncertainty as unc
    from tuning import goals, risk

    plant = make_plant(cfg["plant"])
    tr = cfg["trajectory"]
    n = int(plant.dof)
    q0 = _joint_vector("trajectory.q0", tr["q0"], n)
    qf = _joint_vector("trajectory.qf", tr["qf"], n)
    task = tuning.Task(traj.quintic(q0, qf, tr["duration"]), (q0 + tr["offset"], jnp.zeros(n)))
    spec_text = cfg["uncertainty"] if uncertainty is None else uncertainty
    spec = to_spec(spec_text)
    if spec is not None:
        try:
            unc.sample(plant, spec, jax.random.key(0), 1)
        except ValueError as e:
            raise ConfigError(f"uncertainty: {' '.join(str(e).split())}") from None
    n_train = cfg["samples"] if n_train is None else n_train
    n_heldout = cfg["heldout"] if n_heldout is None else n_heldout
    backend = cfg["backend"]
    true_plant, samples = plant, spec
    if backend == "mjx":
        try:
            from robjax.mjx import load_model
            true_plant = load_model(cfg["plant"])
        except Exception as e:  # noqa: BLE001 - no shipped MJCF for this plant
            raise ConfigError(f"backend: no MJX model for plant {cfg['plant']!r} ({e})") from None
        if spec is not None:
            samples = mjx_uncertainty(plant, spec)
    t = cfg["tuning"]
    try:
        return tuning.Problem(
            plant=true_plant, law=make_law(controller, plant), tasks=task, dt=tr["dt"], steps=tr["steps"],
            goals=[goals.tracking(GOAL), goals.effort(weight=t["effort_weight"])],
            uncertainty=samples, n_train=n_train, n_heldout=n_heldout, key_train=2 * cfg["seed"],
            key_heldout=2 * cfg["seed"] + 1, risk=risk.cvar(t["risk_alpha"]), backend=backend,
            name=controller)
    except ValueError as e:
        raise ConfigError(f"controller: {controller}: {' '.join(str(e).split())}") from None


def precompile(problems: dict, devices, workers=None, gradient: str = "auto") -> float:
    """Compile every controller's training loss-and-gradient and held-out evaluation at once,
    in threads (XLA compiles one executable on one core: on 2 cores two compile side by
    side); :func:`tuning.tune` and :func:`tuning.evaluate` then find them compiled (or loaded
    from the persistent cache).  Returns the wall time (s)."""
    from concurrent.futures import ThreadPoolExecutor

    import tuning
    from tuning.evaluate import gains_metrics

    t0 = time.perf_counter()
    jobs = [(tuning.tune, (p,), dict(iters=0, devices=devices, gradient=gradient)) for p in problems.values()]
    jobs += [(gains_metrics, (p, p.gains), dict(devices=devices)) for p in problems.values()]
    workers = workers or max(1, min(len(jobs), os.cpu_count() or 1))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for f in [pool.submit(fn, *a, **kw) for fn, a, kw in jobs]:
            f.result()
    return time.perf_counter() - t0


# ----------------------------------------------------------------------------- summaries
def heldout_summary(metrics: dict, alpha: float = 0.9) -> dict:
    """The documented held-out keys of one gains set (tuning.evaluate's per-gains dict)."""
    g = metrics["goals"][GOAL]
    return dict(goal=GOAL, n=metrics["n"], mean=g["mean"], cvar=g["cvar90"], cvar_alpha=alpha,
                worst=g["worst"], stable_fraction=metrics["stable_fraction"],
                linear_stable_fraction=metrics.get("linear_stable_fraction"),
                goals={k: {s: v[s] for s in ("mean", "cvar90", "worst", "risk")}
                       for k, v in metrics["goals"].items()})


def gains_dict(gains) -> dict:
    import numpy as np
    return {f: np.asarray(getattr(gains, f), dtype=float).tolist() for f in gains._fields}


def _report(cfg, summary, wall) -> str:
    L = ["# robjax-tune report", "",
         f"Plant `{cfg['plant']}`, uncertainty `{cfg['uncertainty'] or 'none'}`, {cfg['samples']} training / "
         f"{cfg['heldout']} held-out samples, {cfg['iters']} iterations, seed {cfg['seed']}, "
         f"wall time {wall:.1f} s.", "",
         "Held-out RMS tracking error (rad); CVaR_0.9 = mean of the worst 10 %.", "",
         "| controller | gains | mean | CVaR_0.9 | worst | stable fraction | nominal pole margin (1/s) |",
         "| --- | --- | --- | --- | --- | --- | --- |"]
    for c, d in summary.items():
        for label in ("analytic", "tuned"):
            h = d[label]["heldout"]
            poles = d[label]["poles"]
            margin = f"{poles['margin']:.3g}" if poles else "n/a"
            L.append(f"| {c} | {label} | {h['mean']:.4g} | {h['cvar']:.4g} | {h['worst']:.4g} | "
                     f"{h['stable_fraction']:.3f} | {margin} |")
    L += [""]
    for c, d in summary.items():
        L += [f"## {c}", "", f"Analytic gains: `{json.dumps(d['analytic']['gains'])}`", "",
              f"Tuned gains: `{json.dumps(d['tuned']['gains'])}`", ""]
        L += [f"![loss]({d['figures']['loss']})", f"![goals]({d['figures']['goals']})",
              f"![histogram]({d['figures']['histogram']})", ""]
        for m in d["messages"]:
            L.append(f"* {m}")
        L.append("")
    return "\n".join(L)


# ----------------------------------------------------------------------------- robjax-tune
def tune_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="robjax-tune", description="Tune manipulator control gains by gradient descent "
                "through batched closed-loop rollouts (see tuning/config.py for every key).")
    p.add_argument("config", nargs="?", help="TOML configuration (default: the embedded default job)")
    p.add_argument("--plant", help="plant name")
    p.add_argument("--controller", action="append", help="controller name (repeat, or comma-separated)")
    p.add_argument("--uncertainty", metavar="SPEC", help='e.g. "mass=scale:0.7:1.3,payload_mass=uniform:0:1"')
    p.add_argument("--samples", type=int, help="training samples")
    p.add_argument("--heldout", type=int, help="held-out samples")
    p.add_argument("--iters", type=int, help="iterations")
    p.add_argument("--steps", type=int, help="horizon (control periods); config key trajectory.steps")
    p.add_argument("--seed", type=int)
    p.add_argument("--out", metavar="DIR")
    p.add_argument("--resume", action="store_true", default=None)
    p.add_argument("--force", action="store_true", default=None)
    p.add_argument("--backend")
    p.add_argument("--devices", type=devices_arg, help='"all" (default: every local device) or a count')
    return p


def _flag_overrides(args, schema) -> dict:
    over = {}
    for k in schema:
        v = getattr(args, k, None)
        if v is not None:
            over[k] = v
    return over


def _existing(out, controllers):
    paths = [os.path.join(out, "result.json")] + [os.path.join(out, c) for c in controllers]
    return [p for p in paths if os.path.exists(p)]


def tune_main(argv=None) -> int:
    """``robjax-tune``; returns the exit status (0, 2 for bad input, 130 on Ctrl-C)."""
    cfg = None
    try:
        args = tune_parser().parse_args(argv)
        over = _flag_overrides(args, TUNE_SCHEMA)
        if args.steps is not None:
            over["trajectory"] = {"steps": args.steps}
        cfg = load_tune_config(args.config, over)
        return _run_tune(cfg)
    except ConfigError as e:
        return _fail("robjax-tune", e)
    except KeyboardInterrupt:
        return _interrupted("robjax-tune", _tune_kept(cfg))


def _comparable(cfg):
    return {k: v for k, v in cfg.items() if k not in ("resume", "force", "iters", "out")}


def _run_tune(cfg: dict) -> int:
    t_start = time.perf_counter()
    out = cfg["out"]
    if cfg["resume"] and cfg["force"]:
        raise ConfigError("resume: --resume and --force exclude each other")
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError(f"out: {out!r} exists and is not a directory")
    found = _existing(out, cfg["controller"]) if os.path.isdir(out) else []
    if cfg["resume"]:
        if os.path.exists(os.path.join(out, "result.json")):
            raise ConfigError(f"resume: {out}/result.json exists, the run is complete (use --force to redo it)")
        saved = os.path.join(out, "config.json")
        if os.path.exists(saved):
            with open(saved) as f:
                old = json.load(f)
            a, b = _comparable(old), _comparable(cfg)
            diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            if diff:
                raise ConfigError(f"resume: {diff[0]} differs from the run in {out!r} "
                                  f"({a.get(diff[0])!r} there, {b.get(diff[0])!r} now)")
    elif found and not cfg["force"]:
        raise ConfigError(f"out: {found[0]!r} exists (use --force to overwrite or --resume to continue)")
    # the training batch's reverse pass compiled into one kernel per loop on a CPU (its backward
    # loop outgrows the import-time threshold beyond ~16 samples of the RX-60)
    jax, n_devices = _setup_jax(cfg["devices"], loop_bytes=_tuning_loop_bytes(cfg))
    problems = {c: build_problem(cfg, c) for c in cfg["controller"]}  # all checked before any work
    prepare_out(out)
    if cfg["force"]:
        for p in found:
            shutil.rmtree(p) if os.path.isdir(p) else os.unlink(p)
    atomic_write_json(os.path.join(out, "config.json"), cfg)
    atomic_write_text(os.path.join(out, "config.toml"), dumps_toml(cfg))

    import tuning
    from tuning import plots
    t_compile = precompile(problems, n_devices, gradient=cfg["tuning"]["gradient"])
    fig_dir = os.path.join(out, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    summary = {}
    t = cfg["tuning"]
    for c, prob in problems.items():
        cdir = os.path.join(out, c)
        os.makedirs(cdir, exist_ok=True)
        res = tuning.tune(prob, optimizer=t["optimizer"], iters=cfg["iters"], lr=t["lr"], gradient=t["gradient"],
                          checkpoint_dir=os.path.join(cdir, "checkpoint"),
                          checkpoint_every=t["checkpoint_every"], resume=cfg["resume"], progress=True,
                          evaluate=True, devices=n_devices)
        res = res.replace(extra=dict(config=cfg, controller=c))
        res.save(os.path.join(cdir, "tuning_result.json"))
        v = res.verification
        figs = dict(loss=f"figures/{c}_loss.png", goals=f"figures/{c}_goals.png",
                    histogram=f"figures/{c}_{GOAL}_histogram.png")
        plots.loss_history(res, os.path.join(out, figs["loss"]))
        plots.goals_before_after(res, os.path.join(out, figs["goals"]))
        plots.sample_histograms(res, os.path.join(out, figs["histogram"]), GOAL)
        from tuning.result import encode
        summary[c] = dict(
            analytic=dict(gains=gains_dict(res.gains_initial), heldout=heldout_summary(v["baseline"]),
                          poles=v["baseline"].get("nominal_poles"),
                          poles_error=v["baseline"].get("poles_error"), encoded=encode(res.gains_initial)),
            tuned=dict(gains=gains_dict(res.gains), heldout=heldout_summary(v["tuned"]),
                       poles=v["tuned"].get("nominal_poles"),
                       poles_error=v["tuned"].get("poles_error"), encoded=encode(res.gains)),
            margin=v["margin"], messages=res.messages, figures=figs,
            solver={k: res.solver[k] for k in ("iterations_run", "rollouts", "wall_s", "compile_s")},
            loss=res.loss)
    wall = time.perf_counter() - t_start
    result = dict(kind="robjax-tune result", config=cfg, controllers=summary, wall_s=wall, precompile_s=t_compile,
                  versions=tuning.result.versions(), devices=[str(d) for d in jax.local_devices()[:n_devices]])
    atomic_write_text(os.path.join(out, "report.md"), _report(cfg, summary, wall))
    atomic_write_json(os.path.join(out, "result.json"), result)
    print(f"robjax-tune: wrote {out}/result.json, {out}/report.md and {fig_dir}/ ({wall:.1f} s)")
    return 0


# ----------------------------------------------------------------------------- robjax-montecarlo
def montecarlo_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="robjax-montecarlo", description="Evaluate the gains of a robjax-tune result on "
                "a fresh batched Monte Carlo sample, in resumable chunks.")
    p.add_argument("--gains", help="a robjax-tune result.json", required=False)
    p.add_argument("--samples", type=int, help="Monte Carlo samples (default 256)")
    p.add_argument("--uncertainty", metavar="SPEC", help="default: the tuning run's")
    p.add_argument("--chunk", type=int, help="samples per chunk (default 64)")
    p.add_argument("--seed", type=int, help="default: the run's seed (key 2*seed + 2)")
    p.add_argument("--out", metavar="DIR", help="default: DIR-of-gains/montecarlo")
    p.add_argument("--devices", type=devices_arg, help='"all" (default: every local device) or a count')
    p.add_argument("--resume", action="store_true", default=None)
    p.add_argument("--force", action="store_true", default=None)
    return p


def montecarlo_main(argv=None) -> int:
    """``robjax-montecarlo``; returns the exit status."""
    try:
        args = montecarlo_parser().parse_args(argv)
        cfg = check(_flag_overrides(args, MONTECARLO_SCHEMA), MONTECARLO_SCHEMA)
        if "gains" not in cfg:
            raise ConfigError("gains: required (--gains result.json)")
        from tuning import montecarlo
        montecarlo.run(cfg)
        return 0
    except ConfigError as e:
        return _fail("robjax-montecarlo", e)
    except Interrupted as e:
        return _interrupted("robjax-montecarlo", str(e))
    except KeyboardInterrupt:  # before the first chunk
        return _interrupted("robjax-montecarlo", "rerun with --resume to continue")
