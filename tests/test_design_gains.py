"""Single-joint PD/PID gains, PID Routh–Hurwitz region, computed-torque gains (seed examples)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax.design import (
    PIDGains,
    computed_torque_gains,
    lambda_from_poles,
    pd_critical_kd,
    pd_critical_kp,
    pd_damping,
    pd_gains,
    pid_characteristic_polynomial,
    pid_gains,
    pid_ki_max,
    pid_stable,
    routh,
)

# lee-meen408 lecture 10: "M=0.5kgm2, m=1kg, r=0.1m, b=0.1Nms/rad"
M, B = 0.5, 0.1


def test_lecture10_critical_damping_kp9():
    # "For critical damping, what control gains should be used? If we choose k_P = 9, what
    # value should we choose for k_D?"  zeta = (k_D + b) / (2 sqrt(k_P M)) = 1
    kd = pd_critical_kd(M, B, 9.0)
    np.testing.assert_allclose(kd, 2 * np.sqrt(4.5) - 0.1, rtol=1e-14)
    assert round(float(kd), 4) == 4.1426
    zeta, wn = pd_damping(M, B, 9.0, kd)
    np.testing.assert_allclose([zeta, wn], [1.0, np.sqrt(18.0)], rtol=1e-14)


def test_lecture10_printed_pd_example():
    # "a PD controller with kd=2 and kp=2.205 Nm/rad for critical damping"
    np.testing.assert_allclose(pd_critical_kp(M, B, 2.0), 2.205, rtol=1e-14)
    np.testing.assert_allclose(pd_critical_kd(M, B, 2.205), 2.0, rtol=1e-14)


def test_pd_gains_place_the_poles():
    zeta, wn = 0.6, 7.0
    g = pd_gains(M, B, zeta, wn)
    roots = np.roots([M, float(g.kd) + B, float(g.kp)])
    np.testing.assert_allclose(np.abs(roots), wn, rtol=1e-12)
    np.testing.assert_allclose(-roots.real / np.abs(roots), zeta, rtol=1e-12)
    np.testing.assert_allclose(pd_damping(M, B, g.kp, g.kd), (zeta, wn), rtol=1e-12)


def test_computed_torque_gains_melchiorri_example():
    # melchiorri inverse dynamics example: kp = 100, kd = 14 (omega_n = 10, delta = 0.7)
    g = computed_torque_gains(0.7, 10.0, n=1)
    np.testing.assert_allclose(g.kp, [[100.0]])
    np.testing.assert_allclose(g.kd, [[14.0]])
    g = computed_torque_gains(jnp.array([0.7, 1.0, 0.5]), jnp.array([10.0, 4.0, 2.0]))
    np.testing.assert_allclose(g.kp, np.diag([100.0, 16.0, 4.0]))
    np.testing.assert_allclose(g.kd, np.diag([14.0, 8.0, 2.0]))
    with pytest.raises(ValueError, match="pass n"):
        computed_torque_gains(0.7, 10.0)
    with pytest.raises(ValueError, match="zeta"):
        computed_torque_gains(-0.7, 10.0, n=2)


def test_lambda_from_poles_rx60():
    # rx60 paper: poles at -8 -> Lambda1 = 16, Lambda2 = 64; at -4 -> 8, 16
    l1, l2 = lambda_from_poles(-8.0, 3)
    np.testing.assert_allclose(l1, [16.0] * 3)
    np.testing.assert_allclose(l2, [64.0] * 3)
    l1, l2 = lambda_from_poles(jnp.array([[-4.0, -4.0], [-1 + 2j, -1 - 2j]]))
    np.testing.assert_allclose(l1, [8.0, 2.0])
    np.testing.assert_allclose(l2, [16.0, 5.0])
    with pytest.raises(ValueError, match="poles"):
        lambda_from_poles(jnp.array([[-1 + 2j, -1 + 2j]]))
    with pytest.raises(ValueError, match="poles"):
        lambda_from_poles(jnp.ones((2, 3)))


def test_pid_gains_place_three_poles():
    zeta, wn, a = 0.7, 5.0, 3.0
    pair = -zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)
    poles = np.array([pair, np.conj(pair), -a])
    g = pid_gains(M, B, poles)
    char = pid_characteristic_polynomial(M, B, g)
    np.testing.assert_allclose(np.sort_complex(np.roots(char)), np.sort_complex(poles), rtol=1e-12)
    # (s^2 + 2 zeta wn s + wn^2)(s + a) times M
    np.testing.assert_allclose(
        [g.kd + B, g.kp, g.ki], [M * (2 * zeta * wn + a), M * (wn**2 + 2 * zeta * wn * a), M * wn**2 * a]
    )
    assert bool(pid_stable(M, B, g))
    assert float(g.ki) < float(pid_ki_max(M, B, g.kp, g.kd))


def test_pid_stability_region_matches_routh_and_roots():
    rng = np.random.default_rng(0)
    KP = rng.uniform(-1, 10, 400)
    KD = rng.uniform(-1, 5, 400)
    KI = rng.uniform(-1, 40, 400)
    gains = PIDGains(kp=jnp.asarray(KP), ki=jnp.asarray(KI), kd=jnp.asarray(KD))
    region = np.asarray(pid_stable(M, B, gains))
    char = pid_characteristic_polynomial(M, B, gains)
    by_routh = np.asarray(jax.vmap(routh)(char).stable)
    by_roots = np.array([np.all(np.roots(c).real < 0) for c in np.asarray(char)])
    assert region.any() and (~region).any()
    np.testing.assert_array_equal(region, by_roots)
    np.testing.assert_array_equal(by_routh, by_roots)


def test_pid_ki_max_is_marginal():
    # at K_I = (b + K_D) K_P / M the cubic has a pair on the imaginary axis
    KP, KD = 4.0, 1.0
    g = PIDGains(kp=KP, ki=pid_ki_max(M, B, KP, KD), kd=KD)
    res = routh(pid_characteristic_polynomial(M, B, g))
    assert int(res.n_imag) == 2 and int(res.n_rhp) == 0 and bool(res.marginal)


def test_jit_vmap_grad_of_gain_designs():
    # pd_gains: d k_P / d omega_n = 2 M omega_n, d k_D / d zeta = 2 omega_n M
    np.testing.assert_allclose(jax.grad(lambda w: pd_gains(M, B, 0.7, w).kp)(3.0), 2 * M * 3.0)
    np.testing.assert_allclose(jax.grad(lambda z: pd_gains(M, B, z, 3.0).kd)(0.7), 2 * 3.0 * M)
    g = jax.jit(jax.vmap(lambda w: pd_gains(M, B, 1.0, w)))(jnp.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(g.kp, M * np.array([1.0, 4.0, 9.0]))

    def ki(zeta, wn, a):
        pair = -zeta * wn + 1j * wn * jnp.sqrt(1 - zeta**2)
        return pid_gains(M, B, jnp.stack([pair, jnp.conj(pair), -a + 0j])).ki

    # K_I = M wn^2 a
    grads = jax.jit(jax.grad(ki, argnums=(0, 1, 2)))(0.7, 5.0, 3.0)
    np.testing.assert_allclose(grads, [0.0, 2 * M * 5.0 * 3.0, M * 25.0], atol=1e-12)
    kp = jax.vmap(lambda p: pid_gains(M, B, p).kp)(-jnp.array([[1.0, 2.0, 3.0], [2.0, 2.0, 2.0]]))
    np.testing.assert_allclose(kp, M * np.array([11.0, 12.0]))
    dK = jax.jacobian(lambda w: computed_torque_gains(0.5, w).kd)(jnp.array([1.0, 2.0]))
    assert dK.shape == (2, 2, 2)
    np.testing.assert_allclose(dK[1, 1, 1], 1.0)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: pd_gains(-1.0, B, 0.7, 3.0), "M"),
        (lambda: pd_gains(M, B, 0.7, np.nan), "omega_n"),
        (lambda: pd_gains(M, B, 0.0, 3.0), "zeta"),
        (lambda: pd_critical_kd(M, B, -9.0), "KP"),
        (lambda: pd_critical_kp(M, B, -1.0), "KD"),
        (lambda: pid_gains(M, B, [-1.0, -2.0]), "poles"),
        (lambda: pid_gains(M, B, [-1.0, -2.0, 3.0]), "poles"),
        (lambda: pid_gains(M, B, [-1 + 1j, -1 + 1j, -2.0]), "poles"),
        (lambda: pid_gains(M, np.inf, [-1.0, -2.0, -3.0]), "b"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
