"""Centralized (model-based, multivariable) joint-space control laws.

Every law here stores its *estimated* model ``model`` (any :mod:`robjax.plants` pytree) as a
field, separate from the true plant given to :func:`robjax.simulate.simulate`, so model
mismatch is first-class: build the law with a perturbed plant, ``vmap`` over a batch of
models, or differentiate with respect to the model's parameters.  Notation: e = q_d − q,
ė = q̇_d − q̇ (Taghirad's e_q), M̂, Ĉ, ĝ, n̂ = Ĉq̇ + ĝ + f̂ the model's mass matrix, Coriolis
matrix, gravity and bias (``robjax.dynamics``).  Gains are the one family of
:mod:`robjax.control.gains` (what :mod:`robjax.design` returns), read by field name; each
entry is a scalar, a per-joint vector or a matrix (see :func:`apply_gain`).

* :class:`PDGravity` — PD + gravity compensation (melchiorri, "PD control with gravity
  compensation"; taghirad ch. 6, "Partial Feedback Linearization").
* :class:`PDFeedforward` — PD + full-dynamics feedforward (taghirad ch. 6, "PD + FF").
* :class:`ComputedTorque`, :class:`IntegralComputedTorque` — inverse dynamics control
  (taghirad "Computed Torque Controller (IDC)"; melchiorri "Inverse dynamics control";
  rx60 paper eq. 21), without and with integral action.
* :class:`AccelerationFeedbackComputedTorque` — the rx60 paper's position, velocity and
  acceleration feedback computed torque (its eq. 22).
* :class:`EquilibriumStateFeedback` — linear state feedback about an equilibrium
  (rx60 paper eq. 16), with :func:`robjax.design.equilibrium_design` for its gains (eq. 17).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from robjax import dynamics as dyn
from robjax.control.gains import EquilibriumGains, PDGains, PIDGains
from robjax.control.protocol import ControlLaw, apply_gain
from robjax._pytree import pytree_dataclass


def _errors(measurement, reference):
    return reference.q - measurement.q, reference.qd - measurement.qd


def _pd(gains, e, ed):
    kp, kd = gains.kp, gains.kd
    return apply_gain(kp, e) + apply_gain(kd, ed)


# ----------------------------------------------------------------------------- PD + gravity


@pytree_dataclass
class PDGravity(ControlLaw):
    """PD + gravity compensation,  u = ĝ(q) + K_P e + K_D ė.

    melchiorri "PD control with gravity compensation": for a set-point (q̇_d = 0, so
    ė = −q̇) u = ĝ(q) + K_P q̃ − K_D q̇, and with ĝ = g the Lyapunov function
    V = ½ q̇ᵀMq̇ + ½ q̃ᵀK_P q̃ (V̇ = −q̇ᵀK_D q̇ ≤ 0, LaSalle) proves q → q_d for any
    K_P, K_D positive definite.  The same law is taghirad's "partial feedback
    linearization", τ = K_d ė_q + K_p e_q + ĝ(q): only gravity is cancelled.

    Gains: :class:`robjax.control.PDGains`.
    """

    gains_type = PDGains

    model: Any

    def step(self, gains, state, measurement, reference):
        e, ed = _errors(measurement, reference)
        return dyn.gravity(self.model, measurement.q) + _pd(gains, e, ed), state


PartialFeedbackLinearization = PDGravity
"""Taghirad's name for :class:`PDGravity` (τ = K_d ė + K_p e + ĝ(q))."""


# ----------------------------------------------------------------------------- PD + feedforward


@pytree_dataclass
class PDFeedforward(ControlLaw):
    """PD + full-dynamics feedforward (taghirad ch. 6, "PD + FF Controller"):

        u = M̂(q_d) q̈_d + (b̂ + Ĉ(q_d, q̇_d)) q̇_d + ĝ(q_d) + K_P e + K_D ė,

    the feedforward being the model's inverse dynamics along the reference (friction
    f̂(q̇_d) included).  With an exact model and q ≈ q_d the error dynamics are
    M ë + K_D ė + K_P e = 0 (configuration dependent through M).

    Gains: :class:`robjax.control.PDGains`.
    """

    gains_type = PDGains

    model: Any

    def step(self, gains, state, measurement, reference):
        e, ed = _errors(measurement, reference)
        tau_ff = dyn.inverse_dynamics(self.model, reference.q, reference.qd, reference.qdd)
        return tau_ff + _pd(gains, e, ed), state


# ----------------------------------------------------------------------------- computed torque


@pytree_dataclass
class ComputedTorque(ControlLaw):
    """Computed torque / inverse dynamics control (taghirad "Computed Torque Controller
    (IDC)", melchiorri "Inverse dynamics control", rx60 paper eq. 21):

        u = M̂(q) a + n̂(q, q̇),     a = q̈_d + K_D ė + K_P e.

    With an exact model the error obeys ë + K_D ė + K_P e = 0 for any trajectory; with
    mismatch ë + K_D ė + K_P e = M̂⁻¹[(M − M̂) q̈ + (n − n̂)] (taghirad).  The rx60
    paper's eq. 21 is the set-point case, Λ1 = K_D, Λ2 = K_P.

    Gains: :class:`robjax.control.PDGains` (e.g. :func:`robjax.design.computed_torque_gains`).
    """

    gains_type = PDGains

    model: Any

    def step(self, gains, state, measurement, reference):
        e, ed = _errors(measurement, reference)
        a = reference.qdd + _pd(gains, e, ed)
        return dyn.inverse_dynamics(self.model, measurement.q, measurement.qd, a), state


class IntegralState(NamedTuple):
    """∫e dt up to the last control instant, and that instant."""

    integral: Any
    t: Any


@pytree_dataclass
class IntegralComputedTorque(ControlLaw):
    """Computed torque with integral action,

        u = M̂(q) (q̈_d + K_D ė + K_P e + K_I ∫e dt) + n̂(q, q̇).

    With an exact model the error is third order, e⃛ + K_D ë + K_P ė + K_I e = 0 (Hurwitz
    iff, per joint, K_D K_P > K_I > 0 for positive scalars); a constant model error
    (e.g. a gravity or payload bias at a set-point) is removed in steady state, which plain
    :class:`ComputedTorque` leaves as e_ss = K_P⁻¹ M̂⁻¹ Δn.

    The integral is explicit state (:class:`IntegralState`), advanced at each control
    instant t_k by the backward rectangle rule ∫e ← ∫e + e_k (t_k − t_{k−1}) before the
    torque is computed; the state's ``t`` starts at the first measurement's time.

    Gains: :class:`robjax.control.PIDGains` (``kp, ki, kd``; ``kb`` unused).
    """

    gains_type = PIDGains

    model: Any

    def init(self, gains, measurement):
        q = jnp.asarray(measurement.q)
        return IntegralState(jnp.zeros_like(q), jnp.asarray(measurement.t, q.dtype))

    def step(self, gains, state, measurement, reference):
        kp, ki, kd = gains.kp, gains.ki, gains.kd
        e, ed = _errors(measurement, reference)
        integral = state.integral + e * (measurement.t - state.t)
        a = reference.qdd + apply_gain(kd, ed) + apply_gain(kp, e) + apply_gain(ki, integral)
        tau = dyn.inverse_dynamics(self.model, measurement.q, measurement.qd, a)
        return tau, IntegralState(integral, jnp.asarray(measurement.t, state.t.dtype))


# ----------------------------------------------------------------------------- rx60 eq. 22


class AccelerationFeedbackGains(NamedTuple):
    """Gains of :class:`AccelerationFeedbackComputedTorque`: K_P (Λ2), K_D (Λ1) and the
    weight K_A of the reference-model residual (the rx60 paper's identity, K_A = I)."""

    kp: Any
    kd: Any
    ka: Any


class AccelerationState(NamedTuple):
    """Previous velocity sample and its time, for the backward-difference q̈ estimate."""

    qd: Any
    t: Any


@pytree_dataclass
class AccelerationFeedbackComputedTorque(ControlLaw):
    """Computed torque with position, velocity and acceleration feedback (rx60 paper eq. 22):

        U = (Ĵ(θ) + I) θ̈ + Ĥ(θ, θ̇) + Ĝ(θ) + Λ1 θ̇ + Λ2 (θ − θ_des),

    the model's inverse dynamics at the *measured* acceleration plus the residual of the
    reference model θ̈ + Λ1 θ̇ + Λ2 (θ − θ_des) = 0 (eq. 18).  For a tracking reference,
    with K_A weighting the residual (the paper's I),

        u = M̂(q) q̈ + n̂(q, q̇) − K_A (ë + K_D ė + K_P e),   ë = q̈_d − q̈.

    Substituted in M q̈ + n = u with an exact model, K_A (ë + K_D ė + K_P e) = 0: the
    reference model holds exactly for any invertible K_A.  The torque depends on the
    acceleration it causes (an algebraic loop), so the law needs q̈ at the same instant:
    it takes ``measurement.qdd`` when given.  Otherwise it estimates q̈ by the backward
    difference of q̇ over the last control period (zero at the first sample); with that
    one-period delay and an exact model the acceleration obeys
    q̈_k = (I + M⁻¹K_A) q̈_{k−1} + ..., which diverges for the paper's K_A = I (positive
    acceleration feedback) and is stable only for −K_A in (0, 2M) per joint; K_A = −M̂
    makes it plain computed torque delayed by one period.

    Gains: :class:`AccelerationFeedbackGains` ``(kp, kd, ka)``.
    """

    gains_type = AccelerationFeedbackGains

    model: Any

    def init(self, gains, measurement):
        qd = jnp.asarray(measurement.qd)
        return AccelerationState(qd, jnp.asarray(measurement.t, qd.dtype))

    def step(self, gains, state, measurement, reference):
        kp, kd, ka = gains.kp, gains.kd, gains.ka
        e, ed = _errors(measurement, reference)
        if measurement.qdd is not None:
            qdd = measurement.qdd
        else:
            h = measurement.t - state.t
            safe_h = jnp.where(h > 0, h, 1.0)  # guard the division before differentiating
            qdd = jnp.where(h > 0, (measurement.qd - state.qd) / safe_h, 0.0)
        residual = (qdd - reference.qdd) - apply_gain(kd, ed) - apply_gain(kp, e)
        tau = dyn.inverse_dynamics(self.model, measurement.q, measurement.qd, qdd) + apply_gain(ka, residual)
        return tau, AccelerationState(measurement.qd, jnp.asarray(measurement.t, state.t.dtype))


# ----------------------------------------------------------------------------- rx60 eq. 16


@pytree_dataclass
class EquilibriumStateFeedback(ControlLaw):
    """Linear state feedback about an equilibrium (rx60 paper "Linear control law
    synthesis", eq. 16):

        U = Ĝ(θ_eq) + K1 φ + K2 φ̇,     φ = θ − θ_eq,

    with K1 = −J(θ_eq) Λ2 + (∂G/∂θ)_eq, K2 = −J(θ_eq) Λ1 (eq. 17, see
    :func:`robjax.design.equilibrium_design`), which makes the linearisation
    J φ̈ + (∂G/∂θ)_eq φ = K1 φ + K2 φ̇ obey φ̈ + Λ1 φ̇ + Λ2 φ = 0 (local convergence only).
    The reference is ignored: θ_eq is part of the design (the law's field ``q_eq``).

    Gains: :class:`robjax.control.EquilibriumGains` ``(k1, k2)``.
    """

    gains_type = EquilibriumGains

    model: Any
    q_eq: Any

    def step(self, gains, state, measurement, reference):
        K1, K2 = gains.k1, gains.k2
        phi = measurement.q - self.q_eq
        u = dyn.gravity(self.model, self.q_eq) + apply_gain(K1, phi) + apply_gain(K2, measurement.qd)
        return u, state


__all__ = [
    "AccelerationFeedbackComputedTorque",
    "AccelerationFeedbackGains",
    "AccelerationState",
    "ComputedTorque",
    "EquilibriumStateFeedback",
    "IntegralComputedTorque",
    "IntegralState",
    "PDFeedforward",
    "PDGravity",
    "PartialFeedbackLinearization",
]
