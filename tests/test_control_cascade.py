"""Melchiorri's cascade structures, state-variable filter and feedforward on the DC-motor joint."""
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import design, integrators
from robjax import simulate as sim
from robjax import trajectory as tr
from robjax.actuators import dc_motor
from robjax.control import cascade as C
from robjax.control.protocol import Measurement, Reference, Sum
from robjax.plants._single_joint import single_joint

KR = 100.0
MOTOR = dc_motor(Kr=KR)
ACT = sim.Actuator(jax.tree.map(lambda x: jnp.reshape(x, (1,)), MOTOR))
PLANT = single_joint(m=0.0)  # linear joint, no gravity: M = 0.5, b = 0.1
JM = design.dc_motor_joint(MOTOR.RA, MOTOR.I, MOTOR.kt, MOTOR.kv, b=MOTOR.b, I_load=PLANT.M,
                           b_load=PLANT.b, K_r=KR)
KM, TM = float(JM.km), float(JM.Tm)
K1, K2 = design.state_variable_filter_gains(0.7, 200.0)
SVF = C.StateVariableFilterGains(K1, K2)

DESIGNS = {
    "P": design.position_loop(0.7, 2.0, KM, TM),
    "PV": design.position_velocity_loops(0.7, 20.0, KM, TM),
    "PVA": design.position_velocity_acceleration_loops(0.7, 20.0, 4 * 20.0**2 / KM, KM, TM),
}


def make_law(name, h, **kw):
    if name == "P":
        return C.PositionCascade(dt=h, Kr=KR, **kw)
    if name == "PV":
        return C.PositionVelocityCascade(dt=h, Kr=KR, **kw)
    return C.PositionVelocityAccelerationCascade(dt=h, Kr=KR, filter=SVF, **kw)


def closed_loop_eigs(law, gains, dt, every=1):
    """Continuous-time poles log(λ)/h of the Jacobian of one control period of the simulator
    (plant + DC motor + law); modes faster than a tenth of the sample rate (the electrical
    current, the filter's one-sample memory) are dropped."""
    z = jnp.zeros(1)
    m0 = Measurement(t=0.0, q=z, qd=z)
    x0, unravel = jax.flatten_util.ravel_pytree((z, z, z, law.init(gains, m0)))

    def period(x):
        q, qd, cur, s = unravel(x)
        v, s = law.step(gains, s, Measurement(t=0.0, q=q, qd=qd), Reference(z, z, z))
        v = v * jnp.ones(1)
        for _ in range(every):
            tau_fn = lambda w, cur=cur: sim._actuator_torque(ACT, cur, v, w)  # noqa: E731
            qn, qdn = integrators.step(lambda q, qd, tau_fn=tau_fn: sim._accel(PLANT, ACT, q, qd, tau_fn(qd)),
                                       q, qd, dt, "rk4")
            cur = sim._advance_current(ACT, cur, v, qd, dt)
            q, qd = qn, qdn
        return jax.flatten_util.ravel_pytree((q, qd, cur, s))[0]

    lam = np.linalg.eigvals(np.asarray(jax.jit(jax.jacfwd(period))(x0)))
    s = np.log(lam.astype(complex)) / (dt * every)
    return np.sort_complex(s[np.abs(s) < 0.1 / (dt * every)])  # drop sub-sample (digital) modes


def pva_filtered_den(g, k1, k2):
    """Characteristic polynomial of the PVA loop with θ̇, θ̈ from the filter F = k1k2/D_F:
    s²(1 + sT_m) D_F + k_m K_A (1 + sT_A)[K_V K_P k_TP D_F + k1k2 (k_TA s² + K_V k_TV s)]."""
    g = jax.tree.map(float, g)
    DF = np.array([1.0, float(k1), float(k1 * k2)])
    inner = np.polyadd(g.KV * g.KP * g.kTP * DF, float(k1 * k2) * np.array([g.kTA, g.KV * g.kTV, 0.0]))
    return np.polyadd(np.polymul([TM, 1.0, 0.0, 0.0], DF), KM * g.KA * np.polymul([g.TA, 1.0], inner))


@pytest.mark.parametrize("name", ["P", "PV", "PVA"])
def test_cascade_closed_loop_poles_match_design(name):
    g = DESIGNS[name]
    est = closed_loop_eigs(make_law(name, 1e-5), g, 1e-5)
    if name == "PVA":
        want = np.roots(pva_filtered_den(g, K1, K2))  # design poles + the filter's two
    else:
        want = np.roots(np.asarray(design.closed_loop(g, KM, TM).den))
    want = np.sort_complex(want)
    assert est.shape == want.shape
    np.testing.assert_allclose(est, want, rtol=1e-2)
    if name == "PV":  # ω_n = 20, δ = 0.7 and the cancelled motor pole -1/T_m
        np.testing.assert_allclose(np.abs(est[:2]), 20.0, rtol=1e-2)
        assert np.isclose(est[-1].real, -1 / TM, rtol=1e-2)


def test_pva_filter_fast_recovers_design_poles():
    """A filter a decade faster than before leaves the designed poles nearly in place."""
    g = DESIGNS["PVA"]
    k1, k2 = design.state_variable_filter_gains(0.7, 3000.0)
    want = np.sort_complex(np.roots(np.asarray(design.closed_loop(g, KM, TM).den)))
    got = np.sort_complex(np.roots(pva_filtered_den(g, k1, k2)))
    slow = got[np.abs(got) < 100]
    np.testing.assert_allclose(np.sort_complex(slow), want, rtol=2e-2)


def test_state_variable_filter_transfer_function():
    k1, k2, h = 10.0, 10.0, 1e-3  # the slides' example k1 = k2 = 10: δ_f = 0.5, ω_nf = 10
    Ad, Bd = C.state_variable_filter_discrete(k1, k2, h)
    p = np.roots([1.0, k1, k1 * k2])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(np.asarray(Ad))),
                               np.sort_complex(np.exp(p * h)), rtol=1e-12)
    # frequency response from simulated sinusoids, the filter run as a law
    law = C.StateVariableFilter(dt=h)
    gains = C.StateVariableFilterGains(jnp.asarray(k1), jnp.asarray(k2))
    t = np.arange(6000) * h
    r = Reference(jnp.zeros(1), jnp.zeros(1), jnp.zeros(1))

    @jax.jit
    def run(w):
        def body(s, tk):
            m = Measurement(t=tk, q=jnp.sin(w * tk)[None], qd=None)
            _, s = law.step(gains, s, m, r)
            return s, s[1][0]
        s0 = law.init(gains, Measurement(t=0.0, q=jnp.zeros(1), qd=None))
        return jax.lax.scan(body, s0, jnp.asarray(t))[1]

    for w in (2.0, 10.0, 30.0):
        est = np.asarray(run(w))  # (T, 3): θ_f, θ̇_f, θ̈_f
        tail = slice(3000, None)
        X = np.stack([np.sin(w * t[tail]), np.cos(w * t[tail])], 1)
        for k, comp in enumerate((est[tail, 0], est[tail, 1], est[tail, 2])):
            a, b = np.linalg.lstsq(X, comp, rcond=None)[0]
            # exact samples of the filter fed the held input: half-sample lag ω h / 2
            H = (1j * w) ** k * k1 * k2 / ((1j * w) ** 2 + k1 * 1j * w + k1 * k2)
            got = complex(a, b)  # a sin + b cos = Im((a + ib) e^{iwt})
            np.testing.assert_allclose(abs(got), abs(H), rtol=2e-2)
            np.testing.assert_allclose(np.angle(got / H), -w * h / 2, atol=1e-4)


H_SIM, DT_SIM, EVERY = 2e-4, 1e-4, 2
STEPS = 15000  # 3 s
REF = tr.quintic(jnp.zeros(1), jnp.ones(1), 2.0)


def _track(law, gains, plant=PLANT):
    traj = sim.simulate_jit(plant, law, gains, REF, (jnp.zeros(1), jnp.zeros(1)), dt=DT_SIM,
                            steps=STEPS, control_every=EVERY, actuator=ACT)
    return float(jnp.max(jnp.abs(traj.q - traj.q_ref)))


@pytest.mark.parametrize("name", ["P", "PV", "PVA"])
def test_decentralized_feedforward_tracks(name):
    g = DESIGNS[name]
    e0 = _track(make_law(name, H_SIM), g)
    e1 = _track(make_law(name, H_SIM, feedforward=True, model=JM), g)
    print(name, e0, e1)
    if name == "PVA":  # the filter's lag on θ̇, θ̈ keeps a residual error
        assert e1 < 0.05 * e0
    else:  # perfect model: only the digital (ZOH) implementation error remains
        assert e1 < 1e-3 * e0 and e1 < 2e-4


def test_precomputed_torque_removes_gravity_error():
    plant = single_joint()  # with gravity: d = m g r cos(q) / K_r on the motor
    g = DESIGNS["PV"]
    dec = make_law("PV", H_SIM, feedforward=True, model=JM)
    e0 = _track(dec, g, plant)
    law = Sum((dec, C.PrecomputedTorque(plant, MOTOR, inertia=plant.M, damping=plant.b)))
    e1 = _track(law, (g, ()), plant)
    print(e0, e1)
    assert e1 < 1e-2 * e0 and e1 < 1e-4


def test_pidd2_feedforward_reduces_error():
    law = C.PIDD2(dt=H_SIM, Kr=KR, model=JM, filter=SVF)
    g = C.PIDD2Gains(*(jnp.asarray(x) for x in (0.0, 0.2, 5.0, 10.0)))
    e1 = _track(law, g)
    e0 = _track(C.PIDD2(dt=H_SIM, Kr=KR, model=JM, filter=SVF, feedforward=False), g)
    # ė, ë come from the filter (θ̇_f ≠ θ̇_d while moving), so the error is reduced, not zeroed
    assert e1 < 0.2 * e0


@pytest.mark.parametrize("name", ["P", "PV", "PVA", "PIDD2"])
def test_jit_vmap_grad(name):
    if name == "PIDD2":
        law = C.PIDD2(dt=1e-3, Kr=KR, model=JM, filter=SVF)
        g = C.PIDD2Gains(*(jnp.asarray(x) for x in (0.01, 0.2, 5.0, 10.0)))
    else:
        law = make_law(name, 1e-3, feedforward=True, model=JM)
        g = DESIGNS[name]

    def f(gains):
        s = law.init(gains, Measurement(t=0.0, q=jnp.zeros(1), qd=jnp.zeros(1)))
        out = 0.0
        for k in range(4):
            m = Measurement(t=k * 1e-3, q=jnp.full(1, 0.01 * k), qd=jnp.full(1, 0.1))
            v, s = law.step(gains, s, m, Reference(jnp.full(1, 0.05), jnp.full(1, 0.2), jnp.full(1, 1.0)))
            out = out + jnp.sum(v**2)
        return out

    val = jax.jit(f)(g)
    np.testing.assert_allclose(val, f(g), rtol=1e-12)
    batch = jax.tree.map(lambda x: jnp.stack([x, 1.1 * x]), g)
    vals = jax.vmap(f)(batch)
    np.testing.assert_allclose(vals[0], val, rtol=1e-12)
    np.testing.assert_allclose(vals[1], f(jax.tree.map(lambda x: 1.1 * x, g)), rtol=1e-12)
    grad = jax.grad(f)(g)
    leaves = jax.tree.leaves(grad)
    assert all(np.all(np.isfinite(x)) for x in leaves)
    assert sum(float(jnp.sum(jnp.abs(x))) for x in leaves) > 0
