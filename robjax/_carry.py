"""Initial ``lax.scan`` carries marked batched and tangent-carrying where the loop makes them so.

``lax.scan`` decides which carries are batched (under ``vmap``) and which carry a nonzero
tangent (under ``jvp``, ``grad``, ``vjp``) by a fixpoint: it transforms the whole body with
the initial carries' status and, when a carry comes out batched (or with a tangent) that went
in without, transforms the body again.  A rollout's initial state is usually neither (one x0
for every plant sample, independent of the gains being tuned) and becomes both after one
control period, so every transformation of a rollout ran twice, and a nested scan (the RK4
stages) once more per outer pass.  :func:`like` hands the loop its initial carry already
marked like the inputs (its ``anchors``), so each fixpoint closes in its first pass: on the
default robjax-tune computed-torque problem (RX-60, 16 samples, 300 RK4 steps) tracing the
loss and its gradient takes about half as long (loss 2.0 -> 1.0 s, gradient 6.5 -> 3.5 s on
2 CPU cores).

Values, and the compiled loop, are unchanged: the marked carry is ``where(p, x, x)`` (XLA
folds the select) with ``p`` a flag computed from the anchors, always True, and its tangent
is x's own (zero when x has none).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def _traced_leaves(anchors):
    out = []
    for a in jax.tree.leaves(anchors):
        if not isinstance(a, jax.core.Tracer):
            continue
        if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
            a = jax.random.key_data(a)
        out.append(a)
    return out


@jax.custom_jvp
def _mark(x, true, anchor):
    """x, batched where ``true`` is; its tangent goes through :func:`_mark_jvp`."""
    return jnp.where(true, x, x)


@_mark.defjvp
def _mark_jvp(primals, tangents):
    """x's tangent, written as select(true, dx, d anchor): linear in the anchor's tangent, so
    it is no symbolic zero whenever the anchor has one (JAX folds a zero tangent that reads no
    input tangent back to a symbolic zero), yet exactly dx, and the anchor's cotangent
    exactly zero (a select, not 0 *)."""
    x, true, anchor = primals
    dx, _, da = tangents
    return jnp.where(true, x, x), jnp.where(true, dx, jnp.broadcast_to(da.astype(dx.dtype), dx.shape))


def like(carry, anchors):
    """``carry`` (a pytree), equal in value, batched under ``vmap`` where any leaf of
    ``anchors`` is, and with a (zero) tangent under differentiation where any inexact leaf
    of ``anchors`` has one (module docstring).  Concrete anchors are ignored; with none
    traced, ``carry`` is returned as it is."""
    leaves = _traced_leaves(anchors)
    if not leaves:
        return carry
    flag = jnp.zeros((), bool)
    for a in leaves:
        flag = flag | jnp.any(a != a)
    true = flag | ~flag  # True, but traced: batched where any anchor is
    inexact = [jnp.sum(a) for a in leaves if jnp.issubdtype(a.dtype, jnp.inexact)]
    anchor = sum(inexact[1:], inexact[0]) if inexact else None

    def mark(x):
        x = jnp.asarray(x)
        if anchor is None or not jnp.issubdtype(x.dtype, jnp.inexact):
            return jnp.where(true, x, x)
        return _mark(x, true, anchor.astype(x.dtype))
    return jax.tree.map(mark, carry)
