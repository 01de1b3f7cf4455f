"""tuning.lbfgs: the evaluation-per-trial L-BFGS reaches the Rosenbrock minimum, keeps Armijo's
sufficient decrease on every accepted trial, halves the step on a refused one (also one the
caller marks with inf), flags a trial within rounding of the base as stalled, takes a unit
first step, caps the quasi-Newton step and keeps a trust radius."""
import jax
import jax.numpy as jnp
import numpy as np

from tuning import lbfgs


def rosenbrock(x):
    a, b = x
    return (1.0 - a) ** 2 + 100.0 * (b - a * a) ** 2


def _run(f, x0, n):
    step = jax.jit(lbfgs.step)
    vg = jax.jit(jax.value_and_grad(f))
    x, st = x0, lbfgs.init(x0)
    rows = []
    for _ in range(n):
        v, g = vg(x)
        base = float(st.loss)
        slope = float(jnp.vdot(st.grad, st.direction))
        t = float(st.t)
        x, st = step(st, x, v, g)
        rows.append((float(v), base, slope, t, bool(st.accepted), bool(st.stalled)))
    return x, st, rows


def test_reaches_rosenbrock_minimum_with_armijo_steps():
    x, st, rows = _run(rosenbrock, jnp.array([-1.2, 1.0]), 80)
    np.testing.assert_allclose(st.x, [1.0, 1.0], atol=1e-8)
    accepted = [r for r in rows[1:] if r[4]]
    assert len(accepted) > 10
    for v, base, slope, t, _, _ in accepted:  # L(x_t) <= L_b + c1 t g_b' d
        assert v <= base + lbfgs.ARMIJO_C1 * t * slope + 1e-15
    # far fewer evaluations than gradient descent needs (thousands)
    first = next(i for i, r in enumerate(rows) if r[0] < 1e-10)
    assert first < 100


def test_refused_trial_halves_the_step_and_keeps_the_base():
    f = lambda x: jnp.sum((x - 3.0) ** 2)  # noqa: E731
    x0 = jnp.zeros(3)
    st = lbfgs.init(x0)
    v, g = jax.value_and_grad(f)(x0)
    trial, st = lbfgs.step(st, x0, v, g)  # the first evaluation is the base
    assert bool(st.accepted) and float(st.t) == 1.0
    trial2, st2 = lbfgs.step(st, trial, jnp.inf, g)  # the caller refused the trial
    assert not bool(st2.accepted) and float(st2.t) == 0.5
    np.testing.assert_array_equal(st2.x, x0)
    np.testing.assert_allclose(trial2, x0 + 0.5 * st.direction)
    for _ in range(lbfgs.MAX_BACKTRACKS - 1):  # the 20th refusal: memory cleared, t back to 1
        trial2, st2 = lbfgs.step(st2, trial2, jnp.inf, g)
    assert float(st2.t) == 1.0 and int(st2.backtracks) == 0


def test_refused_trial_within_rounding_is_stalled():
    """A trial a rounding step from the base whose loss came out a rounding error higher:
    refused and flagged stalled (the tuner counts it towards patience); a real step is not."""
    x = jnp.array([1.0, 2.0])
    st = lbfgs.init(x)._replace(x=x, loss=jnp.asarray(1.0), grad=jnp.array([1e-9, 0.0]),
                                direction=jnp.array([-1e-17, 0.0]), started=jnp.asarray(True))
    _, tiny = lbfgs.step(st, x + st.direction, jnp.asarray(1.0 + 2e-16), st.grad)
    assert not bool(tiny.accepted) and bool(tiny.stalled)
    st = st._replace(direction=jnp.array([-1e-3, 0.0]))
    _, real = lbfgs.step(st, x + st.direction, jnp.asarray(1.5), st.grad)
    assert not bool(real.accepted) and not bool(real.stalled)


def test_first_step_moves_the_largest_coordinate_by_one_whatever_the_loss_scale():
    """An empty memory steps along -g / ||g||_inf: the same first trial for L and 1e-6 L."""
    x0 = jnp.array([0.5, -1.0, 2.0])
    f = lambda x: jnp.sum(jnp.array([1.0, 4.0, 0.5]) * (x - 3.0) ** 2)  # noqa: E731
    trials = []
    for scale in (1.0, 1e-6):
        v, g = jax.value_and_grad(lambda x: scale * f(x))(x0)
        trial, st = lbfgs.step(lbfgs.init(x0), x0, v, g)
        trials.append(trial)
        np.testing.assert_allclose(float(jnp.max(jnp.abs(trial - x0))), 1.0, rtol=1e-12)
        np.testing.assert_allclose(trial - x0, -g / jnp.max(jnp.abs(g)), rtol=1e-12)
    np.testing.assert_allclose(trials[0], trials[1], rtol=1e-12)
    # a zero gradient: no step (not a NaN)
    trial, _ = lbfgs.step(lbfgs.init(x0), x0, jnp.asarray(0.0), jnp.zeros(3))
    np.testing.assert_array_equal(trial, x0)


def test_quasi_newton_steps_are_capped_at_max_step():
    """A nearly flat quadratic asks for a step of 1e4 from its curvature: the trial moves
    MAX_STEP in the largest coordinate, along the same direction."""
    f = lambda x: 1e-4 * jnp.sum((x - 1e4) ** 2)  # noqa: E731
    vg = jax.value_and_grad(f)
    x, st = jnp.zeros(2), lbfgs.init(jnp.zeros(2))
    for _ in range(2):  # the unit first step, then the memory's s, y give H = 1 / (2e-4)
        v, g = vg(x)
        x, st = lbfgs.step(st, x, v, g)
    step = x - st.x
    np.testing.assert_allclose(float(jnp.max(jnp.abs(step))), lbfgs.MAX_STEP, rtol=1e-12)
    np.testing.assert_allclose(step / jnp.linalg.norm(step), -g / jnp.linalg.norm(g), rtol=1e-9)


def test_trust_radius_follows_the_last_accepted_step():
    """A trial accepted after backtracking caps the next direction at the step that worked;
    a full step doubles the cap (up to MAX_STEP)."""
    f = lambda x: jnp.sum((x - 3.0) ** 2)  # noqa: E731
    vg = jax.value_and_grad(f)
    x0 = jnp.zeros(2)
    v, g = vg(x0)
    trial, st = lbfgs.step(lbfgs.init(x0), x0, v, g)  # base; unit first step
    trial, st = lbfgs.step(st, trial, jnp.inf, g)     # refused: t = 1/2
    trial, st = lbfgs.step(st, trial, jnp.inf, g)     # refused: t = 1/4
    v, g = vg(trial)
    trial, st = lbfgs.step(st, trial, v, g)           # accepted after backtracking
    assert bool(st.accepted)
    np.testing.assert_allclose(float(st.radius), 0.25, rtol=1e-12)
    assert float(jnp.max(jnp.abs(st.direction))) <= 0.25 * (1 + 1e-12)
    v, g = vg(trial)
    trial, st = lbfgs.step(st, trial, v, g)           # a full step accepted: the cap doubles
    assert bool(st.accepted)
    np.testing.assert_allclose(float(st.radius), 0.5, rtol=1e-12)
