"""Property-based tests (hypothesis) of the dynamics identities and of the trajectories'
boundary conditions, over random configurations and random physical parameters.

Every plant structure is jitted once (``_identities``, cached by pytree structure); the
examples only change leaf values, so each extra example costs microseconds, not a compile.
Only the ``robjax.dynamics`` API is used.
"""
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robjax import dynamics as dyn
from robjax import plants
from robjax import trajectory as tr

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

unit = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
factor = st.floats(0.5, 2.0, allow_nan=False, allow_infinity=False)


def vec(n, lo=-1.0, hi=1.0):
    return st.lists(st.floats(lo, hi, allow_nan=False, allow_infinity=False),
                    min_size=n, max_size=n).map(lambda v: jnp.asarray(v, dtype=float))


# --- plants with random physical parameters --------------------------------------------
def _scara(mass, payload):
    return plants.serial_chain(
        a=[0.0, 0.4, 0.35], d=[0.3, 0.0, 0.0], alpha=[0.0, 0.0, np.pi], joint_types="RRP",
        convention="modified", mass=mass,
        com=[[0.2, 0.01, 0.0], [0.15, 0.0, 0.02], [0.0, 0.0, -0.1]],
        inertia=[[0.02, 0.03, 0.04, 0.001, 0.0, 0.002], [0.01, 0.02, 0.02, 0.0, 0.001, 0.0],
                 [0.005, 0.005, 0.001, 0.0, 0.0, 0.0]],
        motor_inertia=[1e-4, 1e-4, 1e-4], gear_ratio=[50.0, -40.0, 20.0],
        viscous=[1e-3, 1e-3, 1e-3], coulomb=[[0.1, -0.1], [0.05, -0.08], [0.2, -0.2]],
        payload_mass=payload, payload_com=[0.0, 0.0, 0.05], name="scara",
    )


_PUMA = plants.puma560()
_RX60 = plants.rx60()


def _scaled_masses(chain, f):
    """Link masses and inertias scaled by the factors f (a heavier link of the same shape)."""
    f = jnp.asarray(f)
    return dataclasses.replace(chain, mass=chain.mass * f, inertia=chain.inertia * f[:, None, None])


# name -> (dof, strategy of a plant, range of q)
PLANT_STRATEGIES = {
    "single_joint": (1, st.builds(
        lambda M, m, r, b: plants.single_joint(M=M, m=m, r=r, b=b),
        st.floats(0.05, 5.0), st.floats(0.0, 5.0), st.floats(0.01, 1.0), st.floats(0.0, 2.0)), 3.0),
    "scalar_nonlinear": (1, st.builds(
        lambda a0, a1f, c, k, d: plants.scalar_nonlinear(a0=a0, a1=a1f * a0, c=c, k=k, d=d),
        st.floats(0.5, 5.0), st.floats(-0.9, 0.9), st.floats(0.0, 2.0), st.floats(-1.0, 1.0),
        st.floats(0.0, 2.0)), 2.0),
    "planar2": (2, st.builds(
        lambda L, m, pm: plants.planar(2, lengths=L, masses=m, payload_mass=pm),
        vec(2, 0.2, 1.5), vec(2, 0.2, 5.0), st.floats(0.0, 2.0)), 3.0),
    "planar3": (3, st.builds(
        lambda L, m, pm: plants.planar(3, lengths=L, masses=m, payload_mass=pm),
        vec(3, 0.2, 1.5), vec(3, 0.2, 5.0), st.floats(0.0, 2.0)), 3.0),
    "puma560": (6, st.builds(lambda f: _scaled_masses(_PUMA, f), vec(6, 0.5, 2.0)), 3.0),
    "rx60": (3, st.builds(lambda f: _scaled_masses(_RX60, f), vec(3, 0.5, 2.0)), 3.0),
    "cartesian_parallel": (3, st.builds(
        lambda mp, ms, ml, md: plants.cartesian_parallel(platform_mass=mp, slider_mass=ms,
                                                         link_mass=ml, distal_mass=md),
        st.floats(0.2, 5.0), st.floats(0.1, 3.0), st.floats(0.05, 2.0), st.floats(0.05, 2.0)), 0.05),
    "scara_modified": (3, st.builds(_scara, vec(3, 0.2, 5.0), st.floats(0.0, 2.0)), 0.3),
}
MECHANICAL = [k for k in PLANT_STRATEGIES if k != "scalar_nonlinear"]  # ScalarNonlinear: no Lagrangian C


_REGRESSOR = {}


def _has_regressor(name, plant):
    if name not in _REGRESSOR:
        _REGRESSOR[name] = _try_regressor(plant)
    return _REGRESSOR[name]


def _try_regressor(plant):
    try:
        jax.eval_shape(lambda p: dyn.regressor(p, *(jnp.zeros(p.dof),) * 3), plant)
        dyn.inertial_parameters(plant)
        return True
    except (NotImplementedError, AttributeError):
        return False


@functools.partial(jax.jit, static_argnames=("regressor",))
def _identities(plant, q, qd, qdd, regressor=True):
    M = dyn.mass_matrix(plant, q)
    tau = dyn.inverse_dynamics(plant, q, qd, qdd)
    Mdot = jax.jvp(lambda x: dyn.mass_matrix(plant, x), (q,), (qd,))[1]
    out = dict(
        M=M,
        tau=tau,
        skew=qd @ (Mdot - 2.0 * dyn.coriolis(plant, q, qd)) @ qd,
        skew_scale=jnp.abs(qd) @ jnp.abs(Mdot) @ jnp.abs(qd),
        qdd_back=dyn.forward_dynamics(plant, q, qd, tau),
        g=dyn.gravity(plant, q),
        dVdq=jax.grad(lambda x: dyn.potential_energy(plant, x))(q),
    )
    if regressor:
        out["Ytheta"] = dyn.regressor(plant, q, qd, qdd) @ dyn.inertial_parameters(plant)
    return out


def _check(name, plant, q, qd, qdd):
    reg = _has_regressor(name, plant)
    out = jax.tree.map(np.asarray, _identities(plant, q, qd, qdd, regressor=reg))
    M, tau = out["M"], out["tau"]
    scale = np.abs(tau).max() + np.abs(M).max() + 1.0
    np.testing.assert_allclose(M, M.T, atol=1e-12 * np.abs(M).max())
    ev = np.linalg.eigvalsh(M)
    assert ev[0] > 1e-9 * ev[-1], f"{name}: M not positive definite, eigenvalues {ev}"
    cond = ev[-1] / ev[0]
    np.testing.assert_allclose(out["qdd_back"], np.asarray(qdd), atol=1e-10 * cond * (1 + np.abs(qdd).max()))
    np.testing.assert_allclose(out["dVdq"], out["g"], atol=1e-10 * scale)
    if name in MECHANICAL:
        assert abs(out["skew"]) <= 1e-10 * (out["skew_scale"] + 1.0), name
    if reg:
        np.testing.assert_allclose(out["Ytheta"], tau, atol=1e-10 * scale)


@pytest.mark.parametrize("name", list(PLANT_STRATEGIES))
def test_dynamics_identities_random_parameters_and_states(name):
    n, plant_strategy, q_range = PLANT_STRATEGIES[name]

    @SETTINGS
    @given(plant=plant_strategy, q=vec(n, -q_range, q_range), qd=vec(n, -2.0, 2.0),
           qdd=vec(n, -2.0, 2.0))
    def check(plant, q, qd, qdd):
        _check(name, plant, q, qd, qdd)

    check()


# --- trajectories: boundary conditions ---------------------------------------------------
@functools.lru_cache(maxsize=None)
def _evaluator(kind):
    """A jitted (params -> values at 0 and tf) per trajectory kind, built from traced params."""

    def ends(traj, tf):
        q0, qd0, qdd0 = traj(jnp.zeros(()))
        q1, qd1, qdd1 = traj(tf)
        return q0, qd0, qdd0, q1, qd1, qdd1

    if kind == "cubic":
        return jax.jit(lambda a, b, tf, v0, vf: ends(tr.cubic(a, b, tf, v0, vf), tf))
    if kind == "quintic":
        return jax.jit(lambda a, b, tf, v0, vf, a0, af: ends(tr.quintic(a, b, tf, v0, vf, a0, af), tf))
    if kind == "lspb":
        return jax.jit(lambda a, b, tf, v: ends(tr.lspb(a, b, tf, v), tf))
    if kind == "trapezoidal":
        def f(a, b, vmax, amax):
            t = tr.trapezoidal(a, b, vmax, amax)
            return ends(t, t.tf) + (t.tf,)
        return jax.jit(f)
    raise KeyError(kind)


def _close(x, y, tol=1e-9):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=tol * (1 + np.abs(np.asarray(y)).max()))


@SETTINGS
@given(q0=vec(3, -2, 2), qf=vec(3, -2, 2), tf=st.floats(0.2, 5.0), v0=vec(3), vf=vec(3))
def test_cubic_boundary_conditions(q0, qf, tf, v0, vf):
    a, va, _, b, vb, _ = _evaluator("cubic")(q0, qf, tf, v0, vf)
    _close(a, q0), _close(b, qf), _close(va, v0), _close(vb, vf)


@SETTINGS
@given(q0=vec(3, -2, 2), qf=vec(3, -2, 2), tf=st.floats(0.2, 5.0), v0=vec(3), vf=vec(3),
       a0=vec(3), af=vec(3))
def test_quintic_boundary_conditions(q0, qf, tf, v0, vf, a0, af):
    a, va, aa, b, vb, ab = _evaluator("quintic")(q0, qf, tf, v0, vf, a0, af)
    for x, y in ((a, q0), (b, qf), (va, v0), (vb, vf), (aa, a0), (ab, af)):
        _close(x, y, 1e-8)


@SETTINGS
@given(q0=vec(3, -2, 2), h=vec(3, 0.05, 2.0), sign=st.sampled_from([-1.0, 1.0]),
       tf=st.floats(0.2, 5.0), s=st.floats(0.02, 1.0))
def test_lspb_boundary_conditions(q0, h, sign, tf, s):
    """Rest to rest for any feasible v, |h|/tf < |v| <= 2|h|/tf, parametrised by s in (0, 1]."""
    qf = q0 + sign * h
    v = sign * (1.0 + s) * h / tf
    a, va, _, b, vb, _ = _evaluator("lspb")(q0, qf, tf, v)
    _close(a, q0), _close(b, qf), _close(va, 0.0), _close(vb, 0.0)


@SETTINGS
@given(q0=vec(3, -2, 2), qf=vec(3, -2, 2), vmax=vec(3, 0.2, 3.0), amax=vec(3, 0.2, 5.0))
def test_trapezoidal_boundary_conditions_and_limits(q0, qf, vmax, amax):
    a, va, _, b, vb, _, T = _evaluator("trapezoidal")(q0, qf, vmax, amax)
    _close(a, q0), _close(b, qf), _close(va, 0.0), _close(vb, 0.0)
    traj = tr.trapezoidal(q0, qf, vmax, amax)
    t = jnp.linspace(0.0, float(T), 201)
    _, qd, qdd = traj(t)
    assert np.all(np.abs(np.asarray(qd)) <= np.asarray(vmax) * (1 + 1e-9))
    assert np.all(np.abs(np.asarray(qdd)) <= np.asarray(amax) * (1 + 1e-9))


@SETTINGS
@given(steps=st.lists(st.floats(0.1, 2.0), min_size=2, max_size=4),
       points=st.lists(st.floats(-2.0, 2.0), min_size=5, max_size=5), v0=unit, vf=unit)
def test_via_points_pass_through_knots_with_clamped_ends(steps, points, v0, vf):
    times = np.concatenate([[0.0], np.cumsum(steps)])
    pts = np.asarray(points[: len(times)])
    traj = tr.via_points(times, pts, v0, vf)
    q, qd, _ = traj(jnp.asarray(times))
    _close(q, pts)
    _close(qd[0], v0), _close(qd[-1], vf)
    # velocity and acceleration continuous at the interior knots
    eps = 1e-7
    for tk in times[1:-1]:
        _, qdl, qddl = traj(tk - eps)
        _, qdr, qddr = traj(tk + eps)
        _close(qdl, qdr, 1e-5), _close(qddl, qddr, 1e-4)
