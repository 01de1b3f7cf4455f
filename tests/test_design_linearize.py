"""Linearisation, closed-loop poles, verify and SISO responses (issue 5)."""
import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import design, dynamics as dyn, plants, trajectory
from robjax.control.protocol import ControlLaw, control_law
from robjax.simulate import simulate
from _shared import _PID


@control_law
class _ExactComputedTorque(ControlLaw):
    """u = M(q)(qdd_d + KD e' + KP e) + n(q, qd), written out here so this test is independent."""

    model: object

    def step(self, gains, state, m, r):
        kp, kd = gains
        a = r.qdd + kd * (r.qd - m.qd) + kp * (r.q - m.q)
        return dyn.mass_matrix(self.model, m.q) @ a + dyn.bias(self.model, m.q, m.qd), state


@control_law
class _PDGravity(ControlLaw):
    model: object

    def step(self, gains, state, m, r):
        kp, kd = gains
        return kp * (r.q - m.q) - kd * m.qd + dyn.gravity(self.model, m.q), state


def test_computed_torque_poles_are_roots_of_error_polynomial():
    p = plants.planar(2)
    kp, kd = jnp.array([25.0, 64.0]), jnp.array([6.0, 10.0])
    q_eq = jnp.array([0.3, -0.4])
    summary = design.closed_loop_poles(p, _ExactComputedTorque(p), (kp, kd), q_eq)
    expected = np.concatenate([np.roots([1.0, kd[i], kp[i]]) for i in range(2)])
    assert design.match_poles(summary.poles, expected) < 1e-9
    np.testing.assert_allclose(sorted(summary.damping), sorted([0.6, 0.6, 0.625, 0.625]), atol=1e-9)
    assert bool(summary.stable) and float(summary.margin) == pytest.approx(3.0)


def test_single_joint_pd_gravity_poles_match_lecture_polynomial():
    p = plants.single_joint()
    kp, kd = 9.0, 2 * np.sqrt(0.5 * 9.0) - 0.1  # lecture 10 critical damping
    summary = design.closed_loop_poles(p, _PDGravity(p), (kp, kd), jnp.array([0.7]))
    expected = np.roots([0.5, 0.1 + kd, kp])  # M s^2 + (b + kD) s + kP
    assert design.match_poles(summary.poles, expected) < 1e-6
    np.testing.assert_allclose(summary.damping, 1.0, atol=1e-6)  # critically damped


def test_sampled_loop_with_integral_state_matches_pid_polynomial():
    p = plants.single_joint(m=0.0)  # no gravity: the PID loop is linear
    kp, kd, ki = 9.0, 2.0, 5.0
    _, poles = design.sampled_closed_loop(p, _PID(), (kp, kd, ki), jnp.array([0.2]), dt=1e-3)
    expected = np.roots([0.5, 0.1 + kd, kp, ki])  # M s^3 + (b + kD) s^2 + kP s + kI
    assert design.match_poles(poles, expected) < 2e-2  # sampled at 1 kHz: O(dt) shift
    bound = float(design.pid_ki_max(0.5, 0.1, kp, kd)) if hasattr(design, "pid_ki_max") else None
    assert bound == pytest.approx((0.1 + kd) * kp / 0.5)
    r = design.routh(jnp.array([0.5, 0.1 + kd, kp, 1.05 * bound]))
    assert not bool(r.stable)


def test_linearize_single_joint_and_controllability():
    p = plants.single_joint()
    lin = design.linearize(p, jnp.array([0.4]))
    A = np.array([[0.0, 1.0], [1.0 * 9.81 * 0.1 * np.sin(0.4) / 0.5, -0.1 / 0.5]])
    np.testing.assert_allclose(lin.A, A, rtol=1e-12)
    np.testing.assert_allclose(lin.B, [[0.0], [2.0]], rtol=1e-12)
    np.testing.assert_allclose(lin.u_eq, [9.81 * 0.1 * np.cos(0.4)], rtol=1e-12)
    assert int(design.controllability_rank(lin.A, lin.B)) == 2
    # (the smooth Coulomb slope at rest, ~1e3 N m s, would make the rank test ill-conditioned)
    puma = plants.puma560(coulomb=np.zeros((6, 2)))
    lin = design.linearize(puma, jnp.full(6, 0.3))
    assert int(design.controllability_rank(lin.A, lin.B, rtol=1e-13)) == 12
    # B's lower block is M^-1, A's lower-left is -M^-1 dg/dq
    M = dyn.mass_matrix(puma, jnp.full(6, 0.3))
    np.testing.assert_allclose(lin.B[6:], np.linalg.inv(M), rtol=1e-9, atol=1e-12)
    dg = jax.jacfwd(lambda q: dyn.gravity(puma, q))(jnp.full(6, 0.3))
    np.testing.assert_allclose(lin.A[6:, :6], -np.linalg.solve(M, dg), rtol=1e-9, atol=1e-9)


def test_linearize_is_differentiable():
    g = jax.grad(lambda m: jnp.sum(design.linearize(plants.single_joint(m=m), jnp.array([0.4])).A))(1.0)
    np.testing.assert_allclose(g, 9.81 * 0.1 * np.sin(0.4) / 0.5, rtol=1e-10)


def test_batched_poles_and_verify_report():
    p = plants.single_joint()
    scales = jnp.array([0.5, 1.0, 2.0, 40.0])
    batch = jax.vmap(lambda s: dataclasses.replace(p, M=p.M * s))(scales)
    law = _PDGravity(p)  # the model keeps the nominal inertia; the true ones vary
    kp, kd = 9.0, 4.1426
    summary, frac = design.batched_closed_loop_poles(batch, law, (kp, kd), jnp.array([0.3]))
    assert summary.poles.shape == (4, 2) and float(frac) == 1.0
    ref = trajectory.setpoint(jnp.array([0.3]))
    rollout = partial(simulate, law=law, gains=(kp, kd), reference=ref,
                      x0=(jnp.zeros(1), jnp.zeros(1)), dt=2e-3, steps=500)
    report = design.verify(batch, law, (kp, kd), jnp.array([0.3]), batched=True,
                           design_poles=np.roots([0.5, 0.1 + kd, kp]),
                           characteristic_polynomial=[0.5, 0.1 + kd, kp],
                           rollout=lambda pl: rollout(pl))
    assert report.stable_fraction == 1.0 and report.routh_stable
    assert report.pole_error[1] < 1e-6 and report.pole_error[3] > 1.0  # nominal vs far-off sample
    ise = report.rollout_metrics["ise"]
    assert ise["worst"] >= ise["cvar"] >= ise["mean"] > 0
    text = design.format_report(report, "single joint PD + gravity")
    assert "stable fraction: 1.000" in text and "| ise |" in text


def test_root_locus_and_step_response_against_references():
    control = pytest.importorskip("control")
    num, den = [1.0, 2.0], [1.0, 3.0, 5.0, 1.0]
    gains = jnp.array([0.0, 1.0, 10.0])
    loci = design.root_locus(num, den, gains)
    for k, row in zip(gains, loci):
        expected = np.roots(np.polyadd(den, float(k) * np.array(num)))
        assert design.match_poles(row, expected) < 1e-9
    t = np.linspace(0, 10, 1001)
    _, y_ref = control.step_response(control.tf(num, den), t)
    np.testing.assert_allclose(design.step_response(num, den, t), y_ref, atol=1e-9)
    _, yi_ref = control.impulse_response(control.tf(num, den), t)
    np.testing.assert_allclose(design.impulse_response(num, den, t), yi_ref, atol=1e-9)
    with pytest.raises(ValueError, match="num must not"):
        design.step_response([1.0, 0.0, 0.0], [1.0, 1.0], t)


def test_rx60_linearisation_reproduces_the_paper():
    """Seed paper (rx60), eqs. 8-12 about theta_eq = 45 deg: A and B as printed.  The paper's
    J is slightly asymmetric in its (1,2)/(2,1) entries; the symmetric physical model takes
    their mean, which moves A[3,1] by 0.0076 and B by up to 3.4e-4 (documented in the fit)."""
    from robjax.plants._rx60 import PAPER_A, PAPER_B, THETA_EQ, load_fit, rx60

    lin = design.linearize(rx60(), jnp.asarray(THETA_EQ))
    model = load_fit()["model"]
    np.testing.assert_allclose(lin.A, np.asarray(model["A"]), atol=1e-9)
    np.testing.assert_allclose(lin.B, np.asarray(model["B"]), atol=1e-9)
    dA = np.abs(np.asarray(lin.A) - PAPER_A)
    dB = np.abs(np.asarray(lin.B) - PAPER_B)
    assert dA.max() < 8e-3 and dB.max() < 4e-4
    mask = np.ones_like(dA, dtype=bool)
    mask[3, 1] = False  # the entry driven by the asymmetric J pair
    assert dA[mask].max() < 5e-5  # every other entry to the printed 4 decimals
    assert int(design.controllability_rank(lin.A, lin.B)) == 6  # as the paper states
    # the paper's pole placement at -8 on this linearisation
    K1, K2 = design.equilibrium_gains(-jnp.asarray(model["K2"]) / 16.0,
                                      jnp.asarray(model["K1"]) - 4.0 * jnp.asarray(model["K2"]), -8.0)
    np.testing.assert_allclose(K1, model["K1"], atol=1e-9)
    np.testing.assert_allclose(K2, model["K2"], atol=1e-9)
