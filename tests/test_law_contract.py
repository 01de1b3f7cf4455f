"""One contract over every control law (as optax tests every transform with one test).

A law earns these checks by being added to ``CASES``: ``init``/``step`` give a torque of
shape (n,) and a state of a fixed structure; the law works under ``jit``; ``vmap`` over a
batch of gains and over a batch of laws (its estimated model and other leaves); ``grad``
with respect to every gain leaf is finite and matches central finite differences along a
random direction; and ``check_gains`` refuses a NaN leaf and gains of another type, naming
the argument.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import control as C
from robjax import design, trajectory
from robjax.actuators import dc_motor
from robjax.control.protocol import Measurement, Reference, check_gains
from robjax.plants import planar, single_joint

f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
P2 = planar(2)
P2_MODEL = planar(2, masses=[1.2, 0.8])
SJ = single_joint()
DT = 1e-3
MOTOR = dc_motor(Kr=100.0)
JM = design.dc_motor_joint(MOTOR.RA, MOTOR.I, MOTOR.kt, MOTOR.kv, b=MOTOR.b, I_load=SJ.M, b_load=SJ.b, K_r=100.0)
SVF = C.StateVariableFilterGains(*design.state_variable_filter_gains(0.7, 200.0))
KM, TM = float(JM.km), float(JM.Tm)
XY = (0, 1)


def _pd2():
    return C.PDGains(f64([30.0, 20.0]), f64([8.0, 6.0]))


def _pid2():
    return C.PIDGains(f64([30.0, 20.0]), f64([5.0, 4.0]), f64([8.0, 6.0]), f64(0.5))


# name -> (law, gains, n, measurement extras)
CASES = {
    "PD": (C.PD(), _pd2(), 2),
    "P": (C.P(), C.PGains(f64([30.0, 20.0])), 2),
    "PI": (C.PI(), C.PIGains(f64([30.0, 20.0]), f64([5.0, 4.0])), 2),
    "PID": (C.PID(), _pid2(), 2),
    "PID-clamping": (C.pid(5.0, "measurement", "clamping"), _pid2(), 2),
    "PID-back-calculation": (C.pid(5.0, "error", "back_calculation"), _pid2(), 2),
    "PDGravity": (C.PDGravity(P2_MODEL), _pd2(), 2),
    "PDFeedforward": (C.PDFeedforward(P2_MODEL), _pd2(), 2),
    "ComputedTorque": (C.ComputedTorque(P2_MODEL), _pd2(), 2),
    "IntegralComputedTorque": (C.IntegralComputedTorque(P2_MODEL), _pid2(), 2),
    "AccelerationFeedbackComputedTorque": (
        C.AccelerationFeedbackComputedTorque(P2_MODEL),
        C.AccelerationFeedbackGains(f64([36.0, 36.0]), f64([12.0, 12.0]), f64([-0.5, -0.5])), 2),
    "EquilibriumStateFeedback": (
        C.EquilibriumStateFeedback(P2_MODEL, f64([0.3, -0.2])),
        design.equilibrium_design(P2_MODEL, f64([0.3, -0.2]), -6.0), 2),
    "RobustInverseDynamics": (
        C.robust_inverse_dynamics(P2_MODEL),
        C.RobustGains(kp=f64(25.0), kd=f64(10.0), rho=f64(2.0), epsilon=f64(0.05), Q=f64(1.0)), 2),
    "AdaptiveInverseDynamics": (
        C.adaptive_inverse_dynamics(single_joint(M=0.6, m=1.2), DT),
        C.AdaptiveGains(kp=f64(25.0), kd=f64(10.0), gamma=f64([0.05] * 3), Q=f64(1.0)), 1),
    "SlotineLi": (
        C.slotine_li(single_joint(M=0.6, m=1.2), DT),
        C.SlotineLiGains(lam=f64(5.0), kd=f64(5.0), gamma=f64([0.5] * 3)), 1),
    "PositionCascade": (C.PositionCascade(dt=DT, Kr=100.0), design.position_loop(0.7, 2.0, KM, TM), 1),
    "PositionVelocityCascade": (
        C.PositionVelocityCascade(dt=DT, Kr=100.0, feedforward=True, model=JM),
        design.position_velocity_loops(0.7, 20.0, KM, TM), 1),
    "PositionVelocityAccelerationCascade": (
        C.PositionVelocityAccelerationCascade(dt=DT, Kr=100.0, filter=SVF),
        design.position_velocity_acceleration_loops(0.7, 20.0, 4 * 20.0**2 / KM, KM, TM), 1),
    "PIDD2": (C.PIDD2(dt=DT, Kr=100.0, model=JM, filter=SVF), C.PIDD2Gains(f64(0.01), f64(0.2), f64(5.0), f64(10.0)), 1),
    "StateVariableFilter": (C.StateVariableFilter(dt=DT), SVF, 1),
    "ReferenceCompensation": (C.ReferenceCompensation(), C.ReferenceCompensationGains(f64(10.0), f64(1.0), f64(0.1)), 1),
    "TransferFunctionController": (
        C.TransferFunctionController(dt=DT), C.TransferFunctionGains(f64([2.0, 10.0]), f64([1.0, 5.0])), 1),
    "TaskComputedTorque": (
        C.TaskComputedTorque(P2_MODEL, trajectory.setpoint(f64([0.5, 0.6])), rows=XY),
        C.TaskGains(f64([30.0, 20.0]), f64([8.0, 7.0]), f64(1.0)), 2),
    "OperationalSpace": (
        C.OperationalSpace(P2_MODEL, trajectory.setpoint(f64([0.5, 0.6])), rows=XY),
        C.TaskGains(f64([30.0, 20.0]), f64([8.0, 7.0])), 2),
    "TaskVelocity": (
        C.TaskVelocity(P2_MODEL, trajectory.setpoint(f64([0.5, 0.6])), task="position", rows=XY),
        C.TaskVelocityGains(f64(5.0), f64(0.5), f64(20.0), f64(4.0)), 2),
    "ForceControl": (C.ForceControl(P2_MODEL, f64([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])),
                     C.ForceGains(f64(0.5), f64([30.0, 20.0]), f64([8.0, 6.0])), 2),
    "Sum(PD, PDFeedforward)": (C.Sum((C.PD(), C.PDFeedforward(P2_MODEL))), (_pd2(), _pd2()), 2),
    "Saturate(PID)": (C.saturate(C.PID(), 4.0, smooth=True), _pid2(), 2),
}


def _signals(n, k):
    """Measurement and reference at sample k (time k * DT), smooth and non-trivial."""
    t = k * DT
    q = 0.1 * jnp.arange(1.0, n + 1) + 0.05 * k
    qd = 0.2 - 0.1 * jnp.arange(n) + 0.02 * k
    meas = Measurement(t=f64(t), q=f64(q), qd=f64(qd), qdd=None,
                       force=f64([1.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    ref = Reference(f64(q + 0.3), f64(qd - 0.1), f64(0.5 * jnp.ones(n)))
    return meas, ref


def _two_steps(law, gains, n):
    """init, then two steps; returns (tau of the second step, final state)."""
    m0, r0 = _signals(n, 0)
    s = law.init(gains, m0)
    _, s = law.step(gains, s, m0, r0)
    m1, r1 = _signals(n, 1)
    tau, s = law.step(gains, s, m1, r1)
    return jnp.asarray(tau) * jnp.ones(n), s


def _scaled(tree, factors):
    return jax.tree.map(lambda x: jnp.stack([x * f for f in factors]), tree)


def _direction(gains):
    leaves, treedef = jax.tree.flatten(gains)
    return jax.tree.unflatten(treedef, [jax.random.normal(jax.random.key(k), jnp.shape(x), jnp.float64)
                                        for k, x in enumerate(leaves)])


def _objective(law, gains, n):
    tau, _ = _two_steps(law, gains, n)
    return jnp.sum(jnp.linspace(1.0, 2.0, n) * jnp.tanh(tau / 10.0))


@pytest.fixture(params=list(CASES), scope="module")
def case(request):
    return request.param, *CASES[request.param]


def test_law_contract(case):
    """Shapes, jit, vmap over gains and over laws, grad wrt every gain leaf against finite
    differences: all computed by one jitted call per law (compile time dominates)."""
    name, law, gains, n = case
    direction = _direction(gains)

    @jax.jit
    def run(law, gains, direction):
        tau, state = _two_steps(law, gains, n)
        m0, _ = _signals(n, 0)
        state0 = law.init(gains, m0)
        tau_scaled = _two_steps(law, jax.tree.map(lambda x: 1.3 * x, gains), n)[0]
        tau_gains = jax.vmap(lambda g: _two_steps(law, g, n)[0])(_scaled(gains, (1.0, 1.3)))
        tau_laws = None
        if jax.tree.leaves(law):  # the law's own leaves (estimated model, dt, ...) batched
            tau_laws = jax.vmap(lambda lw: _two_steps(lw, gains, n)[0])(_scaled(law, (1.0, 1.1)))
        grads = jax.grad(lambda g: _objective(law, g, n))(gains)
        h = 1e-6
        plus = _objective(law, jax.tree.map(lambda x, d: x + h * d, gains, direction), n)
        minus = _objective(law, jax.tree.map(lambda x, d: x - h * d, gains, direction), n)
        return dict(tau=tau, state=state, state0=state0, tau_scaled=tau_scaled, tau_gains=tau_gains,
                    tau_laws=tau_laws, grads=grads, fd=(plus - minus) / (2 * h))

    r = run(law, gains, direction)
    # init/step: a torque per joint, finite, and a state of fixed structure
    assert r["tau"].shape == (n,), name
    assert np.all(np.isfinite(np.asarray(r["tau"]))), name
    assert jax.tree.structure(r["state0"]) == jax.tree.structure(r["state"]), f"{name}: the state changes structure"
    if name in ("PD", "ComputedTorque", "PID-back-calculation"):  # eager equals jit (a few: eager is slow)
        np.testing.assert_allclose(_two_steps(law, gains, n)[0], r["tau"], rtol=1e-12, atol=1e-12)
    # vmap over gains and over laws
    np.testing.assert_allclose(r["tau_gains"][0], r["tau"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r["tau_gains"][1], r["tau_scaled"], rtol=1e-10, atol=1e-12)
    if r["tau_laws"] is not None:
        np.testing.assert_allclose(r["tau_laws"][0], r["tau"], rtol=1e-12, atol=1e-12)
        assert np.all(np.isfinite(np.asarray(r["tau_laws"])))
    # grad with respect to every gain leaf: finite, and right along a random direction
    grads = r["grads"]
    assert jax.tree.structure(grads) == jax.tree.structure(gains)
    for path, leaf in jax.tree_util.tree_leaves_with_path(grads):
        assert np.all(np.isfinite(np.asarray(leaf))), f"{name}: d/d{jax.tree_util.keystr(path)} not finite"
    analytic = sum(jnp.vdot(a, d) for a, d in zip(jax.tree.leaves(grads), jax.tree.leaves(direction)))
    np.testing.assert_allclose(analytic, r["fd"], rtol=1e-5, atol=1e-8)


def test_check_gains_names_the_bad_leaf(case):
    name, law, gains, n = case
    check_gains(law, gains, n)  # the case's own gains are valid
    leaves, treedef = jax.tree.flatten(gains)
    bad = jax.tree.unflatten(treedef, [jnp.full(jnp.shape(leaves[0]), jnp.nan)] + leaves[1:])
    with pytest.raises(ValueError, match=r"gains.*finite"):
        check_gains(law, bad, n)


@pytest.mark.parametrize("law,wrong", [
    (C.PD(), C.PIDGains(1.0, 1.0, 1.0)),  # would silently drop ki
    (C.ComputedTorque(P2_MODEL), C.PIDGains(1.0, 1.0, 1.0)),
    (C.PID(), C.PDGains(1.0, 1.0)),
    (C.PDGravity(P2_MODEL), (1.0, 1.0)),  # a plain tuple: fields are read by name
])
def test_check_gains_refuses_another_gains_type(law, wrong):
    with pytest.raises(ValueError, match=r"gains for \w+ must be"):
        check_gains(law, wrong, 2)


def test_check_gains_refuses_wrong_joint_shape():
    with pytest.raises(ValueError, match=r"gains\.kp.*shape"):
        check_gains(C.PD(), C.PDGains(jnp.ones(3), 1.0), 2)
    with pytest.raises(ValueError, match=r"Sum.laws\[1\]"):
        check_gains(C.Sum((C.PD(), C.PD())), (_pd2(), C.PDGains(jnp.ones((3, 3)), 1.0)), 2)


def test_design_results_feed_the_laws_directly():
    """design returns the control gains family: no conversion, fields by name."""
    g = design.pd_gains(0.5, 0.1, 1.0, 3.0)
    assert isinstance(g, C.PDGains) and design.PDGains is C.PDGains
    check_gains(C.PD(), g, 1)
    g3 = design.pid_gains(0.5, 0.1, jnp.array([-2.0, -3.0, -4.0]))
    assert isinstance(g3, C.PIDGains)
    check_gains(C.IntegralComputedTorque(SJ), g3, 1)
    tau, _ = _two_steps(C.IntegralComputedTorque(SJ), g3, 1)
    assert tau.shape == (1,)
