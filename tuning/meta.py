"""Meta-tuning: one set of gains (or a schedule, or a learned residual) trained over a
*distribution* of tasks and judged on tasks it never saw.

A :class:`tuning.Problem` already averages every rollout goal over its task set, so
training over a task distribution is a Problem whose ``tasks`` are draws from it:

    min_g  R_i [ (1/K) Σ_k J(g; P_i, τ_k) ],   τ_k ~ T (training tasks), P_i ~ P (training plants),

and the held-out check evaluates g on fresh draws τ'_k ~ T (another key) and on the
held-out plants.  This module adds what that needs:

* :func:`task_distribution` — K random point-to-point quintic moves (start and goal uniform
  in a box of configurations, start at rest), the same pytree structure for every draw;
  :func:`train_test_tasks` — training and unseen test tasks from independent keys.
* :func:`learnable_free` — the ``free`` mask of learned components: schedule and network
  parameters real and unconstrained, RBF centres and widths fixed, classical gains per the
  ``classical`` Param (default fixed).
* :func:`pair_metrics` — per (plant, task) RMS error, effort and peak torque of a gains
  pytree on any plants and tasks (for tables over unseen trajectories).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from robjax import metrics
from tuning import params as _params
from tuning.problem import Task


def task_distribution(key, n_tasks: int, lo, hi, duration: float, *, move_fraction: float = 0.8):
    """``n_tasks`` random quintic moves q0 -> qf, q0, qf ~ U(lo, hi) per joint, lasting
    ``move_fraction * duration`` (then held), each starting at rest on its reference."""
    from robjax.trajectory import quintic

    lo, hi = jnp.asarray(lo, float), jnp.asarray(hi, float)
    if lo.shape != hi.shape or lo.ndim != 1 or bool(jnp.any(hi < lo)):
        raise ValueError(f"lo and hi must be (n,) vectors with hi >= lo, got {lo}, {hi}")
    if not isinstance(n_tasks, int) or n_tasks < 1:
        raise ValueError(f"n_tasks must be a positive integer, got {n_tasks!r}")
    if not duration > 0 or not 0 < move_fraction <= 1:
        raise ValueError(f"duration must be positive and move_fraction in (0, 1], got {duration}, {move_fraction}")
    k0, k1 = jax.random.split(key)
    u0 = jax.random.uniform(k0, (n_tasks,) + lo.shape, dtype=lo.dtype)
    u1 = jax.random.uniform(k1, (n_tasks,) + lo.shape, dtype=lo.dtype)
    q0s, qfs = lo + (hi - lo) * u0, lo + (hi - lo) * u1
    return tuple(Task(quintic(q0, qf, move_fraction * duration), (q0, jnp.zeros_like(q0)))
                 for q0, qf in zip(q0s, qfs))


def train_test_tasks(seed: int, n_train: int, n_test: int, lo, hi, duration: float, **kw):
    """(training tasks, unseen test tasks) from the independent keys fold_in(key(seed), 0 / 1)."""
    key = jax.random.key(seed)
    return (task_distribution(jax.random.fold_in(key, 0), n_train, lo, hi, duration, **kw),
            task_distribution(jax.random.fold_in(key, 1), n_test, lo, hi, duration, **kw))


def learnable_free(gains, classical=None):
    """A ``tuning.params`` mask shaped like ``gains``: every MLP / schedule leaf
    ``real("full")``, except RBF centres and widths (fixed); every other (classical) gains
    leaf ``classical`` (default ``params.fixed()``).  Tuples (Sum gains) are mapped entrywise."""
    from robjax.control.schedule import MLPSchedule, RBFSchedule, ScheduleGains
    from robjax.nn import MLP

    classical = _params.fixed() if classical is None else classical
    learn = _params.real("full")

    def same(tree, p):
        return jax.tree.map(lambda _: p, tree)

    def mask(node):
        if isinstance(node, ScheduleGains):
            return ScheduleGains(same(node.base, classical), mask(node.schedule))
        if isinstance(node, RBFSchedule):
            return RBFSchedule(same(node.centers, _params.fixed()), same(node.widths, _params.fixed()),
                               same(node.weights, learn), same(node.bias, learn))
        if isinstance(node, (MLP, MLPSchedule)):
            return same(node, learn)
        if isinstance(node, tuple) and not hasattr(node, "_fields"):
            return tuple(mask(c) for c in node)
        return same(node, classical)

    return mask(gains)


def _stack(tasks):
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *tasks)


def pair_metrics_fn(problem):
    """jit-able ``f(gains, plants, tasks) -> dict of (n_plants, n_tasks)`` arrays (rms error,
    effort ∫‖τ‖², peak |τ_cmd|, diverged) for the problem's law, horizon and simulator
    options; ``plants`` batched on ``axes`` of :meth:`Problem.samples` (pass it as ``axes``)."""
    from tuning.objective import rollout

    def one(gains, plant, task):
        tr = rollout(problem, plant, gains, task)
        e = tr.q_ref - tr.q
        rms = metrics.rms_error(tr.t, e)
        peak_e = jnp.max(jnp.abs(e))
        bad = ~jnp.isfinite(rms) | (peak_e > problem.divergence_bound)
        if tr.diverged is not None:
            bad = bad | jnp.asarray(tr.diverged)
        return dict(rms=rms, effort=metrics.control_effort(tr.t, tr.tau),
                    peak_torque=jnp.max(jnp.abs(tr.tau_command)), diverged=bad)

    def f(gains, plants, tasks, axes=0):
        per_task = lambda p: jax.vmap(lambda t: one(gains, p, t))(tasks)  # noqa: E731
        if axes is None:
            return jax.tree.map(lambda a: a[None], per_task(plants))
        return jax.vmap(per_task, in_axes=(axes,))(plants)

    return f


_PAIR_CACHE: dict = {}


def _pair_jit(problem, axes):
    """The jitted pair-metrics function of ``problem`` (one per problem object and plant axes,
    so every gains pytree of one law family evaluated through it compiles once per shape)."""
    key = (id(problem), repr(axes))
    hit = _PAIR_CACHE.get(key)
    if hit is None or hit[0] is not problem:
        fn = pair_metrics_fn(problem)
        hit = (problem, jax.jit(lambda g, p, t: fn(g, p, t, axes)))
        _PAIR_CACHE[key] = hit
    return hit[1]


def pair_metrics(problem, gains, tasks, which: str = "heldout") -> dict:
    """Per (plant, task) metrics of ``gains`` on the problem's ``which`` plants and ``tasks``
    (a sequence of :class:`Task`): for each metric its (n_plants, n_tasks) ``samples`` and
    mean, CVaR_0.9 and worst over all pairs (plain floats), and the diverged fraction."""
    plants, axes, _ = problem.samples(which)
    out = _pair_jit(problem, axes)(gains, plants, _stack(tuple(tasks)))
    res = {}
    for k, v in out.items():
        v = np.asarray(v)
        if k == "diverged":
            res["diverged_fraction"] = float(np.mean(v))
            continue
        flat = jnp.asarray(v.ravel())
        res[k] = dict(mean=float(jnp.mean(flat)), cvar90=float(metrics.cvar(flat, 0.9)),
                      worst=float(jnp.max(flat)), samples=v.tolist())
    return res


__all__ = ["task_distribution", "train_test_tasks", "learnable_free", "pair_metrics", "pair_metrics_fn"]
