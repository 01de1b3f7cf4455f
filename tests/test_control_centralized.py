"""Centralized model-based laws: exact error dynamics, convergence, mismatch, jit/vmap/grad."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.linalg import expm

from robjax import dynamics as dyn
from robjax import trajectory as tj
from robjax.control.centralized import (
    AccelerationFeedbackComputedTorque,
    AccelerationFeedbackGains,
    ComputedTorque,
    EquilibriumStateFeedback,
    IntegralComputedTorque,
    IntegralState,
    PDFeedforward,
    PDGravity,
    PartialFeedbackLinearization,
)
from robjax.control.protocol import Measurement, PDGains, Reference
from robjax.design import PIDGains, computed_torque_gains, equilibrium_design
from robjax.plants import planar, scalar_nonlinear, single_joint
from robjax.simulate import simulate_jit

# ----------------------------------------------------------------------------- helpers


def _rk4(field, x0, dt, steps):
    """Fixed-step RK4 of x' = field(t, x) (continuous-time closed loop: the torque is
    re-evaluated at every stage, no zero-order hold); returns x at t = k dt, k = 0..steps."""

    def step(x, k):
        t = k * dt
        add = lambda x, d, s: jax.tree.map(lambda a, b: a + s * b, x, d)  # noqa: E731
        k1 = field(t, x)
        k2 = field(t + dt / 2, add(x, k1, dt / 2))
        k3 = field(t + dt / 2, add(x, k2, dt / 2))
        k4 = field(t + dt, add(x, k3, dt))
        x_new = jax.tree.map(lambda a, b, c, d, e: a + dt / 6 * (b + 2 * c + 2 * d + e), x, k1, k2, k3, k4)
        return x_new, x_new

    _, xs = jax.lax.scan(step, x0, jnp.arange(steps))
    return jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), x0, xs)


def _stateless_field(plant, law, gains, ref):
    def field(t, x):
        q, qd = x
        tau, _ = law.step(gains, (), Measurement(t=t, q=q, qd=qd), Reference(*ref(t)))
        return qd, dyn.forward_dynamics(plant, q, qd, tau)

    return field


def _closed_form(A, x0, ts):
    """x(t) = expm(A t) x0 for every t."""
    return jax.vmap(lambda t: expm(A * t) @ x0)(ts)


def _as_matrix(K, n):
    K = jnp.asarray(K)
    return K if K.ndim == 2 else jnp.diag(jnp.broadcast_to(K, (n,)))


def _pd_companion(KP, KD):
    n = KP.shape[0]
    Z, I = jnp.zeros((n, n)), jnp.eye(n)
    return jnp.block([[Z, I], [-KP, -KD]])


PLANT2 = planar(2)
QUINTIC2 = tj.quintic(jnp.array([0.0, 0.0]), jnp.array([1.0, -0.5]), 0.5)
CT_GAINS = computed_torque_gains(jnp.array([0.7, 1.0]), jnp.array([6.0, 8.0]))  # (KP, KD) matrices


def _error_vs_closed_form(law, gains, plant, ref, q0, qd0, dt, steps):
    field = _stateless_field(plant, law, gains, ref)
    q, qd = jax.jit(lambda x0: _rk4(field, x0, dt, steps))((q0, qd0))
    ts = dt * jnp.arange(steps + 1)
    qr, qdr, _ = ref(ts)
    e, ed = qr - q, qdr - qd
    n = q0.shape[0]
    A = _pd_companion(_as_matrix(gains[0], n), _as_matrix(gains[1], n))
    x = _closed_form(A, jnp.concatenate([e[0], ed[0]]), ts)
    return float(jnp.max(jnp.abs(e - x[:, :n]))), float(jnp.max(jnp.abs(e)))


# ----------------------------------------------------------------------------- computed torque


def test_computed_torque_exact_model_error_follows_linear_ode():
    q0, qd0 = jnp.array([0.15, -0.1]), jnp.array([0.3, -0.2])
    law = ComputedTorque(PLANT2)
    dev, emax = _error_vs_closed_form(law, CT_GAINS, PLANT2, QUINTIC2, q0, qd0, 1e-3, 700)
    assert emax > 0.1  # the error is not trivially small
    assert dev < 1e-6, dev


def test_melchiorri_scalar_nonlinear_inverse_dynamics_kp100_kd14():
    plant = scalar_nonlinear()
    ref = tj.quintic(jnp.array([0.0]), jnp.array([1.0]), 1.0)
    gains = PDGains(jnp.array(100.0), jnp.array(14.0))
    dev, emax = _error_vs_closed_form(ComputedTorque(plant), gains, plant, ref, jnp.array([0.2]),
                                      jnp.array([0.0]), 1e-3, 1500)
    assert emax > 0.1
    assert dev < 1e-6, dev


def test_integral_computed_torque_third_order_error_dynamics():
    plant = scalar_nonlinear()
    ref = tj.quintic(jnp.array([0.0]), jnp.array([1.0]), 0.5)
    KP, KI, KD = 74.0, 120.0, 15.0  # (s + 4)(s + 5)(s + 6)
    gains = PIDGains(jnp.array(KP), jnp.array(KI), jnp.array(KD))
    law = IntegralComputedTorque(plant)

    def field(t, x):
        q, qd, z = x
        r = Reference(*ref(t))
        # state time = t: the law's rectangle update adds nothing, the torque uses z = ∫e exactly
        tau, _ = law.step(gains, IntegralState(z, t), Measurement(t=t, q=q, qd=qd), r)
        return qd, dyn.forward_dynamics(plant, q, qd, tau), r.q - q

    dt, steps = 1e-3, 1000
    q0, qd0 = jnp.array([0.2]), jnp.array([-0.5])
    q, qd, z = jax.jit(lambda x0: _rk4(field, x0, dt, steps))((q0, qd0, jnp.zeros(1)))
    ts = dt * jnp.arange(steps + 1)
    qr, qdr, _ = ref(ts)
    A = jnp.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-KI, -KP, -KD]])  # state (∫e, e, ė)
    x = _closed_form(A, jnp.concatenate([jnp.zeros(1), qr[0] - q0, qdr[0] - qd0]), ts)
    assert float(jnp.max(jnp.abs(qr - q))) > 0.1
    np.testing.assert_allclose(z[:, 0], x[:, 0], atol=1e-6)
    np.testing.assert_allclose((qr - q)[:, 0], x[:, 1], atol=1e-6)
    np.testing.assert_allclose((qdr - qd)[:, 0], x[:, 2], atol=1e-6)


def test_integral_action_removes_steady_state_error_of_a_gravity_bias():
    plant, model = single_joint(), single_joint(m=0.7)  # 30 % gravity bias at a set-point
    ref = tj.setpoint(jnp.array([0.4]))
    x0 = (jnp.zeros(1), jnp.zeros(1))
    kw = dict(dt=2e-3, steps=2000)
    ct = simulate_jit(plant, ComputedTorque(model), PDGains(36.0, 12.0), ref, x0, **kw)
    ict = simulate_jit(plant, IntegralComputedTorque(model), PIDGains(74.0, 120.0, 15.0), ref, x0, **kw)
    e_ct = ref.q - ct.q[-1]
    e_ict = float(jnp.max(jnp.abs(ref.q - ict.q[-1])))
    # plain CT keeps e_ss = K_P^-1 M̂^-1 (g - ĝ)
    q = ct.q[-1]
    e_ss = (dyn.gravity(plant, q) - dyn.gravity(model, q)) / (model.M * 36.0)
    np.testing.assert_allclose(e_ct, e_ss, rtol=1e-3)
    print(f"gravity bias: CT e_ss {float(e_ct[0]):.2e}, integral CT {e_ict:.2e}")
    assert float(jnp.abs(e_ct[0])) > 1e-3
    assert e_ict < 1e-5, e_ict


def test_computed_torque_degrades_under_30_percent_mass_error():
    """Recorded for the robust/adaptive work: 30 % heavier links in the true plant."""
    heavy = planar(2, masses=jnp.array([1.3, 1.3]))
    models = jax.tree.map(lambda a, b: jnp.stack([a, b]), PLANT2, planar(2))  # model = nominal, twice
    plants = jax.tree.map(lambda a, b: jnp.stack([a, b]), PLANT2, heavy)  # true: exact, heavy
    run = jax.vmap(lambda p, m: simulate_jit(p, ComputedTorque(m), CT_GAINS, QUINTIC2,
                                             (jnp.zeros(2), jnp.zeros(2)), dt=2e-3, steps=300))
    tr = run(plants, models)
    err = jnp.max(jnp.abs(tr.q_ref - tr.q), axis=(1, 2))
    print(f"CT max tracking error: exact model {float(err[0]):.2e}, 30% mass error {float(err[1]):.2e}")
    assert err[0] < 1e-2  # zero-order hold over dt only
    assert err[1] > 10 * err[0] and err[1] > 1e-2


# ----------------------------------------------------------------------------- rx60 eq. 22


def test_acceleration_feedback_ct_exact_model_follows_reference_model():
    plant = scalar_nonlinear()
    ref = tj.quintic(jnp.array([0.0]), jnp.array([1.0]), 0.5)
    law = AccelerationFeedbackComputedTorque(plant)
    gains = AccelerationFeedbackGains(jnp.array(64.0), jnp.array(16.0), jnp.array(1.0))  # paper: K_A = I

    def field(t, x):
        q, qd = x
        r = Reference(*ref(t))
        meas = Measurement(t=t, q=q, qd=qd)
        u = lambda a: law.step(gains, law.init(gains, meas), meas._replace(qdd=a), r)[0]  # noqa: E731
        # resolve the algebraic loop M q̈ + n = u(q̈), u affine in q̈
        b = u(jnp.zeros(1))
        A = jax.jacfwd(u)(jnp.zeros(1))
        qdd = jnp.linalg.solve(dyn.mass_matrix(plant, q) - A, b - dyn.bias(plant, q, qd))
        return qd, qdd

    dt, steps = 1e-3, 800
    q0, qd0 = jnp.array([0.2]), jnp.array([0.5])
    q, qd = jax.jit(lambda x0: _rk4(field, x0, dt, steps))((q0, qd0))
    ts = dt * jnp.arange(steps + 1)
    qr, qdr, _ = ref(ts)
    x = _closed_form(_pd_companion(jnp.eye(1) * 64.0, jnp.eye(1) * 16.0),
                     jnp.concatenate([qr[0] - q0, qdr[0] - qd0]), ts)
    assert float(jnp.max(jnp.abs(qr - q))) > 0.1
    np.testing.assert_allclose(qr - q, x[:, :1], atol=1e-6)


def test_acceleration_feedback_ct_with_delayed_estimate():
    """Backward-difference q̈ (simulate gives none): K_A = -M̂ converges, the paper's +I diverges."""
    plant = single_joint()
    ref = tj.setpoint(jnp.array([0.5]))
    gains = AccelerationFeedbackGains(jnp.array([64.0, 64.0]), jnp.array([16.0, 16.0]), jnp.array([-0.5, 1.0]))
    run = jax.vmap(lambda g: simulate_jit(plant, AccelerationFeedbackComputedTorque(plant), g, ref,
                                          (jnp.zeros(1), jnp.zeros(1)), dt=1e-3, steps=2000, control_every=2))
    tr = run(gains)
    e = jnp.abs(ref.q - tr.q[:, -1, :])[:, 0]
    assert e[0] < 1e-5, e
    assert not bool(e[1] < 1.0), e  # diverged (inf/nan or large)


# ----------------------------------------------------------------------------- PD + gravity, PD + FF


def test_pd_gravity_converges_to_random_setpoints():
    assert PartialFeedbackLinearization is PDGravity
    targets = jax.random.uniform(jax.random.key(3), (4, 2), minval=-2.0, maxval=2.0)
    law = PDGravity(PLANT2)
    gains = PDGains(jnp.array([[60.0, 5.0], [5.0, 40.0]]), jnp.array([12.0, 8.0]))  # PD matrix / diagonal

    def final_error(qd):
        ref = tj.Setpoint(q=qd)
        tr = simulate_jit(PLANT2, law, gains, ref, (jnp.zeros(2), jnp.zeros(2)), dt=2e-3, steps=2500)
        return jnp.max(jnp.abs(qd - tr.q[-1]))

    errs = jax.vmap(final_error)(targets)
    assert jnp.all(errs < 1e-4), errs


def test_pd_feedforward_tracks_with_exact_model():
    law = PDFeedforward(PLANT2)
    gains = PDGains(400.0, 40.0)
    dt, steps = 2e-3, 500
    field = _stateless_field(PLANT2, law, gains, QUINTIC2)
    roll = jax.jit(lambda x0: _rk4(field, x0, dt, steps))
    q, _ = roll((jnp.zeros(2), jnp.zeros(2)))  # starting on the reference: stays on it
    qr, _, _ = QUINTIC2(dt * jnp.arange(steps + 1))
    assert float(jnp.max(jnp.abs(qr - q))) < 1e-6  # RK4 truncation only
    q, _ = roll((jnp.array([0.1, -0.1]), jnp.zeros(2)))  # initial error: converges
    assert float(jnp.max(jnp.abs(qr[-1] - q[-1]))) < 1e-4  # from 0.1 in 1 s


# ----------------------------------------------------------------------------- rx60 eq. 16


def test_equilibrium_state_feedback_linearised_poles():
    q_eq = jnp.array([0.5, 0.3])
    poles = jnp.array([[-3.0, -5.0], [-4.0, -7.0]])
    gains = equilibrium_design(PLANT2, q_eq, poles)
    law = EquilibriumStateFeedback(PLANT2, q_eq)
    ref = tj.setpoint(q_eq)  # ignored by the law

    def vector_field(x):
        q, qd = x[:2], x[2:]
        tau, _ = law.step(gains, (), Measurement(t=0.0, q=q, qd=qd), Reference(*ref(0.0)))
        return jnp.concatenate([qd, dyn.forward_dynamics(PLANT2, q, qd, tau)])

    x_eq = jnp.concatenate([q_eq, jnp.zeros(2)])
    np.testing.assert_allclose(jax.jit(vector_field)(x_eq), 0.0, atol=1e-12)
    eig = np.sort(np.linalg.eigvals(np.asarray(jax.jit(jax.jacfwd(vector_field))(x_eq))).real)
    np.testing.assert_allclose(eig, [-7.0, -5.0, -4.0, -3.0], atol=1e-8)


def test_equilibrium_state_feedback_converges_locally():
    plant, q_eq = single_joint(b=0.0), jnp.array([0.5])  # the paper's design ignores friction
    gains = equilibrium_design(plant, q_eq, -8.0)  # paper: Λ1 = 16, Λ2 = 64
    np.testing.assert_allclose(gains.k2, -plant.M * 16.0)
    law = EquilibriumStateFeedback(plant, q_eq)
    tr = simulate_jit(plant, law, gains, tj.setpoint(q_eq), (q_eq + 0.1, jnp.zeros(1)), dt=2e-3, steps=1500)
    assert float(jnp.max(jnp.abs(tr.q[-1] - q_eq))) < 1e-6


# ----------------------------------------------------------------------------- jit / vmap / grad


def _cases():
    p = single_joint()
    q_eq = jnp.array([0.3])
    s = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    return {
        "pd_gravity": (PDGravity(p), PDGains(s(30.0), s(8.0))),
        "pd_feedforward": (PDFeedforward(p), PDGains(s(30.0), s(8.0))),
        "computed_torque": (ComputedTorque(p), PDGains(s(36.0), s(12.0))),
        "integral_ct": (IntegralComputedTorque(p), PIDGains(s(36.0), s(20.0), s(12.0))),
        "acceleration_feedback_ct": (AccelerationFeedbackComputedTorque(p),
                                     AccelerationFeedbackGains(s(36.0), s(12.0), s(-0.5))),
        "equilibrium": (EquilibriumStateFeedback(p, q_eq),
                        jax.tree.map(lambda k: k[0, 0], equilibrium_design(p, q_eq, -6.0))),
    }


PLANT1 = single_joint(M=0.6, m=1.2)  # true plant differs from the laws' nominal model
REF1 = tj.quintic(jnp.array([0.0]), jnp.array([0.3]), 0.5)
X01 = (jnp.array([0.1]), jnp.zeros(1))


def _loss(law, gains):
    tr = simulate_jit(PLANT1, law, gains, REF1, X01, dt=5e-3, steps=120)
    target = law.q_eq if isinstance(law, EquilibriumStateFeedback) else tr.q_ref
    return jnp.mean((tr.q - target) ** 2)


@pytest.mark.parametrize("name", list(_cases()))
def test_jit_vmap_grad(name):
    law, gains = _cases()[name]
    other = dataclasses.replace(law, model=single_joint(M=0.7, m=1.1))
    laws = jax.tree.map(lambda a, b: jnp.stack([a, b]), law, other)
    gains_b = jax.tree.map(lambda g: jnp.stack([g, 1.2 * g]), gains)
    # vmap over gains only, and over estimated models only
    by_gains = jax.jit(jax.vmap(_loss, in_axes=(None, 0)))(law, gains_b)
    by_models = jax.jit(jax.vmap(_loss, in_axes=(0, None)))(laws, gains)
    loss0, g = jax.jit(jax.value_and_grad(_loss, argnums=1))(law, gains)
    np.testing.assert_allclose(by_gains[0], loss0, rtol=1e-10)
    np.testing.assert_allclose(by_models[0], loss0, rtol=1e-10)
    assert bool(jnp.all(jnp.isfinite(jnp.stack([by_gains, by_models]))))
    assert by_gains[0] != by_gains[1] and by_models[0] != by_models[1]
    leaves = jax.tree.leaves(g)
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in leaves)
    assert any(float(jnp.max(jnp.abs(x))) > 0 for x in leaves)


def test_grad_wrt_gains_matches_finite_differences():
    law, gains = _cases()["computed_torque"]
    loss = jax.jit(_loss)
    g = jax.jit(jax.grad(_loss, argnums=1))(law, gains)
    h = 1e-4
    for i in range(2):
        up = gains._replace(**{gains._fields[i]: gains[i] + h})
        dn = gains._replace(**{gains._fields[i]: gains[i] - h})
        fd = (loss(law, up) - loss(law, dn)) / (2 * h)
        np.testing.assert_allclose(g[i], fd, rtol=1e-6, atol=1e-12)
