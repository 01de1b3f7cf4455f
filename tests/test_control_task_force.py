"""Task-space velocity / torque control and force control (lecture 10, Taghirad ch. 6)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import dynamics as dyn
from robjax import environment as envm
from robjax import trajectory
from robjax.control.force import ForceControl, ForceGains, predicted_force_error
from robjax.control.protocol import Measurement, Reference
from robjax.control.task_space import (
    OperationalSpace, TaskComputedTorque, TaskGains, TaskVelocity, TaskVelocityGains,
    kinematic_rollout, pose_reference, pose_setpoint, task_error,
)
from robjax.plants._planar import planar
from robjax.plants._puma560 import puma560
from robjax.simulate import simulate_jit

P2 = planar(2)
Q0 = jnp.array([0.3, 1.2])
JOINT_REF = trajectory.setpoint(jnp.zeros(2))  # ignored by the task-space laws
XY = (0, 1)


def _x(q):
    return dyn.forward_kinematics(P2, q)[:2, 3]


def test_task_computed_torque_linear_error_dynamics_planar2():
    """Square J (x-y task of planar(2)), exact model: e'' + K_D e' + K_P e = 0 in task space."""
    e0 = jnp.array([0.1, -0.05])
    law = TaskComputedTorque(P2, trajectory.setpoint(_x(Q0) + e0), task="position", rows=XY)
    kp, kd, dt, steps = 25.0, 6.0, 1e-3, 600  # wn = 5, zeta = 0.6, wd = 4
    traj = simulate_jit(P2, law, TaskGains(kp, kd), JOINT_REF, (Q0, jnp.zeros(2)), dt=dt, steps=steps)
    t = np.asarray(traj.t)
    closed = np.exp(-3.0 * t)[:, None] * (np.cos(4 * t) + 0.75 * np.sin(4 * t))[:, None] * np.asarray(e0)
    err = np.asarray(traj.log)
    np.testing.assert_allclose(err, closed, atol=2e-4)  # O(dt) zero-order-hold error
    assert np.abs(err[-1]).max() < 0.1 * np.abs(e0).max()


def _step(law, gains, q, qd, t=0.3):
    m = Measurement(t=jnp.asarray(0.0), q=q, qd=qd)
    s = law.init(gains, m)
    return law.step(gains, s, Measurement(t=jnp.asarray(t), q=q, qd=qd), Reference(q, qd, qd))[0]


def test_operational_space_equals_computed_torque_square():
    ref = trajectory.quintic(_x(Q0), _x(Q0) + jnp.array([0.2, 0.1]), 1.0)
    g = TaskGains(jnp.array([30.0, 20.0]), jnp.array([8.0, 7.0]))
    ct = TaskComputedTorque(P2, ref, task="position", rows=XY)
    os_ = OperationalSpace(P2, ref, task="position", rows=XY)
    q, qd = jnp.array([0.4, 1.0]), jnp.array([0.5, -0.3])
    np.testing.assert_allclose(jax.jit(_step)(os_, g, q, qd), jax.jit(_step)(ct, g, q, qd), rtol=1e-10)


def _accel_check(law, gains, q, qd, t=0.3):
    """(tau, task acceleration J q'' + Jdot q' on the true plant = law.model, commanded a_x)."""
    tau = _step(law, gains, q, qd, t)
    s = task_error(law.model, law.reference, law.task, law.rows, q, qd, t)
    qdd = dyn.forward_dynamics(law.model, q, qd, tau)
    return tau, s.J @ qdd + s.Jdot_qd, s.a_ff + gains.kd * s.ed + gains.kp * s.e


def test_pose_laws_square_puma_and_redundant_planar3():
    puma = puma560()
    q = jnp.array([0.1, -0.6, 0.4, 0.3, 0.5, -0.2])
    qd = jnp.array([0.2, -0.1, 0.3, 0.1, -0.2, 0.4])
    Td = dyn.forward_kinematics(puma, q + 0.05)
    ref = pose_reference(trajectory.cubic(Td[:3, 3], Td[:3, 3] + 0.1, 2.0), Td[:3, :3],
                         trajectory.cubic(jnp.zeros(3), jnp.array([0.1, 0.0, 0.2]), 2.0))
    g = TaskGains(16.0, 8.0)
    check = jax.jit(_accel_check)
    tau_ct, acc_ct, a_x = check(TaskComputedTorque(puma, ref, task="pose"), g, q, qd)
    tau_os, acc_os, _ = check(OperationalSpace(puma, ref, task="pose"), g, q, qd)
    np.testing.assert_allclose(tau_os, tau_ct, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(acc_ct, a_x, atol=1e-8)  # V_b' = a_x on the true plant
    # redundant planar(3): J q'' + Jdot q' = a_x with the M^-1-weighted inverse (damping 0)
    p3 = planar(3)
    q3, qd3 = jnp.array([0.3, 0.7, -0.4]), jnp.array([0.2, 0.1, -0.3])
    x3 = dyn.forward_kinematics(p3, q3)[:2, 3]
    law3 = OperationalSpace(p3, trajectory.setpoint(x3 + 0.1), task="position", rows=XY)
    _, acc3, a3 = check(law3, g, q3, qd3)
    np.testing.assert_allclose(acc3, a3, atol=1e-9)


def test_velocity_control_puma_log_error_decays_exponentially():
    """Kinematic loop qd = J_b^-1 K_x X_e with a constant X_d: X_e(t) = exp(X_e(0) e^{-k t})."""
    puma = puma560()
    q0 = jnp.array([0.1, -0.6, 0.4, 0.3, 0.5, -0.2])
    Td = dyn.forward_kinematics(puma, q0 + jnp.array([0.2, -0.15, 0.1, 0.3, -0.2, 0.25]))
    law = TaskVelocity(puma, pose_setpoint(Td), task="pose")
    k, dt, steps = 2.0, 0.01, 150
    t, q, e = jax.jit(kinematic_rollout, static_argnames=("dt", "steps"))(
        law, TaskVelocityGains(k), q0, dt=dt, steps=steps)
    e, t = np.asarray(e), np.asarray(t)
    np.testing.assert_allclose(e, np.exp(-k * t)[:, None] * e[0], atol=1e-6 * np.abs(e[0]).max() + 1e-9)
    assert np.linalg.norm(e[-1]) < 0.06 * np.linalg.norm(e[0])


def test_velocity_control_torque_servo_planar2_converges():
    x_d = _x(Q0) + jnp.array([0.15, 0.1])
    law = TaskVelocity(P2, trajectory.setpoint(x_d), damping=0.01, task="position", rows=XY)
    gains = TaskVelocityGains(kx=4.0, ki=0.0, kp=400.0, kd=40.0)
    traj = simulate_jit(P2, law, gains, JOINT_REF, (Q0, jnp.zeros(2)), dt=2e-3, steps=750)
    e = np.linalg.norm(np.asarray(traj.log), axis=1)
    assert e[-1] < 0.01 * e[0]
    assert np.all(np.diff(e[50:]) < 1e-6)  # monotone after the servo transient


# ------------------------------------------------------------------------ force control
FQ0 = jnp.array([-0.4, 1.4])  # tool at x ~ 1.461, y ~ 0.452
WALL = envm.wall(point=[1.5, 0.0, 0.0], normal=[-1.0, 0.0, 0.0], stiffness=1000.0, damping=50.0)
FD = jnp.array([10.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # push the wall along +x with 10 N


def _force_run(model, gains, steps=3000, env=WALL):
    """The contact loop through simulate: -J^T F_tip in the dynamics, F_tip measured by the
    law and recorded in Trajectory.contact_wrench."""
    law = ForceControl(model, FD)
    return simulate_jit(P2, law, gains, trajectory.setpoint(FQ0), (FQ0, jnp.zeros(2)), dt=1e-3,
                        steps=steps, record_every=10, environment=env)


def test_force_control_reaches_fd_against_wall():
    # lecture 10 ideal case: exact gravity model, no sensor feedback -> F_tip = F_d
    tr = _force_run(P2, ForceGains(kd=5.0))
    F = np.asarray(tr.contact_wrench)
    assert F[0, 0] == 0.0 and np.abs(tr.qd[-1]).max() < 1e-4
    np.testing.assert_allclose(F[-1, :2], [10.0, 0.0], atol=1e-3)
    # gravity model 20 % light and a posture PD: the integral removes the force error
    light = planar(2, masses=[0.8, 0.8])
    tr = _force_run(light, ForceGains(kf=20.0, kp=20.0, kd=10.0))
    np.testing.assert_allclose(np.asarray(tr.contact_wrench)[-1, :2], [10.0, 0.0], atol=1e-3)


def test_force_control_without_integral_error_matches_statics():
    light = planar(2, masses=[0.8, 0.8])
    gains = ForceGains(kf=0.0, kp=20.0, kd=10.0)
    tr = _force_run(light, gains)
    q_ss, F_ss = tr.q[-1], np.asarray(tr.contact_wrench)[-1]
    assert np.abs(tr.qd[-1]).max() < 1e-4  # (a slow residual settling of ~3e-5 rad/s)
    dF = predicted_force_error(P2, ForceControl(light, FD), gains, q_ss, FQ0, rows=XY)
    np.testing.assert_allclose(F_ss - np.asarray(FD), dF, atol=2e-3)
    assert abs(dF[0]) > 0.5 and abs(dF[1]) < 2e-3  # a real error, along the wall normal only


# ------------------------------------------------------------------ jit, vmap, grad of gains
def _cost_task(law, gains, steps=40):
    tr = simulate_jit(P2, law, gains, JOINT_REF, (Q0, jnp.zeros(2)), dt=5e-3, steps=steps)
    return jnp.sum(tr.log**2)


H = 1e-4
KS = jnp.array([10.0, 20.0 - H, 20.0, 20.0 + H, 40.0])  # one batch: values, grads and a central difference


def _batched(gains, field, ks):
    n = ks.shape[0]
    G = jax.tree.map(lambda x: jnp.full((n,), x), gains)
    return G._replace(**{field: ks})


@pytest.mark.parametrize("kind", ["ct", "os", "vel"])
def test_task_laws_jit_vmap_grad_over_gains(kind):
    ref = trajectory.setpoint(_x(Q0) + jnp.array([0.1, 0.05]))
    if kind == "vel":
        law = TaskVelocity(P2, ref, damping=0.01, task="position", rows=XY)
        gains, field = TaskVelocityGains(kx=3.0, kp=300.0, kd=30.0), "kx"
    else:
        cls = TaskComputedTorque if kind == "ct" else OperationalSpace
        law, gains, field = cls(P2, ref, task="position", rows=XY), TaskGains(25.0, 10.0), "kp"
    vg = jax.jit(jax.vmap(jax.value_and_grad(lambda G: _cost_task(law, G))))
    val, grad = vg(_batched(gains, field, KS))
    assert val[4] < val[0]  # stiffer gain, smaller error
    assert all(np.isfinite(x).all() for x in jax.tree.leaves(grad))
    dk = getattr(grad, field)
    np.testing.assert_allclose(dk[2], (val[3] - val[1]) / (2 * H), rtol=1e-4)
    assert dk[2] < 0.0


def test_force_law_jit_vmap_grad_smooth_wall():
    light = planar(2, masses=[0.8, 0.8])

    def final_force(kf, k_w):
        e = envm.wall([1.47, 0.0, 0.0], [-1.0, 0.0, 0.0], k_w, 50.0, smooth=True, width=1e-3)
        tr = _force_run(light, ForceGains(kf=kf, kp=20.0, kd=10.0), steps=300, env=e)
        return tr.contact_wrench[-1, 0]

    kfs = jnp.array([0.0, 5.0 - 1e-3, 5.0, 5.0 + 1e-3])
    vals, (gkf, gkw) = jax.jit(jax.vmap(jax.value_and_grad(final_force, argnums=(0, 1)), in_axes=(0, None)))(
        kfs, 1000.0)
    assert np.all(np.isfinite(gkf)) and np.all(np.isfinite(gkw)) and gkf[2] != 0.0
    np.testing.assert_allclose(gkf[2], (vals[3] - vals[1]) / 2e-3, rtol=1e-4)
    # the smooth wall matches the hard one in contact, up to O(k_w w) * exp(-delta / w)
    env = envm.wall([1.47, 0.0, 0.0], [-1.0, 0.0, 0.0], 1000.0, 50.0, smooth=True, width=1e-3)
    hard = envm.wall([1.47, 0.0, 0.0], [-1.0, 0.0, 0.0], 1000.0, 50.0)
    p, pd = jnp.array([1.48, 0.3, 0.0]), jnp.array([0.01, 0.0, 0.0])
    np.testing.assert_allclose(env.normal_force(p, pd), hard.normal_force(p, pd), rtol=1e-3)
    np.testing.assert_allclose(hard.normal_force(p, pd), 10.5)
    assert hard.normal_force(p - jnp.array([0.03, 0, 0]), pd) == 0.0
