"""A maximum whose derivative is a gather, for losses that are differentiated.

``jnp.max``'s derivative shares the cotangent among the entries equal to the maximum,
``g · 1[x = max x] / #{x = max x}``.  That equality compares the forward maximum with the
operand as the backward pass sees it; where XLA computes the operand twice (a fusion
duplicates the elementwise work that produces it into the backward pass, or recomputes it
after a loop) and the two computations round differently in the last bit, no entry equals the
maximum and the derivative is 0/0: NaN, even for a zero cotangent.  Seen in the tuner: the
peak error max |q_ref − q| of a vmapped rollout under ``jax.vjp`` with XLA:CPU at
``--xla_backend_optimization_level=0`` gave NaN rows, every sample counted diverged and the
gradient zero.  :func:`max_at_argmax` takes the value at ``argmax`` instead (the same value;
its derivative flows to the first maximiser, a valid subgradient, and has no division).
"""
from __future__ import annotations

import jax.numpy as jnp


def max_at_argmax(x, axis: int | None = None):
    """max(x) (over ``axis``, or every entry) as ``x[argmax x]``: d/dx is one-hot at the first
    maximiser.  NaN where x has a NaN (argmax points at it), as ``jnp.max``."""
    x = jnp.asarray(x)
    if axis is None:
        flat = jnp.ravel(x)
        return flat[jnp.argmax(flat)]
    k = jnp.expand_dims(jnp.argmax(x, axis=axis), axis)
    return jnp.squeeze(jnp.take_along_axis(x, k, axis=axis), axis)
