"""Robust inverse dynamics by Lyapunov redesign (taghirad-motion-control-chapter6, "Robust
Inverse Dynamics", "Robust IDC", "Controller Structure", "Chattering Reduction").

Seed notation: q̃ = q − q_d, ε = [q̃; q̃'], A = [[0, I], [−K_p, −K_d]], B = [0; I].  The
inverse-dynamics law is built on a *nominal* model (M̂, n̂) and robustified in the outer loop,

    τ = M̂(q) a_r + n̂(q, q'),      a_r = q''_d − K_d q̃' − K_p q̃ + δa,

so that the closed loop is ε' = A ε + B (δa + η) with the uncertainty
η = M⁻¹(M̃ a_r + ñ), M̃ = M̂ − M, ñ = n̂ − n.  With AᵀP + PA = −Q, V = εᵀPε and the bound
‖η‖ ≤ ρ, the choice (v = BᵀPε)

    δa = −ρ v / ‖v‖                      (switching, ``epsilon = 0``)
    δa = −ρ v / max(‖v‖, ε_b)             (boundary layer of width ε_b > 0)

gives V' ≤ −εᵀQε (switching) or V' ≤ −εᵀQε + ρ ε_b / 2 (boundary layer: inside ‖v‖ ≤ ε_b,
2vᵀ(δa + η) ≤ 2ρ(‖v‖ − ‖v‖²/ε_b) ≤ ρ ε_b / 2), hence the ultimate bound
:func:`ultimate_bound`.  With ρ = 0 the law is plain computed torque on the nominal model.

The division by ‖v‖ is made safe for gradients: the norm is computed from a guarded square
(no NaN at v = 0) and the denominator is replaced before dividing (STYLE.md, jnp.where).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from robjax import dynamics as dyn
from robjax.control.protocol import ControlLaw, apply_gain, gain_matrix
from robjax.linalg import lyap
from robjax._pytree import pytree_dataclass


def error_state_matrices(kp, kd, n, dtype=float):
    """The seed's A = [[0, I], [−K_p, −K_d]] (2n x 2n) and B = [0; I] (2n x n)."""
    dtype = jnp.result_type(dtype)
    Kp, Kd = gain_matrix(kp, n, dtype), gain_matrix(kd, n, dtype)
    Z, I = jnp.zeros((n, n), dtype), jnp.eye(n, dtype=dtype)
    A = jnp.block([[Z, I], [-Kp, -Kd]])
    B = jnp.concatenate([Z, I], axis=0)
    return A, B


def lyapunov_matrix(kp, kd, Q, n, dtype=float):
    """P solving AᵀP + PA = −Q for the error dynamics (Q scalar, 2n vector or 2n x 2n).

    Diagonal K_p, K_d (scalars or per-joint vectors) and diagonal Q = diag(q₁, q₂) decouple
    into one 2 x 2 equation per joint, solved in closed form (no 4n² x 4n² linear system in
    every control period):  P₁₂ = q₁/(2k_p),  P₂₂ = (P₁₂ + q₂/2)/k_d,  P₁₁ = k_p P₂₂ + k_d P₁₂.
    Full-matrix gains or Q take the general solver :func:`robjax.linalg.lyap`."""
    dtype = jnp.result_type(dtype)
    kp, kd, Qa = (jnp.asarray(x, dtype) for x in (kp, kd, Q))
    if kp.ndim <= 1 and kd.ndim <= 1 and Qa.ndim <= 1:
        one = jnp.ones(n, dtype)
        kp, kd = kp * one, kd * one
        q = Qa * jnp.ones(2 * n, dtype)
        q1, q2 = q[:n], q[n:]
        p12 = q1 / (2.0 * kp)
        p22 = (p12 + 0.5 * q2) / kd
        p11 = kp * p22 + kd * p12
        return jnp.block([[jnp.diag(p11), jnp.diag(p12)], [jnp.diag(p12), jnp.diag(p22)]])
    A, _ = error_state_matrices(kp, kd, n, dtype)
    return lyap(A, gain_matrix(Q, 2 * n, A.dtype))


def safe_norm(v):
    """‖v‖ with a zero (not NaN) gradient at v = 0."""
    sq = jnp.sum(v * v)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def robust_term(v, rho, epsilon=0.0):
    """δa = −ρ v / max(‖v‖, ε_b), and 0 at v = 0 (switching when ε_b = 0); NaN-free gradients."""
    den = jnp.maximum(safe_norm(v), epsilon)
    pos = den > 0
    return jnp.where(pos, -rho * v / jnp.where(pos, den, 1.0), 0.0)


def ultimate_bound(kp, kd, Q, rho, epsilon, n, dtype=float):
    """Radius of the ball that ‖ε‖ enters and stays in under the boundary-layer law when
    ‖η‖ ≤ ρ: V' ≤ −λ_min(Q)‖ε‖² + ρ ε_b/2 < 0 outside r₀ = sqrt(ρ ε_b / (2 λ_min(Q))), so ε
    ends in the smallest level set of V containing that ball: ‖ε‖ ≤ sqrt(λ_max(P)/λ_min(P)) r₀.
    """
    P = lyapunov_matrix(kp, kd, Q, n, dtype)
    Qm = gain_matrix(Q, 2 * n, P.dtype)
    lp = jnp.linalg.eigvalsh(P)
    r0 = jnp.sqrt(rho * epsilon / (2.0 * jnp.linalg.eigvalsh(Qm)[0]))
    return jnp.sqrt(lp[-1] / lp[0]) * r0


class RobustGains(NamedTuple):
    """K_P, K_D (scalar, per joint or matrix), Q (Lyapunov weight, scalar, 2n vector or
    2n x 2n), ρ (bound on ‖η‖) and ε_b (boundary-layer width; 0 = pure switching)."""

    kp: Any
    kd: Any
    rho: Any
    epsilon: Any = 0.0
    Q: Any = 1.0


class RobustLog(NamedTuple):
    delta_a: Any  # the robust correction δa
    v: Any  # v = BᵀPε
    error: Any  # ε = [q − q_d; q' − q'_d]


def _robust_parts(model, gains, measurement, reference):
    q, qd = measurement.q, measurement.qd
    n = q.shape[-1]
    qt = q - reference.q  # q̃ = −e
    qdt = qd - reference.qd
    eps = jnp.concatenate([qt, qdt])
    P = lyapunov_matrix(gains.kp, gains.kd, gains.Q, n, q.dtype)
    v = apply_gain(P[n:, :], eps)  # BᵀPε (B selects the lower block row)
    da = robust_term(v, gains.rho, gains.epsilon)
    a_r = reference.qdd - apply_gain(gains.kd, qdt) - apply_gain(gains.kp, qt) + da
    return a_r, da, v, eps


@pytree_dataclass
class RobustInverseDynamics(ControlLaw):
    """Taghirad ch. 6 robust IDC: τ = M̂(q)(q''_d − K_d q̃' − K_p q̃ + δa) + n̂(q, q'),
    δa = −ρ v/max(‖v‖, ε_b), v = BᵀPε, AᵀP + PA = −Q (see module docstring).

    ``model`` is the nominal plant (M̂, n̂), any :mod:`robjax.plants` pytree; gains are
    :class:`RobustGains`.  ``log`` records δa, v and ε (:class:`RobustLog`)."""

    gains_type = RobustGains

    model: Any

    def step(self, gains, state, measurement, reference):
        a_r, _, _, _ = _robust_parts(self.model, gains, measurement, reference)
        tau = dyn.inverse_dynamics(self.model, measurement.q, measurement.qd, a_r)
        return tau, state

    def log(self, gains, state, measurement, reference):
        _, da, v, eps = _robust_parts(self.model, gains, measurement, reference)
        return RobustLog(da, v, eps)


def robust_inverse_dynamics(model) -> RobustInverseDynamics:
    """The robust inverse-dynamics law on the nominal ``model``."""
    return RobustInverseDynamics(model)
