"""Properties every plant's dynamics must have (issue 2), on each seed plant."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import dynamics as dyn
from robjax import plants
from robjax.plants.base import Plant
from _shared import scara_modified


PLANTS = {
    "single_joint": plants.single_joint(),
    "scalar_nonlinear": plants.scalar_nonlinear(),
    "planar2": plants.planar(2),
    "planar3": plants.planar(3, lengths=[0.5, 0.4, 0.3], masses=[2.0, 1.5, 1.0], payload_mass=0.3),
    "puma560": plants.puma560(),
    "scara_modified": scara_modified(),
}
MECHANICAL = [k for k in PLANTS if k != "scalar_nonlinear"]  # see ScalarNonlinear's docstring


def random_state(plant, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    n = plant.dof
    return tuple(jnp.asarray(rng.uniform(-scale, scale, n)) for _ in range(3))


def without_friction(plant):
    if hasattr(plant, "viscous"):
        return dataclasses.replace(plant, viscous=0 * plant.viscous, coulomb=0 * plant.coulomb)
    if hasattr(plant, "b"):
        return dataclasses.replace(plant, b=0 * plant.b)
    return plant


@jax.jit
def _skew_residual(plant, q, qd):
    Mdot = jax.jvp(lambda x: dyn.mass_matrix(plant, x), (q,), (qd,))[1]
    S = Mdot - 2.0 * dyn.coriolis(plant, q, qd)
    return qd @ S @ qd, jnp.max(jnp.abs(S + S.T)), jnp.max(jnp.abs(Mdot))


@jax.jit
def _core(plant, q, qd, qdd):
    M = dyn.mass_matrix(plant, q)
    tau = dyn.inverse_dynamics(plant, q, qd, qdd)
    return dict(
        M=M,
        tau=tau,
        qdd_back=dyn.forward_dynamics(plant, q, qd, tau),
        Ytheta=dyn.regressor(plant, q, qd, qdd) @ dyn.inertial_parameters(plant),
        bias=dyn.bias(plant, q, qd),
        parts=M @ qdd + dyn.coriolis(plant, q, qd) @ qd + dyn.gravity(plant, q) + dyn.friction(plant, qd),
        dVdq=jax.grad(lambda x: dyn.potential_energy(plant, x))(q),
        g=dyn.gravity(plant, q),
        M_from_rnea=jax.jacfwd(lambda a: dyn.inverse_dynamics(plant, q, qd, a))(qdd),
    )


@pytest.mark.parametrize("name", list(PLANTS))
def test_core_identities(name):
    plant = PLANTS[name]
    for seed in range(3):
        q, qd, qdd = random_state(plant, seed, 1.5)
        out = _core(plant, q, qd, qdd)
        M = np.asarray(out["M"])
        scale = np.abs(np.asarray(out["tau"])).max() + 1.0
        np.testing.assert_allclose(M, M.T, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M)[0] > 0, "M must be positive definite"
        np.testing.assert_allclose(out["qdd_back"], qdd, atol=1e-9)
        np.testing.assert_allclose(out["Ytheta"], out["tau"], atol=1e-10 * scale)
        np.testing.assert_allclose(out["parts"], out["tau"], atol=1e-10 * scale)
        np.testing.assert_allclose(out["bias"], out["tau"] - M @ np.asarray(qdd), atol=1e-10 * scale)
        np.testing.assert_allclose(out["dVdq"], out["g"], atol=1e-10 * scale)
        np.testing.assert_allclose(out["M_from_rnea"], M, atol=1e-10 * np.abs(M).max())


@pytest.mark.parametrize("name", MECHANICAL)
def test_skew_symmetry(name):
    plant = PLANTS[name]
    for seed in range(3):
        q, qd, _ = random_state(plant, 10 + seed, 2.0)
        quad, skew, mdot = _skew_residual(plant, q, qd)
        assert abs(float(quad)) < 1e-10 * (1 + float(mdot))
        assert float(skew) < 1e-10 * (1 + float(mdot))


def _link_kinetic_energy(chain, q, qd):
    """T from each link's centre-of-mass velocity and angular velocity, via forward kinematics
    only (independent of the CRBA and RNEA)."""
    total = jnp.zeros(())
    m, mr, _ = chain._link_barycentric()
    for i in range(chain.dof):
        def com(x, i=i):
            T = chain.forward_kinematics(x, i + 1)
            r = jnp.where(m[i] > 0, mr[i] / jnp.where(m[i] > 0, m[i], 1.0), 0.0)
            return T[:3, 3] + T[:3, :3] @ r

        def rot(x, i=i):
            return chain.forward_kinematics(x, i + 1)[:3, :3]

        v = jax.jvp(com, (q,), (qd,))[1]
        R, Rdot = jax.jvp(rot, (q,), (qd,))
        W = Rdot @ R.T
        w = jnp.array([W[2, 1], W[0, 2], W[1, 0]])
        r = mr[i] / jnp.where(m[i] > 0, m[i], 1.0)
        Ic = chain.inertia[i] if i < chain.dof - 1 else None
        # composite last link (payload lumped): inertia about the lumped COM
        _, _, IO = chain._link_barycentric()
        Icom = IO[i] - m[i] * (r @ r * jnp.eye(3) - jnp.outer(r, r))
        del Ic
        Iw = R @ Icom @ R.T
        total = total + 0.5 * m[i] * v @ v + 0.5 * w @ Iw @ w
    arm = chain.gear_ratio**2 * chain.motor_inertia
    return total + 0.5 * jnp.sum(arm * qd**2)


@pytest.mark.parametrize("name", ["planar3", "puma560", "scara_modified"])
def test_mass_matrix_is_hessian_of_link_kinetic_energy(name):
    chain = PLANTS[name]
    q, qd, _ = random_state(chain, 3, 1.0)
    H, M = jax.jit(lambda q, qd: (jax.hessian(lambda v: _link_kinetic_energy(chain, q, v))(qd),
                                  dyn.mass_matrix(chain, q)))(q, qd)
    np.testing.assert_allclose(H, M, rtol=1e-10, atol=1e-12)


@jax.jit
def _energy_drift(plant, q0, qd0, dt, steps):
    """max_k |E(x_k) - E(x_0)| over ``steps`` RK4 steps of the unforced, frictionless plant;
    dt and steps are traced (a while loop), so every step size shares one compilation."""
    def f(x):
        q, qd = x
        return qd, dyn.forward_dynamics(plant, q, qd, jnp.zeros_like(q))

    E0 = dyn.total_energy(plant, q0, qd0)

    def step(_, carry):
        x, drift = carry
        k1 = f(x)
        k2 = f(jax.tree.map(lambda a, k: a + 0.5 * dt * k, x, k1))
        k3 = f(jax.tree.map(lambda a, k: a + 0.5 * dt * k, x, k2))
        k4 = f(jax.tree.map(lambda a, k: a + dt * k, x, k3))
        x = jax.tree.map(lambda a, b, c, d, e: a + dt / 6 * (b + 2 * c + 2 * d + e), x, k1, k2, k3, k4)
        return x, jnp.maximum(drift, jnp.abs(dyn.total_energy(plant, *x) - E0))

    _, drift = jax.lax.fori_loop(0, steps, step, ((q0, qd0), jnp.zeros_like(E0)))
    return drift, E0


@pytest.mark.parametrize("name", MECHANICAL)
def test_energy_conserved_without_torque_and_friction(name):
    plant = without_friction(PLANTS[name])
    q0, qd0, _ = random_state(plant, 5, 1.0)
    drift, E0 = _energy_drift(plant, q0, qd0, 1e-3, 1000)
    drift2, _ = _energy_drift(plant, q0, qd0, 5e-4, 2000)
    assert float(drift) < 1e-6 * (1.0 + abs(float(E0)))
    # the drift is integration error: it shrinks with the step
    assert float(drift2) <= float(drift) + 1e-12


def _central_fd(f, x, h=1e-6):
    """Central finite differences of a scalar function, one coordinate at a time."""
    x = np.asarray(x, dtype=float)
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = h
        g[i] = (f(jnp.asarray(x + e)) - f(jnp.asarray(x - e))) / (2 * h)
    return g


@pytest.mark.parametrize("name", ["single_joint", "scalar_nonlinear", "planar2", "puma560"])
def test_parameter_gradients_match_finite_differences(name):
    plant = PLANTS[name]
    q, qd, qdd = random_state(plant, 7, 1.0)
    w = jnp.asarray(np.random.default_rng(1).normal(size=plant.dof))
    leaves, treedef = jax.tree.flatten(plant)

    @jax.jit
    def loss(leaves):
        p = jax.tree.unflatten(treedef, leaves)
        return w @ dyn.inverse_dynamics(p, q, qd, qdd) + dyn.total_energy(p, q, qd) \
            + jnp.sum(dyn.forward_dynamics(p, q, qd, w) ** 2)

    grads = jax.grad(loss)(leaves)
    names = {"single_joint": ["M", "m", "r", "b"], "scalar_nonlinear": ["a0", "a1", "c", "d"],
             "planar2": ["mass", "com", "a"],
             "puma560": ["mass", "com", "inertia", "motor_inertia", "gear_ratio", "viscous"]}[name]
    data_fields = [f.name for f in dataclasses.fields(plant) if isinstance(getattr(plant, f.name), jax.Array)]
    rng = np.random.default_rng(2)
    for field in names:
        k = data_fields.index(field)
        direction = rng.normal(size=np.shape(leaves[k]))
        if field == "inertia":  # inertias are symmetric: perturb symmetrically
            direction = direction + np.swapaxes(direction, -1, -2)
        h = 1e-6 * (np.abs(np.asarray(leaves[k])).max() or 1.0)

        def along(t, k=k, direction=direction):
            ls = list(leaves)
            ls[k] = leaves[k] + t * direction
            return float(loss(ls))

        fd = (along(h) - along(-h)) / (2 * h)
        ad = float(np.sum(np.asarray(grads[k]) * direction))
        np.testing.assert_allclose(ad, fd, rtol=1e-6, atol=1e-8, err_msg=field)


def test_state_gradients_match_finite_differences():
    plant = PLANTS["puma560"]
    q, qd, tau = random_state(plant, 8, 1.0)
    f = jax.jit(lambda x: jnp.sum(jnp.sin(dyn.forward_dynamics(plant, x, qd, tau))))
    np.testing.assert_allclose(jax.grad(f)(q), _central_fd(lambda x: float(f(x)), q), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("name", ["single_joint", "planar2", "puma560"])
def test_jit_vmap_over_plants_and_grad(name):
    plant = PLANTS[name]
    q, qd, qdd = random_state(plant, 9, 1.0)
    scales = jnp.linspace(0.8, 1.2, 4)
    field = "M" if name == "single_joint" else "mass"
    batch = jax.vmap(lambda s: dataclasses.replace(plant, **{field: getattr(plant, field) * s}))(scales)
    tau_b = jax.jit(jax.vmap(lambda p: dyn.inverse_dynamics(p, q, qd, qdd)))(batch)
    for i, s in enumerate(scales):
        p_i = dataclasses.replace(plant, **{field: getattr(plant, field) * s})
        np.testing.assert_allclose(tau_b[i], dyn.inverse_dynamics(p_i, q, qd, qdd), rtol=1e-12, atol=1e-12)
    funcs = [
        lambda p: dyn.mass_matrix(p, q).sum(), lambda p: dyn.coriolis(p, q, qd).sum(),
        lambda p: dyn.gravity(p, q).sum(), lambda p: dyn.friction(p, qd).sum(),
        lambda p: dyn.bias(p, q, qd).sum(), lambda p: dyn.forward_dynamics(p, q, qd, qdd).sum(),
        lambda p: dyn.regressor(p, q, qd, qdd).sum(), lambda p: dyn.kinetic_energy(p, q, qd),
        lambda p: dyn.potential_energy(p, q),
    ]
    if hasattr(plant, "joint_types"):  # serial chains have kinematic frames
        funcs += [lambda p: dyn.forward_kinematics(p, q).sum(), lambda p: dyn.jacobian(p, q).sum(),
                  lambda p: dyn.jacobian_dot_qd(p, q, qd).sum()]
    # every function vmapped over the plants and differentiated w.r.t. the plant, all in one
    # jitted program (one compilation, not one per function)
    outs, grads = jax.jit(lambda b, p: ([jax.vmap(fn)(b) for fn in funcs],
                                        [jax.grad(fn)(p) for fn in funcs]))(batch, plant)
    for fn, out, g in zip(funcs, outs, grads):
        assert out.shape == (4,) and np.all(np.isfinite(out))
        assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g))


def test_float32_works():
    plant = jax.tree.map(lambda x: x.astype(jnp.float32), PLANTS["puma560"])
    q = jnp.full(6, 0.3, dtype=jnp.float32)
    tau = jax.jit(lambda p, q: dyn.inverse_dynamics(p, q, q, q))(plant, q)
    assert tau.dtype == jnp.float32
    np.testing.assert_allclose(tau, dyn.inverse_dynamics(PLANTS["puma560"], q.astype(float), *(q.astype(float),) * 2), rtol=1e-4, atol=1e-4)


def test_kinematics_jacobian_matches_differentiated_pose():
    def both(chain, q):
        xdd = jax.jvp(lambda t: jax.jvp(lambda s: dyn.forward_kinematics(chain, q + s * q)[:3, 3], (t,), (1.0,))[1],
                      (0.0,), (1.0,))[1]
        return dyn.jacobian(chain, q), Plant.jacobian(chain, q), dyn.jacobian_dot_qd(chain, q, q), xdd

    for name in ["planar3", "puma560", "scara_modified"]:
        chain = PLANTS[name]
        q, _, _ = random_state(chain, 11, 1.0)
        J, J_generic, Jd, xdd = jax.jit(lambda q: both(chain, q))(q)  # the chain a constant, as before
        np.testing.assert_allclose(J, J_generic, atol=1e-12)
        np.testing.assert_allclose(Jd[:3], xdd, atol=1e-10)


def test_planar_gravity_closed_form():
    p = plants.planar(2)
    q = jnp.array([0.3, -0.7])
    l, m, g = 1.0, 1.0, 9.81
    g1 = (m * l / 2 + m * l) * g * np.cos(q[0]) + m * l / 2 * g * np.cos(q[0] + q[1])
    g2 = m * l / 2 * g * np.cos(q[0] + q[1])
    np.testing.assert_allclose(dyn.gravity(p, q), [g1, g2], rtol=1e-12)


def test_single_joint_seed_equation():
    p = plants.single_joint()
    q, qd, qdd = jnp.array([0.4]), jnp.array([-0.3]), jnp.array([1.2])
    expected = 0.5 * 1.2 + 0.1 * (-0.3) + 1.0 * 9.81 * 0.1 * np.cos(0.4)
    np.testing.assert_allclose(dyn.inverse_dynamics(p, q, qd, qdd), [expected], rtol=1e-14)


def test_scalar_nonlinear_seed_equation():
    p = plants.scalar_nonlinear()
    q, qd, qdd = 0.7, -1.3, 0.4
    u = (2 + np.sin(q)) * qdd + qd**3 * np.sqrt(1 - 0.5 * np.cos(q)) + np.sqrt(1 + q**2)
    np.testing.assert_allclose(dyn.inverse_dynamics(p, jnp.array([q]), jnp.array([qd]), jnp.array([qdd])), [u], rtol=1e-14)


# ----------------------------------------------------------------- bad input
def test_bad_input_raises_value_error_naming_argument():
    p = PLANTS["puma560"]
    with pytest.raises(ValueError, match="q must have shape"):
        dyn.mass_matrix(p, jnp.zeros(5))
    with pytest.raises(ValueError, match="qd must be finite"):
        dyn.inverse_dynamics(p, jnp.zeros(6), jnp.full(6, jnp.nan), jnp.zeros(6))
    with pytest.raises(ValueError, match="tau must have shape"):
        dyn.forward_dynamics(p, jnp.zeros(6), jnp.zeros(6), jnp.zeros(7))
    with pytest.raises(ValueError, match="q must have shape"):
        jax.jit(lambda q: dyn.gravity(p, q))(jnp.zeros(3))
    with pytest.raises(ValueError, match="mass"):
        plants.puma560(mass=(0.0, -17.4, 4.8, 0.82, 0.34, 0.09))
    bad_inertia = np.array(plants.puma560.__globals__["INERTIA"])
    bad_inertia[1, 0] = -0.5
    with pytest.raises(ValueError, match="inertia"):
        plants.puma560(inertia=bad_inertia)
    with pytest.raises(ValueError, match="M must be positive"):
        plants.single_joint(M=-1.0)
    with pytest.raises(ValueError, match="b must be finite"):
        plants.single_joint(b=np.inf)
    with pytest.raises(ValueError, match="com must have shape"):
        plants.planar(2, com=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="joint_types"):
        plants.serial_chain(a=[1.0], d=[0.0], alpha=[0.0], mass=[1.0], com=[[0, 0, 0]],
                            inertia=[[1, 1, 1, 0, 0, 0]], joint_types="X")
    with pytest.raises(ValueError, match="theta must have shape"):
        dyn.with_inertial_parameters(p, jnp.zeros(3))


def test_triangle_inequality_report():
    from robjax.plants.chain import triangle_inequality_violations

    assert triangle_inequality_violations(plants.planar(3)) == []
    # Armstrong's 1986 link-3 inertia (0.066, 0.086, 0.0125) violates it: reported, not rejected.
    assert triangle_inequality_violations(plants.puma560()) == [2]


def test_triangle_inequality_violation_warns_naming_the_link(monkeypatch):
    from robjax import _checks
    from robjax.plants import _puma560

    monkeypatch.setattr(_puma560, "_SHOWN", set())  # the Puma's warning is shown once per process
    with pytest.warns(UserWarning, match=r"inertia\[2\] \(link 2, 0-based\) violates the triangle") as rec:
        plants.puma560()
    assert not any("link 0" in str(w.message) for w in rec)  # link 1's massless lumped inertia
    bad = [[1.0, 1.0, 1.0, 0, 0, 0], [0.01, 0.01, 0.1, 0, 0, 0]]
    kw = dict(a=[1.0, 1.0], d=[0.0, 0.0], alpha=[0.0, 0.0], mass=[1.0, 1.0],
              com=[[0, 0, 0], [0, 0, 0]])
    with pytest.warns(UserWarning, match=r"link 1, 0-based"):
        plants.serial_chain(inertia=bad, **kw)
    I = np.diag([0.01, 0.01, 0.1])
    with pytest.raises(ValueError, match="triangle inequality"):
        _checks.require_inertia("I", I, triangle=True)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _checks.require_inertia("I", I[None], triangle=False, mass=[0.0])  # massless: exempt
        _checks.require_inertia("I", np.diag([0.05, 0.06, 0.1]), triangle=True)  # satisfied
