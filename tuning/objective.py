"""The loss of a :class:`~tuning.problem.Problem` and its gradient, robust to divergence.

Per sample i the goal vector J_i = [J_1(g; P_i), ..., J_K(g; P_i)] is computed by batched
rollouts (vmap over tasks and samples).  A sample is *diverged* when J_i or its peak error
is non-finite or the peak error exceeds ``divergence_bound``; its goals are replaced by the
goals' finite ``penalty`` values and its gradient by 0.  The gradient is assembled per
sample,

    ∇L = Σ_i [∂L/∂J_i]ᵀ ∇_x J_i      (rows with non-finite ∇_x J_i dropped),

with one forward and one backward pass (``jax.vjp`` with respect to x broadcast over the
samples), so a NaN in one sample never reaches the gains (STYLE.md: make the unsafe branch
safe first).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import lax
from jax.flatten_util import ravel_pytree

from tuning import params as _params


def sample_key(key, *trees):
    """``key`` folded with a hash of the floating-point leaves of ``trees`` (a plant sample and
    a task): each sample and task draws its own sensor noise and disturbance, and the same
    sample draws the same at every iteration (common random numbers), whichever path (tuning,
    evaluation, baselines, Monte Carlo chunks) rolls it out and whatever its index.

        h ← 1000003 h + Σ_j (2j + 1) bits_f32(leaf_j)  (mod 2³², leaf by leaf, h = 0 first)
    """
    h = jnp.zeros((), jnp.uint32)
    for leaf in jax.tree.leaves(trees):
        a = jnp.asarray(leaf)
        if not jnp.issubdtype(a.dtype, jnp.floating):
            continue
        bits = jax.lax.bitcast_convert_type(jax.lax.stop_gradient(a).astype(jnp.float32), jnp.uint32).ravel()
        h = h * jnp.uint32(1000003) + jnp.sum(bits * (2 * jnp.arange(bits.size, dtype=jnp.uint32) + 1), dtype=jnp.uint32)
    return jax.random.fold_in(key, h)


def rollout(problem, plant, gains, task):
    """One closed-loop Trajectory of ``task`` on ``plant`` with the problem's backend; with
    sensor noise or a disturbance in ``problem.sim`` its key is :func:`sample_key` of the
    sample and the task (not one noise sequence shared by every sample)."""
    kw = dict(dt=problem.dt, steps=problem.steps, **problem.sim)
    if kw.get("noise") is not None and kw.get("key") is not None:
        kw["key"] = sample_key(kw["key"], plant, task)
    if problem.backend == "mjx":
        from robjax.mjx import simulate_mjx
        return simulate_mjx(plant, problem.law, gains, task.reference, task.x0, **kw)
    from robjax.simulate import simulate
    return simulate(plant, problem.law, gains, task.reference, task.x0, **kw)


def control_period(problem) -> float:
    return problem.dt * problem.sim.get("control_every", 1)


def sample_values_raw(problem, x, plant, goals=None, task=None):
    """(J (K,), peak error) of one plant sample for free parameters ``x`` (every goal of the
    problem, soft then constrained, unless ``goals``; all tasks unless one ``task``)."""
    goals = problem.all_goals if goals is None else goals
    gains = _params.to_gains(problem.free, problem.gains, x)
    tasks = problem.stacked_tasks if task is None else jax.tree.map(lambda a: a[None], task)
    roll = [g for g in goals if g.kind == "rollout"]
    vals = {}

    def per_task(t):  # the rollout also gives the peak error used to detect divergence (not
        tr = rollout(problem, plant, gains, t)  # differentiated: robjax._max says why it must not be)
        return [jnp.asarray(g.fn(tr, gains)) for g in roll], lax.stop_gradient(jnp.max(jnp.abs(tr.q_ref - tr.q)))

    outs, peaks = jax.vmap(per_task)(tasks)
    for g, v in zip(roll, outs):
        vals[g.name] = jnp.mean(v, axis=0)
    peak = jnp.max(peaks)
    for g in goals:
        if g.kind == "model":
            vals[g.name] = jnp.asarray(g.fn(plant, problem.law, gains, problem.equilibrium,
                                            control_period(problem)))
    return jnp.stack([vals[g.name] for g in goals]), peak


def perturbed_fields(problem):
    """The plant fields the problem's uncertainty perturbs (None: not known, e.g. a callable)."""
    from robjax import uncertainty as unc

    return unc.perturbed_fields(problem.uncertainty) if isinstance(problem.uncertainty, unc.Spec) else None


def fold_nominal(problem, plants, axes):
    """(plants, axes) with every field the uncertainty leaves alone taken from the nominal
    plant (concrete: constant-folded at trace time, and the kinematics of a serial chain stay
    closed over, so :mod:`robjax.dynamics` keeps its unrolled path) and unbatched (axis None);
    the perturbed fields stay the batch's.  Same values: those fields equal the nominal's in
    every sample.  Any other batch (a callable uncertainty, MJX) is returned as it is."""
    fields = perturbed_fields(problem)
    nominal = problem.plant
    if fields is None or axes != 0 or problem.backend != "analytic" or not dataclasses.is_dataclass(nominal):
        return plants, axes
    leaves = [f.name for f in dataclasses.fields(nominal) if not f.metadata.get("static")]
    folded = dataclasses.replace(nominal, **{f: getattr(plants, f) for f in leaves if f in fields})
    in_axes = dataclasses.replace(nominal, **{f: (0 if f in fields else None) for f in leaves})
    return folded, in_axes


def batched_values(problem, x, plants, axes):
    """(J (n, K), peak (n,)) over a batch of plants (``axes`` None: the nominal plant, n=1)."""
    plants, axes = fold_nominal(problem, plants, axes)
    if axes is None:
        v, p = sample_values_raw(problem, x, plants)
        return v[None], p[None]
    return jax.vmap(lambda p: sample_values_raw(problem, x, p), in_axes=(axes,))(plants)


def penalties(problem):
    return jnp.asarray([g.penalty for g in problem.all_goals])


def diverged(problem, vals, peak):
    return (~jnp.all(jnp.isfinite(vals), axis=-1)) | ~jnp.isfinite(peak) | (peak > problem.divergence_bound)


def sanitize(problem, vals, peak):
    bad = diverged(problem, vals, peak)
    return jnp.where(bad[:, None], penalties(problem)[None, :], jnp.where(jnp.isfinite(vals), vals, 0.0)), bad


def aggregate(problem, vals, lam, mu):
    """(loss, parts) from sanitized per-sample goals ``vals`` (n, K): parts holds each goal's
    risk aggregate, each constraint's value C_c and the soft objective."""
    G = len(problem.goals)
    goals = {}
    soft = 0.0
    for k, g in enumerate(problem.goals):
        a = problem.risk_of(g)(vals[:, k])
        goals[g.name] = a
        soft = soft + g.weight * a
    cons = {}
    al = 0.0
    for c_i, c in enumerate(problem.constraints):
        v = problem.risk_of(c)(vals[:, G + c_i]) - c.upper
        cons[c.name] = v
        target = v + c.backoff  # the multiplier iteration aims inside the bound by the backoff
        al = al + (jax.nn.relu(lam[c_i] + mu * target) ** 2 - lam[c_i] ** 2) / (2.0 * mu)
    return soft + al, dict(objective=soft, goals=goals, constraints=cons)


def per_sample_copies(x, n):
    """x with a leading axis of ``n`` copies (broadcast): one set of free parameters per
    sample, so that a VJP or JVP through :func:`per_sample_values` is per sample."""
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + a.shape), x)


def per_sample_values(problem, plants, axes):
    """``per(xs) -> (J (n, K), peak (n,))``: every sample's goals for its own copy of the free
    parameters (``xs``: x with a leading sample axis), what :func:`make_loss_and_grad`
    differentiates (one row of the per-sample gradient each)."""
    plants, in_axes = fold_nominal(problem, plants, axes)
    if in_axes is None:
        return lambda xs: jax.vmap(lambda xi: sample_values_raw(problem, xi, plants))(xs)
    return lambda xs: jax.vmap(lambda xi, p: sample_values_raw(problem, xi, p), in_axes=(0, in_axes))(xs, plants)


def make_loss_and_grad(problem, axes, n, n_real=None, mode="reverse"):
    """``f(x, plants, lam, mu) -> (loss, parts, grad, n_diverged)`` over ``n`` samples (jit it).
    With ``n_real < n`` the last ``n - n_real`` samples are padding (sharding over devices):
    they are rolled out but left out of the risk aggregates, the gradient and the count.

    ``mode``: "reverse" (one backward pass, ``jax.vjp``) or "forward" (the per-sample
    Jacobian ∇_x J_i by ``jax.jvp`` along the p basis directions of x, batched: p tangents
    ride through one forward pass; cheaper than reverse mode where p is small and the pass is
    launch- or overhead-bound, as at tuning batch sizes)."""
    n_real = n if n_real is None else n_real
    if mode not in ("reverse", "forward"):
        raise ValueError(f"mode must be 'reverse' or 'forward', got {mode!r}")

    def f(x, plants, lam, mu):
        per = per_sample_values(problem, plants, axes)
        xs = per_sample_copies(x, n)
        if mode == "reverse":
            (vals, peak), vjp = jax.vjp(per, xs)
        else:  # tangents e_j broadcast over the samples: jac[j] = d(vals)/d x_j per sample
            flat, unravel = ravel_pytree(x)
            basis = jnp.eye(flat.size, dtype=flat.dtype)

            def along(e):
                t = per_sample_copies(unravel(e), n)
                return jax.jvp(per, (xs,), (t,))

            (vals, peak), (jac, _) = jax.vmap(along, out_axes=(None, 0))(basis)
        clean, bad = sanitize(problem, vals, peak)
        real = jnp.arange(n) < n_real
        (loss, parts), cot = jax.value_and_grad(lambda v: aggregate(problem, v[:n_real], lam, mu), has_aux=True)(clean)
        cot = jnp.where(bad[:, None] | ~real[:, None], 0.0, cot)
        if mode == "reverse":
            rows = vjp((cot, jnp.zeros_like(peak)))[0]
        else:  # rows[i] = Σ_k cot[i, k] ∇_x J_ik, shaped like x per sample
            rows = jax.vmap(unravel)(jnp.einsum("jik,ik->ij", jac, cot))
        ok = jnp.ones((n,), bool)
        for r in jax.tree.leaves(rows):
            ok = ok & jnp.all(jnp.isfinite(r.reshape(n, -1)), axis=1)
        grad = jax.tree.map(lambda r: jnp.sum(jnp.where(ok.reshape((n,) + (1,) * (r.ndim - 1)), r, 0.0), 0), rows)
        return loss, parts, grad, jnp.sum(real & bad) + jnp.sum(real & ~ok & ~bad)
    return f


def make_loss(problem, axes, n_real=None):
    """``f(x, plants, lam, mu) -> (loss, parts, n_diverged)`` (forward only; jit/vmap it);
    ``n_real``: as :func:`make_loss_and_grad` (the samples after it are padding)."""
    def f(x, plants, lam, mu):
        vals, peak = batched_values(problem, x, plants, axes)
        clean, bad = sanitize(problem, vals, peak)
        loss, parts = aggregate(problem, clean[:n_real], lam, mu)
        return loss, parts, jnp.sum(bad[:n_real])
    return f
