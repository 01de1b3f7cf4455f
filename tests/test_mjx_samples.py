"""robjax.mjx.samples: the MJX models of analytic Monte Carlo samples are the same robots
(M(q) and the bias torque of every sample equal the analytic sample's), Shepperd's
quaternion equals MuJoCo's, and robjax-tune's MJX backend draws the analytic backend's
robots from the same seed."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from robjax import dynamics as dyn
from robjax import mjx as rmjx
from robjax import uncertainty as unc
from robjax.lie import so3_exp
from robjax.mjx.mjcf import _shipped_plants
from robjax.mjx.samples import check_fields, principal, quat_from_matrix, sample_fields, sample_plants


def _spec(name):
    if name == "single_joint":
        return unc.Spec((unc.scale("M", 0.8, 1.2), unc.scale("m", 0.7, 1.0), unc.scale("b", 0.5, 2.0),
                         unc.scale("r", 0.9, 1.0), unc.add("g", -0.5, 0.5)))
    return unc.Spec((unc.scale("mass", 0.7, 1.3, also=("inertia",)), unc.set_uniform("payload_mass", 0.0, 1.0),
                     unc.add("com", -0.02, 0.02), unc.add("payload_com", -0.05, 0.05),
                     unc.scale("viscous", 0.5, 2.0), unc.scale("motor_inertia", 0.8, 1.2),
                     unc.add("gravity_vector", -0.3, 0.3)))


def _mjx_and_analytic(mplant, nominal, spec, key, n, q, qd):
    """(M, bias) of the MJX batch and of the analytic batch drawn with the same key."""
    batch, axes = sample_plants(mplant, nominal, spec, key, n)
    an = unc.sample(nominal, spec, key, n)
    mj = jax.vmap(lambda p, q, qd: (dyn.mass_matrix(p, q), dyn.bias(p, q, qd)), in_axes=(axes, 0, 0))(batch, q, qd)
    ref = jax.vmap(lambda p, q, qd: (dyn.mass_matrix(p, q), dyn.bias(p, q, qd)))(an, q, qd)
    return mj, ref


@pytest.mark.parametrize("name", ["single_joint", "rx60", "puma560"])  # planar2: test_cli_mjx_backend...
def test_mjx_samples_are_the_analytic_samples(name):
    """Every shipped model (the Puma 560's massless link 1 and triangle-violating link 3
    included) under mass / inertia / payload / centre-of-mass / friction / armature / gravity
    perturbations: M(q) and C qd + g + f of each MJX sample equal the analytic sample's."""
    nominal, mplant = _shipped_plants()[name], rmjx.load_model(name)
    n = 3
    rng = np.random.default_rng(1)
    q, qd = (jnp.asarray(rng.normal(size=(n, nominal.dof))) for _ in range(2))
    f = jax.jit(lambda key, q, qd: _mjx_and_analytic(mplant, nominal, _spec(name), key, n, q, qd))
    (Mm, bm), (Ma, ba) = f(jax.random.key(7), q, qd)
    assert not np.allclose(Ma[0], Ma[1])  # the samples differ
    np.testing.assert_allclose(Mm, Ma, rtol=1e-10, atol=1e-12 * float(jnp.max(jnp.abs(Ma))))
    np.testing.assert_allclose(bm, ba, rtol=1e-10, atol=1e-12 * float(jnp.max(jnp.abs(ba))))


def test_quat_from_matrix_matches_mujoco_on_every_branch():
    """Random rotations and the four Shepperd branches (identity, half turns about x, y, z,
    near-half turns): the same unit quaternion as mju_mat2Quat (up to sign, w >= 0 here)."""
    rng = np.random.default_rng(0)
    axes = np.concatenate([rng.normal(size=(20, 3)), np.eye(3), np.eye(3) + 1e-3])
    angles = np.concatenate([rng.uniform(0, np.pi, 20), [np.pi] * 3, [np.pi - 1e-4] * 3])
    w = axes / np.linalg.norm(axes, axis=1, keepdims=True) * angles[:, None]
    R = np.stack([np.eye(3)] + [np.asarray(so3_exp(jnp.asarray(v))) for v in w])
    got = np.asarray(jax.jit(quat_from_matrix)(jnp.asarray(R)))
    for Ri, qi in zip(R, got):
        ref = np.zeros(4)
        mujoco.mju_mat2Quat(ref, np.ascontiguousarray(Ri).ravel())
        ref = ref * (1.0 if ref[0] >= 0 else -1.0)
        np.testing.assert_allclose(qi, ref, atol=1e-10) if abs(ref[0]) > 1e-6 else \
            np.testing.assert_allclose(np.abs(qi @ ref), 1.0, atol=1e-10)


def test_principal_axes_rebuild_the_inertia():
    """V diag(ev) V^T = I with V = R(iquat), for a full and a diagonal inertia."""
    A = np.array([[0.3, 0.02, -0.01], [0.02, 0.2, 0.03], [-0.01, 0.03, 0.25]])
    for I in (A, np.diag([0.1, 0.1, 0.2])):
        ev, quat = principal(jnp.asarray(I))
        V = np.zeros(9)
        mujoco.mju_quat2Mat(V, np.asarray(quat))
        V = V.reshape(3, 3)
        np.testing.assert_allclose(V @ np.diag(ev) @ V.T, I, atol=1e-14)


def test_unmapped_fields_and_noise_are_refused_by_name():
    nominal, mplant = _shipped_plants()["planar2"], rmjx.load_model("planar2")
    for field in ("a", "alpha", "coulomb", "base"):
        with pytest.raises(ValueError, match=field):
            check_fields(nominal, {field})
    with pytest.raises(ValueError, match="a of a serial chain"):
        sample_plants(mplant, nominal, unc.Spec((unc.scale("a", 0.9, 1.1),)), jax.random.key(0), 2)
    noisy = unc.Spec((unc.scale("mass", 0.9, 1.1),), noise=unc.NoiseRange(0.0, 1e-3))
    with pytest.raises(ValueError, match="noise"):
        sample_plants(mplant, nominal, noisy, jax.random.key(0), 2)
    with pytest.raises(ValueError, match="joints"):
        sample_fields(rmjx.load_model("rx60"), nominal, unc.sample(nominal, _spec("planar2"), jax.random.key(0), 2))
    sj, sj_mjx = _shipped_plants()["single_joint"], rmjx.load_model("single_joint")
    too_light = unc.Spec((unc.scale("M", 1e-3, 2e-3),))  # M below m r^2: no rigid link
    with pytest.raises(ValueError, match=r"M <= m r\^2"):
        sample_plants(sj_mjx, sj, too_light, jax.random.key(0), 2)


def test_cli_mjx_backend_draws_the_analytic_robots():
    """robjax-tune's problem on backend 'mjx' with the default job's uncertainty: its training
    and held-out MJX plants have the analytic problem's M(q), sample by sample."""
    from tuning import cli, config

    cfg = config.load_tune_config(None, {"plant": "planar2", "samples": 3, "heldout": 2})
    pa = cli.build_problem(cfg, "pd")
    pm = cli.build_problem(dict(cfg, backend="mjx"), "pd")
    q = jnp.asarray([0.3, -0.7])
    for which in ("train", "heldout"):
        (a, ax_a, n), (m, ax_m, n_m) = pa.samples(which), pm.samples(which)
        assert n == n_m
        Ma = jax.vmap(lambda p: dyn.mass_matrix(p, q), in_axes=(ax_a,))(a)
        Mm = jax.jit(jax.vmap(lambda p: dyn.mass_matrix(p, q), in_axes=(ax_m,)))(m)
        np.testing.assert_allclose(Mm, Ma, rtol=1e-10)


def test_gradient_through_the_samples_matches_the_analytic_gradient():
    """d/ds of sum M(q) and of the gravity torque of planar(2) (thin rods: two equal principal
    moments, a zero payload inertia) with link 2's mass and inertia scaled by s, payload m_p:
    the MJX samples' gradient equals the analytic one (and is finite)."""
    import dataclasses

    nominal, mplant = _shipped_plants()["planar2"], rmjx.load_model("planar2")
    q = jnp.asarray([0.4, -0.9])

    def chain(x):
        s, mp = x[0], x[1]
        scale = jnp.asarray([1.0, 0.0]) + jnp.asarray([0.0, 1.0]) * s
        one = dataclasses.replace(nominal, mass=nominal.mass * scale,
                                  inertia=nominal.inertia * scale[:, None, None], payload_mass=mp)
        return jax.tree.map(lambda a: a[None], one)

    def mjx_value(x):
        batch, axes = rmjx.batch_plant(mplant, sample_fields(mplant, nominal, chain(x)))
        one = jax.tree.map(lambda a, ax: a[0] if ax == 0 else a, batch, axes)
        return jnp.sum(dyn.mass_matrix(one, q)) + jnp.sum(dyn.gravity(one, q))

    def analytic_value(x):
        one = jax.tree.map(lambda a: a[0], chain(x))
        return jnp.sum(dyn.mass_matrix(one, q)) + jnp.sum(dyn.gravity(one, q))

    x = jnp.asarray([1.3, 0.4])
    g_mjx, g_an = jax.jit(jax.grad(mjx_value))(x), jax.grad(analytic_value)(x)
    assert np.all(np.isfinite(g_mjx))
    np.testing.assert_allclose(g_mjx, g_an, rtol=1e-9)
