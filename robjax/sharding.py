"""The sample axis across devices: Monte Carlo studies and tuning losses on many accelerators.

JAX's own machinery does the work (``jax.sharding.Mesh`` / ``NamedSharding`` and the GSPMD
partitioner behind ``jit``): the leading (sample) axis of every leaf of a batch is split over
a one-dimensional mesh ``("samples",)``, parameters (gains) are replicated, and ``jit`` of a
``vmap`` over samples runs each device's shard locally.  Reductions over samples (mean, CVaR,
max) are ordinary ``jnp`` reductions of the sharded array, so XLA inserts the cross-device
all-reduce / all-gather and the answer equals the single-device one up to floating-point
reassociation.  After ``jax.distributed.initialize()`` the same code spans hosts:
``jax.devices()`` lists every host's devices and :func:`shard_samples` builds the global
array with ``jax.make_array_from_callback`` (each process supplies its addressable shards
from the same, deterministically sampled, batch).

Sample counts that do not divide the device count are padded by repeating the last sample,
and a ``mask`` marks the real ones; the masked reductions here ignore the padding, so no
sample is counted twice.

    mesh = sample_mesh()                                   # all devices
    per_sample = map_samples(lambda p: ise_of(p, gains), plants, mesh=mesh)   # (n,)
    loss, grad = value_and_grad_over_samples(loss_i, gains, plants, reduce="cvar", mesh=mesh)

Communication per reduction is O(devices) scalars (mean, max) or the n per-sample values
(CVaR sorts the gathered vector), against O(n x horizon x state) of local compute: the
scaling estimate of ``experiments/`` uses exactly this ratio.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from robjax.uncertainty import fold_constant_leaves

AXIS = "samples"


def sample_mesh(devices=None) -> Mesh:
    """A 1-D mesh ``("samples",)``: ``devices`` None (all devices, every host), an int k (the
    first k), or a sequence of devices."""
    if devices is None:
        devs = jax.devices()
    elif isinstance(devices, int):
        if devices < 1 or devices > jax.device_count():
            raise ValueError(f"devices must be between 1 and {jax.device_count()}, got {devices}")
        devs = jax.devices()[:devices]
    else:
        devs = list(devices)
        if not devs:
            raise ValueError("devices must not be empty")
    return Mesh(np.asarray(devs), (AXIS,))


def _batch_size(tree) -> int:
    sizes = {int(np.shape(x)[0]) for x in jax.tree.leaves(tree) if np.ndim(x) > 0}
    if len(sizes) != 1:
        raise ValueError(f"batch leaves must share one leading (sample) axis, got sizes {sorted(sizes)}")
    return sizes.pop()


def pad_samples(tree, multiple: int):
    """Pad the leading axis of every leaf to a multiple of ``multiple`` by repeating the last
    sample (a physical plant, so padded rollouts stay finite); returns (padded, mask (m,))."""
    if not isinstance(multiple, int) or multiple < 1:
        raise ValueError(f"multiple must be a positive integer, got {multiple!r}")
    n = _batch_size(tree)
    m = int(math.ceil(n / multiple) * multiple)
    mask = np.arange(m) < n
    if m == n:
        return tree, jnp.asarray(mask)
    idx = np.minimum(np.arange(m), n - 1)
    return jax.tree.map(lambda x: jnp.asarray(x)[idx] if np.ndim(x) > 0 else x, tree), jnp.asarray(mask)


def shard_samples(tree, mesh: Mesh):
    """Place every leaf of a batch with its leading axis split over ``mesh`` (scalar leaves are
    replicated).  The leading axis must divide the mesh size (see :func:`pad_samples`)."""
    k = mesh.devices.size
    n = _batch_size(tree)
    if n % k:
        raise ValueError(f"the sample count {n} must be a multiple of the device count {k}; pad_samples first")

    def put(x):
        x = np.asarray(x) if not isinstance(x, jax.Array) else x
        spec = PartitionSpec(AXIS) if np.ndim(x) > 0 else PartitionSpec()
        sharding = NamedSharding(mesh, spec)
        if jax.process_count() == 1:
            return jax.device_put(x, sharding)
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])

    return jax.tree.map(put, tree)


def replicate(tree, mesh: Mesh):
    """Every leaf replicated on every device of ``mesh`` (gains, parameters)."""
    return jax.tree.map(lambda x: jax.device_put(x, NamedSharding(mesh, PartitionSpec())), tree)


def masked_mean(x, mask):
    """Mean of x over the real samples (mask True)."""
    w = mask.astype(x.dtype)
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.sum(w)


def masked_max(x, mask):
    return jnp.max(jnp.where(mask, x, -jnp.inf))


def masked_cvar(x, mask, alpha: float = 0.9):
    """CVaR_α over the real samples: the mean of the worst k of them, k from the real count n
    by the rule of :func:`robjax.metrics.cvar`; padded entries sort below every real one.
    ``mask`` may be traced."""
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"alpha must be in [0, 1), got {alpha}")
    n = jnp.sum(mask)
    k = jnp.maximum(1, jnp.ceil(jnp.round((1.0 - alpha) * n, 9)))
    low = jnp.min(jnp.where(mask, x, jnp.inf)) - 1.0  # finite: keeps the sort's gradient finite
    top = jnp.sort(jnp.where(mask, x, low))[::-1]
    return jnp.sum(jnp.where(jnp.arange(top.shape[0]) < k, top, 0.0)) / k


_REDUCE = {"mean": masked_mean, "max": masked_max}


def _reduce(values, mask, reduce, alpha):
    if reduce == "cvar":
        return masked_cvar(values, mask, alpha)
    if reduce not in _REDUCE:
        raise ValueError(f"reduce must be 'mean', 'cvar' or 'max', got {reduce!r}")
    return _REDUCE[reduce](values, mask)


def map_samples(fn, batch, *, mesh: Mesh | None = None, devices=None):
    """``vmap(fn)`` over the leading axis of ``batch`` with the samples sharded over ``mesh``
    (default: :func:`sample_mesh` of ``devices``); returns the per-sample outputs of the real
    samples (padding removed), as sharded arrays.  Leaves equal in every sample are folded in
    as constants (:func:`robjax.uncertainty.fold_constant_leaves`)."""
    mesh = sample_mesh(devices) if mesh is None else mesh
    n = _batch_size(batch)
    fn, batch = fold_constant_leaves(fn, batch)
    padded, _ = pad_samples(batch, mesh.devices.size)
    out = jax.jit(jax.vmap(fn))(shard_samples(padded, mesh))
    return jax.tree.map(lambda y: y[:n], out)


def monte_carlo_summary(fn, batch, *, mesh: Mesh | None = None, devices=None, alpha: float = 0.9) -> dict:
    """Per-sample scalar ``fn(sample)`` over a sharded batch, summarised: mean, CVaR_α, max,
    and the count of non-finite values (diverged samples are not averaged in silently)."""
    mesh = sample_mesh(devices) if mesh is None else mesh
    fn, batch = fold_constant_leaves(fn, batch)
    padded, mask = pad_samples(batch, mesh.devices.size)

    @jax.jit
    def run(b):
        v = jax.vmap(fn)(b)
        finite = jnp.isfinite(v) & mask
        safe = jnp.where(finite, v, 0.0)
        return dict(mean=masked_mean(safe, finite), cvar=masked_cvar(safe, finite, alpha),
                    max=masked_max(safe, finite), nonfinite=jnp.sum(mask & ~jnp.isfinite(v)))

    return jax.tree.map(lambda x: x.item(), run(shard_samples(padded, mesh)))


def value_and_grad_over_samples(loss_per_sample, params, batch, *, reduce: str = "mean",
                                alpha: float = 0.9, mesh: Mesh | None = None, devices=None):
    """(L, ∇L) of L(θ) = reduce_i loss_per_sample(θ, sample_i) with the samples sharded over
    ``mesh`` and θ replicated; ``reduce`` is "mean", "cvar" (CVaR_α) or "max".  Equal to the
    single-device value and gradient up to reassociation."""
    mesh = sample_mesh(devices) if mesh is None else mesh
    per_sample, batch = fold_constant_leaves(lambda sample: sample, batch)
    padded, mask = pad_samples(batch, mesh.devices.size)
    mask_np = np.asarray(mask)

    def total(theta, b):
        v = jax.vmap(lambda s: loss_per_sample(theta, per_sample(s)))(b)
        return _reduce(v, mask_np, reduce, alpha)

    vg = jax.jit(jax.value_and_grad(total))
    return vg(replicate(params, mesh), shard_samples(padded, mesh))


__all__ = [
    "AXIS", "sample_mesh", "pad_samples", "shard_samples", "replicate", "masked_mean", "masked_max",
    "masked_cvar", "map_samples", "monte_carlo_summary", "value_and_grad_over_samples",
]
