"""Closed-chain MuJoCo / MJX model of the Cartesian parallel manipulator (robjax.mjx.parallel):
C MuJoCo matches the analytic plant, MJX matches C MuJoCo, gradients match finite differences.
Tolerances are the measured values (module docstring) with a safety margin."""
import pathlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from robjax import dynamics as dyn
from robjax.mjx.parallel import cartesian_parallel_mjcf, closed_chain_qpos
from robjax.plants._cartesian_parallel import cartesian_parallel

Q0 = np.array([0.02, -0.015, 0.01])
SLIDERS = [3, 6, 9]  # qpos of s1, s2, s3 (after the platform's px, py, pz)


@pytest.fixture(scope="module")
def plant():
    jax.config.update("jax_enable_x64", True)
    return cartesian_parallel()


def mj_model(plant, **kw):
    return mujoco.MjModel.from_xml_string(cartesian_parallel_mjcf(plant, **kw))


def c_rollout(m, plant, n):
    d = mujoco.MjData(m)
    d.qpos[:] = closed_chain_qpos(plant, Q0)
    qs, viol = [], 0.0
    for _ in range(n):
        mujoco.mj_step(m, d)
        qs.append(d.qpos.copy())
        viol = max(viol, float(np.max(np.abs(d.efc_pos[:d.nefc]))))
    return np.array(qs), viol


def analytic_rk4(plant, T, h=1e-3):
    f = lambda x: jnp.concatenate([x[3:], dyn.forward_dynamics(plant, x[:3], x[3:], jnp.zeros(3))])  # noqa: E731

    def step(x, _):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)  # noqa: E702
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x, x[:3]

    x0 = jnp.concatenate([jnp.asarray(Q0), jnp.zeros(3)])
    return np.asarray(jax.jit(lambda x: jax.lax.scan(step, x, None, length=int(round(T / h)))[1])(x0))


def test_shipped_xml_is_generated_and_compiles(plant):
    xml = cartesian_parallel_mjcf(plant)
    path = pathlib.Path(__file__).parents[1] / "robjax" / "models" / "cartesian_parallel.xml"
    assert path.read_text(encoding="utf-8") == xml
    m = mujoco.MjModel.from_xml_path(str(path))
    assert (m.nq, m.nv, m.neq, m.nu) == (12, 12, 3, 3)
    assert all(m.eq_type == mujoco.mjtEq.mjEQ_CONNECT)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    d = mujoco.MjData(m)
    d.qpos[:] = closed_chain_qpos(plant, Q0)
    mujoco.mj_forward(m, d)
    assert d.nefc == 9 and np.max(np.abs(d.efc_pos)) < 1e-12  # consistent initial configuration


def test_physical_masses_must_match_plant(plant):
    with pytest.raises(ValueError, match="physical parameters"):
        cartesian_parallel_mjcf(plant, platform_mass=2.0)
    other = cartesian_parallel(platform_mass=2.0, distal_mass=0.0)
    mujoco.MjModel.from_xml_string(cartesian_parallel_mjcf(other, platform_mass=2.0, distal_mass=0.0))


@pytest.mark.parametrize("integrator, tol, viol_tol", [("Euler", 1.5e-4, 1e-6), ("RK4", 1e-6, 1e-8)])
def test_c_mujoco_matches_analytic_free_fall(plant, integrator, tol, viol_tol):
    """Zero actuation, from rest, 0.2 s: measured 9.0e-5 m (Euler, its O(dt) error at dt = 1e-4)
    and 2.6e-8 m (RK4); constraint violation 3.5e-7 / 2.6e-9 m.  The platform falls ~0.19 m."""
    dt, T = 1e-4, 0.2
    qs, viol = c_rollout(mj_model(plant, timestep=dt, integrator=integrator), plant, int(round(T / dt)))
    ref = analytic_rk4(plant, T)
    stride = int(round(1e-3 / dt))
    got = qs[stride - 1::stride]
    assert np.max(np.abs(ref[-1] - Q0)) > 0.1  # it moved
    assert np.max(np.abs(got[:, SLIDERS] - ref)) < tol
    assert np.max(np.abs(got[:, :3] - ref)) < tol
    assert np.max(np.abs(got[:, SLIDERS] - got[:, :3])) < 10 * viol_tol  # sliders = platform
    assert viol < viol_tol


def mjx_rollout(mx, qpos, n, u=jnp.zeros(3)):
    dx = mjx.make_data(mx).replace(qpos=qpos, qvel=jnp.zeros(mx.nv), ctrl=u)

    def body(dx, _):
        dx = mjx.step(mx, dx)
        return dx, dx.qpos

    return jax.lax.scan(body, dx, None, length=n)[1]


@pytest.mark.parametrize("iterations", [None, 1])
def test_mjx_matches_c_mujoco(plant, iterations):
    """mjx.put_model accepts the connect constraints; 200 Euler steps agree with C MuJoCo to
    2.4e-8 (both solvers converged; one Newton iteration is exact for equality constraints)."""
    m = mj_model(plant)
    n = 200
    ref, _ = c_rollout(m, plant, n)
    if iterations is not None:
        m.opt.iterations = iterations
    mx = mjx.put_model(m, impl="jax")
    got = np.asarray(jax.jit(mjx_rollout, static_argnums=2)(mx, jnp.asarray(closed_chain_qpos(plant, Q0)), n))
    assert np.max(np.abs(got - ref)) < 1e-7


N_GRAD = 5


def _loss(mx, qpos0):
    return lambda u: mjx_rollout(mx, qpos0, N_GRAD, u)[-1, 2]  # final platform height


@pytest.fixture(scope="module")
def fd_grad(plant):
    m = mj_model(plant)
    loss = jax.jit(_loss(mjx.put_model(m, impl="jax"), jnp.asarray(closed_chain_qpos(plant, Q0))))
    eps = 1e-3  # loss is nearly linear in the actuator forces
    return np.array([(loss(jnp.zeros(3).at[k].set(eps)) - loss(jnp.zeros(3).at[k].set(-eps))) / (2 * eps)
                     for k in range(3)])


def test_grad_reverse_with_one_iteration(plant, fd_grad):
    """jax.grad through 5 mjx.steps with opt.iterations = 1: finite, = central differences
    (measured relative 1e-8)."""
    m = mj_model(plant)
    m.opt.iterations = 1
    loss = _loss(mjx.put_model(m, impl="jax"), jnp.asarray(closed_chain_qpos(plant, Q0)))
    g = np.asarray(jax.jit(jax.grad(loss))(jnp.zeros(3)))
    assert np.all(np.isfinite(g)) and g[2] > 0
    assert np.max(np.abs(g - fd_grad)) < 1e-5 * np.max(np.abs(fd_grad))


def test_jacfwd_with_default_iterations(plant, fd_grad):
    m = mj_model(plant)
    assert m.opt.iterations > 1
    mx = mjx.put_model(m, impl="jax")
    loss = _loss(mx, jnp.asarray(closed_chain_qpos(plant, Q0)))
    g = np.asarray(jax.jit(jax.jacfwd(loss))(jnp.zeros(3)))
    assert np.all(np.isfinite(g))
    assert np.max(np.abs(g - fd_grad)) < 1e-5 * np.max(np.abs(fd_grad))


def test_reverse_mode_fails_with_default_iterations(plant):
    loss = _loss(mjx.put_model(mj_model(plant), impl="jax"), jnp.asarray(closed_chain_qpos(plant, Q0)))
    with pytest.raises(ValueError, match="Reverse-mode"):  # the solver's while_loop
        jax.eval_shape(jax.grad(loss), jnp.zeros(3))  # raised while tracing: nothing runs
