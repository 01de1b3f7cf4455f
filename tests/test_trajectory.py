"""Properties of robjax.trajectory (Taghirad ch. 6, trajectory planning).

Compile budget: evaluations go through one shared jitted evaluator (``ev``), shape
checks use ``jax.eval_shape`` (no compile), and derivative / gradient checks
compile one function per trajectory type.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from robjax import trajectory as tr

Q0 = np.array([0.1, -0.4])
QF = np.array([1.3, 0.2])
TF = 2.0

_EV = jax.jit(lambda traj, t: traj(t))


def ev(traj, t):
    """traj(t) as NumPy arrays through one jitted evaluator; t is flattened and padded to a
    power-of-two length (>= 8) so that few shapes, hence few compiles, occur."""
    t = np.asarray(t, dtype=np.float64)
    n = t.size
    size = max(8, 1 << (n - 1).bit_length())
    flat = np.zeros(size)
    flat[:n] = t.ravel()
    out = _EV(traj, jnp.asarray(flat))
    return [np.asarray(x)[:n].reshape(t.shape + x.shape[1:]) for x in out]


_PLAN = jax.jit(lambda p: (p.tf, p.tb, p.v))


def plan(traj):
    """(tf, tb, v) of a Trapezoidal, compiled once per shape."""
    return [np.asarray(x) for x in _PLAN(traj)]


def _all_trajectories():
    """name -> (trajectory, 3 interior times away from switching points, (t_start, t_end))."""
    h = QF - Q0
    traps = tr.trapezoidal(Q0, QF, vmax=np.array([1.0, 0.5]), amax=np.array([2.0, 4.0]))
    return {
        "cubic": (tr.cubic(Q0, QF, TF, v0=[0.2, 0.0], vf=[0.0, -0.3]), [0.3, 1.1, 1.7], (0.0, TF)),
        "quintic": (
            tr.quintic(Q0, QF, TF, v0=[0.2, 0.0], vf=[0.0, -0.3], a0=[0.5, 0.0], af=[0.0, 1.0]),
            [0.3, 1.1, 1.7],
            (0.0, TF),
        ),
        "lspb": (tr.lspb(Q0, QF, TF, v=1.5 * h / TF), [0.2, 1.0, 1.85], (0.0, TF)),
        "trapezoidal": (traps, [0.1, 0.8, 1.5], (0.0, None)),  # tf = 1.2 / 1 + 1 / 2 = 1.7
        "via_points": (
            tr.via_points(
                [0.0, 0.7, 1.5, 2.0], np.stack([Q0, [0.5, 0.3], [1.0, -0.1], QF]), v0=[0.1, 0.0]
            ),
            [0.3, 1.0, 1.8],
            (0.0, 2.0),
        ),
        "sinusoid": (
            tr.sinusoid([0.5, 0.2], 0.7, phase=[0.0, 1.0], offset=Q0), [0.0, 0.4, 3.0], None
        ),
        "step": (tr.step(QF, t0=0.5, q_initial=Q0), [0.2, 1.0, 2.0], None),
        "setpoint": (tr.setpoint(QF), [0.2, 1.0, 2.0], None),
    }


TRAJS = _all_trajectories()
NAMES = sorted(TRAJS)
POINT_TO_POINT = ["cubic", "quintic", "lspb", "trapezoidal", "via_points"]


# ---------------------------------------------------------------- seed check
def test_seed_cubic_example_15_to_75_deg_in_3s():
    """Taghirad ch. 6 slide 12: theta(t) = 15 + 20 t^2 - 4.44 t^3, thetadot = 40 t - 13.33 t^2,
    thetaddot = 40 - 26.66 t (the slide truncates -26.666... to -26.66)."""
    traj = tr.cubic(15, 75, 3)
    c = np.asarray(traj.coefficients())
    assert c.shape == (4,)
    np.testing.assert_allclose(c[:3], [15.0, 0.0, 20.0], atol=1e-12)
    assert round(c[3], 2) == -4.44
    np.testing.assert_allclose(c[3], -40.0 / 9.0, rtol=1e-12)
    assert round(2 * c[2], 2) == 40.0 and round(3 * c[3], 2) == -13.33
    assert abs(6 * c[3] - -26.66) < 0.01
    t = np.linspace(0.0, 3.0, 7)
    q, qd, qdd = ev(traj, t)
    np.testing.assert_allclose(q, 15 + 20 * t**2 - 40 / 9 * t**3, rtol=1e-12)
    np.testing.assert_allclose(qd, 40 * t - 40 / 3 * t**2, atol=1e-12)
    np.testing.assert_allclose(qdd, 40 - 80 / 3 * t, atol=1e-12)
    assert q[-1] == pytest.approx(75.0) and qd[-1] == pytest.approx(0.0, abs=1e-12)
    assert qdd[0] != 0.0 and qdd[-1] != 0.0  # "the acceleration is not zero at the start and end"


# ------------------------------------------------------- boundary conditions
def test_cubic_and_quintic_boundary_conditions():
    q, qd, _ = ev(TRAJS["cubic"][0], [0.0, TF])
    np.testing.assert_allclose(q, [Q0, QF], atol=1e-12)
    np.testing.assert_allclose(qd, [[0.2, 0.0], [0.0, -0.3]], atol=1e-12)
    q, qd, qdd = ev(TRAJS["quintic"][0], [0.0, TF])
    np.testing.assert_allclose(q, [Q0, QF], atol=1e-12)
    np.testing.assert_allclose(qd, [[0.2, 0.0], [0.0, -0.3]], atol=1e-12)
    np.testing.assert_allclose(qdd, [[0.5, 0.0], [0.0, 1.0]], atol=1e-12)
    # rest-to-rest default: the quintic's acceleration vanishes at both ends too
    _, qd, qdd = ev(tr.quintic(Q0, QF, TF), [0.0, TF])
    np.testing.assert_allclose(qd, 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd, 0.0, atol=1e-12)


_DERIVS = jax.jit(
    lambda traj, ts: (
        jax.vmap(jax.jacfwd(lambda s: traj(s)[0]))(ts),
        jax.vmap(jax.jacfwd(lambda s: traj(s)[1]))(ts),
        traj(ts),
    )
)


@pytest.mark.parametrize("name", NAMES)
def test_qd_and_qdd_are_time_derivatives(name):
    traj, ts, _ = TRAJS[name]
    dq, dqd, (_, qd, qdd) = _DERIVS(traj, jnp.asarray(ts, jnp.float64))
    np.testing.assert_allclose(dq, qd, atol=1e-10)
    np.testing.assert_allclose(dqd, qdd, atol=1e-10)


@pytest.mark.parametrize("name", POINT_TO_POINT)
def test_holds_initial_before_start_and_final_after_end(name):
    traj, _, (t0, t1) = TRAJS[name]
    if name == "trapezoidal":
        t1 = float(plan(traj)[0])
    q, qd, qdd = ev(traj, [t0 - 1.0, t0 - 1e-3, t0, t1, t1 + 1e-3, t1 + 5.0])
    np.testing.assert_allclose(q[:3], [Q0] * 3, atol=1e-12)
    np.testing.assert_allclose(q[3:], [QF] * 3, atol=1e-12)
    for x in (qd, qdd):
        assert np.all(x[[0, 1, 4, 5]] == 0.0)


# ------------------------------------------------------------------- shapes
@pytest.mark.parametrize("name", NAMES)
def test_vector_shapes(name):
    traj, _, _ = TRAJS[name]
    for t, shape in ((0.3, (2,)), (jnp.linspace(0, 1, 5), (5, 2)), (jnp.ones((3, 4)), (3, 4, 2))):
        out = jax.eval_shape(traj, t)
        assert [o.shape for o in out] == [shape] * 3


def test_scalar_joint_has_no_joint_axis():
    ts = jnp.linspace(0.0, 1.0, 4)
    for traj in (
        tr.cubic(0.0, 1.0, 1.0),
        tr.quintic(0.0, 1.0, 1.0),
        tr.lspb(0.0, 1.0, 1.0, 1.5),
        tr.trapezoidal(0.0, 1.0, 1.0, 1.0),
        tr.via_points([0.0, 0.5, 1.0], [0.0, 2.0, 1.0]),
        tr.step(1.0),
        tr.setpoint(2.0),
        tr.sinusoid(1.0, 1.0),
    ):
        assert [o.shape for o in jax.eval_shape(traj, 0.5)] == [()] * 3
        assert [o.shape for o in jax.eval_shape(traj, ts)] == [(4,)] * 3
    q, _, _ = ev(tr.lspb(0.0, 1.0, 1.0, 1.5), [0.0, 1.0])
    np.testing.assert_allclose(q, [0.0, 1.0], atol=1e-12)


def test_scalar_parameters_broadcast_against_vectors():
    traj = tr.cubic(0.0, QF, TF)  # scalar q0 broadcast to the joints of qf
    assert traj.q0.shape == (2,)
    q, _, _ = ev(traj, [0.0, TF])
    np.testing.assert_allclose(q, [[0.0, 0.0], QF], atol=1e-12)


# ------------------------------------------------------------- via points
def test_via_points_is_the_clamped_spline_with_continuous_qd_qdd():
    times = np.array([0.0, 0.7, 1.5, 2.0, 3.1])
    pts = np.array([[0.0, 1.0], [0.5, 0.2], [1.2, 0.4], [0.9, -0.5], [1.0, 0.0]])
    v0, vf = np.array([0.3, -0.2]), np.array([0.0, 0.4])
    traj = tr.via_points(times, pts, v0=v0, vf=vf)
    d = 1e-7
    ts = np.concatenate([times, times[1:-1] - d, times[1:-1] + d, np.linspace(0.05, 3.05, 6)])
    q, qd, qdd = ev(traj, ts)
    np.testing.assert_allclose(q[:5], pts, atol=1e-12)  # passes through every via point
    np.testing.assert_allclose(qd[0], v0, atol=1e-12)
    np.testing.assert_allclose(qd[4], vf, atol=1e-12)
    left, right = slice(5, 8), slice(8, 11)  # one-sided limits at the interior knots
    for x in (q, qd, qdd):
        np.testing.assert_allclose(x[left], x[right], atol=1e-5)
    np.testing.assert_allclose(qd[1:4], np.asarray(traj.velocities())[1:4], atol=1e-12)
    # ... and it is the clamped cubic spline
    ref = CubicSpline(times, pts, bc_type=((1, v0), (1, vf)))
    np.testing.assert_allclose(q, ref(ts), atol=1e-10)
    np.testing.assert_allclose(qd, ref(ts, 1), atol=1e-10)
    np.testing.assert_allclose(qdd, ref(ts, 2), atol=1e-8)


def test_via_points_two_points_is_the_cubic():
    a = tr.via_points([0.0, TF], np.stack([Q0, QF]), v0=[0.2, 0.0], vf=[0.0, -0.3])
    ts = [0.3, 1.1, 1.7]
    for x, y in zip(ev(a, ts), ev(TRAJS["cubic"][0], ts)):
        np.testing.assert_allclose(x, y, atol=1e-12)


# -------------------------------------------------------------------- LSPB
def test_lspb_blend_time_plateau_and_blends():
    h = QF - Q0
    v = 1.5 * h / TF
    traj = TRAJS["lspb"][0]
    tb = np.asarray(traj.tb)
    np.testing.assert_allclose(tb, (Q0 - QF + v * TF) / v, rtol=1e-12)  # tb = (q0 - qf + v tf)/v
    np.testing.assert_allclose(tb, TF / 3.0, rtol=1e-12)
    np.testing.assert_allclose(traj.acceleration, v / tb, rtol=1e-12)
    tb0 = float(tb[0])
    plateau = np.linspace(tb0 + 1e-9, TF - tb0 - 1e-9, 5)
    blend = np.linspace(0.0, tb0 * 0.999, 5)
    q, qd, qdd = ev(traj, np.concatenate([plateau, blend, TF - blend, [tb0, 0.0, TF]]))
    P, B, D = slice(0, 5), slice(5, 10), slice(10, 15)
    np.testing.assert_allclose(qd[P], np.broadcast_to(v, (5, 2)), rtol=1e-12)  # plateau = v
    np.testing.assert_allclose(qdd[P], 0.0, atol=1e-12)
    np.testing.assert_allclose(q[P], Q0 + v * (plateau[:, None] - tb / 2), atol=1e-12)
    np.testing.assert_allclose(qdd[B], np.broadcast_to(v / tb, (5, 2)), rtol=1e-12)
    np.testing.assert_allclose(qdd[D], np.broadcast_to(-v / tb, (5, 2)), rtol=1e-12)
    np.testing.assert_allclose(qd[B], qd[D], atol=1e-12)  # symmetric blends
    # seed: q(tb) = (q0 + qf)/2 - v (tf/2 - tb)
    np.testing.assert_allclose(q[15], (Q0 + QF) / 2 - v * (TF / 2 - tb), atol=1e-12)
    np.testing.assert_allclose(q[16:], [Q0, QF], atol=1e-12)
    np.testing.assert_allclose(qd[16:], 0.0, atol=1e-12)


def test_lspb_triangular_limit_and_zero_motion_joint():
    traj = tr.lspb([0.0, 1.0], [2.0, 1.0], 2.0, [2.0, 0.0])  # |v| = 2|h|/tf, and a still joint
    np.testing.assert_allclose(traj.tb[0], 1.0, rtol=1e-12)
    q, qd, qdd = ev(traj, np.linspace(0.0, 2.0, 9))
    np.testing.assert_allclose(q[-1], [2.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(q[:, 1], 1.0)
    assert np.all(qd[:, 1] == 0) and np.all(qdd[:, 1] == 0)
    np.testing.assert_allclose(qd[4, 0], 2.0)  # peak velocity at tf/2 is v


@pytest.mark.parametrize(
    "q0, qf, v, match",
    [
        (15.0, 75.0, 10.0, r"20 < v <= 40"),  # too slow: tb would be negative
        (15.0, 75.0, 50.0, r"20 < v <= 40"),  # too fast: tb > tf/2, blends overlap
        (15.0, 75.0, -30.0, r"sign of qf - q0"),
        (75.0, 15.0, 30.0, r"-40 <= v < -20"),
        (1.0, 1.0, 0.5, r"qf == q0"),
    ],
)
def test_lspb_infeasible_velocity(q0, qf, v, match):
    with pytest.raises(ValueError, match=match):
        tr.lspb(q0, qf, 3.0, v)


def test_lspb_infeasible_names_the_joint():
    with pytest.raises(ValueError, match="joint 1"):
        tr.lspb([0.0, 0.0], [1.0, 1.0], 1.0, [1.5, 3.0])


# ------------------------------------------------------------- trapezoidal
def test_trapezoidal_saturated_is_minimum_time():
    d, vmax, amax = 3.0, 1.0, 2.0  # d >= vmax^2/amax: reaches vmax
    traj = tr.trapezoidal(0.5, 0.5 + d, vmax, amax)
    tf, tb, _ = plan(traj)
    assert tf == pytest.approx(d / vmax + vmax / amax, rel=1e-12)
    assert tb == pytest.approx(vmax / amax, rel=1e-12)
    q, qd, qdd = ev(traj, np.linspace(0.0, tf, 400))
    assert np.max(np.abs(qd)) == pytest.approx(vmax, rel=1e-12)  # cruises at vmax
    assert np.max(np.abs(qdd)) == pytest.approx(amax, rel=1e-12)  # blends at amax
    assert q[-1] == pytest.approx(0.5 + d)
    # minimum time: the farthest any rest-to-rest motion with |qd| <= vmax, |qdd| <= amax
    # gets in time T is vmax (T - vmax/amax); at this tf that is exactly d
    assert vmax * (tf - vmax / amax) == pytest.approx(d, rel=1e-12)


def test_trapezoidal_unsaturated_falls_back_to_minimum_time_triangle():
    d, vmax, amax = 0.5, 2.0, 2.0  # d < vmax^2/amax: vmax never reached
    traj = tr.trapezoidal(0.0, -d, vmax, amax)
    tf, tb, v = plan(traj)
    assert tf == pytest.approx(2.0 * np.sqrt(d / amax), rel=1e-12)
    assert tb == pytest.approx(tf / 2, rel=1e-12)
    assert v == pytest.approx(-np.sqrt(d * amax), rel=1e-12) and abs(v) < vmax
    ts = np.linspace(0.0, tf, 400)  # even count: skips the switching instant tf/2
    q, qd, qdd = ev(traj, ts)
    assert np.max(np.abs(qd)) <= np.sqrt(d * amax) * (1 + 1e-12)
    np.testing.assert_allclose(np.abs(qdd), amax, rtol=1e-12)  # bang-bang throughout
    assert q[-1] == pytest.approx(-d)
    # minimum time under |qdd| <= amax: the farthest reachable rest-to-rest in T is amax T^2/4
    assert amax * tf**2 / 4 == pytest.approx(d, rel=1e-12)


def test_trapezoidal_multi_joint_synchronised_to_slowest():
    q0 = np.array([0.0, 1.0, 0.0, 2.0])
    qf = np.array([3.0, 0.5, 0.2, 2.0])  # last joint does not move
    vmax = np.array([1.0, 0.3, 2.0, 1.0])
    amax = np.array([2.0, 5.0, 1.0, 1.0])
    traj = tr.trapezoidal(q0, qf, vmax, amax)
    d = np.abs(qf - q0)
    solo = np.where(d * amax >= vmax**2, d / vmax + vmax / amax, 2 * np.sqrt(d / amax))
    T, tb, v = plan(traj)
    assert T == pytest.approx(solo.max(), rel=1e-12)
    ts = np.linspace(0.0, T, 400)
    q, qd, qdd = ev(traj, ts)
    assert np.all(np.abs(qd) <= vmax * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= amax * (1 + 1e-9))
    np.testing.assert_allclose(q[-1], qf, atol=1e-12)
    np.testing.assert_allclose(q[:, 3], 2.0)
    # the slowest joint runs its own minimum-time profile (it saturates vmax), the
    # others keep their amax during the blends and cruise below their vmax
    k = int(np.argmax(solo))
    assert abs(v[k]) == pytest.approx(min(vmax[k], np.sqrt(d[k] * amax[k])), rel=1e-12)
    np.testing.assert_allclose(np.abs(v[:3]) / tb[:3], amax[:3], rtol=1e-9)
    assert np.all(np.abs(v[:3]) <= vmax[:3])


def _central_fd(f, x, eps=1e-6):
    x = np.asarray(x, dtype=float)
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = eps
        g[i] = (float(f(jnp.asarray(x + e))) - float(f(jnp.asarray(x - e)))) / (2 * eps)
    return g


def test_trapezoidal_gradients_match_fd_including_triangular_slowest_joint():
    ts = jnp.array([0.1, 0.3, 0.55])

    def loss(qf, vmax, amax):  # joint 0 is the slowest and triangular (d amax < vmax^2)
        q, qd, _ = tr.trapezoidal(jnp.zeros(2), qf, vmax, amax)(ts)
        return jnp.sum(q * jnp.array([1.0, 2.0])) + 0.3 * jnp.sum(qd)

    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1, 2)))  # one compile for AD and FD
    args = (jnp.array([0.5, 0.1]), jnp.array([2.0, 2.0]), jnp.array([2.0, 3.0]))
    _, grads = vg(*args)
    for i, g in enumerate(grads):
        fd = _central_fd(lambda x: vg(*args[:i], x, *args[i + 1 :])[0], args[i])
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)


# ----------------------------------------------------------------- gradients
BUILD = {
    "cubic": lambda qf, tf: tr.cubic(Q0, qf, tf, v0=[0.2, 0.0]),
    "lspb": lambda qf, tf: tr.lspb(Q0, qf, tf, v=[0.9, 0.5]),
    "via_points": lambda qf, tf: tr.via_points(
        jnp.stack([0.0, 0.8, tf]), jnp.stack([jnp.asarray(Q0), jnp.array([0.6, 0.5]), qf])
    ),
}


@pytest.mark.parametrize("name", sorted(BUILD))
def test_grad_wrt_qf_and_tf_matches_finite_differences(name):
    ts = jnp.array([0.15, 0.9, 1.6, 2.5])
    w = jnp.array([1.0, -0.5])

    def loss(qf, tf):
        q, qd, qdd = BUILD[name](qf, tf)(ts)
        return jnp.sum((q + 0.3 * qd + 0.05 * qdd) * w)

    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))  # one compile for AD and FD
    qf, tf = jnp.asarray(QF), jnp.asarray(TF)
    _, (gq, gt) = vg(qf, tf)
    np.testing.assert_allclose(gq, _central_fd(lambda x: vg(x, tf)[0], qf), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(gt, _central_fd(lambda x: vg(qf, x)[0], tf), rtol=1e-6, atol=1e-8)
    assert abs(float(gt)) > 0


def test_grad_wrt_trajectory_pytree():
    traj = TRAJS["cubic"][0]
    g = jax.jit(jax.grad(lambda p: jnp.sum(p(jnp.array([0.5, 1.0]))[0])))(traj)
    assert isinstance(g, tr.Cubic)
    # q is affine in (q0, qf) with weights summing to 1 at each t: dL/dq0 + dL/dqf = 2 samples
    np.testing.assert_allclose(g.q0 + g.qf, 2.0, rtol=1e-12)


# ---------------------------------------------------------------- jit / vmap
def test_jit_and_vmap_over_batch_of_q0_and_over_a_batched_pytree():
    ts = jnp.array([0.3, 1.1, 1.7])
    batch = jnp.stack([jnp.asarray(Q0), jnp.asarray(Q0) + 0.2, jnp.zeros(2)])
    def traj_of(q0):
        return tr.cubic(q0, QF, TF, v0=[0.2, 0.0], vf=[0.0, -0.3])

    q, qd, qdd = jax.jit(jax.vmap(lambda q0: traj_of(q0)(ts)))(batch)
    assert q.shape == qd.shape == qdd.shape == (3, 3, 2)
    for b in range(3):
        ref = ev(traj_of(batch[b]), ts)
        for x, y in zip((q[b], qd[b], qdd[b]), ref):
            np.testing.assert_allclose(x, y, atol=1e-12)
    # a trajectory is a pytree: vmap over a batched one
    traj = TRAJS["lspb"][0]
    batched = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), traj)
    out = jax.jit(jax.vmap(lambda p: p(ts)[0]))(batched)
    np.testing.assert_allclose(out[1], ev(traj, ts)[0], atol=1e-12)


def test_value_checks_are_skipped_under_trace():
    # a negative tf inside jit is not concrete: no ValueError (and no crash)
    out = jax.jit(lambda tf: tr.cubic(0.0, 1.0, tf)(0.5)[0])(-1.0)
    assert out.shape == ()


# ------------------------------------------------------------------- float32
_F32 = jax.jit(
    lambda p32, p64, ts: (
        p32(ts),
        p64(ts.astype(jnp.float64)),
        jax.grad(lambda p: jnp.sum(p(ts)[0] + p(ts)[1]))(p32),
    )
)


@pytest.mark.parametrize("name", ["trapezoidal", "via_points"])
def test_float32(name):
    traj64 = TRAJS[name][0]
    traj32 = jax.tree_util.tree_map(lambda x: x.astype(jnp.float32), traj64)
    ts = jnp.linspace(-0.5, 2.9, 7, dtype=jnp.float32)
    out32, out64, g = _F32(traj32, traj64, ts)
    for a, b in zip(out32, out64):
        assert a.dtype == jnp.float32
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    leaves = jax.tree_util.tree_leaves(g)
    assert all(x.dtype == jnp.float32 and np.all(np.isfinite(x)) for x in leaves)


def test_float32_construction_keeps_float32():
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    for traj in (
        tr.cubic(f32(Q0), f32(QF), f32(TF)),  # Python-scalar defaults must not promote
        tr.quintic(f32(Q0), f32(QF), 2.0, v0=0.1),
        tr.lspb(f32(Q0), f32(QF), f32(TF), f32(1.5 * (QF - Q0) / TF)),
        tr.trapezoidal(f32(Q0), f32(QF), 1.0, 2.0),
        tr.via_points(f32([0.0, 1.0, 2.0]), f32(np.stack([Q0, [0.5, 0.5], QF]))),
    ):
        assert all(x.dtype == jnp.float32 for x in jax.tree_util.tree_leaves(traj))
        assert all(x.dtype == jnp.float32 for x in jax.eval_shape(traj, jnp.float32(0.7)))
        assert all(x.dtype == jnp.float32 for x in jax.eval_shape(traj, 1))  # integer t


# ---------------------------------------------------------- simple references
def test_step_setpoint_sinusoid_values():
    q, qd, qdd = ev(tr.step([1.0, 2.0], t0=0.5, q_initial=[-1.0, 0.0]), [0.0, 0.49, 0.5, 3.0])
    np.testing.assert_allclose(q, [[-1, 0], [-1, 0], [1, 2], [1, 2]])
    assert np.all(qd == 0) and np.all(qdd == 0)
    q, qd, qdd = ev(tr.setpoint([0.3, -0.2]), [-1.0, 0.0, 5.0])
    np.testing.assert_allclose(q, np.tile([0.3, -0.2], (3, 1)))
    assert np.all(qd == 0) and np.all(qdd == 0)
    q, qd, qdd = ev(tr.sinusoid(2.0, 0.25, phase=0.1, offset=1.0), 1.0)
    w = 2 * np.pi * 0.25
    assert q == pytest.approx(1.0 + 2.0 * np.sin(w + 0.1))
    assert qd == pytest.approx(2.0 * w * np.cos(w + 0.1))
    assert qdd == pytest.approx(-2.0 * w**2 * np.sin(w + 0.1))


# ------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: tr.cubic([0.0, np.nan], QF, TF), "q0 must be finite"),
        (lambda: tr.quintic(Q0, QF, np.inf), "tf must be finite"),
        (lambda: tr.cubic(Q0, QF, 0.0), "tf must be positive"),
        (lambda: tr.quintic(Q0, QF, -1.0), "tf must be positive"),
        (lambda: tr.lspb(Q0, QF, -2.0, [1.0, 1.0]), "tf must be positive"),
        (lambda: tr.cubic(Q0, [1.0, 2.0, 3.0], TF), "qf has shape"),
        (lambda: tr.quintic(Q0, QF, TF, af=[1.0, 2.0, 3.0]), "af has shape"),
        (lambda: tr.cubic("a", QF, TF), "q0 must be real numeric"),
        (lambda: tr.trapezoidal(Q0, QF, 0.0, 1.0), "vmax must be positive"),
        (lambda: tr.trapezoidal(Q0, QF, 1.0, [1.0, -1.0]), "amax must be positive"),
        (lambda: tr.trapezoidal(Q0, QF, [1.0, 1.0, 1.0], 1.0), "vmax has shape"),
        (lambda: tr.trapezoidal(Q0, [np.nan, 0.0], 1.0, 1.0), "qf must be finite"),
        (lambda: tr.via_points([0.0, 1.0, 1.0], [0.0, 1.0, 2.0]), "times must be strictly incr"),
        (lambda: tr.via_points([0.0, 2.0, 1.0], [0.0, 1.0, 2.0]), "times must be strictly incr"),
        (lambda: tr.via_points([0.0, 1.0], [0.0, 1.0, 2.0]), "points must have leading axis"),
        (lambda: tr.via_points([1.0], [0.0]), "times must be 1-D"),
        (lambda: tr.via_points([0, 1], [[0, 0], [1, 1]], v0=[1.0, 2.0, 3.0]), "v0 has shape"),
        (lambda: tr.via_points([0.0, np.nan], [0.0, 1.0]), "times must be finite"),
        (lambda: tr.step([1.0, 2.0], t0=[0.0, 1.0, 2.0]), "t0 has shape"),
        (lambda: tr.setpoint([np.inf]), "q must be finite"),
        (lambda: tr.sinusoid(1.0, -1.0), "frequency_hz must be non-negative"),
        (lambda: tr.sinusoid([1.0, 2.0], [1.0, 2.0, 3.0]), "frequency_hz has shape"),
    ],
)
def test_bad_input_raises_value_error_naming_argument(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("v", [0.3, 1.5, -0.7, 0.0])
def test_lspb_infeasible_velocity_under_jit_is_clamped_and_ends_at_qf(v):
    """Under jit the constructor cannot refuse an infeasible v (feasible: 0.5 < v <= 1 here):
    the cruise velocity is clamped, the motion still goes from q0 to qf in tf."""
    q0, qf, tf = 0.0, 1.0, 2.0
    f = jax.jit(lambda v, t: tr.lspb(q0, qf, tf, v)(t))
    q, qd, _ = f(v, jnp.asarray(tf))
    assert float(q) == pytest.approx(qf, abs=1e-12)
    q_grid = np.asarray(f(v, jnp.linspace(0.0, tf, 2001))[0])
    assert q_grid[0] == 0.0 and np.all(np.diff(q_grid) >= -1e-12)  # monotone, no jump back
    assert np.max(np.abs(np.diff(q_grid))) < 2e-3  # continuous (|v| <= 1 on a 1e-3 s grid)
    vc = float(jax.jit(lambda v: tr.lspb(q0, qf, tf, v).cruise_velocity)(v))
    assert 0.5 <= vc <= 1.0


def test_lspb_feasible_velocity_is_untouched_under_jit():
    f = jax.jit(lambda v, t: tr.lspb(0.0, 1.0, 2.0, v)(t))
    t = jnp.linspace(0.0, 2.0, 11)
    for a, b in zip(f(0.75, t), tr.lspb(0.0, 1.0, 2.0, 0.75)(t)):
        np.testing.assert_array_equal(a, b)
    g = jax.grad(lambda v: tr.lspb(0.0, 1.0, 2.0, v)(0.5)[0])(0.75)
    assert np.isfinite(g) and g != 0
