"""robjax.simulate: integrator order, batching, zero-order hold, saturation, noise, gradients,
DC motors in the loop, checkpointing and argument validation (issue 3).

Compile time dominates on the CI machine: each test jits one function and reuses it."""
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

from robjax import actuators as act
from robjax import uncertainty as U
from robjax.control import PD, PDGains
from robjax.control.protocol import ControlLaw, control_law
from robjax.plants import planar, puma560, single_joint
from robjax.simulate import (Actuator, band_limited_noise, disturbance_key, noise, simulate,
                             simulate_jit)
from robjax.trajectory import setpoint


@control_law
class LogMeasurement(ControlLaw):
    """PD whose log is the (noisy) measurement the law saw."""

    def step(self, gains, state, measurement, reference):
        return PD().step(gains, state, measurement, reference)

    def log(self, gains, state, measurement, reference):
        return measurement.q, measurement.qd


@control_law
class Constant(ControlLaw):
    """Open loop: the command is the gains (e.g. a motor voltage)."""

    def step(self, gains, state, measurement, reference):
        return gains * jnp.ones_like(measurement.q), state


def _zero_x0(n):
    return jnp.zeros(n), jnp.zeros(n)


# ------------------------------------------------------------- integrator order
@pytest.mark.parametrize("integrator, dts, order", [
    ("euler", (0.02, 0.01, 0.005, 0.0025), 1.0),
    ("rk4", (0.1, 0.05, 0.025, 0.0125), 4.0),
])
def test_convergence_order(integrator, dts, order):
    """Single joint with g = 0 and no torque: M q'' + b q' = 0, q(t) = v0 (1 - e^{-ct}) / c,
    q'(t) = v0 e^{-ct}, c = b / M.  Fit log(max error) against log(dt)."""
    M, b, v0, T = 0.5, 2.0, 1.0, 1.0
    plant = single_joint(M=M, b=b, g=0.0)
    c = b / M
    errs = []
    for dt in dts:
        tr = simulate_jit(plant, PD(), PDGains(0.0, 0.0), setpoint(jnp.zeros(1)),
                          (jnp.zeros(1), jnp.full(1, v0)), dt=dt, duration=T,
                          integrator=integrator)
        t = np.asarray(tr.t)
        q_exact = v0 * (1 - np.exp(-c * t)) / c
        qd_exact = v0 * np.exp(-c * t)
        errs.append(max(np.abs(tr.q[:, 0] - q_exact).max(), np.abs(tr.qd[:, 0] - qd_exact).max()))
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert slope == pytest.approx(order, abs=0.15), (slope, errs)


# ------------------------------------------------------------------ batching
def test_batched_rollout_equals_per_sample_rollouts():
    """vmap over plants (uncertainty.sample), gains, keys and initial states at once."""
    nominal = planar(2, viscous=[0.1, 0.1])
    B = 3
    plants = U.sample(nominal, U.Spec((U.scale("mass", 0.7, 1.3),
                                       U.set_uniform("payload_mass", 0.0, 2.0))), jax.random.key(0), B)
    gains = PDGains(jnp.array([[20.0, 10.0], [30.0, 15.0], [40.0, 5.0]]), jnp.array([[2.0, 1.0]] * B))
    keys = jax.random.split(jax.random.key(1), B)
    q0s = jnp.array([[0.0, 0.1], [0.2, -0.1], [-0.3, 0.4]])
    nz = noise(q_std=1e-3, qd_std=1e-2, torque_std=0.1, bandwidth_hz=20.0)

    def rollout(plant, g, key, q0):
        tr = simulate(plant, PD(), g, setpoint(jnp.array([0.5, -0.5])), (q0, jnp.zeros(2)),
                      dt=1e-3, steps=20, integrator="euler", noise=nz, key=key)
        return tr.q, tr.tau

    one = jax.jit(rollout)
    qs, taus = jax.jit(jax.vmap(rollout))(plants, gains, keys, q0s)
    assert qs.shape == (B, 20, 2)
    for i in range(B):
        q_i, tau_i = one(jax.tree.map(lambda x: x[i], plants), jax.tree.map(lambda x: x[i], gains),
                         keys[i], q0s[i])
        np.testing.assert_allclose(qs[i], q_i, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(taus[i], tau_i, rtol=1e-12, atol=1e-12)
    assert not np.allclose(qs[0], qs[1])


# ------------------------------------------------- zero-order hold, saturation
def test_zero_order_hold_and_saturation_match_manual_integration():
    M, m, r, b, g = 0.5, 1.0, 0.1, 0.1, 9.81
    plant = single_joint()
    kp, kd, limit, every, dt, steps = 20.0, 2.0, 2.0, 5, 1e-3, 40
    tr = simulate_jit(plant, PD(), PDGains(kp, kd), setpoint(jnp.ones(1)), _zero_x0(1),
                      dt=dt, steps=steps, control_every=every, integrator="euler",
                      torque_limit=limit)
    q = qd = 0.0
    qs, taus, cmds = [], [], []
    for _ in range(steps):
        qs.append(q)
        cmd = kp * (1.0 - q) + kd * (0.0 - qd)
        tau = min(max(cmd, -limit), limit)
        cmds.append(cmd)
        taus.append(tau)
        for _ in range(every):  # torque held over the control period
            qd = qd + dt * (tau - b * qd - m * g * r * math.cos(q)) / M
            q = q + dt * qd
    np.testing.assert_allclose(tr.t, np.arange(steps) * every * dt)
    np.testing.assert_allclose(tr.q[:, 0], qs, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(tr.tau[:, 0], taus, rtol=1e-12)
    np.testing.assert_allclose(tr.tau_command[:, 0], cmds, rtol=1e-12)
    assert np.all(np.abs(tr.tau) <= limit)
    assert np.abs(tr.tau_command).max() > limit  # the limit was active
    np.testing.assert_allclose(tr.tau, np.clip(tr.tau_command, -limit, limit))


# ---------------------------------------------------------------------- noise
def test_measurement_noise_statistics():
    q_std, qd_std, N = 0.01, 0.05, 4000
    f = jax.jit(lambda key: simulate(
        single_joint(), LogMeasurement(), PDGains(5.0, 1.0), setpoint(jnp.ones(1)), _zero_x0(1),
        dt=1e-3, steps=N, integrator="euler", noise=noise(q_std=q_std, qd_std=qd_std), key=key))
    tr = f(jax.random.key(7))
    eq = np.asarray(tr.log[0] - tr.q)[:, 0]
    ed = np.asarray(tr.log[1] - tr.qd)[:, 0]
    assert abs(eq.mean()) < 4 * q_std / np.sqrt(N)
    assert abs(ed.mean()) < 4 * qd_std / np.sqrt(N)
    assert eq.std() == pytest.approx(q_std, rel=0.05)
    assert ed.std() == pytest.approx(qd_std, rel=0.05)
    assert abs(np.corrcoef(eq, ed)[0, 1]) < 4 / np.sqrt(N)  # independent q and qd noise
    assert abs(np.corrcoef(eq[1:], eq[:-1])[0, 1]) < 4 / np.sqrt(N)  # white over periods
    again = f(jax.random.key(7))
    np.testing.assert_array_equal(again.log[0], tr.log[0])  # deterministic for a key
    assert not np.allclose(f(jax.random.key(8)).log[0], tr.log[0])


def _minus_3db_hz(d, dt):
    """-3 dB point of the Welch PSD: least-squares fit of log S(f) = log S0 - log(1 + (f/f_c)^2)
    over 0 < f < 5 f_c-ish (the first 50 Hz), robust to the per-bin scatter."""
    from scipy.optimize import curve_fit

    freqs, psd = signal.welch(d, fs=1.0 / dt, nperseg=2048, axis=0)
    psd = psd.mean(axis=1)
    sel = (freqs > 0) & (freqs < 50.0)
    model = lambda f, logS0, fc: logS0 - np.log1p((f / fc) ** 2)  # noqa: E731
    (_, fc), _ = curve_fit(model, freqs[sel], np.log(psd[sel]), p0=(np.log(psd[1]), 5.0))
    return fc


def test_band_limited_noise_has_the_requested_bandwidth():
    dt, f_c, std = 1e-3, 10.0, 0.3
    d = np.asarray(band_limited_noise(jax.random.key(0), 8, 2**15, dt, std, f_c))
    assert d.shape == (2**15, 8)
    assert d.std() == pytest.approx(std, rel=0.03)
    assert abs(d[0].std() - std) < 0.5 * std  # stationary from the first sample
    # autocorrelation exp(-2 pi f_c tau): fit its log over lags up to ~1.5 correlation times
    dc = d - d.mean(0)
    lags = np.arange(1, 25)
    rho = np.array([np.mean(dc[k:] * dc[:-k]) for k in lags]) / dc.var()
    f_acf = -np.polyfit(lags * dt, np.log(rho), 1)[0] / (2 * np.pi)
    assert f_acf == pytest.approx(f_c, rel=0.1)
    assert _minus_3db_hz(d, dt) == pytest.approx(f_c, rel=0.1)
    white = np.asarray(band_limited_noise(jax.random.key(1), 4, 2**14, dt, std))
    assert white.std() == pytest.approx(std, rel=0.03)
    assert abs(np.mean(white[1:] * white[:-1]) / white.var()) < 0.02


def test_simulate_applies_band_limited_noise_from_the_helper():
    """Recover the disturbance from a semi-implicit Euler rollout with zero control:
    d_k = M (qd_{k+1} - qd_k) / dt + b qd_k + m g r cos q_k."""
    plant, dt, N, key = single_joint(), 1e-3, 200, jax.random.key(5)
    tr = simulate_jit(plant, PD(), PDGains(0.0, 0.0), setpoint(jnp.zeros(1)), _zero_x0(1),
                      dt=dt, steps=N, integrator="euler", key=key,
                      noise=noise(torque_std=0.5, bandwidth_hz=10.0))
    q, qd = np.asarray(tr.q[:, 0]), np.asarray(tr.qd[:, 0])
    d_rec = 0.5 * np.diff(qd) / dt + 0.1 * qd[:-1] + 1.0 * 9.81 * 0.1 * np.cos(q[:-1])
    d = band_limited_noise(disturbance_key(key), 1, N, dt, 0.5, 10.0)[:, 0]
    np.testing.assert_allclose(d_rec, d[:-1], rtol=1e-7, atol=1e-9)


# ------------------------------------------------------------------ gradients
def _sj_plant(p):
    return single_joint(M=p["M"], m=p["m"], b=p["b"])


def _puma_plant(p):
    return dataclasses.replace(puma560(), mass=p["mass"], payload_mass=p["payload_mass"])


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("which", ["single_joint", "puma560"])
def test_rollout_gradient_matches_central_differences(which, integrator):
    if which == "single_joint":
        n, steps, dt = 1, 100, 1e-2
        params = dict(kp=jnp.array([20.0]), kd=jnp.array([3.0]), M=jnp.array(0.5),
                      m=jnp.array(1.0), b=jnp.array(0.1))
        make = _sj_plant
    else:
        n, steps, dt = 6, 50, 1e-3
        P = puma560()
        params = dict(kp=jnp.full(6, 200.0), kd=jnp.full(6, 20.0), mass=P.mass,
                      payload_mass=jnp.array(1.0))
        make = _puma_plant
    ref = setpoint(jnp.linspace(0.1, 0.3, n))
    # strongly typed leaves: jnp.full / jnp.array of a Python float are weakly typed, and the
    # perturbed points below are not, which would compile the gradient a second time
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype=float), params)

    def loss(p):
        tr = simulate(make(p), PD(), PDGains(p["kp"], p["kd"]), ref, _zero_x0(n), dt=dt,
                      steps=steps, integrator=integrator)
        return jnp.sum((tr.q - tr.q_ref) ** 2) * dt + 1e-3 * jnp.sum(tr.tau**2) * dt

    vg = jax.jit(jax.value_and_grad(loss))
    _, grad = vg(params)
    rng = np.random.default_rng(0)
    for _ in range(2):
        # random direction scaled to each parameter's magnitude
        direc = jax.tree.map(lambda x: jnp.asarray(rng.standard_normal(np.shape(x))) * (jnp.abs(x) + 0.1),
                             params)
        eps = 1e-6
        lp = vg(jax.tree.map(lambda x, v: x + eps * v, params, direc))[0]
        lm = vg(jax.tree.map(lambda x, v: x - eps * v, params, direc))[0]
        fd = (lp - lm) / (2 * eps)
        ad = sum(jnp.sum(g * v) for g, v in zip(jax.tree.leaves(grad), jax.tree.leaves(direc)))
        assert float(ad) == pytest.approx(float(fd), rel=1e-6, abs=1e-12)
    assert all(np.all(np.isfinite(g)) for g in jax.tree.leaves(grad))


# ------------------------------------------------------------------ DC motor
@pytest.mark.parametrize("mode, steps", [("voltage", 300), ("current", 500)])
def test_dc_motor_in_the_loop_reaches_the_static_gain(mode, steps):
    """Open-loop constant command on a frictionless joint (g = 0): the joint speed settles at
    (motor static velocity gain W_m/V_c(0)) * v / K_r."""
    motor = act.dc_motor(b=1e-4)
    plant = single_joint(M=0.01, b=0.0, g=0.0)
    v = 2.0
    tr = simulate_jit(plant, Constant(), jnp.asarray(v), setpoint(jnp.zeros(1)), _zero_x0(1),
                      dt=1e-3, steps=steps, integrator="euler",
                      actuator=Actuator(jax.tree.map(lambda x: x[None], motor), mode))
    num, den = act.transfer_function(motor, mode)
    w_ss = float(num[-1] / den[-1]) * v
    assert float(tr.qd[-1, 0]) == pytest.approx(w_ss / float(motor.Kr), rel=1e-4)
    assert np.all(np.diff(tr.qd[:, 0]) >= -1e-12)  # first-order-like rise, no overshoot
    if mode == "voltage":
        i_ss = (float(motor.Gv) * v - float(motor.kv * motor.Kr) * float(tr.qd[-1, 0])) / float(motor.RA)
        assert float(tr.actuator_state[-1, 0]) == pytest.approx(i_ss, rel=1e-4)
    else:
        assert tr.actuator_state.shape == (steps, 0)


# --------------------------------------------------------------- checkpointing
def test_checkpointing_gives_the_same_values_and_gradients():
    nz = noise(q_std=1e-3, torque_std=0.05, bandwidth_hz=5.0)

    def loss(kp, M, ckpt):
        tr = simulate(single_joint(M=M), PD(), PDGains(kp, 2.0), setpoint(jnp.ones(1)),
                      _zero_x0(1), dt=1e-3, steps=20, control_every=2, integrator="rk4",
                      noise=nz, key=jax.random.key(2), checkpoint_every=ckpt)
        return jnp.sum((tr.q - tr.q_ref) ** 2), tr.q

    out = {c: jax.jit(jax.value_and_grad(lambda kp, M: loss(kp, M, c), argnums=(0, 1), has_aux=True))(
        jnp.array(30.0), jnp.array(0.5)) for c in (None, 5)}
    (v0, q0), g0 = out[None]
    (v1, q1), g1 = out[5]
    np.testing.assert_allclose(q1, q0, rtol=1e-13)
    np.testing.assert_allclose(v1, v0, rtol=1e-13)
    np.testing.assert_allclose(g1, g0, rtol=1e-11)


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize("kwargs, name", [
    (dict(dt=-1e-3, steps=10), "dt"),
    (dict(dt=1e-3, steps=0), "steps"),
    (dict(dt=1e-3), "steps"),
    (dict(dt=1e-3, steps=10, duration=0.01), "duration"),
    (dict(dt=1e-3, steps=10, integrator="midpoint"), "integrator"),
    (dict(dt=1e-3, steps=10, control_every=0), "control_every"),
    (dict(dt=1e-3, steps=10, record_every=3), "record_every"),
    (dict(dt=1e-3, steps=10, checkpoint_every=3), "checkpoint_every"),
    (dict(dt=1e-3, steps=10, checkpoint_every=0), "checkpoint_every"),
    (dict(dt=1e-3, steps=10, noise=noise(q_std=0.1)), "key"),
    (dict(dt=1e-3, steps=10, torque_limit=-1.0), "torque_limit"),
    (dict(dt=1e-3, steps=10, x0=(jnp.zeros(2), jnp.zeros(1))), "q0"),
])
def test_bad_arguments_raise_naming_the_argument(kwargs, name):
    kwargs = dict(kwargs)
    x0 = kwargs.pop("x0", _zero_x0(1))
    with pytest.raises(ValueError, match=name):
        simulate(single_joint(), PD(), PDGains(1.0, 1.0), setpoint(jnp.zeros(1)), x0, **kwargs)


def test_bad_noise_arguments_raise():
    with pytest.raises(ValueError, match="q_std"):
        noise(q_std=-1.0)
    with pytest.raises(ValueError, match="bandwidth_hz"):
        noise(torque_std=1.0, bandwidth_hz=0.0)
    with pytest.raises(ValueError, match="std"):
        band_limited_noise(jax.random.key(0), 1, 10, 1e-3, -1.0)
    with pytest.raises(ValueError, match="steps"):
        band_limited_noise(jax.random.key(0), 1, 0, 1e-3, 1.0)
    with pytest.raises(ValueError, match="dt"):
        band_limited_noise(jax.random.key(0), 1, 10, 0.0, 1.0)
