"""Force control: gravity compensation plus the desired wrench through J^T.

Seed: Lee, MEEN 408 lecture 10, "Force Control".  With F_tip the wrench the manipulator
applies to the environment, M q'' + c + g + b + J^T F_tip = tau; when the robot moves
slowly, g(q) + J^T F_tip = tau, so without a force sensor

    tau = g^(q) + J^T(q) F_d                                        (lecture 10)

applies F_d if the gravity model g^ is exact.  With a wrist force sensor
(``Measurement.force`` = F_tip) integral action removes the steady error:

    tau = g^(q) + J^T (F_d + K_F int (F_d - F_tip) dt) + K_P (q_d - q) + K_D (qd_d - qd).

The joint PD on simulate's joint reference is optional (K_P = K_D = 0 by default): K_D
damps the motion (the lecture's "moves slowly"), K_P holds a posture but biases the
force.  At a static equilibrium q_ss without integral action the model predicts the
force error J^T (F_tip - F_d) = g^(q) - g(q) + K_P (q_d - q) (see :func:`predicted_force_error`).
Wrenches are world-frame ``[f; m]`` at the tool origin (:mod:`robjax.environment`).
Closed loop with contact: ``simulate(plant, ForceControl(model, F_d), ForceGains(...),
reference, x0, dt=..., steps=..., environment=wall(...))`` adds -J^T F_tip to the plant's
dynamics and hands F_tip to the law as ``Measurement.force``.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from robjax import dynamics as dyn
from robjax.control.protocol import ControlLaw, apply_gain
from robjax._pytree import pytree_dataclass, static_field

__all__ = ["ForceGains", "ForceControl", "predicted_force_error"]


class ForceGains(NamedTuple):
    """kf: integral gain K_F on the force error (0: open loop, the lecture's law);
    kp, kd: optional joint PD on the joint reference."""

    kf: Any = 0.0
    kp: Any = 0.0
    kd: Any = 0.0


@pytree_dataclass
class ForceControl(ControlLaw):
    """tau = g^(q) + J^T (F_d + K_F int (F_d - F) dt) + K_P (q_d - q) + K_D (qd_d - qd)
    (module docstring).  ``wrench`` is F_d (6,) or a pytree callable ``t -> F_d``; g^ and J
    come from ``model``.  Without a measured force (``measurement.force is None``) the
    integral stays at zero.  State: (int (F_d - F) dt, t_prev)."""

    gains_type = ForceGains

    model: Any
    wrench: Any
    frame: int = static_field(default=-1)

    def desired(self, t):
        return self.wrench(t) if callable(self.wrench) else jnp.asarray(self.wrench)

    def init(self, gains, measurement):
        dtype = jnp.result_type(measurement.q)
        return jnp.zeros(6, dtype), jnp.asarray(measurement.t, dtype)

    def step(self, gains, state, measurement, reference):
        integral, t_prev = state
        t, q, qd = measurement.t, measurement.q, measurement.qd
        Fd = self.desired(t)
        if measurement.force is not None:
            integral = integral + (t - t_prev) * (Fd - measurement.force)
        J = dyn.jacobian(self.model, q, self.frame)
        tau = (dyn.gravity(self.model, q) + J.T @ (Fd + apply_gain(gains.kf, integral))
               + apply_gain(gains.kp, reference.q - q) + apply_gain(gains.kd, reference.qd - qd))
        return tau, (integral, t)

    def log(self, gains, state, measurement, reference):
        return state[0]


def predicted_force_error(plant, law: ForceControl, gains: ForceGains, q, q_d, t=0.0, rows=None):
    """Steady force error F_tip - F_d that the statics predict at a rest configuration q
    without integral action: J^T (F_tip - F_d) = g^(q) - g(q) + K_P (q_d - q), solved by
    least squares over the wrench components ``rows`` (default: the first n)."""
    J = dyn.jacobian(plant, q, law.frame)
    n = J.shape[1]
    rows = list(range(n)) if rows is None else list(rows)
    rhs = dyn.gravity(law.model, q) - dyn.gravity(plant, q) + apply_gain(gains.kp, q_d - q)
    Jr = J[jnp.array(rows)]
    dF = jnp.linalg.lstsq(Jr.T, rhs)[0]
    return jnp.zeros(6, J.dtype).at[jnp.array(rows)].set(dF)
