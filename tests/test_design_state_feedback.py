"""place / lqr / lyap against python-control and scipy; LQR gradients against finite differences;
the rx60 paper's printed K1, K2."""
import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from robjax.design import equilibrium_gains, lqr, lyap, place


def random_system(rng, n, m):
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    return A, B


def random_poles(rng, n, n_pairs):
    re = -rng.uniform(0.5, 4.0, n - n_pairs)
    pr = -rng.uniform(0.3, 3.0, n_pairs) + 1j * rng.uniform(0.5, 4.0, n_pairs)
    return np.concatenate([re[: n - 2 * n_pairs], pr, np.conj(pr)])


def eig_error(A, B, K, poles):
    e = np.linalg.eigvals(A - B @ np.asarray(K))
    # match each requested pole to the nearest eigenvalue (sorting is fragile for pairs)
    err, rest = 0.0, list(e)
    for p in poles:
        k = int(np.argmin(np.abs(np.asarray(rest) - p)))
        err = max(err, abs(rest.pop(k) - p) / max(1.0, abs(p)))
    return err


# ----------------------------------------------------------------------------- place


@pytest.mark.parametrize("n, m, n_pairs", [(3, 1, 1), (4, 2, 1), (6, 2, 2)])
def test_place_matches_python_control(n, m, n_pairs):
    rng = np.random.default_rng(10 * n + m)
    for trial in range(4):
        A, B = random_system(rng, n, m)
        poles = random_poles(rng, n, n_pairs if trial % 2 else 0)
        K = place(A, B, poles)
        assert K.shape == (m, n) and K.dtype == jnp.float64
        Kc = control.place(A, B, poles)
        err, err_c = eig_error(A, B, K, poles), eig_error(A, B, Kc, poles)
        assert err <= 10 * err_c + 1e-11, (err, err_c)
        if m == 1:  # single input: K is unique
            np.testing.assert_allclose(K, Kc, rtol=1e-7, atol=1e-9)


def test_place_repeated_poles_up_to_rank_b():
    rng = np.random.default_rng(3)
    A, B = random_system(rng, 4, 2)
    for poles in ([-1.0, -1.0, -2.0, -2.0], [-1 + 1j, -1 - 1j, -1 + 1j, -1 - 1j]):
        K = place(A, B, np.asarray(poles))
        assert eig_error(A, B, K, poles) < 1e-7
        # diagonalisable closed loop: a full set of eigenvectors
        assert np.linalg.matrix_rank(np.linalg.eig(A - B @ np.asarray(K))[1], tol=1e-6) == 4
    with pytest.raises(ValueError, match="poles"):
        place(A, B, np.array([-1.0, -1.0, -1.0, -2.0]))  # multiplicity 3 > rank B = 2


def test_place_double_integrator_is_the_pd_design():
    # joint as a double integrator: u = -K x with K = [omega_n^2, 2 zeta omega_n]
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    zeta, wn = 0.6, 5.0
    p = -zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)
    np.testing.assert_allclose(place(A, B, np.array([p, np.conj(p)])), [[wn**2, 2 * zeta * wn]], rtol=1e-12)


def test_place_grad_and_vmap_wrt_poles():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    # K = [p1 p2, -(p1 + p2)]: dK0/dp1 = p2, dK1/dp1 = -1
    jac = jax.jit(jax.jacrev(lambda p: place(A, B, p)))(jnp.array([-2.0, -3.0]))
    np.testing.assert_allclose(jac[0], [[-3.0, -2.0], [-1.0, -1.0]], atol=1e-10)
    Ks = jax.jit(jax.vmap(lambda p: place(A, B, p)))(-jnp.array([[1.0, 2.0], [3.0, 4.0]]))
    np.testing.assert_allclose(Ks[:, 0], [[2.0, 3.0], [12.0, 7.0]], rtol=1e-12)


def test_place_mimo_derivative_keeps_the_poles():
    """For m > 1 K is not unique; the derivative must still move the poles as requested."""
    rng = np.random.default_rng(5)
    A, B = random_system(rng, 4, 2)
    p = jnp.array([-1.0, -2.0, -3.0, -4.0])
    dp = jnp.array([0.3, -0.2, 0.5, 0.1])
    K, dK = jax.jit(lambda p, dp: jax.jvp(lambda p: place(A, B, p), (p,), (dp,)))(p, dp)
    h = 1e-5
    first_order = np.asarray(K) + h * np.asarray(dK)
    zeroth_order = np.asarray(K)
    target = np.asarray(p + h * dp)
    assert eig_error(A, B, first_order, target) < 1e-8  # O(h^2)
    assert eig_error(A, B, zeroth_order, target) > 1e-6  # O(h)


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.ones((2, 3)), np.ones((2, 1)), [-1.0, -2.0]), "A"),
        ((np.eye(2), np.ones((3, 1)), [-1.0, -2.0]), "B"),
        ((np.eye(2), np.ones((2, 1)), [-1.0, -2.0, -3.0]), "poles"),
        ((np.eye(2), np.array([[1.0], [np.nan]]), [-1.0, -2.0]), "B"),
        ((np.diag([1.0, 2.0]), np.array([[1.0], [0.0]]), [-1.0, -2.0]), "not controllable"),
        ((np.zeros((2, 2)), np.array([[1.0, 2.0], [1.0, 2.0]]), [-1.0, -2.0]), "B must have full column rank"),
        ((np.eye(2) * 0.1, np.eye(2), [-1 + 1j, -2 - 1j]), "conjugate"),
    ],
)
def test_place_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        place(*args)


# ----------------------------------------------------------------------------- lqr


@pytest.mark.parametrize("n, m", [(2, 1), (4, 2), (6, 2)])
def test_lqr_matches_python_control(n, m):
    rng = np.random.default_rng(100 + n)
    for _ in range(3):
        A, B = random_system(rng, n, m)
        L = rng.standard_normal((n, n))
        Q = L @ L.T + 0.1 * np.eye(n)
        Lr = rng.standard_normal((m, m))
        R = Lr @ Lr.T + 0.5 * np.eye(m)
        K, P = lqr(A, B, Q, R)
        Kc, Pc, _ = control.lqr(A, B, Q, R)
        np.testing.assert_allclose(P, Pc, rtol=1e-8, atol=1e-10 * np.abs(Pc).max())
        np.testing.assert_allclose(K, Kc, rtol=1e-8, atol=1e-10 * np.abs(Kc).max())
        res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T) @ P + Q
        assert np.abs(res).max() < 1e-10 * max(1.0, np.abs(np.asarray(P)).max())
        assert np.all(np.linalg.eigvals(A - B @ np.asarray(K)).real < 0)


def test_lqr_double_integrator_closed_form():
    # A = [[0,1],[0,0]], B = [0,1], Q = diag(q, 0), R = r: K = [sqrt(q/r), sqrt(2 sqrt(q/r))]
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, _ = lqr(A, B, np.diag([4.0, 0.0]), np.array([[1.0]]))
    np.testing.assert_allclose(K, [[2.0, 2.0]], rtol=1e-12)


def _sym_dir(rng, k):
    D = rng.standard_normal((k, k))
    return D + D.T


def test_lqr_gradients_match_finite_differences():
    rng = np.random.default_rng(7)
    n, m = 3, 2
    A, B = random_system(rng, n, m)
    L = rng.standard_normal((n, n))
    Q = L @ L.T + np.eye(n)
    R = np.diag([1.0, 2.0]) + 0.3

    @jax.jit
    def f(A, B, Q, R):
        K, P = lqr(A, B, Q, R)
        return jnp.trace(P) + jnp.sum(K * jnp.arange(1.0, 1.0 + m * n).reshape(m, n))

    grads = jax.jit(jax.grad(f, argnums=(0, 1, 2, 3)))(A, B, Q, R)
    args = [A, B, Q, R]
    h = 1e-6
    for i in range(4):
        for _ in range(2):
            D = _sym_dir(rng, args[i].shape[0]) if i >= 2 else rng.standard_normal(args[i].shape)
            plus = [a + h * D if j == i else a for j, a in enumerate(args)]
            minus = [a - h * D if j == i else a for j, a in enumerate(args)]
            fd = (float(f(*plus)) - float(f(*minus))) / (2 * h)
            np.testing.assert_allclose(np.sum(np.asarray(grads[i]) * D), fd, rtol=1e-6, atol=1e-8)
    # forward mode agrees with reverse mode
    D = [rng.standard_normal(A.shape), rng.standard_normal(B.shape), _sym_dir(rng, n), _sym_dir(rng, m)]
    _, tangent = jax.jit(lambda a, d: jax.jvp(f, a, d))(tuple(args), tuple(D))
    np.testing.assert_allclose(tangent, sum(np.sum(np.asarray(g) * d) for g, d in zip(grads, D)), rtol=1e-9)


def test_lqr_jit_vmap():
    rng = np.random.default_rng(8)
    A, B = random_system(rng, 3, 2)
    weights = jnp.array([0.5, 1.0, 4.0])
    Ks = jax.jit(jax.vmap(lambda q: lqr(A, B, q * jnp.eye(3), jnp.eye(2)).K))(weights)
    for q, K in zip(np.asarray(weights), np.asarray(Ks)):
        np.testing.assert_allclose(K, control.lqr(A, B, q * np.eye(3), np.eye(2))[0], rtol=1e-8)


def test_float32():
    rng = np.random.default_rng(9)
    A, B = (x.astype(np.float32) for x in random_system(rng, 2, 1))
    K, P = lqr(A, B, np.eye(2, dtype=np.float32), np.eye(1, dtype=np.float32))
    assert K.dtype == jnp.float32 and P.dtype == jnp.float32
    Kc, Pc, _ = control.lqr(A.astype(float), B.astype(float), np.eye(2), np.eye(1))
    np.testing.assert_allclose(P, Pc, rtol=1e-4)
    Kp = place(A, B, np.array([-1.0, -2.0], np.float32))
    assert Kp.dtype == jnp.float32
    assert eig_error(A.astype(float), B.astype(float), np.asarray(Kp, float), [-1.0, -2.0]) < 1e-4


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.ones((2, 3)), np.ones((2, 1)), np.eye(2), np.eye(1)), "A"),
        ((np.eye(2), np.ones((3, 1)), np.eye(2), np.eye(1)), "B"),
        ((np.eye(2), np.ones((2, 1)), np.eye(3), np.eye(1)), "Q"),
        ((np.eye(2), np.ones((2, 1)), np.eye(2), -np.eye(1)), "R must be positive definite"),
        ((np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((1, 1))), "R must be positive definite"),
        ((np.eye(2), np.ones((2, 1)), np.array([[1.0, 1.0], [0.0, 1.0]]), np.eye(1)), "Q must be symmetric"),
        ((np.eye(2), np.ones((2, 1)), np.eye(2), np.full((1, 1), np.inf)), "R"),
        ((np.eye(2), np.array([[1.0], [0.0]]), np.eye(2), np.eye(1)), "stabilisable"),
    ],
)
def test_lqr_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        lqr(*args)


# ----------------------------------------------------------------------------- lyap


def test_lyap_matches_scipy_and_gradients():
    rng = np.random.default_rng(11)
    A = rng.standard_normal((3, 3)) - 3 * np.eye(3)
    L = rng.standard_normal((3, 3))
    Q = L @ L.T + np.eye(3)
    P = lyap(A, Q)
    np.testing.assert_allclose(P, scipy.linalg.solve_continuous_lyapunov(A.T, -Q), rtol=1e-10)
    np.testing.assert_allclose(A.T @ P + P @ A, -Q, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(np.asarray(P)) > 0)  # Hurwitz A, Q > 0 -> P > 0
    f = jax.jit(lambda A, Q: jnp.sum(lyap(A, Q) ** 2))
    gA, gQ = jax.jit(jax.grad(f, argnums=(0, 1)))(A, Q)
    h = 1e-6
    for g, i in ((gA, 0), (gQ, 1)):
        D = rng.standard_normal((3, 3))
        args_p = [A + h * D, Q] if i == 0 else [A, Q + h * D]
        args_m = [A - h * D, Q] if i == 0 else [A, Q - h * D]
        fd = (float(f(*args_p)) - float(f(*args_m))) / (2 * h)
        np.testing.assert_allclose(np.sum(np.asarray(g) * D), fd, rtol=1e-6)


def test_lyap_bad_input():
    with pytest.raises(ValueError, match="A"):
        lyap(np.ones((2, 3)), np.eye(2))
    with pytest.raises(ValueError, match="Q"):
        lyap(-np.eye(2), np.eye(3))
    with pytest.raises(ValueError, match="A has eigenvalues"):
        lyap(np.diag([1.0, -1.0]), np.eye(2))


# ----------------------------------------------------------------------------- rx60 equilibrium gains

# rx60 paper, "Simulation of the linear control": poles at -8 (Lambda1 = 16 I, Lambda2 = 64 I)
K1_PRINTED = np.array(
    [[-496.5120, 2.5812, 0.1257], [0.8304, -422.8159, -35.0276], [0.1257, -35.0276, -38.4448]]
)
K2_PRINTED = np.array([[-124.1280, 0.6453, 0.0314], [0.2076, -99.5102, -8.7569], [0.0314, -8.7569, -9.6112]])


def test_equilibrium_gains_reproduce_rx60_printed_k1_k2():
    # K2 = -J Lambda1 and K1 = -J Lambda2 + dG/dtheta with Lambda1 = 16, Lambda2 = 64 imply
    # J = -K2/16 and dG/dtheta = K1 + 64 J; the design must return the printed numbers.
    J = -K2_PRINTED / 16.0
    dGdq = K1_PRINTED + 64.0 * J
    K1, K2 = equilibrium_gains(J, dGdq, -8.0)
    np.testing.assert_array_equal(np.round(np.asarray(K1), 4), K1_PRINTED)
    np.testing.assert_array_equal(np.round(np.asarray(K2), 4), K2_PRINTED)
    K1b, K2b = equilibrium_gains(J, dGdq, jnp.full((3, 2), -8.0))
    np.testing.assert_allclose(K1b, K1)
    np.testing.assert_allclose(K2b, K2)


def test_equilibrium_gains_closed_loop_poles():
    # J phi'' + dG phi = K1 phi + K2 phi'  ->  [[0, I], [J^-1 (K1 - dG), J^-1 K2]]
    rng = np.random.default_rng(12)
    L = rng.standard_normal((3, 3))
    J = L @ L.T + 3 * np.eye(3)
    dGdq = rng.standard_normal((3, 3))
    poles = np.array([[-2.0, -5.0], [-1 + 3j, -1 - 3j], [-4.0, -4.0]])
    K1, K2 = equilibrium_gains(J, dGdq, poles)
    Acl = np.block([[np.zeros((3, 3)), np.eye(3)], [np.linalg.solve(J, K1 - dGdq), np.linalg.solve(J, K2)]])
    ev = np.linalg.eigvals(Acl)
    for p in poles.reshape(-1):
        assert np.min(np.abs(ev - p)) < 1e-6
    # differentiable w.r.t. the pole (d K2 / d p = J for a double pole p: K2 = 2 p J)
    dK2 = jax.jacobian(lambda p: equilibrium_gains(J, dGdq, p).k2)(-8.0)
    np.testing.assert_allclose(dK2, 2 * J, rtol=1e-12)
    batch = jax.jit(jax.vmap(lambda p: equilibrium_gains(J, dGdq, p).k1))(jnp.array([-2.0, -8.0]))
    np.testing.assert_allclose(batch[1], -64 * J + dGdq, rtol=1e-12)


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.ones((2, 3)), np.eye(2), -8.0), "J"),
        ((np.eye(2), np.eye(3), -8.0), "dGdq"),
        ((np.eye(2), np.eye(2), np.ones((3, 2))), "poles"),
        ((np.eye(2), np.eye(2), np.ones(2)), "poles"),
        ((np.eye(2), np.eye(2), np.nan), "poles"),
    ],
)
def test_equilibrium_gains_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        equilibrium_gains(*args)
