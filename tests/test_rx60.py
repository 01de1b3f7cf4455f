"""The RX-60 plant against the seed paper's printed K1, K2, A, B (section III, θeq = 45° x 3).

K2 = -16 J(θeq) and K1 = -64 J(θeq) + dG/dθ are printed to 4 decimals, so the model must
reproduce every entry to 5e-5, except the (1,2)/(2,1) pair where the paper's J is not
symmetric: there the model holds the pair's mean and the residual is the documented one.
The fit itself (experiments/fit_rx60.py) is not rerun here.
"""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import dynamics

from robjax.plants import _rx60 as RX  # noqa: E402  (module internals: fit data, paper matrices)
from robjax.plants.chain import SerialChain, triangle_inequality_violations

PRINTED = 5e-5  # half of the last printed digit
PAIR = [(0, 1), (1, 0)]  # the asymmetric pair of the paper's J (0-based)


@pytest.fixture(scope="module")
def plant():
    return RX.rx60()


@pytest.fixture(scope="module")
def fit():
    return RX.load_fit()


@pytest.fixture(scope="module")
def at_eq(plant):
    q = jnp.asarray(RX.THETA_EQ)
    M = np.asarray(dynamics.mass_matrix(plant, q))
    dG = np.asarray(jax.jacfwd(lambda x: dynamics.gravity(plant, x))(q))
    return M, dG


def _symmetric_entries():
    return [(i, j) for i in range(3) for j in range(3) if (i, j) not in PAIR]


# ------------------------------------------------------------------ the paper's constants
def test_constants_transcribe_the_paper():
    np.testing.assert_allclose(RX.THETA_EQ, np.pi / 4 * np.ones(3))
    # K1 = 4 K2 wherever dG/dθ vanishes: a check on the transcription of both matrices
    for i, j in [(0, 0), (0, 1), (1, 0), (1, 2), (2, 1), (2, 2)]:
        assert abs(RX.PAPER_K1[i, j] - 4 * RX.PAPER_K2[i, j]) < 1e-9
    # the printed A and B are the linearisation of the paper's own (asymmetric) J
    # (with dG/dθ's 1e-4 rounding artefacts in (1,3)/(3,1) dropped: the paper's is diagonal)
    Jinv = np.linalg.inv(RX.IMPLIED_J)
    dG = np.diag(np.diag(RX.IMPLIED_DG))
    np.testing.assert_allclose(RX.PAPER_B[3:], Jinv, atol=PRINTED)
    np.testing.assert_allclose(RX.PAPER_A[3:, :3], -Jinv @ dG, atol=PRINTED)
    np.testing.assert_array_equal(RX.PAPER_A[:3], np.hstack([np.zeros((3, 3)), np.eye(3)]))
    np.testing.assert_array_equal(RX.PAPER_A[3:, 3:], 0.0)
    np.testing.assert_array_equal(RX.PAPER_B[:3], 0.0)


def test_implied_values():
    """J = -K2/16 is asymmetric only in (1,2)/(2,1); dG/dθ = diag(0, -24.775, 0)."""
    J, dG = RX.IMPLIED_J, RX.IMPLIED_DG
    assert abs(J[0, 1] - J[1, 0]) > 0.02
    for i, j in [(0, 2), (1, 2)]:
        assert J[i, j] == J[j, i]
    expected = np.diag([0.0, -24.7751, 0.0])
    np.testing.assert_allclose(dG, expected, atol=1.01e-4)  # K1_13 - 4 K2_13 = 1e-4 (rounding)


# ------------------------------------------------------------------ the fitted model
def test_mass_matrix_reproduces_K2(plant, at_eq, fit):
    M, _ = at_eq
    K2 = -RX.LAMBDA1 * M
    for i, j in _symmetric_entries():
        assert abs(K2[i, j] - RX.PAPER_K2[i, j]) <= PRINTED, (i, j, K2[i, j])
    # the asymmetric pair: the model holds the mean, residual ±(0.6453 - 0.2076)/2
    mean = 0.5 * (RX.PAPER_K2[0, 1] + RX.PAPER_K2[1, 0])
    assert abs(K2[0, 1] - mean) <= PRINTED
    documented = np.asarray(fit["residual"]["K2"])
    for i, j in PAIR:
        assert K2[i, j] - RX.PAPER_K2[i, j] == pytest.approx(documented[i, j], abs=1e-9)
    assert documented[0, 1] == pytest.approx(-0.21885, abs=1e-4)
    assert documented[1, 0] == pytest.approx(0.21885, abs=1e-4)


def test_gravity_slope_reproduces_K1(plant, at_eq, fit):
    M, dG = at_eq
    K1 = -RX.LAMBDA2 * M + dG
    for i, j in _symmetric_entries():
        assert abs(K1[i, j] - RX.PAPER_K1[i, j]) <= PRINTED, (i, j, K1[i, j])
    documented = np.asarray(fit["residual"]["K1"])
    for i, j in PAIR:
        assert K1[i, j] - RX.PAPER_K1[i, j] == pytest.approx(documented[i, j], abs=1e-9)
    assert documented[0, 1] == pytest.approx(-0.8754, abs=1e-3)
    assert documented[1, 0] == pytest.approx(0.8754, abs=1e-3)


def test_gravity_structure(plant, at_eq):
    """Joint 1 vertical: G1 ≡ 0; G3 ~ sin(q2 + q3) has zero slope with the forearm level."""
    _, dG = at_eq
    np.testing.assert_allclose(dG[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(dG[:, 0], 0.0, atol=1e-12)
    assert abs(dG[2, 2]) < 1e-5 and abs(dG[1, 2]) < 1e-5
    assert dG[1, 1] == pytest.approx(RX.IMPLIED_DG[1, 1], abs=5 * PRINTED)
    np.testing.assert_allclose(dG, dG.T, atol=1e-12)  # a Hessian of the potential
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 3)
        g = np.asarray(dynamics.gravity(plant, jnp.asarray(q)))
        assert abs(g[0]) < 1e-12
        # upright forearm (q2 + q3 = 0): the forearm COM is on its axis (to 4e-8 m), so
        # joint 3 carries (almost) no gravity torque
        q_up = np.array([q[0], q[1], -q[1]])
        g_up = np.asarray(dynamics.gravity(plant, jnp.asarray(q_up)))
        assert abs(g_up[2]) < 1e-5


def test_linearisation_against_printed_A_B(at_eq, fit):
    """The model's A, B differ from the printed ones only through the asymmetric J12/J21."""
    M, dG = at_eq
    Minv = np.linalg.inv(M)
    A_low, B_low = -Minv @ dG, Minv
    np.testing.assert_allclose(A_low, np.asarray(fit["model"]["A"])[3:, :3], atol=1e-9)
    np.testing.assert_allclose(B_low, np.asarray(fit["model"]["B"])[3:], atol=1e-9)
    np.testing.assert_allclose(np.asarray(fit["residual"]["A"])[3:, :3],
                               A_low - RX.PAPER_A[3:, :3], atol=1e-9)
    np.testing.assert_allclose(np.asarray(fit["residual"]["B"])[3:],
                               B_low - RX.PAPER_B[3:], atol=1e-9)
    # documented size of the disagreement: B to 4e-4, A to 8e-3 (A(4,2) = 24.8 B(4,2))
    assert np.abs(B_low - RX.PAPER_B[3:]).max() < 4e-4
    assert np.abs(A_low - RX.PAPER_A[3:, :3]).max() < 8e-3
    # the entries of B far from the pair agree to the printed digits
    for i, j in [(0, 0), (1, 1), (2, 2), (1, 2), (2, 1)]:
        assert abs(B_low[i, j] - RX.PAPER_B[3 + i, j]) < 1e-4


# ------------------------------------------------------------------ physical validity
def test_physically_valid(plant):
    m = np.asarray(plant.mass)
    assert np.all(m > 0)
    assert triangle_inequality_violations(plant) == []
    for I in np.asarray(plant.inertia):
        np.testing.assert_allclose(I, I.T, atol=1e-15)
        assert np.linalg.eigvalsh(I).min() > 0
    assert np.all(np.asarray(plant.motor_inertia) > 0)
    np.testing.assert_array_equal(np.asarray(plant.gear_ratio), 1.0)
    bounds = np.asarray(RX.COM_BOUNDS)
    com = np.asarray(plant.com)
    assert np.all(com >= bounds[..., 0]) and np.all(com <= bounds[..., 1])


def test_mass_matrix_spd_at_random_q(plant):
    rng = np.random.default_rng(1)
    M_of = jax.jit(lambda q: dynamics.mass_matrix(plant, q))
    for _ in range(20):
        M = np.asarray(M_of(jnp.asarray(rng.uniform(-np.pi, np.pi, 3))))
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0.1


# ------------------------------------------------------------------ kinematics and API
def test_kinematics_public_dimensions(plant):
    T0 = np.asarray(dynamics.forward_kinematics(plant, jnp.zeros(3)))
    # upright at zero: wrist centre 0.341 + 0.290 + 0.310 above the floor, 49 mm aside
    np.testing.assert_allclose(T0[:3, 3], [0.0, 0.049, 0.941], atol=1e-12)
    q = jnp.asarray(RX.THETA_EQ)
    _, ps, axes, _ = plant.link_frames(q)
    ps = np.asarray(ps)
    wrist = np.asarray(dynamics.forward_kinematics(plant, q))[:3, 3]
    shoulder, elbow = ps[2], ps[3]
    np.testing.assert_allclose(shoulder, [0.0, 0.0, 0.341], atol=1e-12)
    lateral = np.asarray(axes[1])
    along = elbow - shoulder
    assert np.dot(along, lateral) == pytest.approx(0.049)
    assert np.linalg.norm(along - np.dot(along, lateral) * lateral) == pytest.approx(0.290)
    assert np.linalg.norm(wrist - elbow) == pytest.approx(0.310)
    assert wrist[2] == pytest.approx(elbow[2])  # forearm level at θeq (q2 + q3 = 90°)
    np.testing.assert_allclose(np.asarray(axes[0]), [0.0, 0.0, 1.0], atol=1e-12)


def test_json_loads_and_matches(plant, fit):
    assert isinstance(plant, SerialChain) and plant.name == "rx60"
    assert plant.convention == "modified" and plant.dof == 3
    p = fit["parameters"]
    np.testing.assert_array_equal(np.asarray(plant.mass), p["mass"])
    np.testing.assert_array_equal(np.asarray(plant.com), p["com"])
    np.testing.assert_array_equal(np.asarray(plant.inertia), p["inertia"])
    np.testing.assert_array_equal(np.asarray(plant.motor_inertia), p["armature"])
    kin = fit["kinematics"]
    np.testing.assert_allclose(np.asarray(plant.a), kin["a"])
    np.testing.assert_allclose(np.asarray(plant.d), kin["d"])
    np.testing.assert_allclose(np.asarray(plant.alpha), kin["alpha"])
    np.testing.assert_allclose(np.asarray(plant.offset), kin["offset"])
    for key, value in [("K1", RX.PAPER_K1), ("K2", RX.PAPER_K2), ("A", RX.PAPER_A),
                       ("B", RX.PAPER_B)]:
        np.testing.assert_array_equal(np.asarray(fit["paper"][key]), value)
    prov = fit["provenance"]
    for key in ("seed", "date", "method", "loss", "script"):
        assert prov[key]
    assert "rx60-computed-torque-linear-nonlinear" in prov["seed"]
    np.testing.assert_allclose(fit["theta_eq_rad"], RX.THETA_EQ)


def test_stored_model_matches_library(at_eq, fit):
    """The json's J, dG/dθ, K1, K2 and residuals are what the library computes now."""
    M, dG = at_eq
    model = fit["model"]
    np.testing.assert_allclose(M, model["J"], atol=1e-10)
    np.testing.assert_allclose(dG, model["dG_dtheta"], atol=1e-10)
    np.testing.assert_allclose(-RX.LAMBDA2 * M + dG - RX.PAPER_K1, fit["residual"]["K1"],
                               atol=1e-9)
    np.testing.assert_allclose(-RX.LAMBDA1 * M - RX.PAPER_K2, fit["residual"]["K2"], atol=1e-9)


def test_overrides(plant):
    heavy = RX.rx60(payload_mass=2.0, payload_com=(0.0, 0.31, 0.0))
    assert heavy.name == "rx60"
    q = jnp.asarray(RX.THETA_EQ)
    assert float(dynamics.mass_matrix(heavy, q)[1, 1]) > float(dynamics.mass_matrix(plant, q)[1, 1])
    custom = RX.rx60(name="rx60-variant", viscous=(1.0, 1.0, 1.0))
    assert custom.name == "rx60-variant"
    np.testing.assert_allclose(np.asarray(dynamics.friction(custom, jnp.ones(3))), 1.0)


def test_float32():
    with jax.enable_x64(False):
        p = RX.rx60()
        q = jnp.asarray(RX.THETA_EQ, dtype=jnp.float32)
        M = dynamics.mass_matrix(p, q)
        assert M.dtype == jnp.float32
        np.testing.assert_allclose(np.asarray(M), -RX.PAPER_K2 / 16, atol=2e-2)
        assert np.linalg.eigvalsh(np.asarray(M, dtype=float)).min() > 0


def test_pytree_roundtrip(plant):
    leaves, tree = jax.tree_util.tree_flatten(plant)
    again = jax.tree_util.tree_unflatten(tree, leaves)
    assert dataclasses.asdict(again).keys() == dataclasses.asdict(plant).keys()
    batched = jax.vmap(lambda s: dataclasses.replace(plant, mass=plant.mass * s).mass)(
        jnp.array([1.0, 2.0])
    )
    assert batched.shape == (2, 3)
