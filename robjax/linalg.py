"""Small linear-algebra kernels shared by control laws and designs (a layer below both).

* :func:`lyap` — P with AᵀP + PA = −Q (taghirad ch. 6, robust / adaptive inverse
  dynamics: "Use Lyapunov matrix equation AᵀP + PA = −Q").
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from robjax._checks import is_concrete, n_by_n_matrix, square_matrix


@jax.jit
def solve_lyapunov(A, Q):
    """Unchecked kernel of :func:`lyap`: AᵀP + PA = −Q by the Kronecker form (I⊗Aᵀ + Aᵀ⊗I) vec P = −vec Q (row-major vec)."""
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    L = jnp.kron(A.T, eye) + jnp.kron(eye, A.T)
    return jnp.linalg.solve(L, -Q.reshape(-1)).reshape(n, n)


def lyap(A, Q):
    """P solving the continuous Lyapunov equation AᵀP + PA = −Q.

    The solution is unique iff λ_i(A) + λ_j(A) ≠ 0 for all i, j; for Hurwitz A and
    Q = Qᵀ > 0, P = Pᵀ > 0 and V = xᵀPx is a Lyapunov function (taghirad ch. 6, robust
    inverse dynamics: "If ∃ a symmetric positive definite matrix P for any symmetric
    positive definite Q such that AᵀP + PA = −Q, the linear subsystem is stable").

    Solved as one linear system in the n² unknowns (exact, differentiable by JAX's
    linear-solve rules; cost O(n⁶), meant for the small state dimensions of a
    manipulator's joints).  Note the convention: ``scipy.linalg.solve_continuous_lyapunov(A.T, -Q)``.
    """
    A = square_matrix("A", A)
    n = A.shape[0]
    Q = n_by_n_matrix("Q", Q, n)
    if is_concrete(A):
        ev = np.linalg.eigvals(np.asarray(A, dtype=float))
        gap = np.abs(ev[:, None] + ev[None, :]).min()
        if gap <= 1e-10 * max(1.0, np.abs(ev).max()):
            raise ValueError(f"A has eigenvalues with λ_i + λ_j = 0 ({ev}); the Lyapunov equation is singular")
    dtype = jnp.result_type(A, Q)
    return solve_lyapunov(A.astype(dtype), Q.astype(dtype))
