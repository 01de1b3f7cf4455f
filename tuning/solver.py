"""``tune``: gradient descent on the problem's loss with optax, safely.

Each iteration evaluates (L, ∇L) at x_k on the training samples (common random numbers, or
fresh samples per iteration with ``resample=True``), then takes x_{k+1} = x_k + optax
update (Adam by default, gradient clipped to a global norm ``clip``; or L-BFGS,
:mod:`tuning.lbfgs`, whose backtracking trials are iterations: an iteration is then one
loss-and-gradient evaluation, an accepted trial's gradient the next step's).  A step whose
loss or gradient is non-finite, that makes more training samples diverge than at the start,
or whose loss grows beyond ``max_increase``
times the best so far is *rejected*: x and the optimiser state go back to the last
accepted point and the learning rate is halved (recorded in the history and messages; for
L-BFGS the trial is refused and the step from the last base point halved), so the returned
gains are always finite.  Hard constraints C_c <= 0 are met by the augmented
Lagrangian: every ``al_every`` iterations λ_c ← max(0, λ_c + μ (C_c + b_c)) (Hestenes–Powell;
b_c the constraint's ``backoff``, a margin inside the bound).
With hard constraints the returned gains are the accepted iterate of least soft objective
among those that meet every constraint (C_c <= 0 on the training samples), not the last one:
the multiplier iteration approaches the boundary from either side, and its last iterate may
sit just outside it.  When no iterate is feasible the least violating one is returned, with a
message; ``Result.solver["selected_iteration"]`` says which iterate the gains are.

Checkpoints (``checkpoint_dir``) are written atomically (a temporary file, then
``os.replace``) and hold every piece of state, so a resumed run returns bitwise the same
gains as an uninterrupted one.  Ctrl-C (KeyboardInterrupt) drops the half-done iteration,
writes the checkpoint of the last completed one and re-raises.
"""
from __future__ import annotations

import os
import pickle
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from tuning import lbfgs as _lbfgs
from tuning import params as _params
from tuning.objective import make_loss_and_grad
from tuning.problem import resolve_devices as _resolve_devices

CHECKPOINT = "tune_state.pkl"
_norm = getattr(getattr(optax, "tree", None), "norm", None) or optax.global_norm


def _optimizer(optimizer, lr, clip):
    if optimizer == "adam":
        def make(learning_rate):
            parts = [optax.clip_by_global_norm(clip)] if clip is not None else []
            return optax.chain(*parts, optax.adam(learning_rate))
        return optax.inject_hyperparams(make)(learning_rate=lr), "adam"
    if optimizer == "lbfgs":
        return _lbfgs, "lbfgs"
    if isinstance(optimizer, optax.GradientTransformation):
        return optimizer, "custom"
    raise ValueError(f"optimizer must be 'adam', 'lbfgs' or an optax.GradientTransformation, got {optimizer!r}")


def _linesearch_evaluations(opt_state) -> int:
    """Loss evaluations the optimiser's line search spent on its last step (L-BFGS: optax's
    ``num_linesearch_steps``; 0 for optimisers without a line search)."""
    try:
        n = optax.tree_utils.tree_get(opt_state, "num_linesearch_steps")
    except (KeyError, ValueError, AttributeError):
        return 0
    return 0 if n is None else int(n)


def _set_lr(state, lr):
    if hasattr(state, "hyperparams") and "learning_rate" in state.hyperparams:
        hp = dict(state.hyperparams)
        hp["learning_rate"] = jnp.asarray(lr, jnp.asarray(hp["learning_rate"]).dtype)
        return state._replace(hyperparams=hp)
    return state


def _to_host(tree):
    return jax.tree.map(lambda a: np.asarray(a) if isinstance(a, (jax.Array, np.ndarray)) else a, tree)


def _to_device(tree):
    return jax.tree.map(lambda a: jnp.asarray(a) if isinstance(a, np.ndarray) else a, tree)


def save_state(path, state: dict):
    """Atomic pickle: write ``path.tmp`` then ``os.replace`` it over ``path``."""
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:
        pickle.dump(_to_host(state), f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_state(path) -> dict:
    with open(path, "rb") as f:
        return _to_device(pickle.load(f))


def _floats(tree):
    return jax.tree.map(lambda a: float(a), tree)


def _gains_lists(gains):
    return [np.asarray(g, dtype=float).tolist() for g in jax.tree.leaves(gains)]


_LG_CACHE: dict = {}


def _cached_jit(problem, key, build):
    """jit(build()) kept per problem object and ``key`` (so a resumed run, or a second learning
    rate, reuses the compiled executable)."""
    key = (id(problem),) + key
    hit = _LG_CACHE.get(key)
    if hit is None or hit[0] is not problem:
        hit = (problem, jax.jit(build()))
        _LG_CACHE[key] = hit
    return hit[1]


def _compiled_loss_and_grad(problem, axes, n, n_real=None):
    """jit(make_loss_and_grad) shared by every call on the same problem object."""
    return _cached_jit(problem, (repr(axes), n, n_real), lambda: make_loss_and_grad(problem, axes, n, n_real))


FORWARD_MODE_MAX_PARAMS = 16
"""``gradient="auto"`` takes forward mode on an accelerator when at most this many scalars are
tuned (there a pass is launch-bound at tuning batch sizes, so p tangents cost little more
than one rollout); reverse mode on a CPU, where the tangents' arithmetic is paid in full."""


def gradient_mode(gradient: str, n_params: int, platform: str | None = None) -> str:
    """The differentiation mode ``tune`` uses: "reverse" or "forward" (see
    :data:`FORWARD_MODE_MAX_PARAMS` for "auto")."""
    if gradient not in ("auto", "reverse", "forward"):
        raise ValueError(f"gradient must be 'auto', 'reverse' or 'forward', got {gradient!r}")
    if gradient != "auto":
        return gradient
    platform = platform or jax.default_backend()
    return "forward" if platform != "cpu" and n_params <= FORWARD_MODE_MAX_PARAMS else "reverse"


def _compiled_iteration(problem, axes, n, n_real=None, mode="reverse"):
    """jit of one iteration's evaluation: ``(loss, parts, grad, n_diverged, |grad|, gains
    leaves)``, the monitored numbers computed on the device with the loss and its gradient, so
    that an iteration costs one call and one transfer to the host (:func:`_cached_jit`)."""
    def build():
        lg = make_loss_and_grad(problem, axes, n, n_real, mode=mode)

        def iteration(x, plants, lam, mu):
            loss, parts, grad, nbad = lg(x, plants, lam, mu)
            gains = jax.tree.leaves(_params.to_gains(problem.free, problem.gains, x))
            return loss, parts, grad, nbad, _norm(grad), gains
        return iteration
    return _cached_jit(problem, ("iteration", repr(axes), n, n_real, mode), build)


_STEP_CACHE: dict = {}


def _signature(args) -> str:
    """Shapes, dtypes and shardings of ``args``: what an AOT-compiled executable is bound to."""
    return repr(jax.tree.map(lambda a: (jnp.shape(a), jnp.result_type(a), getattr(a, "sharding", None)), args))


def _compiled_step(opt, opt_name, clip, args):
    """AOT-compiled optimiser step (x, state, loss, grad) -> (x, state), shared by every
    ``tune`` call with the same optimiser, shapes and shardings (the learning rate is in the
    state; a sharded run's replicated arrays need their own executable)."""
    key = (opt_name, clip if opt_name == "adam" else None, id(opt) if opt_name == "custom" else None, _signature(args))
    hit = _STEP_CACHE.get(key)
    if hit is None or (opt_name == "custom" and hit[0] is not opt):
        if opt_name == "lbfgs":
            def step(x, s, loss, grad):
                return _lbfgs.step(s, x, loss, grad)
        else:
            def step(x, s, loss, grad):
                u, s = opt.update(grad, s, x)
                return optax.apply_updates(x, u), s
        hit = (opt, jax.jit(step).lower(*args).compile())
        _STEP_CACHE[key] = hit
    return hit[1]


def _compile_cached(problem, fn, args):
    """AOT-compiled ``fn`` for these argument shapes, kept with the problem's entry."""
    sig = _signature(args)
    for key, hit in list(_LG_CACHE.items()):  # a copy: precompiling threads may add entries
        if hit[0] is problem and hit[1] is fn:
            comp = hit[2] if len(hit) > 2 else {}
            if sig not in comp:
                comp[sig] = fn.lower(*args).compile()
                _LG_CACHE[key] = (hit[0], hit[1], comp)
            return comp[sig]
    return fn.lower(*args).compile()


def _track_feasibility(st, k, x, objective, violation):
    """Remember the feasible accepted iterate of least objective, and the least violating one."""
    if violation <= 0.0 and (st.get("feasible") is None or objective < st["feasible"][0]):
        st["feasible"] = (objective, k, x)
    if st.get("least_violating") is None or violation < st["least_violating"][0]:
        st["least_violating"] = (violation, k, x)


def _selected(st, x0, resample, nc):
    """(x of the returned gains, its iteration or None for x0), by the module docstring's rule."""
    if nc:
        if st.get("feasible") is not None:
            return st["feasible"][2], st["feasible"][1]
        if st.get("least_violating") is not None:
            v, k, x = st["least_violating"]
            msg = (f"no accepted iterate met every hard constraint; returning the least violating one "
                   f"(iteration {k}, max C = {v:.4g})")
            if msg not in st["messages"]:
                st["messages"].append(msg)
            return x, k
        return x0, None
    if not resample:
        best = [h["iteration"] for h in st["history"] if h["accepted"] and h["loss"] == st["best"]]
        return st["best_x"], (best[-1] if best else None)
    if st["acc"] is None:
        return x0, None
    acc = [h["iteration"] for h in st["history"] if h["accepted"]]
    return st["acc"][0], (acc[-1] if acc else None)


def tune(problem, *, optimizer="adam", iters: int = 200, lr: float = 0.05, clip: float | None = 10.0,
         x64: bool | None = None, resample: bool = False, patience: int | None = None, tol: float = 1e-6,
         checkpoint_dir=None, checkpoint_every: int | None = None, resume: bool = True,
         progress: bool = False, mu: float = 10.0, al_every: int = 20, max_increase: float = 10.0,
         min_lr: float | None = None, evaluate: bool = False, devices=None, gradient: str = "auto"):
    """Tune ``problem.gains``; returns a :class:`tuning.Result` (see the module docstring).

    Args:
      optimizer: "adam" (default), "lbfgs" (needs common random numbers) or an optax transform.
      iters, lr, clip: iterations, learning rate, global-norm gradient clip (None: none).
      x64: enable float64 first (a global JAX setting).
      resample: fresh training samples every iteration (key fold_in(key_train, k)) instead
        of common random numbers.
      patience, tol: stop after ``patience`` iterations without a relative improvement > tol.
      checkpoint_dir, checkpoint_every, resume: atomic checkpoints every k iterations (and at
        the end); with ``resume`` an existing checkpoint is continued.
      mu, al_every: augmented-Lagrangian penalty and multiplier-update period.
      max_increase: reject a step whose loss exceeds this factor times the best loss.
      evaluate: run :func:`tuning.evaluate` on the held-out set before returning.
      devices: split the sample axis over these devices (None: every local device; an int k:
        the first k; :meth:`Problem.placed_samples`): same loss and gradient as one device up
        to float reassociation, any sample count (padded, the padding masked out).
      gradient: "reverse" (backward pass), "forward" (p tangents through one forward pass;
        :func:`tuning.objective.make_loss_and_grad`) or "auto" (:func:`gradient_mode`): the
        same gradient to rounding, at different cost.
    """
    from tuning.result import Result, versions

    if x64:
        jax.config.update("jax_enable_x64", True)
    if not isinstance(iters, int) or iters < 0:
        raise ValueError(f"iters must be a non-negative integer, got {iters!r}")
    if not mu > 0:
        raise ValueError(f"mu must be positive, got {mu!r}")
    if not lr > 0:
        raise ValueError(f"lr must be positive, got {lr!r}")
    if optimizer == "lbfgs" and resample:
        raise ValueError("optimizer: 'lbfgs' needs common random numbers (resample=False)")
    if checkpoint_every is not None and (not isinstance(checkpoint_every, int) or checkpoint_every < 1):
        raise ValueError(f"checkpoint_every must be a positive integer, got {checkpoint_every!r}")
    min_lr = lr * 1e-6 if min_lr is None else min_lr
    opt, opt_name = _optimizer(optimizer, lr, clip)
    plants, axes, n, n_real = problem.placed_samples("train", devices)
    mode = gradient_mode(gradient, _params.count(problem.free, problem.gains))
    lg = _compiled_iteration(problem, axes, n, n_real, mode)
    n_tasks = len(problem.tasks)
    nc = len(problem.constraints)

    path = None if checkpoint_dir is None else os.path.join(os.fspath(checkpoint_dir), CHECKPOINT)
    if path is not None:
        os.makedirs(checkpoint_dir, exist_ok=True)
    x0 = _params.init_params(problem.free, problem.gains)
    if path is not None and resume and os.path.exists(path):
        st = load_state(path)
        if opt_name == "lbfgs" and not isinstance(st["opt"], _lbfgs.State):  # an earlier version's optax state
            st["opt"] = opt.init(st["x"])
            st["messages"].append("resumed: the checkpoint's L-BFGS state is an earlier version's; memory restarted")
    else:
        st = dict(it=0, x=x0, opt=opt.init(x0), acc=None, lr=float(lr), lam=jnp.zeros(nc), best=np.inf,
                  best_x=x0, stale=0, nbad0=None, history=[], messages=[], rollouts=0, done=False,
                  wall=0.0, feasible=None, least_violating=None)
    t_start = time.perf_counter() - st["wall"]
    compile_s = 0.0  # ahead-of-time compilation, timed apart from the iterations' wall time
    tc = time.perf_counter()
    lg_c = _compile_cached(problem, lg, (st["x"], plants, st["lam"], mu))
    compile_s += time.perf_counter() - tc
    step_c = None
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=iters, initial=st["it"], desc=problem.name or "tune")
    # the state after the last completed iteration (its dict and the lengths of its lists, the
    # lists being appended to in place), taken in one store: a Ctrl-C anywhere finds it whole
    snap = (dict(st), len(st["history"]), len(st["messages"]))
    try:
        while st["it"] < iters and not st["done"]:
            k = st["it"]
            if resample:
                key = jax.random.fold_in(jax.random.key(problem.key_train), k)
                plants = problem.placed_samples("train", devices, key=key)[0]
            x = st["x"]
            loss, parts, grad, nbad, gnorm, gains = lg_c(x, plants, st["lam"], mu)
            loss_f, parts_h, gnorm, nbad, gains = jax.device_get((loss, parts, gnorm, nbad, gains))  # one transfer
            if step_c is None:
                tc = time.perf_counter()
                step_c = _compiled_step(opt, opt_name, clip, (x, st["opt"], loss, grad))
                compile_s += time.perf_counter() - tc
            st["rollouts"] += n_real * n_tasks
            loss_f, gnorm, nbad = float(loss_f), float(gnorm), int(nbad)
            finite = bool(np.isfinite(loss_f) and np.isfinite(gnorm))
            if st["nbad0"] is None:
                if not finite:
                    raise ValueError("gains: the initial gains give a non-finite loss")
                st["nbad0"] = nbad
            reason = None
            if not finite:
                reason = "non-finite loss or gradient"
            elif nbad > st["nbad0"]:
                reason = f"{nbad} of {n_real} training samples diverged (start: {st['nbad0']})"
            elif np.isfinite(st["best"]) and loss_f > max_increase * max(st["best"], 1e-300):
                reason = f"loss {loss_f:.4g} > {max_increase} x best {st['best']:.4g}"
            accepted = reason is None
            st["history"].append(dict(
                iteration=k, loss=loss_f, objective=float(parts_h["objective"]), goals=_floats(parts_h["goals"]),
                constraints=_floats(parts_h["constraints"]), grad_norm=gnorm, lr=st["lr"], accepted=accepted,
                n_diverged=nbad, gains=_gains_lists(gains),
                rollouts=st["rollouts"], wall=time.perf_counter() - t_start - compile_s))
            if not accepted and opt_name == "lbfgs":  # a refused trial: backtrack from the base point
                st["messages"].append(f"iteration {k}: trial refused ({reason}); step halved")
                st["x"], st["opt"] = step_c(x, st["opt"], np.full(loss.shape, np.inf, loss.dtype), grad)
            elif not accepted:
                st["lr"] = st["lr"] / 2.0
                st["messages"].append(f"iteration {k}: step rejected ({reason}); "
                                      f"learning rate halved to {st['lr']:.3g}")
                if st["acc"] is None:
                    st["x"], st["opt"] = x0, opt.init(x0)
                else:
                    st["x"], st["opt"] = st["acc"]
                st["opt"] = _set_lr(st["opt"], st["lr"])
                if st["lr"] < min_lr:
                    st["messages"].append(f"stopped: learning rate below {min_lr:.3g} after repeated rejections")
                    st["done"] = True
            else:
                st["acc"] = (x, st["opt"])
                if nc:
                    row = st["history"][-1]
                    _track_feasibility(st, k, x, row["objective"], max(row["constraints"].values()))
                improved = loss_f < st["best"] - tol * abs(st["best"]) if np.isfinite(st["best"]) else True
                if loss_f < st["best"]:
                    st["best"], st["best_x"] = loss_f, x
                taken = True  # L-BFGS: a backtracking trial is no plateau
                if opt_name == "lbfgs" and not st["done"]:
                    st["x"], st["opt"] = step_c(x, st["opt"], loss, grad)
                    taken = bool(st["opt"].accepted) or bool(st["opt"].stalled)  # no eager op (one compiles)
                st["stale"] = 0 if improved else st["stale"] + int(taken)
                if patience is not None and st["stale"] >= patience:
                    st["messages"].append(f"stopped: plateau ({patience} iterations without relative "
                                          f"improvement {tol:g})")
                    st["done"] = True
                if nc and (k + 1) % al_every == 0:
                    c = jnp.asarray([parts_h["constraints"][cn.name] + cn.backoff for cn in problem.constraints])
                    st["lam"] = jax.nn.relu(st["lam"] + mu * c)
                    st["best"] = np.inf  # the loss changed with λ
                    if opt_name == "lbfgs":  # a new loss: start again from this point
                        st["x"], st["opt"] = x, opt.init(x)
                if not st["done"] and opt_name != "lbfgs":
                    st["x"], st["opt"] = step_c(x, st["opt"], loss, grad)
                    st["rollouts"] += n_real * n_tasks * _linesearch_evaluations(st["opt"])
            st["it"] = k + 1
            st["wall"] = time.perf_counter() - t_start - compile_s
            snap = (dict(st), len(st["history"]), len(st["messages"]))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{loss_f:.4g}")
            if path is not None and checkpoint_every is not None and st["it"] % checkpoint_every == 0:
                save_state(path, st)
    except KeyboardInterrupt:
        # Ctrl-C: drop the half-done iteration, write the last completed one atomically
        # and re-raise, so that ``resume`` continues bitwise as if never interrupted
        if bar is not None:
            bar.close()
        if path is not None:
            done, n_hist, n_msg = snap
            save_state(path, dict(done, history=done["history"][:n_hist], messages=done["messages"][:n_msg]))
        raise
    if bar is not None:
        bar.close()
    if path is not None:
        save_state(path, st)
    x_final, selected = _selected(st, x0, resample, nc)
    tuned = _params.to_gains(problem.free, problem.gains, x_final)
    res = Result(
        problem=problem.describe(), gains_initial=problem.gains, gains=tuned, history=st["history"],
        messages=list(st["messages"]), multipliers=np.asarray(st["lam"]).tolist(),
        solver=dict(optimizer=opt_name, iters=iters, iterations_run=st["it"], lr=lr, clip=clip,
                    resample=resample, mu=mu, al_every=al_every, rollouts=st["rollouts"], gradient=mode,
                    selected_iteration=selected,
                    wall_s=st["wall"], compile_s=compile_s,
                    devices=len(_resolve_devices(devices)) if axes is not None else 1),
        versions=versions(), seeds=dict(key_train=problem.key_train, key_heldout=problem.key_heldout))
    if evaluate:
        from tuning.evaluate import evaluate as _evaluate
        res = res.replace(verification=_evaluate(problem, tuned, baseline=problem.gains, devices=devices))
    return res
