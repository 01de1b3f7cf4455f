"""Gains of single-joint PD / PID loops and of computed-torque control, by pole placement.

Joint model (lee-meen408 lecture 10, "Control of a single joint"): M θ̈ + b θ̇ = τ, with
M the inertia about the axis and b the viscous friction (gravity, when present, is a
disturbance).  With τ = k_P θ_e + k_D θ̇_e the set-point error obeys

    M θ̈_e + (k_D + b) θ̇_e + k_P θ_e = 0   <=>   θ̈_e + 2ζω_n θ̇_e + ω_n² θ_e = 0,
    ω_n = sqrt(k_P / M),   ζ = (k_D + b) / (2 sqrt(k_P M)),

stable iff k_P > 0 and k_D + b > 0; critical damping is ζ = 1.  With an integral term
k_I ∫θ_e the characteristic polynomial is the cubic ("PID control", lecture 10)

    M s³ + (b + K_D) s² + K_P s + K_I,

stable (Routh–Hurwitz) iff K_D > −b, K_P > 0 and (b + K_D) K_P / M > K_I > 0.

Computed torque (inverse dynamics control, melchiorri "Inverse dynamics control";
taghirad ch. 6 "computed torque"): the error obeys ë + K_D ė + K_P e = 0 and
K_P = diag(ω_n²), K_D = diag(2ζω_n) give each joint damping ζ_i and frequency ω_n,i.

Every function is pure jnp: it works under ``jit``/``vmap`` and is differentiable with
respect to all of its arguments.  Value checks (finite, positive) run only eagerly.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from robjax._checks import as_float_array, is_concrete, require_finite, require_positive
from robjax.control.gains import PDGains, PIDGains


def _scalarish(name, x, *, positive=False, nonnegative=False):
    x = as_float_array(name, x)
    require_finite(name, x)
    if positive:
        require_positive(name, x)
    if nonnegative:
        require_positive(name, x, strict=False)
    return x


def pd_gains(M, b, zeta, omega_n) -> PDGains:
    """PD gains placing the joint's error poles at damping ``zeta``, frequency ``omega_n``.

    k_P = M ω_n²,  k_D = 2ζω_n M − b   (lee-meen408 lecture 10, PD error dynamics).
    Broadcasts over arrays of joints.  ``zeta = 1`` is critical damping.
    """
    M = _scalarish("M", M, positive=True)
    b = _scalarish("b", b)
    zeta = _scalarish("zeta", zeta, positive=True)
    omega_n = _scalarish("omega_n", omega_n, positive=True)
    return PDGains(M * omega_n**2, 2.0 * zeta * omega_n * M - b)


def pd_critical_kd(M, b, KP):
    """Derivative gain for critical damping given k_P: k_D = 2 sqrt(k_P M) − b.

    Lecture 10's question "If we choose k_P = 9, what value should we choose for k_D?"
    (M = 0.5, b = 0.1): k_D = 2 sqrt(4.5) − 0.1 ≈ 4.1426.
    """
    M = _scalarish("M", M, positive=True)
    b = _scalarish("b", b)
    KP = _scalarish("KP", KP, positive=True)
    return 2.0 * jnp.sqrt(KP * M) - b


def pd_critical_kp(M, b, KD):
    """Proportional gain for critical damping given k_D: k_P = (k_D + b)² / (4M).

    Lecture 10's PD-vs-PID example: k_D = 2 "and k_P = 2.205 Nm/rad for critical
    damping" (M = 0.5, b = 0.1): (2.1)² / 2 = 2.205.
    """
    M = _scalarish("M", M, positive=True)
    b = _scalarish("b", b)
    KD = _scalarish("KD", KD)
    if is_concrete(KD) and is_concrete(b):
        require_positive("KD + b", np.asarray(KD) + np.asarray(b))
    return (KD + b) ** 2 / (4.0 * M)


def pd_damping(M, b, KP, KD):
    """(ζ, ω_n) of the PD loop: ω_n = sqrt(k_P/M), ζ = (k_D + b) / (2 sqrt(k_P M))."""
    M = _scalarish("M", M, positive=True)
    b = _scalarish("b", b)
    KP = _scalarish("KP", KP, positive=True)
    KD = _scalarish("KD", KD)
    return (KD + b) / (2.0 * jnp.sqrt(KP * M)), jnp.sqrt(KP / M)


def _broadcast_joints(name_a, a, name_b, b, n):
    a = _scalarish(name_a, a, positive=True)
    b = _scalarish(name_b, b, positive=True)
    if a.ndim > 1 or b.ndim > 1:
        raise ValueError(f"{name_a} and {name_b} must be scalars or 1-D, got shapes {a.shape}, {b.shape}")
    shape = jnp.broadcast_shapes(a.shape, b.shape)
    if n is not None:
        if shape not in ((), (n,)):
            raise ValueError(f"{name_a}, {name_b} must be scalars or have shape ({n},), got {a.shape}, {b.shape}")
        shape = (n,)
    elif shape == ():
        raise ValueError(f"{name_a} and {name_b} are both scalars: pass n, the number of joints")
    return jnp.broadcast_to(a, shape), jnp.broadcast_to(b, shape)


def computed_torque_gains(zeta, omega_n, n: int | None = None) -> PDGains:
    """K_P = diag(ω_n²), K_D = diag(2ζω_n) for the error dynamics ë + K_D ė + K_P e = 0.

    melchiorri "Inverse dynamics control": "K_P = diag{ω²_ni}, K_D = diag{2δ_i ω_ni}";
    its scalar example uses k_p = 100, k_d = 14, i.e. ω_n = 10, δ = 0.7.
    ``zeta``, ``omega_n``: scalars or (n,) per joint; ``n`` is required when both are scalars.
    Returns (n, n) diagonal matrices.
    """
    zeta, omega_n = _broadcast_joints("zeta", zeta, "omega_n", omega_n, n)
    return PDGains(jnp.diag(omega_n**2), jnp.diag(2.0 * zeta * omega_n))


def lambda_from_poles(poles, n: int | None = None):
    """(Λ1, Λ2) of s² + Λ1 s + Λ2 = (s − p1)(s − p2) per joint: Λ1 = −(p1+p2), Λ2 = p1 p2.

    ``poles``: a scalar (a double pole, the same for every joint; ``n`` required), a
    (2,) pair for every joint (``n`` required), or an (n, 2) array of per-joint pairs;
    real or complex-conjugate pairs.  Returns two real (n,) vectors.
    rx60 paper: poles at −8 give Λ1 = 16, Λ2 = 64; at −4, Λ1 = 8, Λ2 = 16.
    """
    p = jnp.asarray(poles)
    if not (jnp.issubdtype(p.dtype, jnp.floating) or jnp.issubdtype(p.dtype, jnp.complexfloating)):
        p = p.astype(jnp.result_type(float))
    require_finite("poles", p)
    if p.ndim == 0:
        p = jnp.stack([p, p])
    if p.ndim == 1:
        if p.shape[0] != 2:
            raise ValueError(f"poles must be a scalar, a (2,) pair or (n, 2), got shape {p.shape}")
        if n is None:
            raise ValueError("poles is a single pair: pass n, the number of joints")
        p = jnp.broadcast_to(p, (n, 2))
    if p.ndim != 2 or p.shape[1] != 2 or (n is not None and p.shape[0] != n):
        want = f"({n}, 2)" if n is not None else "(n, 2)"
        raise ValueError(f"poles must have shape {want}, got {p.shape}")
    if is_concrete(p) and jnp.iscomplexobj(p):
        pn = np.asarray(p)
        ok = np.isclose(pn[:, 0], np.conj(pn[:, 1]), rtol=1e-6, atol=1e-9 * max(1.0, np.abs(pn).max()))
        ok |= (np.abs(pn.imag) <= 1e-9 * max(1.0, np.abs(pn).max())).all(axis=1)
        if not ok.all():
            raise ValueError(f"poles: each pair must be real or complex conjugate, got {pn}")
    lam1 = jnp.real(-(p[:, 0] + p[:, 1]))
    lam2 = jnp.real(p[:, 0] * p[:, 1])
    return lam1, lam2


def pid_gains(M, b, poles) -> PIDGains:
    """PID gains placing the three roots of M s³ + (b + K_D) s² + K_P s + K_I at ``poles``.

    Matching M (s − p1)(s − p2)(s − p3) = M [s³ − σ1 s² + σ2 s − σ3] (σk the elementary
    symmetric functions of the poles): K_D = −M σ1 − b, K_P = M σ2, K_I = −M σ3
    (lee-meen408 lecture 10, PID characteristic equation).  ``poles``: (3,), real or
    containing one complex-conjugate pair; batched leading axes broadcast with M, b.
    """
    M = _scalarish("M", M, positive=True)
    b = _scalarish("b", b)
    p = jnp.asarray(poles)
    if not (jnp.issubdtype(p.dtype, jnp.floating) or jnp.issubdtype(p.dtype, jnp.complexfloating)):
        p = p.astype(jnp.result_type(float))
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"poles must have shape (..., 3), got {p.shape}")
    require_finite("poles", p)
    if is_concrete(p):
        pn = np.asarray(p)
        if np.any(pn.real >= 0):
            raise ValueError(f"poles must have negative real parts, got {pn}")
        if np.iscomplexobj(pn):
            coeffs = np.stack([pn.sum(-1), (pn[..., 0] * pn[..., 1] + pn[..., 0] * pn[..., 2]
                               + pn[..., 1] * pn[..., 2]), pn.prod(-1)])
            if np.any(np.abs(coeffs.imag) > 1e-9 * max(1.0, np.abs(coeffs).max())):
                raise ValueError(f"poles must be real or contain a complex-conjugate pair, got {pn}")
    p1, p2, p3 = p[..., 0], p[..., 1], p[..., 2]
    s1 = jnp.real(p1 + p2 + p3)
    s2 = jnp.real(p1 * p2 + p1 * p3 + p2 * p3)
    s3 = jnp.real(p1 * p2 * p3)
    return PIDGains(kp=M * s2, ki=-M * s3, kd=-M * s1 - b)


def pid_ki_max(M, b, KP, KD):
    """Largest stable integral gain, K_I < (b + K_D) K_P / M (lecture 10 PID stability)."""
    return (b + KD) * KP / M


def pid_stable(M, b, gains: PIDGains):
    """Routh–Hurwitz region of the PID joint loop (lee-meen408 lecture 10):

    K_D > −b,  K_P > 0,  (b + K_D) K_P / M > K_I > 0   (M > 0).

    Returns a boolean array (broadcast over the gains); jit/vmap compatible.
    """
    KP, KI, KD = gains.kp, gains.ki, gains.kd
    return (KD + b > 0) & (KP > 0) & (KI > 0) & (KI < pid_ki_max(M, b, KP, KD))


def pid_characteristic_polynomial(M, b, gains: PIDGains):
    """Coefficients [M, b + K_D, K_P, K_I] of the PID joint loop's characteristic cubic."""
    KP, KI, KD = gains.kp, gains.ki, gains.kd
    M, b = jnp.asarray(M), jnp.asarray(b)
    return jnp.stack(jnp.broadcast_arrays(M, b + KD, KP, KI), axis=-1)
