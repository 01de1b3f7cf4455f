"""Robust and adaptive inverse dynamics (taghirad ch. 6) and Slotine-Li: properties.

Short horizons on single_joint and planar(2); each law is rolled out by the one jitted
``simulate_jit`` (same shapes and static arguments, so it compiles once per law)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.tree_util import Partial

from robjax import dynamics as dyn
from robjax import plants
from robjax.control.adaptive import (
    AdaptiveGains, SlotineLiGains, adaptive_inverse_dynamics, slotine_li, slotine_li_regressor,
)
from robjax.control.robust import (
    RobustGains, lyapunov_matrix, robust_inverse_dynamics, robust_term, ultimate_bound,
)
from robjax.simulate import simulate_jit

DT = 0.002
f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731


def _sines(t, amp, freq, offset):
    """Sum of sinusoids per joint (amp, freq of shape (n, k)): q, q', q''."""
    w = 2 * jnp.pi * freq
    return (offset + jnp.sum(amp * jnp.sin(w * t), -1), jnp.sum(amp * w * jnp.cos(w * t), -1),
            jnp.sum(-amp * w**2 * jnp.sin(w * t), -1))


def sines(amp, freq, offset=None):
    amp, freq = f64(amp), f64(freq)
    return Partial(_sines, amp=amp, freq=freq,
                   offset=jnp.zeros(amp.shape[0]) if offset is None else f64(offset))


def setpoint(q):
    q = f64(q)
    return sines(jnp.zeros((q.shape[0], 1)), jnp.ones((q.shape[0], 1)), q)


def on_reference(ref):
    q, qd, _ = ref(0.0)
    return (q, qd)


def error_norm(tr):
    return jnp.linalg.norm(jnp.concatenate([tr.q - tr.q_ref, tr.qd - tr.qd_ref], 1), axis=1)


# ----------------------------------------------------------------------------- robust

SJ_REF = sines([[0.5, 0.2]], [[0.3, 0.6]])


def _robust_gains(rho, eps):
    return RobustGains(kp=f64(25.0), kd=f64(10.0), rho=f64(rho), epsilon=f64(eps), Q=f64(1.0))


@pytest.fixture(scope="module")
def sj_robust_runs():
    plant = plants.single_joint()
    model = plants.single_joint(M=0.5 * 1.3, m=1.3)  # 30 % mass error (and gravity load)
    law = robust_inverse_dynamics(model)
    runs = {}
    for key, (rho, eps) in dict(ct=(0.0, 0.0), switch=(10.0, 0.0), layer=(10.0, 0.002)).items():
        g = _robust_gains(rho, eps)
        runs[key] = (g, simulate_jit(plant, law, g, SJ_REF, on_reference(SJ_REF), dt=DT, steps=1500))
    return plant, runs


def _eta(plant, g, tr):
    """η = q'' − a_r along the run (the seed's lumped uncertainty), from the true dynamics."""
    eps = tr.log.error
    n = plant.dof
    a_r = tr.qdd_ref - g.kd * eps[:, n:] - g.kp * eps[:, :n] + tr.log.delta_a
    qdd = jax.vmap(lambda q, qd, tau: dyn.forward_dynamics(plant, q, qd, tau))(tr.q, tr.qd, tr.tau)
    return jnp.linalg.norm(qdd - a_r, axis=1)


def test_robust_keeps_error_inside_lyapunov_bound(sj_robust_runs):
    plant, runs = sj_robust_runs
    g, tr = runs["layer"]
    # the bound's premise ‖η‖ ≤ ρ holds along the run ...
    assert float(_eta(plant, g, tr).max()) < float(g.rho)
    # ... so ε (starting at 0) stays in the level set of V bounding r0 = sqrt(ρ ε_b / 2 λmin(Q))
    bound = float(ultimate_bound(g.kp, g.kd, g.Q, g.rho, g.epsilon, 1))
    e_layer = error_norm(tr)
    assert float(e_layer.max()) < bound
    # plain computed torque (ρ = 0) on the same wrong model degrades: a persistent error
    e_ct = error_norm(runs["ct"][1])
    assert float(e_ct[750:].max()) > 5 * float(e_layer[750:].max())
    assert float(error_norm(runs["switch"][1])[750:].max()) < 0.5 * float(e_ct[750:].max())


def test_boundary_layer_removes_chattering(sj_robust_runs):
    _, runs = sj_robust_runs
    seconds = 1500 * DT

    def switching(tr):
        flips = jnp.sum(jnp.diff(jnp.sign(tr.log.delta_a), axis=0) != 0) / seconds
        tv = jnp.sum(jnp.abs(jnp.diff(tr.tau, axis=0))) / seconds
        return float(flips), float(tv)

    flips_sw, tv_sw = switching(runs["switch"][1])
    flips_bl, tv_bl = switching(runs["layer"][1])
    _, tv_ct = switching(runs["ct"][1])
    assert flips_sw > 100.0  # δa switches sign at a large fraction of control periods
    assert flips_bl < 5.0
    assert tv_sw > 50 * tv_bl
    assert tv_bl < 1.5 * tv_ct  # the boundary layer's torque is as smooth as plain CT's


def test_robust_term_safe_at_zero():
    v0 = jnp.zeros(2)
    for eps in (0.0, 0.1):
        J = jax.jacfwd(robust_term)(v0, 2.0, eps)
        assert np.all(np.isfinite(J))
        assert np.allclose(robust_term(v0, 2.0, eps), 0.0)
    gr = jax.grad(lambda r, e: jnp.sum(robust_term(v0, r, e)), argnums=(0, 1))(2.0, 0.0)
    assert all(np.isfinite(x) for x in gr)
    v = jnp.array([3.0, 4.0])
    assert np.allclose(robust_term(v, 2.0), -2.0 * v / 5.0)
    assert np.allclose(robust_term(0.01 * v, 2.0, 0.1), -2.0 * 0.01 * v / 0.1)  # linear inside
    P = lyapunov_matrix(25.0, 10.0, 1.0, 2)
    A = jnp.block([[jnp.zeros((2, 2)), jnp.eye(2)], [-25 * jnp.eye(2), -10 * jnp.eye(2)]])
    assert np.allclose(A.T @ P + P @ A, -jnp.eye(4), atol=1e-10)


def test_robust_planar_jit_vmap_grad():
    plant = plants.planar(2)
    model = plants.planar(2, masses=[1.3, 1.3])
    law = robust_inverse_dynamics(model)
    ref = sines([[0.4, 0.1], [0.3, 0.1]], [[0.4, 0.9], [0.5, 1.1]])
    x0 = (f64([0.05, -0.05]), f64([0.0, 0.0]))

    def loss(g):
        tr = simulate_jit(plant, law, g, ref, x0, dt=DT, steps=100, integrator="euler")
        return jnp.mean(error_norm(tr) ** 2) + 1e-4 * jnp.mean(tr.tau**2)

    g = _robust_gains(5.0, 0.01)
    grads = jax.grad(loss)(g)
    for leaf in jax.tree.leaves(grads):
        assert np.all(np.isfinite(leaf))
    h = 1e-4
    fd = (loss(g._replace(rho=g.rho + h)) - loss(g._replace(rho=g.rho - h))) / (2 * h)
    assert np.isclose(grads.rho, fd, rtol=1e-3, atol=1e-9)
    assert float(grads.rho) != 0.0
    # pure switching law: gradients stay finite too (safe norm)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(jax.grad(loss)(_robust_gains(5.0, 0.0))))
    assert float(loss(g)) < float(loss(g._replace(rho=f64(0.0))))  # robustness helps


def test_robust_vmap_over_gains(sj_robust_runs):
    plant, runs = sj_robust_runs
    law = robust_inverse_dynamics(plants.single_joint(M=0.5 * 1.3, m=1.3))
    gs = jax.tree.map(lambda *x: jnp.stack(x), *(runs[k][0] for k in ("ct", "switch", "layer")))
    sim = lambda g: simulate_jit(plant, law, g, SJ_REF, on_reference(SJ_REF), dt=DT, steps=1500)  # noqa: E731
    batched = jax.vmap(sim)(gs)
    for i, k in enumerate(("ct", "switch", "layer")):
        assert np.allclose(batched.q[i], runs[k][1].q, atol=1e-12)


# ----------------------------------------------------------------------------- adaptive

SJ_PE = sines([[0.8, 0.4]], [[0.5, 1.3]])
SJ_MODEL = dict(M=0.5 * 1.3, m=0.7, b=0.2)  # θ̂(0) = (0.65, 0.2, 0.07) vs θ = (0.5, 0.1, 0.1)


def _adaptive_laws(model):
    return dict(
        slotine_li=(slotine_li(model, DT), SlotineLiGains(lam=f64(5.0), kd=f64(5.0), gamma=f64([0.5] * 3))),
        taghirad=(adaptive_inverse_dynamics(model, DT),
                  AdaptiveGains(kp=f64(25.0), kd=f64(10.0), gamma=f64([0.05] * 3), Q=f64(1.0))),
        taghirad_qdd_d=(adaptive_inverse_dynamics(model, DT, use_desired_acceleration=True),
                        AdaptiveGains(kp=f64(25.0), kd=f64(10.0), gamma=f64([0.5] * 3), Q=f64(1.0))),
    )


def _theta(tr):
    return tr.log.theta if hasattr(tr.log, "theta") else tr.log


@pytest.mark.parametrize("name", ["slotine_li", "taghirad", "taghirad_qdd_d"])
def test_adaptive_persistent_excitation(name):
    plant, model = plants.single_joint(), plants.single_joint(**SJ_MODEL)
    law, g = _adaptive_laws(model)[name]
    tr = simulate_jit(plant, law, g, SJ_PE, on_reference(SJ_PE), dt=DT, steps=5000)
    e = jnp.abs(tr.q - tr.q_ref)[:, 0]
    assert float(e[-500:].max()) < 0.2 * float(e[:500].max())
    # prediction Y θ̂ vs Y θ along the trajectory (all three parameters are identifiable here)
    theta = dyn.inertial_parameters(plant)
    qdd = jax.vmap(lambda q, qd, tau: dyn.forward_dynamics(plant, q, qd, tau))(tr.q, tr.qd, tr.tau)
    Y = jax.vmap(lambda q, qd, a: dyn.regressor(plant, q, qd, a))(tr.q, tr.qd, qdd)
    th = _theta(tr)
    rms = lambda d: float(jnp.sqrt(jnp.mean(jnp.einsum("tij,j->ti", Y, d) ** 2)))  # noqa: E731
    assert rms(th[-1] - theta) < 0.1 * rms(th[0] - theta)
    # mass and gravity load converge; b carries the zero-order-hold bias ~ M ω² dt / 2
    assert np.allclose(th[-1][jnp.array([0, 2])], theta[jnp.array([0, 2])], rtol=0.06)
    assert abs(float(th[-1][1] - theta[1])) < 0.05


@pytest.mark.parametrize("name", ["slotine_li", "taghirad"])
def test_adaptive_setpoint_bounded(name):
    plant, model = plants.single_joint(), plants.single_joint(**SJ_MODEL)
    law, g = _adaptive_laws(model)[name]
    ref = setpoint([0.5])
    tr = simulate_jit(plant, law, g, ref, (f64([0.0]), f64([0.0])), dt=DT, steps=2500)
    # Taghirad's law overshoots the gravity estimate in the transient and then recovers
    # slowly (at rest its rate is ∝ P21 q̃, small); Slotine-Li settles within the horizon
    tol = 0.01 if name == "slotine_li" else 0.2
    assert float(jnp.abs(tr.q - tr.q_ref)[-250:].max()) < tol * 0.5
    e = jnp.abs(tr.q - tr.q_ref)[:, 0]
    assert float(e[-250:].max()) < float(e[1000:1250].min())  # still converging
    theta = dyn.inertial_parameters(plant)
    dth = _theta(tr) - theta
    # the Lyapunov function bounds the estimates: V(t) <= V(0) (1 + small discrete-time slack)
    if name == "slotine_li":
        s = tr.log.s[:, 0]
        V = 0.5 * plant.M * s**2 + 0.5 * jnp.sum(g.gamma * dth**2, 1)
    else:
        P = lyapunov_matrix(g.kp, g.kd, g.Q, 1)
        eps = jnp.concatenate([tr.q - tr.q_ref, tr.qd - tr.qd_ref], 1)
        V = jnp.einsum("ti,ij,tj->t", eps, P, eps) + jnp.sum(g.gamma * dth**2, 1)
    V0 = 0.5 * plant.M * (g.lam * 0.5) ** 2 + 0.5 * jnp.sum(g.gamma * dth[0] ** 2) if name == "slotine_li" \
        else float(V[0])
    assert float(V.max()) <= 1.05 * float(V0)
    assert np.all(np.isfinite(dth)) and float(jnp.abs(dth).max()) < 2.0


@pytest.mark.parametrize("name", ["slotine_li", "taghirad"])
def test_adaptive_jit_vmap_grad(name):
    plant, model = plants.single_joint(), plants.single_joint(**SJ_MODEL)
    law, g = _adaptive_laws(model)[name]

    def loss(g):
        tr = simulate_jit(plant, law, g, SJ_PE, (f64([0.1]), f64([0.0])), dt=DT, steps=300)
        return jnp.mean(error_norm(tr) ** 2)

    grads = jax.grad(loss)(g)
    for leaf in jax.tree.leaves(grads):
        assert np.all(np.isfinite(leaf))
    assert float(jnp.abs(grads.gamma).sum()) > 0
    h = 1e-5
    d = jnp.array([h, 0.0, 0.0])
    fd = (loss(g._replace(gamma=g.gamma + d)) - loss(g._replace(gamma=g.gamma - d))) / (2 * h)
    assert np.isclose(grads.gamma[0], fd, rtol=1e-3, atol=1e-10)
    gammas = jnp.stack([g.gamma, 2 * g.gamma])
    batched = jax.vmap(lambda gm: loss(g._replace(gamma=gm)))(gammas)
    assert np.allclose(batched, [loss(g._replace(gamma=gm)) for gm in gammas], rtol=1e-10)


def test_slotine_li_regressor_and_planar():
    plant = plants.planar(2, viscous=[0.1, 0.1])
    q, qd, qdr, qddr = f64([0.3, -0.4]), f64([0.5, 0.2]), f64([0.1, -0.3]), f64([1.0, 2.0])

    @jax.jit
    def check(plant):
        Y = slotine_li_regressor(plant, q, qd, qdr, qddr)
        expected = (dyn.mass_matrix(plant, q) @ qddr + dyn.coriolis(plant, q, qd) @ qdr
                    + dyn.gravity(plant, q) + dyn.friction(plant, qd))
        # with q'_r = q' it is the inverse-dynamics regressor
        return (Y @ dyn.inertial_parameters(plant) - expected,
                slotine_li_regressor(plant, q, qd, qd, qddr) - dyn.regressor(plant, q, qd, qddr))

    d1, d2 = check(plant)
    assert np.allclose(d1, 0.0, atol=1e-10) and np.allclose(d2, 0.0, atol=1e-10)
    # on planar(2) with wrong masses: tracks, and beats the non-adapting law (Γ⁻¹ -> 0)
    model = plants.planar(2, masses=[1.3, 0.7], viscous=[0.05, 0.15])
    law = slotine_li(model, DT)
    ref = sines([[0.4, 0.2], [0.3, 0.2]], [[0.4, 1.0], [0.5, 1.2]])
    g = SlotineLiGains(lam=f64(5.0), kd=f64(5.0), gamma=f64(1.0))
    run = lambda g: simulate_jit(plant, law, g, ref, on_reference(ref), dt=DT, steps=500,  # noqa: E731
                                 integrator="euler")
    tr, tr0 = run(g), run(g._replace(gamma=f64(1e12)))
    e, e0 = error_norm(tr), error_norm(tr0)
    assert np.all(np.isfinite(e))
    assert float(e[-100:].max()) < 0.5 * float(e0[-100:].max())


def test_lyapunov_matrix_closed_form_equals_the_general_solver():
    """Diagonal K_p, K_d, Q: the per-joint 2 x 2 closed form equals robjax.linalg.lyap on the
    full 2n x 2n error dynamics, and solves AᵀP + PA = −Q; a full-matrix Q takes lyap."""
    from robjax.control.protocol import gain_matrix
    from robjax.control.robust import error_state_matrices, lyapunov_matrix
    from robjax.linalg import lyap

    rng = np.random.default_rng(3)
    n = 6
    cases = [(rng.uniform(1, 50, n), rng.uniform(1, 20, n), rng.uniform(0.5, 3, 2 * n)),
             (25.0, 10.0, 1.0), (rng.uniform(1, 50, n), 7.0, 2.0)]
    for kp, kd, Q in cases:
        P = lyapunov_matrix(kp, kd, Q, n)
        A, _ = error_state_matrices(kp, kd, n)
        Qm = gain_matrix(Q, 2 * n, A.dtype)
        np.testing.assert_allclose(P, lyap(A, Qm), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(A.T @ P + P @ A, -Qm, atol=1e-12)
    Qfull = np.eye(2 * n) + 0.1 * np.ones((2 * n, 2 * n))
    A, _ = error_state_matrices(cases[0][0], cases[0][1], n)
    P = lyapunov_matrix(cases[0][0], cases[0][1], Qfull, n)
    np.testing.assert_allclose(A.T @ P + P @ A, -Qfull, atol=1e-10)
