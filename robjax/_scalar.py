"""Trace-time scalar algebra with structural zeros, for unrolled small-n kernels.

The fast paths (:mod:`robjax.plants._unrolled`, :mod:`robjax._ldlt`) write rigid-body
algorithms as straight-line code over *scalars*: each quantity is either a JAX scalar (a
batch vector once ``vmap`` adds the batch axis) or a Python ``float``.  A Python float is a
constant known at trace time; ``0.0`` and ``1.0`` are pruned (``0 * x = 0``, ``1 * x = x``,
``0 + x = x``), so structural zeros (the joint axis z = (0, 0, 1), a massless link, a DH
parameter that is exactly zero in a constant plant) cost nothing in the compiled graph.  XLA
cannot do this itself: ``x * 0`` is not ``0`` under IEEE rules (NaN, inf), so it keeps it.

Every operation is elementwise, so the whole graph fuses into one loop over the batch.
Vectors are 3-tuples, matrices 3-tuples of rows.
"""
from __future__ import annotations

import math
import operator

import jax.numpy as jnp
import numpy as np
from jax import lax


def _lax_operands(a, b):
    """(a, b) as ``lax`` takes them (one dtype and shape), or None where only the operators'
    promotion applies.  ``lax.mul`` etc. bind the primitive directly; the operators
    ``a * b`` go through ``jnp.multiply``, a jitted ufunc traced and inlined at every call
    (Puma 560 rollout gradient: ~2,800 of them, ~15 % of its trace time).  A Python float
    becomes a constant of the array's dtype, as the operators' weak typing makes it, unless
    the array is weakly typed itself (then the operators decide)."""
    if type(a) is float:
        return (_constant_like(a, b), b) if _strong_inexact(b) else None
    if type(b) is float:
        return (a, _constant_like(b, a)) if _strong_inexact(a) else None
    if _inexact_array(a) and getattr(b, "dtype", None) == a.dtype and a.shape == b.shape:
        return a, b
    return None


def _inexact_array(x) -> bool:
    return getattr(x, "dtype", None) is not None and jnp.issubdtype(x.dtype, jnp.inexact)


def _strong_inexact(x) -> bool:
    """An inexact tracer or array that is not weakly typed (numpy arrays have no aval: False)."""
    aval = getattr(x, "aval", None)
    return aval is not None and not aval.weak_type and _inexact_array(x)


def _constant_like(c: float, x):
    return np.asarray(c, x.dtype)


def _binary(fast, slow, a, b):
    ops = _lax_operands(a, b)
    return slow(a, b) if ops is None else fast(*ops)


def _unary(fast, slow, x):
    return fast(x) if _inexact_array(x) else slow(x)


def is_zero(x) -> bool:
    return type(x) is float and x == 0.0


def is_one(x) -> bool:
    return type(x) is float and x == 1.0


def mul(a, b):
    if is_zero(a) or is_zero(b):
        return 0.0
    if is_one(a):
        return b
    if is_one(b):
        return a
    return _binary(lax.mul, operator.mul, a, b)


def add(*xs):
    out = 0.0
    for x in xs:
        if is_zero(x):
            continue
        out = x if is_zero(out) else _binary(lax.add, operator.add, out, x)
    return out


def neg(a):
    if is_zero(a):
        return 0.0
    return -a if type(a) is float else _unary(lax.neg, operator.neg, a)


def sub(a, b):
    if is_zero(b):
        return a
    if is_zero(a):
        return neg(b)
    return _binary(lax.sub, operator.sub, a, b)


def cos(x):
    return math.cos(x) if type(x) is float else _unary(lax.cos, jnp.cos, x)


def sin(x):
    return math.sin(x) if type(x) is float else _unary(lax.sin, jnp.sin, x)


def vadd(*vs):
    return tuple(add(*c) for c in zip(*vs))


def vsub(a, b):
    return tuple(sub(x, y) for x, y in zip(a, b))


def vscale(s, v):
    return tuple(mul(s, x) for x in v)


def dot(a, b):
    return add(*(mul(x, y) for x, y in zip(a, b)))


def cross(a, b):
    return (
        sub(mul(a[1], b[2]), mul(a[2], b[1])),
        sub(mul(a[2], b[0]), mul(a[0], b[2])),
        sub(mul(a[0], b[1]), mul(a[1], b[0])),
    )


def matvec(A, v):
    return tuple(dot(row, v) for row in A)


def matmul(A, B):
    cols = tuple(zip(*B))
    return tuple(tuple(dot(row, c) for c in cols) for row in A)


def transpose(A):
    return tuple(zip(*A))


def sym(I6):
    """Symmetric 3x3 from (xx, xy, xz, yy, yz, zz)."""
    xx, xy, xz, yy, yz, zz = I6
    return ((xx, xy, xz), (xy, yy, yz), (xz, yz, zz))


def sym6(I):
    """(xx, xy, xz, yy, yz, zz) of a symmetric 3x3."""
    return (I[0][0], I[0][1], I[0][2], I[1][1], I[1][2], I[2][2])


def constant(x, snap: float = 0.0):
    """A concrete scalar as a Python float (pruned when 0 or 1; values within ``snap`` of
    0 or +-1 are snapped, e.g. cos(pi/2) = 6e-17 -> 0); a traced one unchanged."""
    if type(x) is float:
        v = x
    else:
        return x
    for target in (0.0, 1.0, -1.0):
        if abs(v - target) <= snap:
            return target
    return v
