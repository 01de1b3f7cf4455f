"""One dynamics API for every plant: M q'' + C(q, q') q' + g(q) + f(q') = tau.

Every function takes a plant pytree first (see :mod:`robjax.plants`) and is pure:
it works under ``jit``, ``vmap`` (over batches of plants or states) and ``grad``
(with respect to states and physical parameters).  Arguments are validated:
a joint vector of the wrong length raises ``ValueError`` naming it at trace
time, a non-finite one when called eagerly.

Fast path: for a :class:`robjax.plants.SerialChain`, ``mass_matrix``, ``gravity``, ``bias``,
``inverse_dynamics`` and ``forward_dynamics`` run the RNEA / CRBA unrolled over the links at
trace time (:mod:`robjax.plants._unrolled`), and ``forward_dynamics`` of any plant with at
most 7 joints solves with an unrolled LDL^T (:mod:`robjax._ldlt`).  Same API, same numbers
(to rounding) as the plant's own reference methods, which stay the definition;
:func:`fast_path` switches it off at trace time (``with fast_path(False): ...``) to compare.
"""
from __future__ import annotations

import contextlib

import jax

import jax.numpy as jnp
from jax.scipy.linalg import cho_factor, cho_solve

from robjax import _ldlt
from robjax._checks import check_vector, is_concrete
from robjax.plants import _unrolled
from robjax.plants.chain import SerialChain

_FAST = [True]


@contextlib.contextmanager
def fast_path(enabled=True):
    """Trace-time switch of the fast path (module docstring): True (default: concrete
    plants), False (never) or "always" (traced plants too).  It acts when a function is
    traced: wrap the first call of a jitted function, not later cached calls."""
    if enabled not in (True, False, "always"):
        raise ValueError(f"enabled must be True, False or 'always', got {enabled!r}")
    old = _FAST[0]
    _FAST[0] = enabled
    try:
        yield
    finally:
        _FAST[0] = old


def fast_path_enabled() -> bool:
    return _FAST[0]


GEOMETRY_FIELDS = ("a", "d", "alpha", "offset", "theta", "gravity_vector", "base", "tool")
"""The kinematic leaves of a :class:`~robjax.plants.SerialChain` (its shape, not its masses)."""

TRACED_INERTIA_MAX_DOF = _ldlt.MAX_UNROLLED
"""Largest chain whose unrolled path also serves traced masses, inertias and friction."""


def _chain(plant) -> bool:
    """The unrolled path serves a serial chain whose parameters are concrete (closed over:
    constants folded, zeros pruned), and a chain of at most :data:`TRACED_INERTIA_MAX_DOF`
    joints whose geometry is concrete while its masses, inertias or friction are traced (a
    Monte Carlo batch of payloads and link masses, as ``tuning`` builds it).  Measured on 2
    CPU cores, batch 16, the tuner's loss and gradient w.r.t. the gains (computed torque,
    RK4): Puma 560 (6 joints), 100 steps, 17 ms vs 168 ms on the reference path, compile
    8.9 s vs 12.8 s.  A chain with traced geometry (a whole plant as a jit argument) takes
    the reference path unless ``fast_path("always")``."""
    if not _FAST[0] or not isinstance(plant, SerialChain):
        return False
    if _FAST[0] == "always":
        return True
    leaves = jax.tree.leaves(plant)
    if all(is_concrete(x) for x in leaves):
        return True
    return plant.dof <= TRACED_INERTIA_MAX_DOF and all(
        is_concrete(x) for f in GEOMETRY_FIELDS for x in jax.tree.leaves(getattr(plant, f)))


def _v(plant, name, x):
    return check_vector(name, x, plant.dof)


def mass_matrix(plant, q):
    """Joint-space inertia M(q) (symmetric positive definite), motor armature included."""
    q = _v(plant, "q", q)
    if _chain(plant):
        return _unrolled.mass_matrix(plant, q)
    return plant.mass_matrix(q)


def coriolis(plant, q, qd):
    """Coriolis/centrifugal matrix C(q, qd) with Mdot - 2C skew-symmetric (Christoffel form)."""
    return plant.coriolis(_v(plant, "q", q), _v(plant, "qd", qd))


def gravity(plant, q):
    """Gravity torque g(q) = dV/dq."""
    q = _v(plant, "q", q)
    if _chain(plant):
        return _unrolled.gravity(plant, q)
    return plant.gravity(q)


def friction(plant, qd):
    """Joint friction torque f(qd): viscous plus smooth Coulomb (opposes motion when negated)."""
    return plant.friction(_v(plant, "qd", qd))


def bias(plant, q, qd):
    """n(q, qd) = C(q, qd) qd + g(q) + f(qd): the torque needed at zero acceleration."""
    q, qd = _v(plant, "q", q), _v(plant, "qd", qd)
    if _chain(plant):
        return _unrolled.bias_rigid(plant, q, qd) + _unrolled.friction_array(plant, qd)
    return plant.rigid_inverse_dynamics(q, qd, jnp.zeros_like(qd)) + plant.friction(qd)


def inverse_dynamics(plant, q, qd, qdd):
    """tau = M(q) qdd + C(q, qd) qd + g(q) + f(qd) (recursive Newton-Euler for chains)."""
    q, qd, qdd = _v(plant, "q", q), _v(plant, "qd", qd), _v(plant, "qdd", qdd)
    if _chain(plant):
        return _unrolled.rigid_inverse_dynamics(plant, q, qd, qdd) + _unrolled.friction_array(plant, qd)
    return plant.rigid_inverse_dynamics(q, qd, qdd) + plant.friction(qd)


def forward_dynamics(plant, q, qd, tau):
    """qdd = M(q)^-1 (tau - n(q, qd)), by a Cholesky solve (never an explicit inverse);
    unrolled CRBA + RNEA + LDL^T on the fast path (module docstring)."""
    q, qd, tau = _v(plant, "q", q), _v(plant, "qd", qd), _v(plant, "tau", tau)
    if _chain(plant):
        return _unrolled.forward_dynamics(plant, q, qd, tau)
    M = plant.mass_matrix(q)
    rhs = tau - plant.rigid_inverse_dynamics(q, qd, jnp.zeros_like(qd)) - plant.friction(qd)
    if _FAST[0] and plant.dof <= _ldlt.MAX_UNROLLED:
        return _ldlt.solve_spd(M, rhs)
    return cho_solve(cho_factor(M), rhs)


def regressor(plant, q, qd, qdd):
    """Y(q, qd, qdd) with inverse_dynamics(plant, q, qd, qdd) = Y @ inertial_parameters(plant)."""
    q, qd, qdd = _v(plant, "q", q), _v(plant, "qd", qd), _v(plant, "qdd", qdd)
    return plant.regressor(q, qd, qdd)


def inertial_parameters(plant):
    """The plant's parameter vector theta in which the inverse dynamics are linear."""
    return plant.inertial_parameters()


def with_inertial_parameters(plant, theta):
    """A copy of ``plant`` whose inertial-parameter vector is ``theta``."""
    theta = jnp.asarray(theta)
    expected = plant.inertial_parameters().shape
    if theta.shape != expected:
        raise ValueError(f"theta must have shape {expected}, got {theta.shape}")
    return plant.with_inertial_parameters(theta)


def kinetic_energy(plant, q, qd):
    """T(q, qd) = 1/2 qd^T M(q) qd."""
    return plant.kinetic_energy(_v(plant, "q", q), _v(plant, "qd", qd))


def potential_energy(plant, q):
    """V(q), with g(q) = dV/dq."""
    return plant.potential_energy(_v(plant, "q", q))


def total_energy(plant, q, qd):
    """T + V (conserved with tau = 0 and no friction)."""
    return kinetic_energy(plant, q, qd) + potential_energy(plant, q)


def forward_kinematics(plant, q, frame: int = -1):
    """Homogeneous transform (4 x 4) of a link frame in the world; -1 is the tool frame."""
    return plant.forward_kinematics(_v(plant, "q", q), frame)


def jacobian(plant, q, frame: int = -1):
    """Geometric Jacobian (6 x n), rows [v; omega] of the frame origin, in the world frame."""
    return plant.jacobian(_v(plant, "q", q), frame)


def jacobian_dot_qd(plant, q, qd, frame: int = -1):
    """Jdot(q, qd) qd, the velocity-product term of the task acceleration x'' = J q'' + Jdot qd."""
    import jax

    q, qd = _v(plant, "q", q), _v(plant, "qd", qd)
    _, jdot = jax.jvp(lambda qq: plant.jacobian(qq, frame), (q,), (qd,))
    return jdot @ qd
