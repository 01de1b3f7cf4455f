"""Task-space control laws: velocity input (resolved rates) and torque input (computed
torque in task space, and the Lambda / eta operational-space form).

Seeds: Lee, MEEN 408 lecture 10, "Task-Space Motion Control – Velocity Input" and
"– Torque/Force Input"; Taghirad, ch. 6, "Computed Torque in Task Space".

References.  :func:`robjax.simulate.simulate` hands every law a *joint-space*
``Reference(q, qd, qdd)``; these laws ignore it and read their task-space reference from
their own ``reference`` field, a pytree callable of t (so it is traced, batched and
differentiated like any other field):

* ``task="position"``: ``reference(t) -> (x_d, xd_d, xdd_d)``, the tool-origin position
  components ``rows`` (e.g. ``(0, 1)`` for the x-y task of a planar arm) in the world frame.
  Any :mod:`robjax.trajectory` object over vectors of that length serves.
* ``task="pose"``: ``reference(t) -> (X_d, V_d, Vdot_d)``, the desired pose X_d in SE(3)
  and its body twist V_d = vee(X_d^-1 Xdot_d) (and derivative), ``[v; omega]`` ordering;
  build one with :func:`pose_reference` (derivatives by ``jax.jvp`` in t) or
  :func:`pose_setpoint`.

Task error (pose): X = T(q) the tool pose, X_e = log(X^-1 X_d) (lecture 10's X_e, in the
tool frame {b}); the velocity error is V_e = Ad_{X^-1 X_d} V_d - V_b, V_b = J_b q', and
J_b = diag(R^T, R^T) J the body Jacobian ([v; omega] of the tool origin in {b}).
Position: e = x_d - x, e' = xd_d - J q'.

Pseudo-inverse.  Non-square (or singular) Jacobians use the damped least-squares inverse
J^+ = J^T (J J^T + lambda^2 I)^-1 (m <= n; (J^T J + lambda^2 I)^-1 J^T for m > n);
``damping = 0`` gives the exact inverse for square J.  For a redundant arm the null-space
motion is not controlled by these laws (add joint damping if it drifts).
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from robjax import dynamics as dyn
from robjax import _carry, integrators, lie
from robjax.control.protocol import ControlLaw, apply_gain
from robjax._pytree import pytree_dataclass, static_field

__all__ = [
    "TaskGains", "TaskVelocityGains", "TaskVelocity", "TaskComputedTorque", "OperationalSpace",
    "PoseReference", "PosePath", "pose_reference", "pose_setpoint", "damped_pinv_solve",
    "task_error", "body_jacobian", "kinematic_rollout",
]


# --------------------------------------------------------------------------- references
@pytree_dataclass
class PoseReference:
    """(X_d, V_d, Vdot_d) from a pose path ``path(t) -> 4 x 4``: V_d = vee(X_d^-1 Xdot_d)
    (body twist) and its time derivative, both by forward-mode differentiation in t."""

    path: Any

    def __call__(self, t):
        t = jnp.asarray(t, dtype=jnp.result_type(float))

        def body_twist(s):
            X, Xd = jax.jvp(self.path, (s,), (jnp.ones_like(s),))
            return lie.vee6(lie.se3_inverse(X) @ Xd)

        V, Vdot = jax.jvp(body_twist, (t,), (jnp.ones_like(t),))
        return self.path(t), V, Vdot


@pytree_dataclass
class PosePath:
    """X(t) = [R0 exp(rotvec(t)^), position(t)]; ``position`` and ``rotvec`` are
    :mod:`robjax.trajectory`-style callables over 3-vectors (only their first output is
    used); ``rotvec=None`` keeps the orientation R0."""

    position: Any
    R0: Any
    rotvec: Any = None

    def __call__(self, t):
        p = self.position(t)[0]
        R = self.R0 if self.rotvec is None else self.R0 @ lie.so3_exp(self.rotvec(t)[0])
        top = jnp.concatenate([R, p[:, None]], axis=1)
        return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]], dtype=top.dtype)], axis=0)


def pose_reference(position, R0=None, rotvec=None) -> PoseReference:
    """Pose reference X_d(t) = [R0 exp(rotvec(t)^), position(t)] with body twist and
    acceleration; e.g. ``pose_reference(trajectory.quintic(p0, pf, 1.0), R0)``."""
    R0 = jnp.eye(3) if R0 is None else jnp.asarray(R0, dtype=jnp.result_type(float))
    return PoseReference(PosePath(position, R0, rotvec))


@pytree_dataclass
class _ConstantPose:
    pose: Any

    def __call__(self, t):
        return self.pose


def pose_setpoint(T) -> PoseReference:
    """Constant pose reference X_d = T (V_d = Vdot_d = 0)."""
    return PoseReference(_ConstantPose(jnp.asarray(T, dtype=jnp.result_type(float))))


# --------------------------------------------------------------------------- kinematics
def damped_pinv_solve(J, v, damping=0.0):
    """J^+ v with the damped least-squares inverse (see the module docstring)."""
    m, n = J.shape
    lam2 = jnp.asarray(damping) ** 2
    if m <= n:
        return J.T @ jnp.linalg.solve(J @ J.T + lam2 * jnp.eye(m, dtype=J.dtype), v)
    return jnp.linalg.solve(J.T @ J + lam2 * jnp.eye(n, dtype=J.dtype), J.T @ v)


def body_jacobian(plant, q, frame: int = -1):
    """J_b = diag(R^T, R^T) J: the tool-frame Jacobian, V_b = J_b q' = vee(X^-1 Xdot)."""
    R = dyn.forward_kinematics(plant, q, frame)[:3, :3]
    J = dyn.jacobian(plant, q, frame)
    return jnp.concatenate([R.T @ J[:3], R.T @ J[3:]], axis=0)


class TaskState(NamedTuple):
    """What the task-space laws need at one instant (task coordinates)."""

    e: Any  # task error (x_d - x, or X_e = log(X^-1 X_d))
    ed: Any  # velocity error
    v_ff: Any  # feedforward velocity (xd_d, or Ad_{X^-1 X_d} V_d)
    a_ff: Any  # feedforward acceleration d/dt v_ff
    J: Any  # task Jacobian (rows of J, or J_b)
    Jdot_qd: Any  # Jdot q'


def task_error(plant, reference, task: str, rows, q, qd, t, frame: int = -1) -> TaskState:
    """Task error, velocity error, feedforward and Jacobian terms (module docstring).

    Pose feedforward acceleration: d/dt (Ad_{X_e} V_d) = Ad_{X_e} Vdot_d - ad_{V_b} Ad_{X_e} V_d
    (with X_e = X^-1 X_d, from Xdot_e = -[V_b] X_e + X_e [V_d]).
    """
    if task == "position":
        rows = list(rows)
        x = dyn.forward_kinematics(plant, q, frame)[:3, 3][jnp.array(rows)]
        J = dyn.jacobian(plant, q, frame)[jnp.array(rows)]
        x_d, xd_d, xdd_d = reference(t)
        Jdq = dyn.jacobian_dot_qd(plant, q, qd, frame)[jnp.array(rows)]
        return TaskState(x_d - x, xd_d - J @ qd, xd_d, xdd_d, J, Jdq)
    if task == "pose":
        X = dyn.forward_kinematics(plant, q, frame)
        X_d, V_d, Vdot_d = reference(t)
        Xe = lie.se3_inverse(X) @ X_d
        Ad = lie.adjoint(Xe)
        Jb, Jbdq = jax.jvp(lambda qq: body_jacobian(plant, qq, frame), (q,), (qd,))
        Vb = Jb @ qd
        W = Ad @ V_d
        a_ff = Ad @ Vdot_d - lie.ad(Vb) @ W
        return TaskState(lie.se3_log(Xe), W - Vb, W, a_ff, Jb, Jbdq @ qd)
    raise ValueError(f"task must be 'position' or 'pose', got {task!r}")


def _integrate_error(state, e, t):
    integral, t_prev = state
    return integral + (t - t_prev) * e, t


def _init_integral(law, q, t):
    m = 6 if law.task == "pose" else len(law.rows)
    dtype = jnp.result_type(q)
    return jnp.zeros(m, dtype), jnp.asarray(t, dtype)


# --------------------------------------------------------------------------- velocity input
@dataclasses.dataclass(frozen=True)
class _TaskSpaceLaw(ControlLaw):
    """Shared by the task-space laws: the fields (estimated ``model``, task ``reference``,
    damped-pseudoinverse ``damping``, ``task`` ("position" or "pose"), task ``rows``,
    end-effector ``frame``), the integral state (int e, t_prev) and the logged task error e_x."""

    model: Any
    reference: Any
    damping: Any = 0.0
    task: str = static_field(default="position")
    rows: tuple = static_field(default=(0, 1, 2))
    frame: int = static_field(default=-1)

    def init(self, gains, measurement):
        return _init_integral(self, measurement.q, measurement.t)

    def log(self, gains, state, measurement, reference):
        return task_error(self.model, self.reference, self.task, self.rows, measurement.q,
                          measurement.qd, measurement.t, self.frame).e


class TaskVelocityGains(NamedTuple):
    """kx: task error gain K_x (K_p of lecture 10), ki: task integral gain K_i;
    kp, kd: joint servo PD on the commanded joint motion (q_c, qd_c)."""

    kx: Any
    ki: Any = 0.0
    kp: Any = 0.0
    kd: Any = 0.0


@pytree_dataclass
class TaskVelocity(_TaskSpaceLaw):
    """Task-space motion control with velocity input (lecture 10):

        V_c = Ad_{X^-1 X_d} V_d + K_x X_e + K_i int X_e dt,   X_e = log(X^-1 X_d),
        qd_c = J_b^+ V_c   (damped pseudo-inverse, damping lambda),

    (position task: V_c = xd_d + K_x e + K_i int e, qd_c = J^+ V_c).  A torque-controlled
    robot tracks qd_c with a joint servo: q_c = int qd_c dt (kept in the state, starting
    at the measured q) and

        tau = g^(q) + K_P (q_c - q) + K_D (qd_c - qd),

    g^ from ``model``.  :meth:`velocity_command` gives qd_c alone (the kinematic loop
    qd = qd_c of :func:`kinematic_rollout`).  State: (int e, t_prev, q_c, qd_c_prev).
    """

    gains_type = TaskVelocityGains

    task: str = static_field(default="pose")

    def init(self, gains, measurement):
        integral, t0 = _init_integral(self, measurement.q, measurement.t)
        q = jnp.asarray(measurement.q)
        return integral, t0, q, jnp.zeros_like(q)

    def velocity_command(self, gains, integral, q, qd, t):
        s = task_error(self.model, self.reference, self.task, self.rows, q, qd, t, self.frame)
        V = s.v_ff + apply_gain(gains.kx, s.e) + apply_gain(gains.ki, integral)
        return damped_pinv_solve(s.J, V, self.damping), s

    def step(self, gains, state, measurement, reference):
        integral, t_prev, q_c, qd_c_prev = state
        t, q, qd = measurement.t, measurement.q, measurement.qd
        q_c = q_c + (t - t_prev) * qd_c_prev
        s = task_error(self.model, self.reference, self.task, self.rows, q, qd, t, self.frame)
        integral = integral + (t - t_prev) * s.e
        V = s.v_ff + apply_gain(gains.kx, s.e) + apply_gain(gains.ki, integral)
        qd_c = damped_pinv_solve(s.J, V, self.damping)
        tau = (dyn.gravity(self.model, q) + apply_gain(gains.kp, q_c - q)
               + apply_gain(gains.kd, qd_c - qd))
        return tau, (integral, t, q_c, qd_c)


def kinematic_rollout(law: TaskVelocity, gains, q0, *, dt: float, steps: int):
    """Kinematic loop qd = qd_c(q, t) (a perfect joint-velocity servo), RK4 with step dt
    (:func:`robjax.integrators.ode_step`); the task integral is advanced by Euler.  Returns (t, q, e): (steps + 1,) samples of
    time, joints and task error (X_e or x_d - x)."""
    q0 = jnp.asarray(q0, dtype=jnp.result_type(float))
    zero = jnp.zeros_like(q0)
    integral0, _ = _init_integral(law, q0, 0.0)

    def body(carry, k):
        q, integral = carry
        t = k * dt
        e = task_error(law.model, law.reference, law.task, law.rows, q, zero, t, law.frame).e
        q_new = integrators.ode_step(
            lambda s, x: law.velocity_command(gains, integral, x, zero, s)[0], t, q, dt, "rk4")
        return (q_new, integral + dt * e), (t, q, e)

    carry = _carry.like((q0, integral0), (law, gains))
    (qf, integral), (t, q, e) = jax.lax.scan(body, carry, jnp.arange(steps))
    ef = task_error(law.model, law.reference, law.task, law.rows, qf, zero, steps * dt, law.frame).e
    cat = lambda a, b: jnp.concatenate([a, b[None]], axis=0)  # noqa: E731
    return cat(t, jnp.asarray(steps * dt, t.dtype)), cat(q, qf), cat(e, ef)


# --------------------------------------------------------------------------- torque input
class TaskGains(NamedTuple):
    """Task-space PD(+I) gains of a_x = xdd_d + K_D e' + K_P e + K_I int e."""

    kp: Any
    kd: Any
    ki: Any = 0.0


def _task_acceleration(law, gains, state, measurement):
    t, q, qd = measurement.t, measurement.q, measurement.qd
    s = task_error(law.model, law.reference, law.task, law.rows, q, qd, t, law.frame)
    integral, t = _integrate_error(state, s.e, t)
    a_x = (s.a_ff + apply_gain(gains.kd, s.ed) + apply_gain(gains.kp, s.e)
           + apply_gain(gains.ki, integral))
    return a_x, s, (integral, t)


@pytree_dataclass
class TaskComputedTorque(_TaskSpaceLaw):
    """Computed torque in task space (Taghirad ch. 6; lecture 10):

        a_x = xdd_d + K_D e_x' + K_P e_x (+ K_I int e_x),
        a_q = J^+ (a_x - Jdot q'),         tau = M^(q) a_q + n^(q, q'),

    with J^+ = J^-1 for square J (``damping = 0``), the damped pseudo-inverse otherwise;
    M^, n^ = C q' + g + friction from ``model``.  With a perfect model and square J the
    task error obeys e'' + K_D e' + K_P e = 0 (position task).  Pose task: e_x = X_e,
    e_x' = V_e, xdd_d = d/dt (Ad_{X^-1 X_d} V_d) (see :func:`task_error`).
    State: (int e, t_prev)."""

    gains_type = TaskGains

    def step(self, gains, state, measurement, reference):
        q, qd = measurement.q, measurement.qd
        a_x, s, state = _task_acceleration(self, gains, state, measurement)
        a_q = damped_pinv_solve(s.J, a_x - s.Jdot_qd, self.damping)
        tau = dyn.mass_matrix(self.model, q) @ a_q + dyn.bias(self.model, q, qd)
        return tau, state


@pytree_dataclass
class OperationalSpace(_TaskSpaceLaw):
    """Task-space torque control with the task-space dynamics (lecture 10,
    F = Lambda(theta) Vdot + eta(theta, V), tau = J^T F):

        Lambda = (J M^-1 J^T + lambda^2 I)^-1,   eta = Lambda (J M^-1 n - Jdot q'),
        F = Lambda a_x + eta,                    tau = J^T F,

    a_x as in :class:`TaskComputedTorque`.  For square J and lambda = 0 this equals the
    task-space computed torque exactly (J^T Lambda = M J^-1); for a redundant arm it
    realises J q'' + Jdot q' = a_x with the dynamically consistent (M^-1-weighted) inverse.
    State: (int e, t_prev)."""

    gains_type = TaskGains

    def dynamics(self, q, qd, J, Jdot_qd):
        """(Lambda, eta) of the model in task coordinates."""
        M = dyn.mass_matrix(self.model, q)
        n = dyn.bias(self.model, q, qd)
        MinvJT = jnp.linalg.solve(M, J.T)
        m = J.shape[0]
        Lam = jnp.linalg.inv(J @ MinvJT + jnp.asarray(self.damping) ** 2 * jnp.eye(m, dtype=J.dtype))
        eta = Lam @ (MinvJT.T @ n - Jdot_qd)
        return Lam, eta

    def step(self, gains, state, measurement, reference):
        q, qd = measurement.q, measurement.qd
        a_x, s, state = _task_acceleration(self, gains, state, measurement)
        Lam, eta = self.dynamics(q, qd, s.J, s.Jdot_qd)
        return s.J.T @ (Lam @ a_x + eta), state
