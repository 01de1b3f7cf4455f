"""robjax._max.max_at_argmax: jnp.max's value, a derivative without an equality test.

The defect it mends (robjax._max's docstring) needs XLA to compute the operand twice with
different rounding, which the suite's XLA:CPU codegen does (tests/conftest.py sets
--xla_backend_optimization_level=0): the vmapped rollout's peak error under jax.vjp below
was NaN with jnp.max there, and every tuner sample counted as diverged."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import metrics
from robjax._max import max_at_argmax
from robjax.control import PD, PDGains
from robjax.plants import single_joint
from robjax.simulate import simulate
from robjax.trajectory import quintic


@pytest.mark.parametrize("axis", [None, 0, 1])
def test_value_is_jnp_max_and_nan_propagates(axis):
    x = jnp.asarray(np.random.default_rng(0).standard_normal((5, 3)))
    np.testing.assert_array_equal(max_at_argmax(x, axis), jnp.max(x, axis=axis))
    bad = x.at[2, 1].set(jnp.nan)
    assert np.array_equal(np.isnan(max_at_argmax(bad, axis)), np.isnan(jnp.max(bad, axis=axis)))


def test_gradient_is_one_hot_at_the_first_maximiser():
    x = jnp.array([1.0, 3.0, -2.0, 3.0])  # a tie: jnp.max splits the cotangent 0.5 / 0.5
    np.testing.assert_array_equal(jax.grad(max_at_argmax)(x), [0.0, 1.0, 0.0, 0.0])
    X = jnp.array([[1.0, 4.0], [2.0, 0.0], [2.0, 5.0]])
    g = jax.jit(jax.grad(lambda X: jnp.sum(jnp.array([1.0, 10.0]) * max_at_argmax(X, 0))))(X)
    np.testing.assert_array_equal(g, [[0.0, 0.0], [1.0, 0.0], [0.0, 10.0]])
    v = jax.vmap(jax.grad(max_at_argmax))(X)
    np.testing.assert_array_equal(v, [[0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    t = jax.jvp(max_at_argmax, (x,), (jnp.array([5.0, 7.0, 9.0, 11.0]),))[1]
    assert float(t) == 7.0


def test_peak_error_of_vmapped_rollout_differentiates_to_finite_values():
    """metrics.peak_error over a batch of plants, reverse mode through the rollouts (a zero
    cotangent on one sample too): finite and equal to each sample's own gradient."""
    plant = single_joint(M=0.5, b=0.1, g=0.0)
    ref = quintic(jnp.zeros(1), jnp.ones(1), 0.4)

    def peak(kp, M):
        tr = simulate(dataclasses.replace(plant, M=M), PD(), PDGains(kp, jnp.array([2.0])), ref,
                      (jnp.zeros(1), jnp.zeros(1)), dt=0.01, steps=60, integrator="euler")
        return metrics.peak_error(tr.t, tr.q_ref - tr.q)

    Ms = jnp.array([0.46, 0.51, 0.48, 0.52])
    kps = jnp.full((4, 1), 10.0)

    def batched(kps, cot):
        _, vjp = jax.vjp(lambda k: jax.vmap(peak)(k, Ms), kps)
        return vjp(cot)[0]

    g = jax.jit(batched)(kps, jnp.array([1.0, 0.0, 1.0, 1.0]))
    assert np.all(np.isfinite(g)) and float(g[1, 0]) == 0.0
    each = jax.jit(jax.vmap(jax.grad(peak)))(kps, Ms)
    np.testing.assert_allclose(np.asarray(g)[[0, 2, 3]], np.asarray(each)[[0, 2, 3]], rtol=1e-12)
    assert np.all(np.abs(np.asarray(each)) > 1e-4)
