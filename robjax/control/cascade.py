"""Melchiorri's decentralized cascade controllers for DC-motor joints, the state-variable
filter, decentralized feedforward, PIDD² and the pre-computed torque feedforward.

Seed: C. Melchiorri, *Control of robot manipulators*, "Decentralized position control"
(position feedback, slides 22-29; position and velocity feedback, 30-33; position, velocity
and acceleration feedback, 34-38; Remarks / state variable filter, 39-41; decentralized
feed-forward compensation, 54-62; pre-calculated / pre-computed torque feed-forward, 63-67).

Every law here outputs the armature voltage V_A (the amplifier command of
``simulate(..., actuator=Actuator(motors))`` with G_v = 1; for G_v != 1 fold it into k_m).
Signals are motor side: θ = K_r q, θ̇ = K_r q̇ (``Kr`` field, default 1), θ_d = K_r q_d.
The joint model of the designs is Θ/V_A = k_m / (s (1 + s T_m)) (:mod:`robjax.design.cascade`),
and the gains are the design NamedTuples of that module (``position_loop`` ...), so a design
plugs in directly: ``PositionVelocityCascade(dt=h, Kr=100.)`` with gains
``robjax.design.position_velocity_loops(...)``.

Digital implementation, control period ``dt`` (a field; it must equal the simulator's
``dt * control_every``): each PI block C(s) = K (1 + sT)/s = K T + K/s is
``y_k = K T x_k + I_k``, ``I_{k+1} = I_k + dt K x_k`` (forward Euler, I in output units).

State-variable filter (slide 39): θ̈_f = k_1 (k_2 (θ - θ_f) - θ̇_f), i.e.

    Θ_f(s)/Θ(s) = k_1 k_2 / (s² + k_1 s + k_1 k_2),  ω_nf = sqrt(k_1 k_2),  δ_f = 0.5 sqrt(k_1/k_2),

with state (θ_f, θ̇_f) discretised *exactly* for a zero-order-held θ (ZOH):
(θ_f, θ̇_f)_{k+1} = A_d (θ_f, θ̇_f)_k + B_d θ_k, [A_d B_d; 0 1] = expm([A B; 0 0] dt); the law
also keeps θ_{k-1}; its outputs at instant k are θ̇_f,k (the exact sample) and
θ̈_f,k = k_1 k_2 ((θ_{k-1} + θ_k)/2 - θ_f,k) - k_1 θ̇_f,k (the mean of the two one-sided
limits at the sample), so all three have frequency response H(jω) e^{-jωh/2} + O(h²).  The position feedback uses the raw
θ; velocity / acceleration feedback use the filter when ``estimator="filter"`` (else the
measured q̇, q̈ of the :class:`~robjax.control.protocol.Measurement`).
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp
from jax.scipy.linalg import expm

from robjax import dynamics as dyn
from robjax.control.protocol import ControlLaw
from robjax._pytree import pytree_dataclass, static_field

_ESTIMATORS = ("measured", "filter")


# --------------------------------------------------------------------------------------
# state-variable filter
# --------------------------------------------------------------------------------------
class StateVariableFilterGains(NamedTuple):
    """(k_1, k_2) of Θ_f/Θ = k_1 k_2/(s² + k_1 s + k_1 k_2); see
    ``robjax.design.state_variable_filter_gains`` (from δ_f, ω_nf)."""

    k1: Any
    k2: Any


def state_variable_filter_matrices(k1, k2):
    """Continuous (A, B, C, D) of the filter, state (θ_f, θ̇_f), input θ, outputs
    (θ_f, θ̇_f, θ̈_f): A = [[0, 1], [-k1 k2, -k1]], B = [0, k1 k2]^T, C = [I; A[1]], D = [0, 0, k1 k2]."""
    k1, k2 = jnp.asarray(k1), jnp.asarray(k2)
    z, o = jnp.zeros_like(k1 * k2), jnp.ones_like(k1 * k2)
    A = jnp.array([[z, o], [-k1 * k2, -k1]])
    B = jnp.array([z, k1 * k2])
    C = jnp.array([[o, z], [z, o], [-k1 * k2, -k1]])
    D = jnp.array([z, z, k1 * k2])
    return A, B, C, D


def _svf_zoh(k1, k2, h):
    A, B, _, _ = state_variable_filter_matrices(k1, k2)
    M = jnp.zeros((3, 3), A.dtype).at[:2, :2].set(A).at[:2, 2].set(B)
    E = expm(M * h)
    return E[:2, :2], E[:2, 2]


def state_variable_filter_discrete(k1, k2, dt):
    """Exact ZOH discretisation (A_d (..., 2, 2), B_d (..., 2)); k1, k2 scalars or per joint."""
    k1, k2 = jnp.broadcast_arrays(jnp.asarray(k1, float), jnp.asarray(k2, float))
    f = jnp.vectorize(lambda a, b: _svf_zoh(a, b, dt), signature="(),()->(2,2),(2)")
    return f(k1, k2)


def _svf_outputs(k1, k2, z, theta):
    """(θ̇_f, θ̈_f) at the current instant from the state z = (θ_f, θ̇_f, θ_{k-1}) and θ_k.

    θ̈_f jumps at a sample (the held input changes from θ_{k-1} to θ_k); the mean of its two
    one-sided limits, k1 k2 ((θ_{k-1} + θ_k)/2 - θ_f) - k1 θ̇_f, has the same half-sample lag
    as θ_f and θ̇_f (either limit alone has a phase error ~ k1 k2 h / (2ω) at low ω)."""
    return z[..., 1], k1 * k2 * (0.5 * (z[..., 2] + theta) - z[..., 0]) - k1 * z[..., 1]


def _svf_advance(k1, k2, dt, z, theta):
    Ad, Bd = state_variable_filter_discrete(k1, k2, dt)
    zf = jnp.einsum("...ij,...j->...i", Ad, z[..., :2]) + Bd * theta[..., None]
    return jnp.concatenate([zf, theta[..., None]], axis=-1)


def _svf_init(theta):
    theta = jnp.asarray(theta, dtype=jnp.result_type(theta, float))
    return jnp.stack([theta, jnp.zeros_like(theta), theta], axis=-1)  # at rest at the first sample


@pytree_dataclass
class StateVariableFilter(ControlLaw):
    """The filter alone as a (zero-output) law whose ``log`` is the estimate
    (θ_f, θ̇_f, θ̈_f) of θ = K_r q at each sample (state: (z, last estimate)); gains :class:`StateVariableFilterGains`.  Use it to
    inspect the estimator in a rollout (Melchiorri's trapezoidal-velocity example, slide 40)."""

    gains_type = StateVariableFilterGains

    dt: Any
    Kr: Any = 1.0

    def init(self, gains, measurement):
        theta = self.Kr * jnp.asarray(measurement.q)
        z = _svf_init(theta)
        return z, jnp.stack([z[..., 0], z[..., 1], jnp.zeros_like(z[..., 0])], axis=-1)  # (θ_f, θ̇_f, θ̈_f)

    def step(self, gains, state, measurement, reference):
        z, _ = state
        theta = self.Kr * jnp.asarray(measurement.q)
        v, a = _svf_outputs(gains.k1, gains.k2, z, theta)
        new = _svf_advance(gains.k1, gains.k2, self.dt, z, theta)
        return jnp.zeros_like(theta), (new, jnp.stack([z[..., 0], v, a], axis=-1))

    def log(self, gains, state, measurement, reference):
        return state[1]  # (θ_f, θ̇_f, θ̈_f) at this sample


# --------------------------------------------------------------------------------------
# cascade structures
# --------------------------------------------------------------------------------------
class CascadeState(NamedTuple):
    """Integral of the outermost-to-innermost PI block (output units) and the filter state."""

    integral: Any
    filter: Any


def _check_estimator(estimator, filt):
    if estimator not in _ESTIMATORS:
        raise ValueError(f"estimator must be one of {_ESTIMATORS}, got {estimator!r}")
    if estimator == "filter" and filt is None:
        raise ValueError("estimator='filter' needs filter=StateVariableFilterGains(k1, k2)")


def _check_model(feedforward, model):
    if feedforward and model is None:
        raise ValueError("feedforward=True needs model=robjax.design.DCMotorJoint(km, Tm)")


@dataclasses.dataclass(frozen=True)
class _Cascade(ControlLaw):
    """Shared fields and plumbing of the cascades: argument checks, motor-side signals,
    filter, PI integrator.  ``dt`` control period, ``Kr`` gear ratio (θ = K_r q),
    ``model`` a :class:`robjax.design.DCMotorJoint` for feedforward, ``filter`` the
    state-variable filter gains for ``estimator="filter"``."""

    dt: Any
    Kr: Any = 1.0
    model: Any = None
    filter: Any = None
    feedforward: bool = static_field(default=False)
    estimator: str = static_field(default="measured")

    def __post_init__(self):
        _check_model(self.feedforward, self.model)
        _check_estimator(self.estimator, self.filter)

    def init(self, gains, measurement):
        theta = self.Kr * jnp.asarray(measurement.q)
        theta = jnp.asarray(theta, jnp.result_type(theta, float))
        z = _svf_init(theta) if self.estimator == "filter" else jnp.zeros(theta.shape + (0,), theta.dtype)  # no filter
        return CascadeState(jnp.zeros_like(theta), z)

    def _signals(self, state, measurement, reference):
        theta = self.Kr * jnp.asarray(measurement.q)
        if self.estimator == "filter":
            thd, thdd = _svf_outputs(self.filter.k1, self.filter.k2, state.filter, theta)
            z = _svf_advance(self.filter.k1, self.filter.k2, self.dt, state.filter, theta)
        else:
            thd = self.Kr * jnp.asarray(measurement.qd)
            thdd = None if measurement.qdd is None else self.Kr * jnp.asarray(measurement.qdd)
            z = state.filter
        ref = (self.Kr * reference.q, self.Kr * reference.qd, self.Kr * reference.qdd)
        return theta, thd, thdd, ref, z

    def _pi(self, K, T, x, state, z):
        """C(s) = K (1 + sT)/s on x: returns (y, new state)."""
        y = K * T * x + state.integral
        return y, CascadeState(state.integral + self.dt * K * x, z)

    def log(self, gains, state, measurement, reference):
        return state.integral


@pytree_dataclass
class PositionCascade(_Cascade):
    """Position feedback with a PI (Melchiorri slides 22-29), gains ``robjax.design.PositionLoop``:

        V_A = C_P(s) (θ_r - k_TP θ),   C_P(s) = K_P (1 + s T_P)/s,   θ_r = k_TP θ_d,

    closed loop Θ/Θ_r = k_m K_P (1 + sT_P) / (s²(1 + sT_m) + k_m K_P k_TP (1 + sT_P)).
    ``feedforward=True`` (slide 54) adds the model-based voltage (1/k_m) θ̇_d + (T_m/k_m) θ̈_d,
    equivalent to Θ'_r = [k_TP + s²(1 + sT_m)/(k_m K_P (1 + sT_P))] Θ_d; it needs
    ``model = DCMotorJoint(k_m, T_m)`` and then θ ≡ θ_d for a perfect model.
    """

    def step(self, gains, state, measurement, reference):
        theta, _, _, (thd_, thd_d, thd_dd), z = self._signals(state, measurement, reference)
        x = gains.kTP * thd_ - gains.kTP * theta
        v, state = self._pi(gains.KP, gains.TP, x, state, z)
        if self.feedforward:
            v = v + thd_d / self.model.km + self.model.Tm / self.model.km * thd_dd
        return v, state


@pytree_dataclass
class PositionVelocityCascade(_Cascade):
    """Position (P) + velocity (PI) loops (Melchiorri slides 30-33), gains
    ``robjax.design.PositionVelocityLoops``:

        V_A = C_V(s) (K_P (θ_r - k_TP θ) - k_TV θ̇),   C_V(s) = K_V (1 + s T_V)/s,

    θ_r = k_TP θ_d, or with ``feedforward=True`` (slide 56, needs ``model`` for k_m)

        Θ'_r = [k_TP + s k_TV/K_P + s²/(k_m K_P K_V)] Θ_d,

    realised from the reference velocity and acceleration (no differentiation); with
    T_V = T_m it makes θ ≡ θ_d for a perfect model.  θ̇ is measured or filtered (``estimator``).
    """

    def step(self, gains, state, measurement, reference):
        theta, thd, _, (th_d, thd_d, thdd_d), z = self._signals(state, measurement, reference)
        theta_r = gains.kTP * th_d
        if self.feedforward:
            theta_r = theta_r + gains.kTV / gains.KP * thd_d + thdd_d / (self.model.km * gains.KP * gains.KV)
        x = gains.KP * (theta_r - gains.kTP * theta) - gains.kTV * thd
        return self._pi(gains.KV, gains.TV, x, state, z)


@pytree_dataclass
class PositionVelocityAccelerationCascade(_Cascade):
    """Position + velocity + acceleration (PI) loops (Melchiorri slides 34-38), gains
    ``robjax.design.PositionVelocityAccelerationLoops``:

        V_A = C_A(s) (K_V (K_P (θ_r - k_TP θ) - k_TV θ̇) - k_TA θ̈),   C_A(s) = K_A (1 + s T_A)/s,

    θ_r = k_TP θ_d, or with ``feedforward=True`` (slide 57, needs ``model`` for k_m)

        Θ'_r = [k_TP + s k_TV/K_P + s² (1 + k_m K_A k_TA)/(k_m K_P K_V K_A)] Θ_d.

    The acceleration is not measured in practice: ``estimator="filter"`` (the default, with
    ``filter=StateVariableFilterGains(k1, k2)``) estimates θ̇ and θ̈ with the state-variable
    filter (slide 39); the closed loop then has the filter's two poles as well.
    """

    estimator: str = static_field(default="filter")

    def step(self, gains, state, measurement, reference):
        theta, thd, thdd, (th_d, thd_d, thdd_d), z = self._signals(state, measurement, reference)
        if thdd is None:
            raise ValueError("estimator='measured' needs Measurement.qdd; use estimator='filter'")
        theta_r = gains.kTP * th_d
        if self.feedforward:
            km = self.model.km
            theta_r = (theta_r + gains.kTV / gains.KP * thd_d
                       + (1.0 + km * gains.KA * gains.kTA) / (km * gains.KP * gains.KV * gains.KA) * thdd_d)
        x = gains.KV * (gains.KP * (theta_r - gains.kTP * theta) - gains.kTV * thd) - gains.kTA * thdd
        return self._pi(gains.KA, gains.TA, x, state, z)


class PIDD2Gains(NamedTuple):
    """u = a2 ë + a1 ė + a0 e + a_m1 ∫e (Melchiorri slide 63's a_2, a_1, a_0, a_-1)."""

    a2: Any
    a1: Any
    a0: Any
    am1: Any


@pytree_dataclass
class PIDD2(_Cascade):
    """PIDD² with velocity / acceleration feedforward (Melchiorri slides 62-65):

        V_A = a_2 ë + a_1 ė + a_0 e + a_-1 ∫_0^t e + (1/k_m) θ̇_d + (T_m/k_m) θ̈_d,

    e = θ_d - θ (motor side, k_TP = 1), ė = θ̇_d - θ̇, ë = θ̈_d - θ̈ with θ̇, θ̈ from the
    state-variable filter (default) or measured.  With the feedforward (``feedforward=True``,
    ``model`` = DCMotorJoint) the error obeys a'_2 ë + a'_1 ė + a'_0 e + a'_-1 ∫e = (R_A/k_t) d,
    a'_2 = a_2 + T_m/k_m, a'_1 = a_1 + 1/k_m: zero error for d = 0.  Gains :class:`PIDD2Gains`.
    """

    gains_type = PIDD2Gains

    feedforward: bool = static_field(default=True)
    estimator: str = static_field(default="filter")

    def step(self, gains: PIDD2Gains, state, measurement, reference):
        theta, thd, thdd, (th_d, thd_d, thdd_d), z = self._signals(state, measurement, reference)
        if thdd is None:
            raise ValueError("estimator='measured' needs Measurement.qdd; use estimator='filter'")
        e = th_d - theta
        v = gains.a2 * (thdd_d - thdd) + gains.a1 * (thd_d - thd) + gains.a0 * e + state.integral
        state = CascadeState(state.integral + self.dt * gains.am1 * e, z)
        if self.feedforward:
            v = v + thd_d / self.model.km + self.model.Tm / self.model.km * thdd_d
        return v, state


# --------------------------------------------------------------------------------------
# centralized pre-computed torque feedforward
# --------------------------------------------------------------------------------------
@pytree_dataclass
class PrecomputedTorque(ControlLaw):
    """Centralized pre-computed torque feedforward (Melchiorri slides 66-67), in volts:

        d_d = K_r^-1 ΔM(q_d) K_r^-1 q̈_md + K_r^-1 C(q_d, q̇_d) K_r^-1 q̇_md + K_r^-1 g(q_d)
            = K_r^-1 [τ_id(q_d, q̇_d, q̈_d) - diag(inertia) q̈_d - diag(damping) q̇_d],
        V_ff = (R_A / k_t) d_d,

    τ_id = ``robjax.dynamics.inverse_dynamics(plant, ...)`` of the law's own model ``plant``
    (may differ from the true plant), ``motors`` a DCMotor (R_A, k_t, K_r per joint), and
    ``inertia`` / ``damping`` the constant link-side inertia and viscous friction already in
    the decentralized model (the ``I_load``, ``b_load`` of ``robjax.design.dc_motor_joint``);
    ΔM = M(q) - diag(inertia).  Add it to a decentralized law with :class:`Sum`; gains ``()``.
    """

    plant: Any
    motors: Any
    inertia: Any = 0.0
    damping: Any = 0.0

    def step(self, gains, state, measurement, reference):
        tau = dyn.inverse_dynamics(self.plant, reference.q, reference.qd, reference.qdd)
        d = (tau - self.inertia * reference.qdd - self.damping * reference.qd) / self.motors.Kr
        return self.motors.RA / self.motors.kt * d, state
