"""Unrolled LDL^T solve of a small symmetric positive-definite system M x = b.

For n <= :data:`MAX_UNROLLED` the factorisation is written out at trace time as scalar
arithmetic (Golub & Van Loan, *Matrix Computations*, 4th ed., alg. 4.1.2):

    D_j  = M_jj - sum_{k<j} L_jk^2 D_k,
    L_ij = (M_ij - sum_{k<j} L_ik L_jk D_k) / D_j          (i > j),

then L y = b, z = D^-1 y, L^T x = z.  No square roots, n reciprocals, about n^3/6 + 2 n^2
multiply-adds; every operation is elementwise, so under ``vmap`` it fuses with the code
around it instead of calling LAPACK's ``potrf`` / ``potrs`` once per batch element.
Differentiable like any elementwise code.  Larger n fall back to ``cho_factor`` /
``cho_solve``.
"""
from __future__ import annotations

import jax.numpy as jnp
from jax.scipy.linalg import cho_factor, cho_solve

from robjax import _scalar as s

MAX_UNROLLED = 7


def ldlt_factor_scalars(M):
    """(L, D^-1) of M = L D L^T (unit lower L), M as nested lists (lower triangle read)."""
    n = len(M)
    L = [[0.0] * n for _ in range(n)]
    LD = [[0.0] * n for _ in range(n)]  # L_jk D_k
    Dinv = [None] * n
    for j in range(n):
        dj = s.sub(M[j][j], s.add(*(s.mul(L[j][k], LD[j][k]) for k in range(j))))
        Dinv[j] = 1.0 / dj
        for i in range(j + 1, n):
            num = s.sub(M[i][j], s.add(*(s.mul(L[i][k], LD[j][k]) for k in range(j))))
            L[i][j] = s.mul(num, Dinv[j])
            LD[i][j] = s.mul(L[i][j], dj)
    return L, Dinv


def ldlt_solve_factored(L, Dinv, b):
    """x with L D L^T x = b from :func:`ldlt_factor_scalars` (b a list of scalars)."""
    n = len(b)
    y = []
    for i in range(n):
        y.append(s.sub(b[i], s.add(*(s.mul(L[i][k], y[k]) for k in range(i)))))
    z = [s.mul(yi, di) for yi, di in zip(y, Dinv)]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = s.sub(z[i], s.add(*(s.mul(L[k][i], x[k]) for k in range(i + 1, n))))
    return x


def ldlt_solve_scalars(M, b):
    """x with M x = b, M given as nested lists of scalars (its lower triangle is read) and b
    as a list; returns a list of scalars."""
    return ldlt_solve_factored(*ldlt_factor_scalars(M), b)


def solve_spd(M, b):
    """x = M^-1 b for a symmetric positive-definite (n, n) array M (unrolled LDL^T for
    n <= MAX_UNROLLED, Cholesky otherwise)."""
    n = b.shape[-1]
    if n > MAX_UNROLLED:
        return cho_solve(cho_factor(M), b)
    x = ldlt_solve_scalars([[M[i, j] for j in range(n)] for i in range(n)], [b[i] for i in range(n)])
    dtype = jnp.result_type(M, b)
    return jnp.stack([jnp.asarray(v, dtype) for v in x])
