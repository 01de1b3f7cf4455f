"""robjax.uncertainty: batched plant samples from a spec (issue 3)."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import dynamics as dyn
from robjax import uncertainty as U
from robjax.plants import planar, single_joint

KEY = jax.random.key(3)


def _plant():
    return planar(2, viscous=[0.1, 0.2], coulomb=[[0.1, -0.1], [0.2, -0.3]])


SPEC = U.Spec(perturbations=(
    U.scale("mass", 0.7, 1.3, also=("inertia",)),
    U.set_uniform("payload_mass", 0.0, 2.0),
    U.scale("viscous", 0.5, 2.0, distribution="log_uniform"),
    U.scale("coulomb", 0.5, 2.0),
))


def test_deterministic_for_a_key_and_shapes():
    p = _plant()
    a, b = U.sample(p, SPEC, KEY, 8), U.sample(p, SPEC, KEY, 8)
    c = U.sample(p, SPEC, jax.random.key(4), 8)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a.mass, c.mass)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(p)):
        assert x.shape == (8,) + y.shape
    assert a.joint_types == p.joint_types
    # unperturbed leaves are the nominal ones, broadcast
    np.testing.assert_array_equal(a.a, np.broadcast_to(p.a, (8, 2)))
    # also=("inertia",): the inertia scales with the same per-link factor as the mass
    np.testing.assert_allclose(a.inertia, p.inertia[None] * (a.mass / p.mass)[:, :, None, None],
                               rtol=1e-14)


def test_a_float32_plant_samples_float32_leaves():
    """Every sampled leaf keeps the plant's dtype (a float64 draw made a float32 plant's
    masses float64, and a float32 rollout's scan carry then changed type)."""
    p = jax.tree.map(lambda x: x.astype(jnp.float32), _plant())
    for name in U.valid_fields(p):
        assert getattr(U.sample(p, SPEC, KEY, 4), name).dtype == jnp.float32, name


def test_bounds_and_means():
    p = _plant()
    n = 20000
    b = U.sample(p, SPEC, KEY, n)
    f = np.asarray(b.mass / p.mass)
    assert f.min() >= 0.7 and f.max() <= 1.3
    np.testing.assert_allclose(f.mean(0), 1.0, atol=4 * 0.6 / np.sqrt(12 * n))
    np.testing.assert_allclose(f.std(0), 0.6 / np.sqrt(12), rtol=0.03)
    pm = np.asarray(b.payload_mass)
    assert pm.min() >= 0 and pm.max() <= 2
    np.testing.assert_allclose(pm.mean(), 1.0, atol=4 * 2 / np.sqrt(12 * n))
    lv = np.log(np.asarray(b.viscous / p.viscous))  # log-uniform: log factor ~ U(log .5, log 2)
    assert lv.min() >= np.log(0.5) - 1e-12 and lv.max() <= np.log(2) + 1e-12
    np.testing.assert_allclose(lv.mean(0), 0.0, atol=4 * np.log(4) / np.sqrt(12 * n))
    c = np.asarray(b.coulomb)
    assert np.all(c[..., 0] >= 0) and np.all(c[..., 1] <= 0)
    # independent per element: the two links' factors are uncorrelated
    assert abs(np.corrcoef(f[:, 0], f[:, 1])[0, 1]) < 0.05


def test_normal_additive_and_shared_keep_validity():
    p = single_joint()
    spec = U.Spec((U.scale("M", 1.0, 0.2, "normal"), U.add("b", 0.0, 0.02, "normal"),
                   U.add("m", 0.5, 0.1, "normal", shared=True)))
    b = U.sample(p, spec, KEY, 5000)
    # normal draws are conditioned on x >= mean - 4 std: factors >= 0.2, friction >= 0.02
    assert float(b.M.min()) >= 0.2 * 0.5 - 1e-15
    assert float(b.b.min()) >= 0.1 - 0.08 - 1e-15
    np.testing.assert_allclose(float(jnp.mean(b.M)), 0.5, atol=0.01)
    np.testing.assert_allclose(float(jnp.mean(b.m)), 1.5, atol=0.01)
    np.testing.assert_allclose(float(jnp.std(b.m)), 0.1, rtol=0.05)
    pl = U.sample(_plant(), U.Spec((U.scale("mass", 0.5, 1.5, shared=True),)), KEY, 100)
    np.testing.assert_allclose(pl.mass[:, 0], pl.mass[:, 1])  # one factor for all links


def test_specs_that_leave_the_physical_domain_are_refused():
    # a normal scale whose mean - 4 std <= 0 would give masses 0 (singular M, NaN rollouts)
    with pytest.raises(ValueError, match=r"mass: scale\('mass'.*'normal'.*factor <= 0.*log_uniform"):
        U.scale("mass", 1.0, 0.3, "normal")
    with pytest.raises(ValueError, match=r"M: .*'normal'"):
        U.scale("M", 1.0, 2.0, "normal")
    with pytest.raises(ValueError, match=r"payload_mass: set\('payload_mass'.*'uniform'.*negative"):
        U.set_uniform("payload_mass", -1.0, 2.0)
    with pytest.raises(ValueError, match="mass.*factor <= 0"):
        U.scale("mass", 0.0, 2.0)  # a zero mass that is not nominally zero
    with pytest.raises(ValueError, match="negative factor"):
        U.scale("viscous", -0.5, 2.0)
    with pytest.raises(ValueError, match="M must be positive|M.*<= 0"):
        U.set_value("M", 0.0, 1.0)
    with pytest.raises(ValueError, match=r"b: add\('b'.*'normal'.*negative"):
        U.sample(single_joint(), U.Spec((U.add("b", 0.0, 1.0, "normal"),)), KEY, 2)
    with pytest.raises(ValueError, match="viscous.*negative"):
        U.sample(_plant(), U.Spec((U.add("viscous", -0.5, 0.0),)), KEY, 2)
    with pytest.raises(ValueError, match=r"coulomb.*Tc\+ >= 0 >= Tc-"):
        U.sample(_plant(), U.Spec((U.set_uniform("coulomb", 0.1, 0.2),)), KEY, 2)
    # per-column Coulomb ranges are fine
    c = U.sample(_plant(), U.Spec((U.set_uniform("coulomb", [0.0, -0.2], [0.2, 0.0]),)), KEY, 50).coulomb
    assert np.all(np.asarray(c)[..., 0] >= 0) and np.all(np.asarray(c)[..., 1] <= 0)


def test_truncated_normal_is_an_explicit_opt_in_and_masses_never_vanish():
    p = _plant()
    spec = U.Spec((U.scale("mass", 1.0, 0.5, "normal", truncate_below=0.2),))
    b = U.sample(p, spec, KEY, 20000)
    f = np.asarray(b.mass / p.mass)
    assert f.min() >= 0.2 and np.all(np.asarray(b.mass) > 0)
    with pytest.raises(ValueError, match="factor <= 0"):
        U.scale("mass", 1.0, 0.5, "normal", truncate_below=0.0)
    with pytest.raises(ValueError, match="truncate_below applies to distribution='normal'"):
        U.scale("mass", 0.5, 1.5, truncate_below=0.2)
    # a masslesss link stays massless, a massive one never reaches 0
    nominal = dataclasses.replace(p, mass=jnp.array([0.0, 1.0]))
    bm = U.sample(nominal, U.Spec((U.scale("mass", 1.0, 0.2, "normal"),)), KEY, 20000).mass
    assert np.all(np.asarray(bm[:, 0]) == 0) and float(bm[:, 1].min()) >= 0.2 - 1e-15
    assert not hasattr(U, "_OPS")


def test_noise_levels_alongside():
    spec = U.Spec((U.scale("M", 0.9, 1.1),),
                  U.NoiseRange(q_std=(1e-3, 2e-3), qd_std=0.01, bandwidth_hz=5.0))
    plants, noises = U.sample_with_noise(single_joint(), spec, KEY, 1000)
    assert plants.M.shape == (1000,) and noises.q_std.shape == (1000,)
    assert float(noises.q_std.min()) >= 1e-3 and float(noises.q_std.max()) <= 2e-3
    np.testing.assert_array_equal(noises.qd_std, 0.01)
    np.testing.assert_array_equal(noises.bandwidth_hz, 5.0)
    np.testing.assert_array_equal(U.sample_noise(spec, KEY, 1000).q_std, noises.q_std)


def test_jit_vmap_inverse_dynamics_and_grad_wrt_nominal():
    p = _plant()
    q, qd, qdd = jnp.array([0.3, -0.2]), jnp.array([0.5, 0.1]), jnp.array([1.0, -1.0])

    def mc_loss(nominal, key):
        batch = U.sample(nominal, SPEC, key, 16)
        tau = jax.vmap(lambda pl: dyn.inverse_dynamics(pl, q, qd, qdd))(batch)
        return jnp.mean(jnp.sum(tau**2, axis=1)), batch

    f = jax.jit(mc_loss)
    loss, batch = f(p, KEY)
    eager = U.sample(p, SPEC, KEY, 16)
    np.testing.assert_allclose(batch.mass, eager.mass, rtol=1e-14)
    per = [dyn.inverse_dynamics(jax.tree.map(lambda x: x[i], eager), q, qd, qdd) for i in range(3)]
    tau = jax.vmap(lambda pl: dyn.inverse_dynamics(pl, q, qd, qdd))(eager)
    np.testing.assert_allclose(tau[:3], np.stack(per), rtol=1e-12)
    # grad of the Monte Carlo loss w.r.t. the nominal link masses vs central differences
    g = jax.jit(jax.grad(lambda m: mc_loss(dataclasses.replace(p, mass=m), KEY)[0]))
    m0 = p.mass
    gm = g(m0)
    eps = 1e-6
    for i in range(2):
        e = jnp.zeros(2).at[i].set(eps)
        lp = f(dataclasses.replace(p, mass=m0 + e), KEY)[0]
        lm = f(dataclasses.replace(p, mass=m0 - e), KEY)[0]
        np.testing.assert_allclose(gm[i], (lp - lm) / (2 * eps), rtol=1e-6)
    assert np.all(np.isfinite(gm)) and np.any(np.abs(gm) > 0)


def test_validation():
    p = _plant()
    with pytest.raises(ValueError, match=r"'masses'.*valid fields: .*mass"):
        U.sample(p, U.Spec((U.scale("masses", 0.5, 1.5),)), KEY, 2)
    with pytest.raises(ValueError, match="low must be <= high"):
        U.scale("mass", 1.3, 0.7)
    with pytest.raises(ValueError, match="log_uniform needs 0 < low"):
        U.scale("viscous", 0.0, 2.0, "log_uniform")
    with pytest.raises(ValueError, match="std must be non-negative"):
        U.add("b", 0.0, -1.0, "normal")
    with pytest.raises(ValueError, match="distribution must be one of"):
        U.scale("mass", 0.5, 1.5, "cauchy")
    with pytest.raises(ValueError, match="inertia"):
        U.add("inertia", 0.0, 1.0)
    with pytest.raises(ValueError, match="n must be a positive integer"):
        U.sample(p, SPEC, KEY, 0)
    with pytest.raises(ValueError, match="noise.q_std"):
        U.sample_noise(U.Spec(noise=U.NoiseRange(q_std=(-1.0, 1.0))), KEY, 2)
