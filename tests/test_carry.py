"""robjax._carry.like: the initial scan carry marked batched / tangent-carrying like its
anchors, with values, gradients and rollouts unchanged."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import _carry, plants
from robjax.control import PD, PDGains
from robjax.simulate import simulate
from robjax.trajectory import quintic

jax.config.update("jax_enable_x64", True)


def test_values_unchanged_and_concrete_anchors_ignored():
    x = (jnp.arange(3.0), {"s": jnp.asarray(True)})
    assert _carry.like(x, (1.0, np.ones(2))) is x  # nothing traced: returned as it is
    out = jax.jit(lambda g: _carry.like(x, g))(jnp.asarray([jnp.nan, 2.0]))  # a NaN anchor too
    np.testing.assert_array_equal(out[0], x[0])
    assert bool(out[1]["s"]) is True


def test_batched_where_an_anchor_is():
    x0 = jnp.arange(3.0)
    gs = jnp.arange(4.0)
    # unmarked, x0 does not depend on the mapped g: it can leave vmap unbatched
    jax.vmap(lambda g: x0, out_axes=None)(gs)
    with pytest.raises(ValueError):  # marked, it is batched like g
        jax.vmap(lambda g: _carry.like(x0, g), out_axes=None)(gs)
    key = jax.random.split(jax.random.key(0), 4)  # PRNG keys anchor batching too
    with pytest.raises(ValueError):
        jax.vmap(lambda k: _carry.like(x0, k), out_axes=None)(key)
    np.testing.assert_array_equal(jax.vmap(lambda g: _carry.like(x0, g))(gs), jnp.broadcast_to(x0, (4, 3)))


def test_tangent_is_no_symbolic_zero_but_exactly_zero():
    x0 = jnp.arange(3.0)
    _, lin = jax.linearize(lambda g: _carry.like(x0, g), 1.5)
    jaxpr = jax.make_jaxpr(lin)(1.0).jaxpr
    used = {str(v) for e in jaxpr.eqns for v in e.invars}
    assert str(jaxpr.invars[0]) in used  # the linear map reads the anchor's tangent ...
    np.testing.assert_array_equal(lin(1.0), jnp.zeros(3))  # ... and is exactly zero
    # the anchor's cotangent is exactly zero, also against a non-finite cotangent
    _, vjp = jax.vjp(lambda g: _carry.like(x0, g), 1.5)
    assert float(vjp(jnp.full(3, jnp.inf))[0]) == 0.0
    # x's own tangent passes through
    _, lin2 = jax.linearize(lambda x, g: _carry.like(x, g), x0, 1.5)
    np.testing.assert_array_equal(lin2(jnp.ones(3), 0.0), jnp.ones(3))


def test_rollout_and_gradient_equal_the_unmarked_loop(monkeypatch):
    """simulate (RK4, vmapped over damping gains, differentiated in the stiffness) gives the
    same numbers with the carries marked as with like() switched off."""
    plant = plants.planar(2)
    ref = quintic(jnp.zeros(2), jnp.asarray([0.5, -0.3]), 0.3)
    kds = jnp.asarray([12.0, 20.0, 30.0])

    def loss(kp):
        def one(kd):
            tr = simulate(plant, PD(), PDGains(kp * jnp.ones(2), kd * jnp.ones(2)), ref,
                          (jnp.zeros(2), jnp.zeros(2)), dt=0.01, steps=30)
            return jnp.sum((tr.q - tr.q_ref) ** 2)
        return jnp.sum(jax.vmap(one)(kds))

    marked = jax.jit(jax.value_and_grad(loss))(100.0)
    monkeypatch.setattr(_carry, "like", lambda carry, anchors: carry)
    plain = jax.jit(jax.value_and_grad(loss))(100.0)
    assert float(marked[1]) != 0.0
    np.testing.assert_allclose(marked[0], plain[0], rtol=1e-13)
    np.testing.assert_allclose(marked[1], plain[1], rtol=1e-12)
