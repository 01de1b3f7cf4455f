"""State feedback for linear(ised) models ẋ = A x + B u, u = −K x: pole placement, LQR, Lyapunov.

* :func:`place` — K with eig(A − BK) = poles (multi-input), by the Kautsky–Nichols–Van
  Dooren robust assignment (method 0): each closed-loop eigenvector is chosen in its
  admissible subspace to make the eigenvector matrix as well conditioned as possible.
* :func:`lqr` / :func:`care` — the stabilising solution P of the continuous algebraic
  Riccati equation AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0 and K = R⁻¹ Bᵀ P.
* :func:`lyap` — P with AᵀP + PA = −Q (taghirad ch. 6, robust / adaptive inverse
  dynamics: "Use Lyapunov matrix equation AᵀP + PA = −Q").
* :func:`equilibrium_gains` — the rx60 paper's linear control about an equilibrium,
  V = K1 φ + K2 φ̇ with K1 = −J Λ2 + ∂G/∂θ, K2 = −J Λ1 (its eq. 17), and
  :func:`equilibrium_design` computing J and ∂G/∂θ from a plant model.

All are pure JAX (``jit``/``vmap``) and differentiable.  Value checks (finite, shapes,
R positive definite, controllability, pole multiplicity) run only when the arguments
are concrete, and raise ``ValueError`` naming the argument.
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from robjax._checks import as_float_array, is_concrete, require_finite
from robjax._checks import square_matrix as _square
from robjax._checks import n_by_n_matrix as _n_by_n
from robjax.control.gains import EquilibriumGains
from robjax.linalg import lyap, solve_lyapunov  # noqa: F401  (lyap is part of design's API)
from robjax import dynamics as dyn
from robjax.design.joint_gains import lambda_from_poles


# ----------------------------------------------------------------------------- checks


def _input_matrix(B, n):
    B = as_float_array("B", B)
    if B.ndim == 1:
        B = B[:, None]
    if B.ndim != 2 or B.shape[0] != n or B.shape[1] == 0:
        raise ValueError(f"B must have shape ({n}, m) with m >= 1, got shape {tuple(B.shape)}")
    require_finite("B", B)
    return B


def _symmetric(name, X, n, *, definite: bool, semi: bool = False):
    X = as_float_array(name, X)
    if X.ndim == 0 and n == 1:
        X = X.reshape(1, 1)
    X = _n_by_n(name, X, n)
    if is_concrete(X):
        a = np.asarray(X, dtype=float)
        scale = max(1.0, float(np.abs(a).max()))
        if not np.allclose(a, a.T, rtol=1e-6, atol=1e-9 * scale):
            raise ValueError(f"{name} must be symmetric, got {a}")
        ev = np.linalg.eigvalsh(0.5 * (a + a.T))
        if definite and ev[0] <= 1e-12 * max(1.0, abs(ev[-1])):
            raise ValueError(f"{name} must be positive definite, eigenvalues {ev}")
        if semi and ev[0] < -1e-9 * max(1.0, abs(ev[-1])):
            raise ValueError(f"{name} must be positive semi-definite, eigenvalues {ev}")
    return 0.5 * (X + X.T)


def _uncontrollable_modes(A, B):
    """Eigenvalues μ of A where the PBH matrix [A − μI, B] loses rank (numpy, concrete only)."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    scale = max(1.0, np.linalg.norm(np.hstack([A, B]), 2))
    bad = []
    for mu in np.linalg.eigvals(A):
        s = np.linalg.svd(np.hstack([A - mu * np.eye(n), B]), compute_uv=False)
        if s[-1] <= 1e-10 * scale:
            bad.append(mu)
    return bad


def _sym(X):
    return 0.5 * (X + jnp.swapaxes(X, -1, -2))


# ----------------------------------------------------------------------------- Lyapunov


# ----------------------------------------------------------------------------- Riccati


def _matrix_sign(H, maxiter=100):
    """sign(H) by the Newton iteration Z ← (μZ + (μZ)⁻¹)/2 with determinant scaling μ = |det Z|^(−1/N)."""
    N = H.shape[0]
    tol = 10.0 * N * jnp.finfo(H.dtype).eps

    def body(state):
        k, Z, _ = state
        Zi = jnp.linalg.inv(Z)
        _, logdet = jnp.linalg.slogdet(Z)
        mu = jnp.exp(-logdet / N)
        Z_scaled = 0.5 * (mu * Z + Zi / mu)
        Z_plain = 0.5 * (Z + Zi)
        diff_plain = jnp.linalg.norm(Z_plain - Z, 1) / jnp.linalg.norm(Z_plain, 1)
        # scale while far from convergence; plain Newton near it (quadratic convergence)
        Z_new = jnp.where(diff_plain > 1e-2, Z_scaled, Z_plain)
        diff = jnp.linalg.norm(Z_new - Z, 1) / jnp.linalg.norm(Z_new, 1)
        return k + 1, Z_new, diff

    def cond(state):
        k, _, diff = state
        return (k < maxiter) & (diff > tol)

    _, Z, _ = lax.while_loop(cond, body, (0, H, jnp.asarray(jnp.inf, H.dtype)))
    return Z


@partial(jax.jit, static_argnames="refine")
def _care_solve(A, B, Q, R, refine=3):
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    S = _sym(B @ jnp.linalg.solve(R, B.T))
    H = jnp.block([[A, -S], [-Q, -A.T]])
    W = _matrix_sign(H)
    # the stable invariant subspace span[I; P] is the null space of W + I
    lhs = jnp.concatenate([W[:n, n:], W[n:, n:] + eye], axis=0)
    rhs = -jnp.concatenate([W[:n, :n] + eye, W[n:, :n]], axis=0)
    P = _sym(jnp.linalg.lstsq(lhs, rhs)[0])
    # Newton–Kleinman refinement: (A − SP_k)ᵀ P + P (A − SP_k) = −(Q + P_k S P_k)
    for _ in range(refine):
        P = _sym(solve_lyapunov(A - S @ P, Q + P @ S @ P))
    return P


@jax.custom_jvp
def _care(A, B, Q, R):
    return _care_solve(A, B, Q, R)


@_care.defjvp
def _care_jvp(primals, tangents):
    # Implicit function theorem on F(P) = AᵀP + PA − PSP + Q = 0 with A_cl = A − SP:
    # A_clᵀ dP + dP A_cl = −(dAᵀP + P dA − P dS P + dQ),  dS = dB R⁻¹Bᵀ + B R⁻¹dBᵀ − B R⁻¹ dR R⁻¹Bᵀ.
    P = _care(*primals)
    return P, _care_tangent(*primals, P, *tangents)


@jax.jit
def _care_tangent(A, B, Q, R, P, dA, dB, dQ, dR):
    RiBt = jnp.linalg.solve(R, B.T)
    Acl = A - B @ RiBt @ P
    dS = dB @ RiBt + RiBt.T @ dB.T - RiBt.T @ dR @ RiBt
    rhs = dA.T @ P + P @ dA - P @ dS @ P + dQ
    return _sym(solve_lyapunov(Acl, rhs))


def _check_stabilising(A, B, P, K):
    if not all(is_concrete(x) for x in (A, B, P, K)):
        return
    Pn, Kn = np.asarray(P), np.asarray(K)
    ok = np.all(np.isfinite(Pn)) and np.all(np.isfinite(Kn))
    if ok:
        ev = np.linalg.eigvals(np.asarray(A) - np.asarray(B) @ Kn)
        ok = np.all(ev.real < 0)
    if not ok:
        raise ValueError(
            "no stabilising solution of the Riccati equation: (A, B) must be stabilisable and "
            "(Q, A) without unobservable modes on the imaginary axis"
        )


def _riccati_inputs(A, B, Q, R):
    A = _square("A", A)
    n = A.shape[0]
    B = _input_matrix(B, n)
    Q = _symmetric("Q", Q, n, definite=False, semi=True)
    R = _symmetric("R", R, B.shape[1], definite=True)
    if is_concrete(A) and is_concrete(B):
        modes = [mu for mu in _uncontrollable_modes(A, B) if mu.real >= 0]
        if modes:
            raise ValueError(f"(A, B) is not stabilisable: uncontrollable modes {np.asarray(modes)}")
    dtype = jnp.result_type(A, B, Q, R)
    return tuple(x.astype(dtype) for x in (A, B, Q, R))


def care(A, B, Q, R):
    """Stabilising solution P of AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0 (continuous-time ARE).

    Solved by the matrix sign function of the Hamiltonian [[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]]
    (its stable invariant subspace is span[I; P]), refined by Newton–Kleinman steps
    (A − SP_k)ᵀP + P(A − SP_k) = −(Q + P_k S P_k), S = BR⁻¹Bᵀ.  Pure jnp (runs on
    accelerators, where no Schur decomposition is available).
    Differentiable: a ``custom_jvp`` by the implicit function theorem, the tangent
    dP solving the Lyapunov equation A_clᵀ dP + dP A_cl = −(dAᵀP + P dA − P dS P + dQ);
    reverse mode follows by transposition.  Q and R are symmetrised.
    """
    A, B, Q, R = _riccati_inputs(A, B, Q, R)
    P = _care(A, B, Q, R)
    _check_stabilising(A, B, P, jnp.linalg.solve(R, B.T @ P))
    return P


class LQRResult(NamedTuple):
    """K = R⁻¹BᵀP (u = −Kx) and the Riccati solution P."""

    K: jax.Array
    P: jax.Array


def lqr(A, B, Q, R) -> LQRResult:
    """Continuous-time LQR: minimise ∫ xᵀQx + uᵀRu dt for ẋ = Ax + Bu, giving u = −Kx.

    K = R⁻¹ Bᵀ P with P the stabilising solution of AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0
    (see :func:`care`; same convention as ``control.lqr``, which returns (K, P, E)).
    Differentiable in A, B, Q, R (implicit function theorem through the Lyapunov equation).
    Q must be symmetric positive semi-definite and R symmetric positive definite.
    """
    A, B, Q, R = _riccati_inputs(A, B, Q, R)
    P = _care(A, B, Q, R)
    K = jnp.linalg.solve(R, B.T @ P)
    _check_stabilising(A, B, P, K)
    return LQRResult(K=K, P=P)


# ----------------------------------------------------------------------------- pole placement


_REAL_POLE_RTOL = 1e-8  # |Im λ| below this (relative) counts as a real pole


def _pair_conjugates(lam, tol):
    """partner[j] = index of conj(lam_j) (itself for real poles); leaders have Im > 0."""
    n = lam.shape[0]
    leader = lam.imag > tol
    follower = lam.imag < -tol
    big = jnp.asarray(jnp.inf, lam.real.dtype)
    order_l = jnp.lexsort((jnp.where(leader, jnp.abs(lam.imag), big), jnp.where(leader, lam.real, big)))
    order_f = jnp.lexsort((jnp.where(follower, jnp.abs(lam.imag), big), jnp.where(follower, lam.real, big)))
    k = jnp.arange(n)
    n_lead = jnp.sum(leader)
    partner = jnp.arange(n)
    partner = partner.at[order_l].set(jnp.where(k < n_lead, order_f, partner[order_l]))
    partner = partner.at[order_f].set(jnp.where(k < n_lead, order_l, partner[order_f]))
    return partner, leader, follower


def _null_spaces(A, B, lam):
    """Orthonormal bases (n_poles, n+m, m) of null([A − λI, −B]) for every pole λ."""
    n, m = B.shape
    cdtype = lam.dtype
    eye = jnp.eye(n, dtype=cdtype)

    def one(l):
        mat = jnp.concatenate([A.astype(cdtype) - l * eye, -B.astype(cdtype)], axis=1)
        _, _, vh = jnp.linalg.svd(mat, full_matrices=True)
        return vh[n:, :].conj().T

    return jax.vmap(one)(lam)


def _knv_eigenvectors(N, lam, sweeps):
    """KNV method 0: x_j ← projection onto S_j of the vector orthogonal to the other columns."""
    n = N.shape[0]
    cdtype = lam.dtype
    real_dtype = lam.real.dtype
    rtol = max(_REAL_POLE_RTOL, 100.0 * float(jnp.finfo(real_dtype).eps))
    tol = rtol * jnp.maximum(1.0, jnp.max(jnp.abs(lam)))
    partner, leader, follower = _pair_conjugates(lam, tol)
    is_real = ~(leader | follower)
    Qs = jnp.linalg.qr(N[:, :n, :])[0]  # (n, n, m): orthonormal basis of each S_j

    def project(j, y):
        x = Qs[j] @ (Qs[j].conj().T @ y)
        x = jnp.where(is_real[j], jnp.real(x).astype(cdtype), x)
        return x / jnp.linalg.norm(x)

    rng = np.random.default_rng(0)
    R0 = jnp.asarray(rng.standard_normal((n, n)), dtype=cdtype)

    def set_column(X, j, x):
        X = X.at[:, j].set(jnp.where(follower[j], X[:, j], x))
        return X.at[:, partner[j]].set(jnp.where(leader[j], x.conj(), X[:, partner[j]]))

    X = jnp.zeros((n, n), cdtype)
    X = lax.fori_loop(0, n, lambda j, X: set_column(X, j, project(j, R0[:, j])), X)

    def update(idx, X):
        j = idx % n
        y = jnp.linalg.solve(X.conj().T, jnp.eye(n, dtype=cdtype)[:, j])  # ⊥ every other column
        return set_column(X, j, project(j, y))

    return lax.fori_loop(0, sweeps * n, update, X)


def _check_place(A, B, poles):
    A, B, p = np.asarray(A, dtype=float), np.asarray(B, dtype=float), np.asarray(poles)
    n, m = B.shape
    if np.linalg.matrix_rank(B) < m:
        raise ValueError(f"B must have full column rank {m}, got rank {np.linalg.matrix_rank(B)}")
    bad = _uncontrollable_modes(A, B)
    if bad:
        raise ValueError(f"(A, B) is not controllable: uncontrollable modes {np.asarray(bad)}")
    scale = max(1.0, float(np.abs(p).max()))
    fdtype = p.real.dtype if np.issubdtype(p.real.dtype, np.floating) else np.float64
    tol = max(_REAL_POLE_RTOL, 100.0 * float(np.finfo(fdtype).eps)) * scale
    pos = np.sort_complex(p[p.imag > tol])
    neg = np.sort_complex(np.conj(p[p.imag < -tol]))
    if pos.shape != neg.shape or not np.allclose(pos, neg, rtol=1e-8, atol=tol):
        raise ValueError(f"poles must be real or come in complex-conjugate pairs, got {p}")
    for lam in p:
        mult = int(np.sum(np.abs(p - lam) <= 1e-6 * scale))
        if mult > m:
            raise ValueError(
                f"poles: {lam} is repeated {mult} times, more than rank B = {m} (a repeated pole "
                "can be assigned with diagonalisable closed loop at most rank(B) times)"
            )


@partial(jax.jit, static_argnums=3)
def _place(A, B, lam, sweeps):
    n = A.shape[0]
    cdtype = lam.dtype

    # nominal robust eigenvector choice (no gradient)
    A0, B0, lam0 = (lax.stop_gradient(x) for x in (A, B, lam))
    N = _null_spaces(A0, B0, lam0)
    X0 = _knv_eigenvectors(N, lam0, sweeps)
    # coordinates c_j of x_j in the basis N_j[:n] (normal equations; exact as x_j ∈ range N_j[:n]);
    # since N_j is orthonormal, N_jᴴ [x_j; g_j] = c_j
    Nx = N[:, :n, :]
    gram = jnp.einsum("jkm,jkl->jml", Nx.conj(), Nx)
    coords = jnp.linalg.solve(gram, jnp.einsum("jkm,kj->jm", Nx.conj(), X0)[..., None])[..., 0]

    # differentiable re-solve of the eigenvector equations
    eye = jnp.eye(n, dtype=cdtype)

    def vec(l, Nj, cj):
        top = jnp.concatenate([A.astype(cdtype) - l * eye, -B.astype(cdtype)], axis=1)
        M = jnp.concatenate([top, Nj.conj().T], axis=0)
        rhs = jnp.concatenate([jnp.zeros(n, cdtype), cj])
        return jnp.linalg.solve(M, rhs)

    V = jax.vmap(vec)(lam, N, coords)  # (n, n+m): rows [x_j; g_j]
    X, G = V[:, :n].T, V[:, n:].T
    K = jnp.real(jnp.linalg.solve(X.T, G.T).T)  # K = G X⁻¹
    return K


def place(A, B, poles, *, sweeps: int = 20):
    """Gain K with eig(A − BK) = ``poles`` (u = −Kx), multi-input, robust (KNV method 0).

    Kautsky, Nichols & Van Dooren (1985): the closed-loop eigenvector x_j of λ_j must lie
    in S_j = {x : (A − λ_j I) x ∈ range B}; with X = [x_1 … x_n] and G = [g_1 … g_n],
    (A − λ_j I) x_j = B g_j, the gain is K = G X⁻¹, so that (A − BK) X = X Λ.  Method 0
    sweeps over the columns, replacing x_j by the normalised projection onto S_j of the
    vector orthogonal to the other n − 1 columns (the j-th column of X⁻ᴴ), which drives
    X towards orthogonality and makes the assignment insensitive (as in
    ``control.place`` / ``scipy.signal.place_poles``).  Complex-conjugate poles get
    conjugate eigenvectors, so K is real; a pole may be repeated up to rank(B) times.

    Differentiable: the eigenvector choice is fixed by its coordinates c_j in an
    orthonormal basis N_j of null([A − λ_j I, −B]), and [x_j; g_j] is recomputed from
    [[A − λ_j I, −B], [N_jᴴ]] [x_j; g_j] = [0; c_j], a linear solve in A, B, λ_j.  For a
    single input K is unique and this is its exact derivative; for several inputs it is
    the derivative of the gain family with those fixed coordinates.

    Args:
      A: (n, n); B: (n, m) with rank m; poles: (n,) real or complex.
      sweeps: KNV sweeps over the columns.
    Returns:
      K, (m, n) real, in the dtype of A and B.
    """
    A = _square("A", A)
    n = A.shape[0]
    B = _input_matrix(B, n)
    p = jnp.asarray(poles)
    if p.ndim != 1 or p.shape[0] != n:
        raise ValueError(f"poles must have shape ({n},), got shape {tuple(p.shape)}")
    require_finite("poles", p)
    if all(is_concrete(x) for x in (A, B, p)):
        _check_place(A, B, p)
    real_dtype = jnp.result_type(A, B)
    cdtype = jnp.result_type(real_dtype, jnp.complex64)
    K = _place(A.astype(real_dtype), B.astype(real_dtype), p.astype(cdtype), sweeps)
    if is_concrete(K) and not np.all(np.isfinite(np.asarray(K))):
        raise ValueError("poles could not be assigned (singular eigenvector matrix); check multiplicities")
    return K


# ----------------------------------------------------------------------------- rx60 linear control


def equilibrium_gains(J, dGdq, poles) -> EquilibriumGains:
    """Linear control about an equilibrium, rx60 paper "Linear control law synthesis".

    Linearised about θ_eq (φ = θ − θ_eq): J(θ_eq) φ̈ + (∂G/∂θ)_eq φ = V with V = K1 φ + K2 φ̇,
    U = G(θ_eq) + V (eq. 15–16).  Imposing φ̈ + Λ1 φ̇ + Λ2 φ = 0 with Λ1, Λ2 diagonal
    (the sums and products of each joint's pole pair) gives (eq. 17)

        K1 = −J(θ_eq) Λ2 + (∂G/∂θ)_eq,     K2 = −J(θ_eq) Λ1.

    The closed loop is J(φ̈ + Λ1 φ̇ + Λ2 φ) = 0, so each joint has its requested poles for
    any invertible J.  Sign convention: V = +[K1 K2] [φ; φ̇] (the paper's), whereas
    :func:`place` returns K for u = −K x.

    Args:
      J: (n, n) inertia matrix at the equilibrium.
      dGdq: (n, n) gravity Jacobian ∂G/∂θ at the equilibrium.
      poles: a scalar (a double pole for every joint; the paper uses −8, Λ1 = 16 I,
        Λ2 = 64 I) or (n, 2) per-joint pole pairs (real or complex conjugate).
    """
    J = _square("J", J)
    n = J.shape[0]
    dGdq = _n_by_n("dGdq", dGdq, n)
    p = jnp.asarray(poles)
    if p.ndim not in (0, 2):
        raise ValueError(f"poles must be a scalar or have shape ({n}, 2), got shape {tuple(p.shape)}")
    lam1, lam2 = lambda_from_poles(p, n)
    dtype = jnp.result_type(J, dGdq, lam1)
    J, dGdq = J.astype(dtype), dGdq.astype(dtype)
    return EquilibriumGains(k1=-J * lam2[None, :] + dGdq, k2=-J * lam1[None, :])


def equilibrium_design(model, q_eq, poles) -> EquilibriumGains:
    """k1, k2 of eq. 17 for ``model`` linearised at ``q_eq`` (J = M̂(θ_eq), ∂Ĝ/∂θ by
    ``jax.jacfwd``); ``poles`` as in :func:`equilibrium_gains` (the paper: −8, i.e.
    Λ1 = 16 I, Λ2 = 64 I).  Viscous friction is not part of the design.  The gains of
    :class:`robjax.control.EquilibriumStateFeedback`."""
    q_eq = jnp.asarray(q_eq)
    J = dyn.mass_matrix(model, q_eq)
    dGdq = jax.jacfwd(lambda q: dyn.gravity(model, q))(q_eq)
    return equilibrium_gains(J, dGdq, poles)
