"""3-DOF Cartesian parallel manipulator (seed chapter, eqs. 30-39): F = M q'' + G q' + K."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import dynamics as dyn
from robjax.plants.base import Plant
from robjax.plants._cartesian_parallel import CartesianParallel, cartesian_parallel

PHYS = dict(platform_mass=1.5, slider_mass=0.8, link_mass=0.4, distal_mass=0.3,
            link_com=0.11, link_inertia=2.5e-3, link_lengths=(0.25, 0.22))
G0 = 9.81
U, V = (1, 2, 0), (2, 0, 1)


def _plant(**kw):
    return cartesian_parallel(**{**PHYS, **kw})


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-0.05, 0.05, size=(n, 3))
    qd = rng.normal(scale=0.5, size=(n, 3))
    qdd = rng.normal(scale=2.0, size=(n, 3))
    return [jnp.asarray(a) for a in (q, qd, qdd)]


# --- an independent Lagrangian: body positions from circle intersection --------------------
def _bodies(q, offsets, L1, L2, c1, branch=1):
    """3D positions of each limb's proximal-link centre of mass and elbow, and the unit
    vectors along the proximal links (limb i's plane spanned by e_U[i], e_V[i])."""
    eye = jnp.eye(3)
    coms, elbows, dirs = [], [], []
    for i in range(3):
        p0 = -offsets[i]  # slider revolute, in-plane (platform revolute sits at (q_U, q_V))
        t = jnp.stack([q[U[i]], q[V[i]]])
        r = t - p0
        d = jnp.linalg.norm(r)
        rh = r / d
        a = (L1**2 - L2**2 + d**2) / (2 * d)
        h = jnp.sqrt(L1**2 - a**2)
        perp = jnp.stack([-rh[1], rh[0]])
        elbow2 = p0 + a * rh - branch * h * perp
        u2 = (elbow2 - p0) / L1

        def lift(p2, along=q[i]):
            return along * eye[i] + p2[0] * eye[U[i]] + p2[1] * eye[V[i]]

        coms.append(lift(p0 + c1 * u2))
        elbows.append(lift(elbow2))
        dirs.append(u2)
    return coms, elbows, dirs


def _lagrangian_T_V(q, qd, phys=PHYS, offsets=None, branch=1):
    mp, ms, m1, m2 = (phys[k] for k in ("platform_mass", "slider_mass", "link_mass",
                                         "distal_mass"))
    c1, Ic = phys["link_com"], phys["link_inertia"]
    L1, L2 = phys["link_lengths"]
    offsets = jnp.full((3, 2), 0.2) if offsets is None else offsets

    def geom(qq):
        return _bodies(qq, offsets, L1, L2, c1, branch)

    (coms, elbows, dirs), (vcoms, velbows, ddirs) = jax.jvp(geom, (q,), (qd,))
    T = 0.5 * (mp + 1.5 * m2) * qd @ qd  # platform + the distal links' platform halves
    V = G0 * (mp + 1.5 * m2) * q[2]
    for i in range(3):
        omega = dirs[i][0] * ddirs[i][1] - dirs[i][1] * ddirs[i][0]
        T += 0.5 * ms * qd[i] ** 2 + 0.5 * m1 * vcoms[i] @ vcoms[i] + 0.5 * Ic * omega**2
        T += 0.5 * (0.5 * m2) * velbows[i] @ velbows[i]
        V += G0 * (ms * q[i] * (i == 2) + m1 * coms[i][2] + 0.5 * m2 * elbows[i][2])
    return T, V


def test_plant_protocol_and_pytree():
    p = _plant()
    assert isinstance(p, CartesianParallel) and p.dof == 3
    leaves = jax.tree_util.tree_leaves(p)
    assert len(leaves) == 7  # A, B, C, E, link_lengths, offsets, viscous
    # the chapter's coefficients from the documented Lagrangian
    two_A = 1.5 + 0.3 * 1.5 + 0.8 + 0.4 + 0.15
    assert float(p.A) == pytest.approx(two_A / 2)
    assert float(p.B) == pytest.approx((2.5e-3 + 0.4 * 0.11**2 + 0.15 * 0.25**2) / 2)
    assert float(p.C) == pytest.approx(-G0 * (0.4 * 0.11 + 0.15 * 0.25))
    assert float(p.E) == pytest.approx(-G0 * two_A)


def test_defaults_build_and_are_in_workspace():
    p = cartesian_parallel()
    M, Gm = jax.jit(lambda q: (dyn.mass_matrix(p, q), p.gamma(q)))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(M))) and np.all(np.isfinite(np.asarray(Gm)))


def _batched(f):
    return jax.jit(jax.vmap(f))


@pytest.mark.parametrize("branch", [1, -1])
def test_gamma_is_the_jacobian_of_the_link_angles(branch):
    p = _plant(branch=branch)
    q_s = _random_states(5)[0]

    def one(q):
        _, _, dirs = _bodies(q, p.offsets, 0.25, 0.22, 0.11, branch)
        return p.gamma(q), jax.jacfwd(p.link_angles)(q), p.link_angles(q), jnp.stack(dirs)

    gam, jac, th, dirs = _batched(one)(q_s)
    np.testing.assert_allclose(np.asarray(gam), np.asarray(jac), atol=1e-12)
    # link angles agree with the circle-intersection elbows of the test's own kinematics
    np.testing.assert_allclose(np.cos(th), dirs[..., 0], atol=1e-12)
    np.testing.assert_allclose(np.sin(th), dirs[..., 1], atol=1e-12)


def test_mass_matrix_symmetric_positive_definite():
    p = _plant()
    q_s = _random_states(10)[0]
    Ms, Gs = _batched(lambda q: (dyn.mass_matrix(p, q), p.gamma(q)))(q_s)
    A, B = float(p.A), float(p.B)
    for M, Gm in zip(np.asarray(Ms), np.asarray(Gs)):
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        ev = np.linalg.eigvalsh(M)
        assert ev[0] >= 2 * A - 1e-12  # M = 2A I + PSD
        np.testing.assert_allclose(M, 2 * A * np.eye(3) + 2 * B * Gm.T @ Gm)  # chapter form


@pytest.mark.parametrize("branch", [1, -1])
def test_mass_matrix_is_hessian_of_independent_kinetic_energy(branch):
    p = _plant(branch=branch)
    q_s, qd_s, _ = _random_states(4, seed=1)

    def one(q, qd):
        H = jax.hessian(lambda v: _lagrangian_T_V(q, v, branch=branch)[0])(qd)
        return (H, dyn.mass_matrix(p, q), _lagrangian_T_V(q, qd, branch=branch)[0],
                dyn.kinetic_energy(p, q, qd), 0.5 * qd @ p.mass_matrix(q) @ qd)

    H, M, T_ind, T, T_M = _batched(one)(q_s, qd_s)
    np.testing.assert_allclose(np.asarray(M), np.asarray(H), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(T), np.asarray(T_ind), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(T), np.asarray(T_M), rtol=1e-12)


def test_gravity_is_gradient_of_independent_potential():
    p = _plant()
    q_s = _random_states(4, seed=2)[0]

    def one(q):
        V_ind = lambda qq: _lagrangian_T_V(qq, jnp.zeros(3))[1]  # noqa: E731
        return (dyn.gravity(p, q), jax.grad(V_ind)(q), jax.grad(p.potential_energy)(q),
                dyn.potential_energy(p, q) - V_ind(q))

    g, g_ind, g_V, dV = _batched(one)(q_s)
    np.testing.assert_allclose(np.asarray(g), np.asarray(g_ind), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(g), np.asarray(g_V), atol=1e-12)
    np.testing.assert_allclose(np.asarray(dV), float(dV[0]), atol=1e-12)  # up to a constant


def test_christoffel_and_chapter_coriolis_agree_and_are_skew():
    p = _plant()
    q_s, qd_s, _ = _random_states(6, seed=3)

    def one(q, qd):
        Cc = Plant.coriolis(p, q, qd)  # the protocol's generic Christoffel form
        Gch = p.chapter_coriolis_matrix(q, qd)  # Gamma^T 2B Gamma'
        Mdot = jax.jvp(p.mass_matrix, (q,), (qd,))[1]
        return Cc, Gch, dyn.coriolis(p, q, qd), Mdot

    Cc, Gch, Cdyn, Mdot = (np.asarray(a) for a in _batched(one)(q_s, qd_s))
    qd_s = np.asarray(qd_s)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", Cc, qd_s),
                               np.einsum("nij,nj->ni", Gch, qd_s), atol=1e-12)
    # for this M = 2AI + 2B Gamma^T Gamma with Gamma = dth/dq they coincide as matrices
    np.testing.assert_allclose(Cc, Gch, atol=1e-12)
    np.testing.assert_allclose(Cdyn, Gch, atol=0)
    for Cm in (Cc, Gch):
        N = Mdot - 2 * Cm
        np.testing.assert_allclose(np.einsum("ni,nij,nj->n", qd_s, N, qd_s), 0.0, atol=1e-12)
        np.testing.assert_allclose(N, -np.swapaxes(N, 1, 2), atol=1e-12)


def test_inverse_dynamics_is_the_chapter_equation():
    """F = M q'' + G q' + K + f_v q' (eq. 39 plus friction).  Together with the Hessian and
    gravity tests above (M and V from the independent Lagrangian) this pins the whole
    Euler-Lagrange equation."""
    fv = jnp.array([1.0, 2.0, 3.0])
    p = _plant(viscous=fv)

    def one(q, qd, qdd):
        F = (p.mass_matrix(q) @ qdd + p.chapter_coriolis_matrix(q, qd) @ qd + p.gravity(q)
             + fv * qd)
        generic = Plant.rigid_inverse_dynamics(p, q, qd, qdd) + p.friction(qd)
        return dyn.inverse_dynamics(p, q, qd, qdd), F, generic

    F_dyn, F, F_generic = _batched(one)(*_random_states(4, seed=4))
    np.testing.assert_allclose(np.asarray(F_dyn), np.asarray(F), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(F_generic), np.asarray(F), rtol=1e-12, atol=1e-12)


def test_forward_of_inverse_is_identity():
    p = _plant(viscous=(0.5, 0.5, 1.0))
    q_s, qd_s, qdd_s = _random_states(5, seed=5)
    out = _batched(lambda q, qd, qdd: dyn.forward_dynamics(
        p, q, qd, dyn.inverse_dynamics(p, q, qd, qdd)))(q_s, qd_s, qdd_s)
    np.testing.assert_allclose(np.asarray(out), np.asarray(qdd_s), rtol=1e-10, atol=1e-10)


def test_regressor_times_theta_is_inverse_dynamics():
    p = _plant(viscous=(1.0, 0.3, 2.0))
    theta = dyn.inertial_parameters(p)
    assert theta.shape == (7,)
    other = dyn.with_inertial_parameters(p, jnp.array([3.0, 0.01, -1.0, -50.0, 0.1, 0.2, 0.3]))

    def one(q, qd, qdd):
        return (dyn.regressor(p, q, qd, qdd), dyn.inverse_dynamics(p, q, qd, qdd),
                dyn.inverse_dynamics(other, q, qd, qdd))

    Y, F, F_other = _batched(one)(*_random_states(5, seed=6))
    assert Y.shape == (5, 3, 7)
    np.testing.assert_allclose(np.asarray(Y @ theta), np.asarray(F), atol=1e-12)
    # linear in theta: the same Y serves any parameter vector
    np.testing.assert_allclose(np.asarray(Y @ dyn.inertial_parameters(other)),
                               np.asarray(F_other), atol=1e-12)
    with pytest.raises(ValueError, match="theta"):
        dyn.with_inertial_parameters(p, jnp.zeros(4))


def test_energy_conserved_without_input_or_friction():
    p = _plant()
    dt, n = 1e-3, 100

    def f(x):
        q, qd = x[:3], x[3:]
        return jnp.concatenate([qd, dyn.forward_dynamics(p, q, qd, jnp.zeros(3))])

    def step(x, _):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x, dyn.total_energy(p, x[:3], x[3:])

    x0 = jnp.array([0.01, -0.02, 0.015, 0.3, -0.2, 0.5])
    x, energies = jax.jit(lambda x0: jax.lax.scan(step, x0, None, length=n))(x0)
    E0 = float(dyn.total_energy(p, x0[:3], x0[3:]))
    assert np.max(np.abs(np.asarray(energies) - E0)) < 1e-9 * max(1.0, abs(E0))
    assert float(jnp.linalg.norm(x[:3] - x0[:3])) > 1e-2  # it really moved


def test_parameter_gradients_match_finite_differences():
    q = jnp.array([0.02, -0.01, 0.03])
    qd = jnp.array([0.4, -0.3, 0.2])
    F = jnp.array([1.0, -2.0, 30.0])

    @jax.jit
    def f(x):  # x = [platform_mass, link_mass, L1, L2]
        p = _plant(platform_mass=x[0], link_mass=x[1], link_lengths=x[2:4])
        return dyn.forward_dynamics(p, q, qd, F)

    x0 = jnp.array([1.5, 0.4, 0.25, 0.22])
    J = np.asarray(jax.jit(jax.jacfwd(f))(x0))
    h = 1e-6
    J_fd = np.stack([(np.asarray(f(x0.at[k].add(h))) - np.asarray(f(x0.at[k].add(-h)))) / (2 * h)
                     for k in range(4)], axis=1)
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-8)
    assert np.all(np.abs(J).max(axis=0) > 1e-3)  # every parameter matters
    # gradient w.r.t. the plant pytree's leaves (the chapter's coefficients) = regressor row
    p = _plant()
    grads, Y = jax.jit(lambda pp: (jax.grad(lambda p2: dyn.inverse_dynamics(p2, q, qd, F)[2])(pp),
                                   dyn.regressor(pp, q, qd, F)))(p)
    np.testing.assert_allclose([float(grads.A), float(grads.B), float(grads.C), float(grads.E)],
                               np.asarray(Y[2, :4]), rtol=1e-12)


def test_jit_vmap_over_a_batch_of_plants():
    masses = jnp.array([0.5, 1.0, 2.0, 4.0])
    plants = jax.vmap(lambda m: _plant(platform_mass=m))(masses)
    assert plants.A.shape == (4,) and plants.offsets.shape == (4, 3, 2)
    q_s, qd_s, qdd_s = _random_states(4, seed=7)
    F = jax.jit(jax.vmap(dyn.inverse_dynamics))(plants, q_s, qd_s, qdd_s)
    one = jax.jit(dyn.inverse_dynamics)
    for k in range(4):
        ref = one(_plant(platform_mass=float(masses[k])), q_s[k], qd_s[k], qdd_s[k])
        np.testing.assert_allclose(np.asarray(F[k]), np.asarray(ref), rtol=1e-12)
    # one plant, a batch of states; and grad through vmap
    p = _plant()
    M = jax.jit(jax.vmap(lambda q: dyn.mass_matrix(p, q)))(q_s)
    assert M.shape == (4, 3, 3)
    g = jax.jit(jax.grad(lambda ms: jnp.sum(jax.vmap(
        lambda m, q, qd: dyn.total_energy(_plant(platform_mass=m), q, qd))(ms, q_s, qd_s))))(
        masses)
    # T + V is affine in m_p: dE/dm_p = 1/2 |qd|^2 + g z
    expected = 0.5 * jnp.sum(qd_s**2, axis=1) + G0 * q_s[:, 2]
    np.testing.assert_allclose(np.asarray(g), np.asarray(expected), rtol=1e-10)


def test_float32():
    kw = {k: (jnp.asarray(v, jnp.float32)) for k, v in PHYS.items()}
    p = cartesian_parallel(**kw, viscous=jnp.zeros(3, jnp.float32), g=jnp.float32(9.81))
    assert p.A.dtype == jnp.float32 and p.offsets.dtype == jnp.float32
    q = jnp.array([0.02, -0.01, 0.03], jnp.float32)
    qd = jnp.array([0.4, -0.3, 0.2], jnp.float32)
    F = jnp.array([1.0, -2.0, 30.0], jnp.float32)
    fd = jax.jit(dyn.forward_dynamics)
    qdd = fd(p, q, qd, F)
    assert qdd.dtype == jnp.float32
    ref = fd(_plant(), q.astype(jnp.float64), qd.astype(jnp.float64), F.astype(jnp.float64))
    np.testing.assert_allclose(np.asarray(qdd), np.asarray(ref), rtol=1e-4, atol=1e-4)


def test_task_space_is_the_platform_position():
    p = _plant()
    q = jnp.array([0.01, 0.02, -0.03])
    T, J = jax.jit(lambda q: (dyn.forward_kinematics(p, q), dyn.jacobian(p, q)))(q)
    np.testing.assert_allclose(np.asarray(T[:3, 3]), np.asarray(q))
    np.testing.assert_allclose(np.asarray(J), np.vstack([np.eye(3), np.zeros((3, 3))]),
                               atol=1e-14)


@pytest.mark.parametrize("name", ["platform_mass", "slider_mass", "link_mass", "distal_mass",
                                  "link_inertia", "link_com"])
def test_negative_mass_raises(name):
    with pytest.raises(ValueError, match=name):
        _plant(**{name: -0.1})


def test_bad_arguments_raise():
    p = _plant()
    with pytest.raises(ValueError, match="q"):
        dyn.mass_matrix(p, jnp.zeros(2))
    with pytest.raises(ValueError, match="qd"):
        dyn.inverse_dynamics(p, jnp.zeros(3), jnp.zeros(4), jnp.zeros(3))
    with pytest.raises(ValueError, match="platform_mass"):
        _plant(platform_mass=0.0)
    with pytest.raises(ValueError, match="link_lengths"):
        _plant(link_lengths=(0.25, -0.1))
    with pytest.raises(ValueError, match="link_lengths"):
        _plant(link_lengths=(0.25, 0.2, 0.1))
    with pytest.raises(ValueError, match="offsets"):
        _plant(offsets=jnp.zeros((2, 2)))
    with pytest.raises(ValueError, match="viscous"):
        _plant(viscous=(-1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="branch"):
        _plant(branch=0)
