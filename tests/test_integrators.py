"""robjax.integrators: the one integrator module (semi-implicit Euler, RK4) used by every
rollout; its update equations on a linear oscillator, and that the callers use it."""
import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import integrators

W2 = 4.0  # q'' = -w^2 q


def _accel(q, qd):
    return -W2 * q


def test_semi_implicit_euler_update():
    q, qd, h = jnp.array([1.0]), jnp.array([0.5]), 0.1
    q1, qd1 = integrators.step(_accel, q, qd, h, "euler")
    qd_want = 0.5 + h * (-W2 * 1.0)
    np.testing.assert_allclose(qd1, [qd_want], rtol=1e-15)
    np.testing.assert_allclose(q1, [1.0 + h * qd_want], rtol=1e-15)  # uses the new velocity


def test_rk4_matches_the_taylor_series_of_the_exact_flow():
    """For x' = A x one RK4 step is sum_{k<=4} (hA)^k / k!, exactly."""
    A = jnp.array([[0.0, 1.0], [-W2, -0.3]])
    h = 0.05
    x = jnp.array([1.0, 0.5])
    hA = h * A
    P = jnp.eye(2) + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
    got = integrators.rk4(lambda t, x: A @ x, 0.0, x, h)
    np.testing.assert_allclose(got, P @ x, rtol=1e-14)
    q1, qd1 = integrators.step(lambda q, qd: A[1, 0] * q + A[1, 1] * qd, x[:1], x[1:], h, "rk4")
    np.testing.assert_allclose(jnp.concatenate([q1, qd1]), P @ x, rtol=1e-14)


@pytest.mark.parametrize("integrator, order", [("euler", 1.0), ("rk4", 4.0)])
def test_order_on_a_time_varying_ode(integrator, order):
    """x' = cos(t) x (pytree state), x(t) = exp(sin t); global error at t = 1 ~ h^order."""
    def f(t, x):
        return {"x": jnp.cos(t) * x["x"]}

    def solve(n):
        h = 1.0 / n
        x = {"x": jnp.asarray(1.0)}
        for k in range(n):
            x = integrators.ode_step(f, k * h, x, h, integrator)
        return float(x["x"])

    ns = (8, 16, 32) if integrator == "rk4" else (32, 64, 128)
    errs = [abs(solve(n) - np.exp(np.sin(1.0))) for n in ns]
    slope = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    assert slope == pytest.approx(order, abs=0.2), errs


def test_bad_integrator_name_raises():
    for bad in ("midpoint", None, "RK4"):
        with pytest.raises(ValueError, match="integrator"):
            integrators.step(_accel, jnp.zeros(1), jnp.zeros(1), 0.1, bad)
    assert integrators.check_integrator("rk4") == "rk4"


def test_jit_and_grad_through_a_step():
    g = jax.jit(jax.grad(lambda w2: integrators.step(lambda q, qd: -w2 * q, 1.0, 0.0, 0.1, "rk4")[0]))
    eps = 1e-6
    f = lambda w2: integrators.step(lambda q, qd: -w2 * q, 1.0, 0.0, 0.1, "rk4")[0]  # noqa: E731
    assert float(g(4.0)) == pytest.approx(float((f(4.0 + eps) - f(4.0 - eps)) / (2 * eps)), rel=1e-7)


def test_no_other_rk4_in_the_library():
    """Every rollout steps through robjax.integrators: no hand-written RK4 stage elsewhere."""
    root = pathlib.Path(integrators.__file__).parent
    stage = re.compile(r"\bk4\s*=")
    offenders = [str(p.relative_to(root)) for p in root.rglob("*.py")
                 if p.name != "integrators.py" and stage.search(p.read_text())]
    assert offenders == []
