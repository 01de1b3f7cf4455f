"""design.verify: linearisation at the closed-loop equilibrium (Newton), CVaR from metrics."""
import math
import warnings
from functools import partial

import jax.numpy as jnp
import numpy as np
import pytest

from robjax import design, dynamics as dyn, metrics, plants, trajectory
from robjax.control.protocol import ControlLaw, control_law
from robjax.simulate import simulate
from _shared import _PID


@control_law
class _PD(ControlLaw):
    """tau = K_P (q_d - q) - K_D qd: no gravity compensation (lecture 10)."""

    def step(self, gains, state, m, r):
        kp, kd = gains
        return kp * (r.q - m.q) - kd * m.qd, state


@control_law
class _Constant(ControlLaw):
    """tau = c: no equilibrium exists where |c| > m g r."""

    def step(self, gains, state, m, r):
        return jnp.broadcast_to(gains, m.q.shape), state


def _offset_equilibrium(kp, q_d, mgr):
    """theta* with k_P (q_d - theta) = m g r cos(theta), by bisection (independent of Newton)."""
    f = lambda th: kp * (q_d - th) - mgr * math.cos(th)  # noqa: E731
    lo, hi = q_d - 2.0, q_d + 0.5
    assert f(lo) > 0 > f(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_pd_under_gravity_is_linearised_at_the_offset_equilibrium():
    p = plants.single_joint()  # M = 0.5, b = 0.1, m g r = 0.981
    M, b, mgr = 0.5, 0.1, 0.981
    kp, kd, q_d = 2.205, 2.0, 0.0  # lecture 10's critically damped example, horizontal set-point
    theta = _offset_equilibrium(kp, q_d, mgr)
    assert theta == pytest.approx(-0.405, abs=5e-3)  # k_P e = m g r cos(theta): ~0.4 rad offset
    ref = trajectory.setpoint(jnp.array([q_d]))
    tr = simulate(p, _PD(), (kp, kd), ref, (jnp.zeros(1), jnp.zeros(1)), dt=2e-3, steps=3000)
    assert float(tr.q[-1, 0]) == pytest.approx(theta, abs=1e-4)  # the loop settles there (6 s)

    v = design.verify(p, _PD(), (kp, kd), jnp.array([q_d]))
    assert v.stable_fraction == 1.0
    assert bool(v.equilibrium_found[0])
    np.testing.assert_allclose(v.equilibrium[0], [theta], atol=1e-10)
    np.testing.assert_allclose(v.equilibrium_shift[0], [theta - q_d], atol=1e-10)
    # poles of the loop linearised at theta*: M s^2 + (b + k_D) s + (k_P - m g r sin theta*)
    expected = np.roots([M, b + kd, kp - mgr * math.sin(theta)])
    assert design.match_poles(v.poles[0], expected) < 1e-9
    # (at q_eq the stiffness would be k_P alone: clearly different poles)
    assert design.match_poles(v.poles[0], np.roots([M, b + kd, kp])) > 0.1
    assert "closed-loop equilibrium (Newton) for 1/1" in design.format_report(v)


def test_equilibrium_is_q_eq_where_gravity_is_compensated_and_for_integral_action():
    p = plants.planar(2)
    q_eq = jnp.array([0.3, -0.4])

    @control_law
    class _PDG(ControlLaw):
        def step(self, gains, state, m, r):
            return 25.0 * (r.q - m.q) - 6.0 * m.qd + dyn.gravity(p, m.q), state

    v = design.verify(p, _PDG(), None, q_eq)
    assert bool(v.equilibrium_found[0]) and np.max(np.abs(v.equilibrium_shift)) < 1e-12
    # PID, sampled loop: the integral state absorbs gravity, q* = q_eq
    sj = plants.single_joint()
    gains = (9.0, 4.1426, 2.0)
    v = design.verify(sj, _PID(), gains, jnp.array([0.3]), sampled_dt=1e-3)
    assert bool(v.equilibrium_found[0]) and abs(float(v.equilibrium_shift[0, 0])) < 1e-10
    assert v.stable_fraction == 1.0


def test_newton_failure_warns_and_falls_back_to_q_eq():
    p = plants.single_joint()  # |tau| = 2 > m g r: no torque balance anywhere
    with pytest.warns(UserWarning, match=r"Newton found no closed-loop equilibrium.*\[0\]"):
        v = design.verify(p, _Constant(), jnp.asarray(2.0), jnp.array([0.3]))
    assert not bool(v.equilibrium_found[0])
    np.testing.assert_allclose(v.equilibrium[0], [0.3])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        v0 = design.verify(p, _Constant(), jnp.asarray(2.0), jnp.array([0.3]), find_equilibrium=False)
    np.testing.assert_allclose(np.sort_complex(v0.poles[0]), np.sort_complex(v.poles[0]))


def test_verify_cvar_is_metrics_cvar_of_the_batch():
    p = plants.single_joint()
    import jax
    scales = jnp.array([0.5, 1.0, 2.0, 4.0, 8.0])
    import dataclasses
    batch = jax.vmap(lambda s: dataclasses.replace(p, M=p.M * s))(scales)
    ref = trajectory.setpoint(jnp.array([0.3]))
    rollout = partial(simulate, law=_PD(), gains=(9.0, 4.1426), reference=ref,
                      x0=(jnp.zeros(1), jnp.zeros(1)), dt=2e-3, steps=300)
    v = design.verify(batch, _PD(), (9.0, 4.1426), jnp.array([0.3]), batched=True,
                      rollout=lambda pl: rollout(pl), cvar_level=0.6)
    tr = jax.vmap(lambda pl: rollout(pl))(batch)
    ise = jax.vmap(metrics.ise)(tr.t, tr.q_ref - tr.q)
    top2 = np.sort(np.asarray(ise))[::-1][:2].mean()  # k = ceil(0.4 * 5) = 2
    assert v.rollout_metrics["ise"]["cvar"] == pytest.approx(top2, rel=1e-12)
    assert v.cvar_level == 0.6 and "CVaR0.6" in design.format_report(v)
    assert not hasattr(design, "cvar")  # one CVaR, in robjax.metrics
