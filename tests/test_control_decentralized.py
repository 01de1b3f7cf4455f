"""Independent-joint P/PI/PID with anti-windup, and Melchiorri's reference compensation."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from robjax import design
from robjax import simulate as sim
from robjax import trajectory as tr
from robjax import control as P
from robjax.control import reference_compensation as RC
from robjax.control.protocol import PD, Measurement, PDGains, Reference, Sum
from robjax.plants._single_joint import single_joint

PLANT = single_joint()  # lee-meen408 lecture 10: M = 0.5, m = 1, r = 0.1, b = 0.1
M, B, MGR = 0.5, 0.1, 1.0 * 9.81 * 0.1
THD = 0.5
X0 = (jnp.zeros(1), jnp.zeros(1))
DT, STEPS = 1e-2, 1500  # 15 s


def _run(law, gains, ref=None, steps=STEPS):
    ref = tr.setpoint(jnp.full(1, THD)) if ref is None else ref
    return sim.simulate_jit(PLANT, law, gains, ref, X0, dt=DT, steps=steps)


def test_pd_with_gravity_rests_where_kp_e_equals_mgr_cos():
    kp = 9.0
    kd = float(design.pd_critical_kd(M, B, kp))  # 4.1426 (lecture 10)
    traj = _run(PD(), PDGains(jnp.asarray(kp), jnp.asarray(kd)))
    theta = brentq(lambda th: kp * (THD - th) - MGR * np.cos(th), -1.0, 1.0)
    np.testing.assert_allclose(float(traj.q[-1, 0]), theta, atol=1e-7)
    assert THD - theta > 0.05  # a visible steady-state error


def test_pid_removes_gravity_error_and_routh_bound():
    g = design.pid_gains(M, B, jnp.array([-3.0, -3.0, -3.0]))
    law = P.PID()
    traj = _run(law, g)
    assert abs(float(traj.q[-1, 0]) - THD) < 1e-5
    kp, kd = 9.0, float(design.pd_critical_kd(M, B, 9.0))
    ki_max = float(design.pid_ki_max(M, B, kp, kd))  # (b + K_D) K_P / M = 76.3
    env = {}
    for f in (0.8, 1.2):
        e = np.abs(np.asarray(_run(law, P.PIDGains(*map(jnp.asarray, (kp, f * ki_max, kd)))).q[:, 0]) - THD)
        env[f] = (e[500:1000].max(), e[1000:].max())
    print(env)
    assert env[0.8][1] < 0.8 * env[0.8][0]  # inside the bound: the error envelope decays
    assert env[1.2][1] > 1.25 * env[1.2][0]  # beyond it: it grows


LIMIT = 2.0  # N m, well below the initial PID demand K_P * 1 rad = 24 N m


def _windup(mode, kb=0.0):
    g = design.pid_gains(M, B, jnp.array([-4.0, -4.0, -4.0]))
    law = P.pid(limit=LIMIT, anti_windup=mode)
    traj = _run(law, g._replace(kb=jnp.asarray(kb)), ref=tr.setpoint(jnp.ones(1)), steps=1000)
    q = np.asarray(traj.q[:, 0])
    assert np.all(np.abs(np.asarray(traj.tau_command)) <= LIMIT + 1e-12)
    return q.max() - 1.0, float(np.abs(np.asarray(traj.log)).max()), abs(q[-1] - 1.0)


def test_anti_windup_reduces_overshoot_and_integrator():
    plain = _windup("none")
    clamp = _windup("clamping")
    back = _windup("back_calculation", kb=5.0)
    print("overshoot / max |I| / final error", plain, clamp, back)
    for aw in (clamp, back):
        assert aw[0] < 0.5 * plain[0]  # overshoot
        assert aw[1] < 0.5 * plain[1]  # integral action
        assert aw[2] < 1e-3  # still removes the gravity error
    assert plain[0] > 0.2  # windup is real here


def test_derivative_on_measurement_has_no_kick():
    """On a ramp reference, derivative-on-error adds K_D qd_d; on measurement it does not."""
    ref = tr.quintic(jnp.zeros(1), jnp.ones(1), 1.0)
    g = P.PIDGains(jnp.asarray(10.0), jnp.asarray(0.0), jnp.asarray(2.0))
    m = Measurement(t=0.5, q=jnp.zeros(1), qd=jnp.zeros(1))
    r = Reference(*ref(0.5))
    u_err, _ = P.PID().step(g, P.PID().init(g, m), m, r)
    u_meas, _ = P.PID(derivative="measurement").step(g, P.PID().init(g, m), m, r)
    np.testing.assert_allclose(u_err - u_meas, 2.0 * r.qd)


# ---------------------------------------------------------------- reference compensation
H_RC = 1e-3
RC_STEPS = 12000  # 12 s
YD = tr.quintic(jnp.zeros(()), jnp.asarray(500.0), 10.0)


@jax.jit
def _siso(gains):
    """G = 1/(s + 10) (exact ZOH) under u = R(s) e + C_a(s) y_d (Melchiorri slides 50-53)."""
    law = Sum((RC.TransferFunctionController(dt=H_RC), RC.ReferenceCompensation()))
    a = jnp.exp(-10.0 * H_RC)

    def body(c, k):
        y, s = c
        t = k * H_RC
        r = Reference(*YD(t))
        u, s = law.step(gains, s, Measurement(t=t, q=y, qd=None), r)
        return (a * y + (1 - a) / 10.0 * u, s), (y, r.q, r.qd)

    s0 = law.init(gains, Measurement(t=0.0, q=jnp.zeros(()), qd=None))
    return jax.lax.scan(body, (jnp.zeros(()), s0), jnp.arange(RC_STEPS))[1]


R_GAINS = RC.TransferFunctionGains(jnp.array([100.0, 1000.0]), jnp.array([1.0, 100.0]))


def test_reference_compensation_reproduces_slides():
    full = RC.reference_compensation_gains([1.0], [1.0, 10.0])
    static = RC.reference_compensation_gains([1.0], [1.0, 10.0], partial=True)
    np.testing.assert_allclose([float(x) for x in full], [10.0, 1.0, 0.0])
    np.testing.assert_allclose([float(x) for x in static], [10.0, 0.0, 0.0])
    none = RC.ReferenceCompensationGains(*(jnp.zeros(()),) * 3)
    err = {}
    for name, ca in (("none", none), ("static", static), ("full", full)):
        y, yd, ydd = map(np.asarray, _siso((R_GAINS, ca)))
        err[name] = (yd - y, ydd)
    print({k: float(np.abs(v[0]).max()) for k, v in err.items()})
    e, _ = err["none"]
    np.testing.assert_allclose(e[-1], 250.0, rtol=1e-3)  # loop 100/(s + 200): y = y_d / 2
    e, v = err["static"]
    assert abs(e[-1]) < 1e-6  # y = y_d for a constant reference
    # during the motion E ≈ s (s + 100)/((s + 10)(s + 200)) Y_d ≈ ẏ_d / 20 (peak ≈ 4.7)
    np.testing.assert_allclose(e.max(), v.max() / 20.0, rtol=3e-2)
    e, _ = err["full"]
    # "perfect tracking": only the O(h) zero-order-hold error of the digital loop remains
    assert np.abs(e).max() < 1e-2 * np.abs(err["static"][0]).max()


# ---------------------------------------------------------------- jit / vmap / grad
LAWS = {
    "P": (P.P(limit=jnp.asarray(5.0)), P.PGains(jnp.asarray(3.0))),
    "PI": (P.PI(limit=jnp.asarray(1.2), anti_windup="clamping"), P.PIGains(jnp.asarray(3.0), jnp.asarray(2.0), jnp.asarray(0.0))),
    "PID": (P.PID(), P.PIDGains(*map(jnp.asarray, (3.0, 2.0, 1.0, 0.0)))),
    "PID-clamp": (P.pid(1.2, "measurement", "clamping"), P.PIDGains(*map(jnp.asarray, (3.0, 2.0, 1.0, 0.0)))),
    "PID-back": (P.pid(1.2, "error", "back_calculation"), P.PIDGains(*map(jnp.asarray, (3.0, 2.0, 1.0, 4.0)))),
    "TF+Ca": (Sum((RC.TransferFunctionController(dt=0.01), RC.ReferenceCompensation())),
              (R_GAINS, RC.ReferenceCompensationGains(*map(jnp.asarray, (10.0, 1.0, 0.1))))),
}


@pytest.mark.parametrize("name", list(LAWS))
def test_jit_vmap_grad(name):
    law, g = LAWS[name]

    def f(gains):
        s = law.init(gains, Measurement(t=0.0, q=jnp.zeros(1), qd=jnp.zeros(1)))
        out = 0.0
        for k in range(4):
            m = Measurement(t=k * 0.01, q=jnp.full(1, 0.02 * k), qd=jnp.full(1, 0.1))
            u, s = law.step(gains, s, m, Reference(jnp.full(1, 0.3), jnp.full(1, 0.2), jnp.full(1, 1.0)))
            out = out + jnp.sum(jnp.sin(u))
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
