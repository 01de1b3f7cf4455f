"""Gradient-free baselines under a rollout budget: CMA-ES (pycma), random search, Optuna.

All search the same unconstrained x of :mod:`tuning.params` (so positivity and boxes hold)
(hard constraints as the exact penalty objective + 1e3 Σ max(0, C_c))
and evaluate a whole population in one batched, jitted call (vmap over candidates of the
problem's forward loss on the training samples).  The budget counts rollouts:
candidates x training samples x tasks.  Each returns a :class:`tuning.Result` whose history
has one entry per generation (best loss so far, its unconstrained x as ``x``, rollouts and
wall time; the batched function is compiled ahead of time and that time is reported apart,
as ``solver["compile_s"]``, not in the per-generation wall time).

:func:`heldout_curve` scores a sequence of incumbents (the gradient's iterates or a
baseline's best-so-far) on the *held-out* samples with the soft objective alone (no
augmented-Lagrangian or penalty terms) and, separately, each constraint's value, so every
method is compared on the same held-out loss (:func:`reach` - rollouts and wall time to a
target).
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from tuning import params as _params
from tuning.objective import make_loss


_SETUP: dict = {}


def _setup(problem, penalty: float = 1e3):
    """(x0, unravel, batched penalised loss, rollouts per candidate), cached per problem so
    that several baselines on one problem share the jitted function."""
    key = (id(problem), penalty)
    if key in _SETUP and _SETUP[key][0] is problem:
        return _SETUP[key][1]
    out = _setup_uncached(problem, penalty)
    _SETUP[key] = (problem, out)
    return out


def _setup_uncached(problem, penalty):
    plants, axes, n = problem.samples("train")
    x0 = _params.init_params(problem.free, problem.gains)
    flat0, unravel = ravel_pytree(x0)
    loss = make_loss(problem, axes)
    lam = jnp.zeros(len(problem.constraints))
    mu = 10.0

    @jax.jit
    def batch(X):
        def one(v):
            _, parts, _ = loss(unravel(v), plants, lam, mu)
            viol = sum((jax.nn.relu(c) for c in parts["constraints"].values()), 0.0)
            return parts["objective"] + penalty * viol
        return jax.vmap(one)(X)

    per = n * len(problem.tasks)
    return np.asarray(flat0), unravel, batch, per


def _finish(problem, name, best_x, hist, rollouts, wall, unravel, extra=None):
    from tuning.result import Result, versions

    gains = _params.to_gains(problem.free, problem.gains, unravel(jnp.asarray(best_x)))
    return Result(problem=problem.describe(), gains_initial=problem.gains, gains=gains, history=hist,
                  solver=dict(optimizer=name, rollouts=rollouts, wall_s=wall, **(extra or {})),
                  versions=versions(), seeds=dict(key_train=problem.key_train, key_heldout=problem.key_heldout))


_COMPILED: dict = {}


def _loop(problem, name, budget, ask, tell, per, pop, batch, unravel, extra=None):
    tc = time.perf_counter()
    d = len(ravel_pytree(_params.init_params(problem.free, problem.gains))[0])
    ck = (id(batch), pop, d)
    if ck not in _COMPILED or _COMPILED[ck][0] is not batch:
        _COMPILED[ck] = (batch, batch.lower(jnp.zeros((pop, d))).compile())
    batch = _COMPILED[ck][1]
    compile_s = time.perf_counter() - tc
    extra = dict(extra or {}, compile_s=compile_s)
    t0 = time.perf_counter()
    best, best_x, hist, used, gen = np.inf, None, [], 0, 0
    while used + pop * per <= budget:
        X = ask()
        f = np.asarray(batch(jnp.asarray(X)))
        f = np.where(np.isfinite(f), f, 1e30)
        used += pop * per
        i = int(np.argmin(f))
        if f[i] < best:
            best, best_x = float(f[i]), np.array(X[i])
        tell(X, f)
        hist.append(dict(iteration=gen, loss=best, objective=best, rollouts=used, x=best_x.tolist(),
                         wall=time.perf_counter() - t0, accepted=True, goals={}, constraints={}))
        gen += 1
    if best_x is None:
        raise ValueError(f"budget: {budget} rollouts is less than one generation ({pop * per})")
    return _finish(problem, name, best_x, hist, used, time.perf_counter() - t0, unravel, extra)


def random_search(problem, budget: int, *, scale: float = 0.5, popsize: int = 16, seed: int = 0):
    """x ~ x0 + scale N(0, I) in the unconstrained space (the first candidate is x0)."""
    flat0, unravel, batch, per = _setup(problem)
    rng = np.random.default_rng(seed)
    first = [True]

    def ask():
        X = flat0 + scale * rng.standard_normal((popsize, flat0.size))
        if first[0]:
            X[0] = flat0
            first[0] = False
        return X

    return _loop(problem, "random", budget, ask, lambda X, f: None, per, popsize, batch, unravel,
                 dict(scale=scale, popsize=popsize, seed=seed))


def cma_es(problem, budget: int, *, sigma0: float = 0.5, popsize: int | None = None, seed: int = 0):
    """CMA-ES (Hansen; pycma) started at x0 with step size ``sigma0``."""
    import cma

    flat0, unravel, batch, per = _setup(problem)
    opts = {"seed": seed + 1, "verbose": -9}
    if popsize is not None:
        opts["popsize"] = popsize
    es = cma.CMAEvolutionStrategy(flat0.tolist() if flat0.size > 1 else [float(flat0[0]), 0.0][:1] * 1,
                                  sigma0, opts) if flat0.size > 1 else None
    if es is None:  # pycma needs >= 2 dimensions: add a dummy coordinate
        es = cma.CMAEvolutionStrategy([float(flat0[0]), 0.0], sigma0, opts)
    pop = es.popsize
    d = flat0.size

    def ask():
        ask.last = es.ask()
        return np.asarray(ask.last)[:, :d]

    def tell(X, f):
        es.tell(ask.last, f.tolist())

    return _loop(problem, "cma-es", budget, ask, tell, per, pop, batch, unravel,
                 dict(sigma0=sigma0, popsize=pop, seed=seed))


def optuna_search(problem, budget: int, *, radius: float = 2.0, popsize: int = 16, seed: int = 0):
    """Optuna TPE over the box x0 ± radius (unconstrained space), asked in batches of
    ``popsize`` so that each batch is one batched rollout."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    flat0, unravel, batch, per = _setup(problem)
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=seed))
    study.enqueue_trial({f"x{i}": float(v) for i, v in enumerate(flat0)})
    trials = []

    def ask():
        trials.clear()
        X = np.empty((popsize, flat0.size))
        for j in range(popsize):
            t = study.ask()
            for i, v in enumerate(flat0):
                X[j, i] = t.suggest_float(f"x{i}", float(v - radius), float(v + radius))
            trials.append(t)
        return X

    def tell(X, f):
        for t, v in zip(trials, f):
            study.tell(t, float(v))

    return _loop(problem, "optuna-tpe", budget, ask, tell, per, popsize, batch, unravel,
                 dict(radius=radius, popsize=popsize, seed=seed))


# ----------------------------------------------------------------------------- fair comparison
_HELD: dict = {}


def heldout_scorer(problem):
    """jitted ``X (k, d) -> (objective (k,), constraints (k, C), stable_fraction (k,))`` on
    the held-out samples: the soft objective Σ w R(J) without multiplier or penalty terms."""
    key = id(problem)
    if key in _HELD and _HELD[key][0] is problem:
        return _HELD[key][1], _HELD[key][2]
    plants, axes, n = problem.samples("heldout")
    _, unravel = ravel_pytree(_params.init_params(problem.free, problem.gains))
    loss = make_loss(problem, axes)
    lam = jnp.zeros(len(problem.constraints))

    @jax.jit
    def score(X):
        def one(v):
            _, parts, nbad = loss(unravel(v), plants, lam, 1.0)
            c = jnp.stack([parts["constraints"][c.name] for c in problem.constraints]) \
                if problem.constraints else jnp.zeros(0)
            return parts["objective"], c, 1.0 - nbad / n
        return jax.vmap(one)(X)

    _HELD[key] = (problem, score, unravel)
    return score, unravel


def flat_x(problem, gains):
    """The flat unconstrained x of a gains pytree (as the baselines search it)."""
    return np.asarray(ravel_pytree(_params.init_params(problem.free, gains))[0])


def heldout_curve(problem, result, *, chunk: int = 16):
    """Held-out objective / constraints / stable fraction of every history entry's incumbent
    (a baseline's ``x``; a gradient run's iterate rebuilt from its ``gains``), with the
    cumulative rollouts and wall time (compile excluded) at that entry."""
    import jax.tree_util as jtu

    score, _ = heldout_scorer(problem)
    treedef = jtu.tree_structure(problem.gains)
    X, rollouts, wall = [], [], []
    per = problem.n_train * len(problem.tasks)
    for h in result.history:
        if "x" in h:
            X.append(np.asarray(h["x"], float))
            rollouts.append(h["rollouts"])
        else:
            leaves = [jnp.asarray(g) for g in h["gains"]]
            X.append(flat_x(problem, jtu.tree_unflatten(treedef, leaves)))
            rollouts.append((h["iteration"] + 1) * per)
        wall.append(h["wall"])
    X = np.stack(X)
    k = len(X)
    X = np.concatenate([X, np.repeat(X[-1:], (-k) % chunk, 0)])  # one compiled shape
    out = [score(jnp.asarray(X[i:i + chunk])) for i in range(0, len(X), chunk)]
    obj = np.concatenate([np.asarray(o[0]) for o in out])[:k]
    cons = np.concatenate([np.asarray(o[1]) for o in out])[:k]
    stab = np.concatenate([np.asarray(o[2]) for o in out])[:k]
    return dict(objective=obj.tolist(), constraint_max=(cons.max(axis=1) if cons.size else np.zeros(k)).tolist(),
                stable_fraction=stab.tolist(), rollouts=rollouts, wall=wall)


def reach(curve, target, *, feas_tol: float = 1e-3):
    """(rollouts, wall s) at the first incumbent whose held-out objective <= target, with
    every held-out constraint <= feas_tol and every held-out sample stable; (None, None)
    if never."""
    for o, c, s, r, w in zip(curve["objective"], curve["constraint_max"], curve["stable_fraction"],
                             curve["rollouts"], curve["wall"]):
        if o <= target and c <= feas_tol and s >= 1.0:
            return r, w
    return None, None
