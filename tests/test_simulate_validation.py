"""Issue 9: honest answers to bad input at the entry of simulate, and divergence flagged per
sample (held state, finite values and gradients, a RuntimeWarning outside a trace).

Kept small for the CI machine: one-joint plants, short horizons, shared jitted functions."""
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import metrics, trajectory
from robjax.control import PD, PDGains, PIDGains
from robjax.plants import planar, single_joint
from robjax.simulate import divergence_report, simulate, simulate_jit

X1 = (jnp.zeros(1), jnp.zeros(1))


def _sim(**kw):
    args = dict(plant=single_joint(), law=PD(), gains=PDGains(20.0, 2.0),
                reference=trajectory.setpoint(jnp.zeros(1)), x0=X1)
    args.update({k: kw.pop(k) for k in list(kw) if k in args})
    kw.setdefault("dt", 1e-3)
    kw.setdefault("steps", 4)
    return simulate(args["plant"], args["law"], args["gains"], args["reference"], args["x0"], **kw)


# ------------------------------------------------------------------ reference
@pytest.mark.parametrize("make", [lambda q0, q1, T: trajectory.step(q1),
                                  lambda q0, q1, T: trajectory.cubic(q0, q1, T)])
def test_scalar_reference_on_one_joint_is_broadcast_to_joints(make):
    """A scalar trajectory on a one-joint plant used to be recorded as (T,) against q (T, 1),
    so q_ref - q broadcast to (T, T) and the ISE came out ~T times too large."""
    dt, steps = 1e-2, 50
    T = dt * steps
    tr = simulate_jit(single_joint(), PD(), PDGains(20.0, 2.0), make(0.0, 1.0, T), X1, dt=dt, steps=steps)
    assert tr.q_ref.shape == tr.qd_ref.shape == tr.qdd_ref.shape == tr.q.shape == (steps, 1)
    e = tr.q_ref - tr.q
    assert e.shape == (steps, 1)
    want = np.trapezoid(np.asarray(e[:, 0]) ** 2, np.asarray(tr.t))
    np.testing.assert_allclose(metrics.ise(tr.t, e), want, rtol=1e-12)
    # the same rollout as with the (1,)-vector trajectory
    vec = simulate_jit(single_joint(), PD(), PDGains(20.0, 2.0), make(jnp.zeros(1), jnp.ones(1), T),
                       X1, dt=dt, steps=steps)
    np.testing.assert_allclose(tr.q, vec.q, rtol=1e-14)
    np.testing.assert_allclose(tr.q_ref, vec.q_ref, rtol=1e-14)


def test_scalar_reference_is_broadcast_to_every_joint():
    tr = _sim(plant=planar(2), reference=trajectory.step(0.5), x0=(jnp.zeros(2), jnp.zeros(2)))
    assert tr.q_ref.shape == (4, 2)
    np.testing.assert_allclose(tr.q_ref, 0.5)


@pytest.mark.parametrize("reference, match", [
    (trajectory.setpoint(jnp.zeros(3)), r"reference output q_d .*\(2,\)"),
    (lambda t: (jnp.zeros(2), jnp.zeros(3), jnp.zeros(2)), "reference output qd_d"),
    (lambda t: (jnp.zeros(2), jnp.zeros(2), jnp.zeros((2, 2))), "reference output qdd_d"),
    (lambda t: (jnp.zeros(2), jnp.zeros(2)), r"reference\(t\) must return"),
    (jnp.zeros(2), "reference must be a callable"),
    ((jnp.zeros(2), jnp.zeros(2), jnp.zeros(2)), "reference must be a callable"),
])
def test_bad_reference_raises_naming_reference(reference, match):
    with pytest.raises(ValueError, match=match):
        _sim(plant=planar(2), reference=reference, x0=(jnp.zeros(2), jnp.zeros(2)))


# ------------------------------------------------------------------ gains
@pytest.mark.parametrize("gains, match", [
    (PDGains(jnp.nan, 2.0), r"gains\.kp must be finite"),
    (PDGains(20.0, jnp.array([1.0, jnp.inf])), r"gains\.kd"),
    (PDGains(jnp.ones(3), 2.0), r"gains\.kp must be a scalar, \(1,\)"),
    (PIDGains(20.0, 1.0, 2.0), "PDGains"),
    ((20.0, 2.0), "PDGains"),
])
def test_bad_gains_raise_naming_the_leaf(gains, match):
    with pytest.raises(ValueError, match=match):
        _sim(gains=gains)


def test_concrete_bad_gain_raises_under_jit():
    """A Python-float gain inside a jitted loss is still concrete: NaN is caught."""
    f = jax.jit(lambda kp: _sim(gains=PDGains(kp, jnp.nan)).q)
    with pytest.raises(ValueError, match=r"gains\.kd must be finite"):
        f(20.0)


def test_bad_law_raises():
    with pytest.raises(ValueError, match="law"):
        _sim(law=object())


# ------------------------------------------------------------------ horizon
@pytest.mark.parametrize("kwargs, match", [
    (dict(steps=10, duration=0.01), "not both"),
    (dict(steps=None, duration=-1.0), "duration"),
    (dict(steps=None, duration=1e-5), "duration"),
    (dict(steps=True), "steps"),
    (dict(state_bound=0.0), "state_bound"),
    (dict(state_bound=jnp.nan), "state_bound"),
    (dict(state_bound=1.0, x0=(jnp.full(1, 2.0), jnp.zeros(1))), "state_bound"),
    (dict(environment=object()), "environment"),
])
def test_bad_options_raise_naming_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        _sim(**kwargs)


# ------------------------------------------------------------------ divergence
STIFF = dict(dt=1e-2, steps=20, integrator="euler")  # kp = 1e6 on M = 0.5: |1 - h^2 kp / M| >> 1


def test_stiff_gain_with_coarse_step_diverges_flagged_held_and_warned():
    with pytest.warns(RuntimeWarning, match="diverged.*sampled_closed_loop"):
        tr = simulate(single_joint(), PD(), PDGains(1e6, 10.0), trajectory.step(1.0), X1, **STIFF)
    assert tr.diverged.shape == () and bool(tr.diverged)
    for x in (tr.q, tr.qd, tr.tau):
        assert np.all(np.isfinite(x))
    assert np.abs(tr.q).max() <= 1e6 and np.abs(tr.qd).max() <= 1e6
    np.testing.assert_array_equal(tr.q[-5:], np.broadcast_to(tr.q[-1], (5, 1)))  # held
    with pytest.warns(RuntimeWarning, match="diverged"):
        simulate_jit(single_joint(), PD(), PDGains(1e6, 10.0), trajectory.step(1.0), X1, **STIFF)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ok = simulate_jit(single_joint(), PD(), PDGains(20.0, 2.0), trajectory.step(1.0), X1, **STIFF)
    assert not bool(ok.diverged)


def test_state_bound_option_sets_the_divergence_threshold():
    kw = dict(STIFF, steps=5)
    loose = simulate_jit(single_joint(), PD(), PDGains(20.0, 2.0), trajectory.step(1.0), X1, **kw)
    assert not bool(loose.diverged)
    with pytest.warns(RuntimeWarning):
        tight = simulate_jit(single_joint(), PD(), PDGains(20.0, 2.0), trajectory.step(1.0), X1,
                             state_bound=1e-3, **kw)
    assert bool(tight.diverged) and np.abs(tight.q).max() <= 1e-3


def test_unguarded_rollout_equals_the_guarded_one_until_it_diverges():
    """state_bound=None drops the guard: the same numbers and gradient for a stable loop,
    an unbounded state and the flag from the final state for a diverging one."""
    def loss(kp, bound):
        tr = simulate(single_joint(), PD(), PDGains(kp, 2.0), trajectory.step(1.0), X1,
                      state_bound=bound, **STIFF)
        return jnp.sum((tr.q_ref - tr.q) ** 2), tr

    guarded = jax.jit(jax.value_and_grad(lambda kp: loss(kp, 1e6), has_aux=True))
    free = jax.jit(jax.value_and_grad(lambda kp: loss(kp, None), has_aux=True))
    (v0, tr0), g0 = guarded(20.0)
    (v1, tr1), g1 = free(20.0)
    np.testing.assert_array_equal(tr1.q, tr0.q)
    assert float(v1) == float(v0) and float(g1) == float(g0) and not bool(tr1.diverged)
    (_, tr), _ = free(1e6)
    assert bool(tr.diverged) and np.abs(tr.q).max() > 1e6  # not held: the guard is off
    trs = jax.vmap(lambda kp: loss(kp, None)[1])(jnp.array([20.0, 1e6]))
    np.testing.assert_array_equal(trs.diverged, [False, True])


def test_batch_with_one_diverging_sample_has_finite_gradient_and_report():
    kps = jnp.array([20.0, 1e6, 40.0])

    def loss(kp):
        tr = simulate(single_joint(), PD(), PDGains(kp, 10.0), trajectory.step(1.0), X1, **STIFF)
        return jnp.sum((tr.q_ref - tr.q) ** 2), tr

    (vals, trs), grads = jax.jit(jax.vmap(jax.value_and_grad(loss, has_aux=True)))(kps)
    np.testing.assert_array_equal(trs.diverged, [False, True, False])
    count, idx = divergence_report(trs)
    assert count == 1 and idx.tolist() == [1]
    assert np.all(np.isfinite(vals)) and np.all(np.isfinite(grads))
    assert np.all(np.isfinite(trs.q))
    g_mean = jax.jit(jax.grad(lambda k: jnp.mean(jax.vmap(lambda x: loss(x)[0])(k))))(kps)
    assert np.all(np.isfinite(g_mean))
    # the stable samples' gradients are those of the unbatched rollouts
    g0 = jax.jit(jax.grad(lambda k: loss(k)[0]))(kps[0])
    np.testing.assert_allclose(grads[0], g0, rtol=1e-12)


def test_recorded_samples_are_the_start_states_of_their_periods():
    """Trajectory sample k is the state at the start of period k (the loop records each
    period's end state and shifts it back): q[0], qd[0] are x0 and sample k + 1 is one
    semi-implicit Euler step of sample k under the torque recorded at k."""
    from robjax import dynamics

    plant = planar(2)
    x0 = (jnp.array([0.3, -0.2]), jnp.array([0.1, 0.0]))
    tr = simulate(plant, PD(), PDGains(jnp.full(2, 50.0), jnp.full(2, 5.0)),
                  trajectory.setpoint(jnp.array([0.5, 0.1])), x0, dt=1e-3, steps=6, integrator="euler")
    np.testing.assert_array_equal(tr.q[0], x0[0])
    np.testing.assert_array_equal(tr.qd[0], x0[1])
    qdd = jax.vmap(lambda q, qd, tau: dynamics.forward_dynamics(plant, q, qd, tau))(tr.q[:-1], tr.qd[:-1], tr.tau[:-1])
    qd_next = tr.qd[:-1] + 1e-3 * qdd
    np.testing.assert_allclose(tr.qd[1:], qd_next, rtol=0, atol=1e-14)
    np.testing.assert_allclose(tr.q[1:], tr.q[:-1] + 1e-3 * qd_next, rtol=0, atol=1e-14)


@pytest.mark.parametrize("which", ["computed_torque", "slotine_li"])
def test_law_recomputed_in_the_backward_pass_gives_the_stored_gradient(which, monkeypatch):
    """simulate wraps the law in jax.checkpoint (REMAT_LAW): the reverse pass recomputes a
    model-based law instead of storing its intermediates.  Values and gradients (gains and
    plant parameters) equal those of the stored law, for a stateless model-based law and a
    stateful adaptive one; a reference that is a plain function."""
    import robjax.simulate as sim_mod
    from robjax.control import ComputedTorque, SlotineLiGains, slotine_li

    dt = 1e-3
    if which == "computed_torque":
        step = trajectory.step(jnp.array([0.4, -0.3]))
        plant, ref, x0 = planar(2), lambda t: step(t), (jnp.zeros(2), jnp.zeros(2))  # a plain function
        law = lambda m: ComputedTorque(m)  # noqa: E731
        gains = PDGains(jnp.array([36.0, 49.0]), jnp.array([12.0, 14.0]))
    else:
        plant, ref, x0 = single_joint(), trajectory.step(0.5), X1
        law = lambda m: slotine_li(m, dt)  # noqa: E731
        gains = SlotineLiGains(lam=jnp.asarray(5.0), kd=jnp.asarray(5.0), gamma=jnp.asarray([0.5] * 3))

    def loss(g, scale):
        model = jax.tree.map(lambda x: x * scale, plant)  # the law's model parameters
        tr = simulate(plant, law(model), g, ref, x0, dt=dt, steps=30)
        return jnp.sum((tr.q_ref - tr.q) ** 2) + 1e-6 * jnp.sum(tr.tau ** 2)

    out = {}
    for flag in (True, False):
        monkeypatch.setattr(sim_mod, "REMAT_LAW", flag)
        out[flag] = jax.jit(jax.value_and_grad(lambda g, s: loss(g, s), argnums=(0, 1)))(gains, 1.1)
    (v1, g1), (v0, g0) = out[True], out[False]
    assert float(v1) == pytest.approx(float(v0), rel=1e-13)
    for a, b in zip(jax.tree.leaves(g1), jax.tree.leaves(g0)):
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-14)
    assert any(float(jnp.max(jnp.abs(x))) > 0 for x in jax.tree.leaves(g1[0]))


def test_recomputed_law_is_pinned_off_the_cpu_from_law_gpu_pin_min_dof(monkeypatch):
    """The law is recomputed in the backward pass (REMAT_LAW) and, off the CPU, traced with its
    joint trig and model behind optimisation barriers from LAW_GPU_PIN_MIN_DOF = 3 joints,
    while a 3-joint plant stays unpinned (GPU_PIN_MIN_DOF = 4; on an H100 the unpinned
    recomputed law ran the default job's reverse pass 3x slower at 64 samples).  Checked on
    CPU by selecting the GPU branch: barriers in the computed-torque rollout's jaxpr only with
    the law pins on, and the values and gradients equal the CPU branch's."""
    import robjax.simulate as sim_mod
    from robjax.control import ComputedTorque
    from robjax.plants import _unrolled

    assert sim_mod.REMAT_LAW is True
    assert sim_mod.LAW_GPU_PIN_MIN_DOF == 3 < _unrolled.GPU_PIN_MIN_DOF
    arm = planar(3, lengths=[0.5, 0.4, 0.3], masses=[2.0, 1.5, 1.0])
    ref = trajectory.step(jnp.array([0.4, -0.3, 0.2]))
    x0 = (jnp.zeros(3), jnp.zeros(3))

    def loss(kp):
        tr = simulate(arm, ComputedTorque(arm), PDGains(kp, 2 * jnp.sqrt(kp)), ref, x0, dt=1e-3, steps=8)
        return jnp.sum((tr.q_ref - tr.q) ** 2)

    def value_and_grad():  # a new function each time: traced afresh under the branch selected
        return jax.jit(jax.value_and_grad(lambda kp: loss(kp)))

    kp = jnp.array([36.0, 49.0, 64.0])
    want, want_grad = value_and_grad()(kp)
    barriers = {}
    with monkeypatch.context() as mp:
        mp.setattr(jax, "default_backend", lambda: "gpu")
        for law_pins in (None, 3):
            mp.setattr(sim_mod, "LAW_GPU_PIN_MIN_DOF", law_pins)
            barriers[law_pins] = str(jax.make_jaxpr(jax.grad(loss))(kp)).count("optimization_barrier")
        got, got_grad = value_and_grad()(kp)
        assert _unrolled.pin_min_dof(3) == _unrolled.GPU_PIN_MIN_DOF
        with _unrolled.gpu_pins_from(3):
            assert _unrolled.pin_min_dof(3) == 3 and _unrolled.pin_min_dof(5) == 5
        assert _unrolled.pin_min_dof(3) == _unrolled.GPU_PIN_MIN_DOF  # restored on exit
    if jax.default_backend() == "cpu":
        with _unrolled.gpu_pins_from(9):  # the CPU's pins are the CPU's
            assert _unrolled.pin_min_dof(3) == 3
    assert barriers[None] == 0 and barriers[3] > 0, barriers
    np.testing.assert_allclose(got, want, rtol=1e-12)
    np.testing.assert_allclose(got_grad, want_grad, rtol=1e-10, atol=1e-12)
    assert float(jnp.max(jnp.abs(want_grad))) > 0
