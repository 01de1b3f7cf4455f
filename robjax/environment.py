"""Contact environments for force control; :func:`robjax.simulate.simulate` feeds their
wrench back (``simulate(..., environment=env)``).

Seed: Lee, MEEN 408 lecture 10, "Force Control": with F_tip the wrench the manipulator
applies to the environment,

    M(q) q'' + c(q, q') + g(q) + b(q') + J^T(q) F_tip = tau,

and a pure force task needs an environment that resists motion: a compliant wall (one
direction) or a spring (every direction).

Convention.  Wrenches are world-frame 6-vectors ``[f; m]`` at the tool-frame origin, the
row order of :func:`robjax.dynamics.jacobian` (so J^T F is their joint torque).
``contact_wrench`` returns F_tip (robot on environment); the environment pushes back with
-F_tip.  It is also what a wrist force sensor measures (``Measurement.force``).  Each model
names the plant frame in contact (``frame``, static, default -1: the tool).
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from robjax import dynamics as dyn
from robjax._pytree import pytree_dataclass, static_field

__all__ = ["Wall", "Spring", "wall", "spring", "contact_wrench", "contact_wrench_and_torque"]


@pytree_dataclass
class Wall:
    """Compliant plane through ``point`` with unit ``normal`` pointing into free space.
    Penetration delta = -n . (p - point) (> 0 inside), rate delta' = -n . p'; the normal
    force the tool exerts on the wall is

        f = max(k_w delta + b_w delta', 0) if delta > 0 else 0,      F_tip = [-f n; 0]

    (a Kelvin-Voigt contact that pushes, never pulls).  ``smooth=True`` replaces it by
    f = k_w w softplus(delta / w) + b_w delta' sigmoid(delta / w) (width w), differentiable
    everywhere; it differs from the hard model by O(k_w w) near contact (the damping part
    may pull slightly while separating)."""

    point: Any
    normal: Any
    stiffness: Any
    damping: Any = 0.0
    width: Any = 1e-3
    smooth: bool = static_field(default=False)
    frame: int = static_field(default=-1)

    def normal_force(self, p, pd):
        n = self.normal
        delta = -jnp.dot(n, p - self.point)
        rate = -jnp.dot(n, pd)
        if self.smooth:
            w = self.width
            return (self.stiffness * w * jax.nn.softplus(delta / w)
                    + self.damping * rate * jax.nn.sigmoid(delta / w))
        f = jnp.maximum(self.stiffness * delta + self.damping * rate, 0.0)
        return jnp.where(delta > 0, f, 0.0)

    def force(self, p, pd):
        """Force (3,) the tool exerts on the wall at position p, velocity pd."""
        return -self.normal_force(p, pd) * self.normal


def wall(point, normal, stiffness, damping=0.0, *, smooth=False, width=1e-3, frame=-1) -> Wall:
    """Compliant wall (stiffness k_w N/m, damping b_w N s/m) touched by the plant's ``frame``;
    ``normal`` is normalised."""
    f = lambda x: jnp.asarray(x, dtype=jnp.result_type(float))  # noqa: E731
    n = f(normal)
    return Wall(f(point), n / jnp.linalg.norm(n), f(stiffness), f(damping), f(width), smooth, frame)


@pytree_dataclass
class Spring:
    """Tool attached to ``anchor`` by an isotropic spring-damper (resists every direction,
    the lecture's ideal pure-force-control case): force on the spring k (p - anchor) + b p'."""

    anchor: Any
    stiffness: Any
    damping: Any = 0.0
    frame: int = static_field(default=-1)

    def force(self, p, pd):
        return self.stiffness * (p - self.anchor) + self.damping * pd


def spring(anchor, stiffness, damping=0.0, *, frame=-1) -> Spring:
    """Spring-damper (k N/m, b N s/m) from ``anchor`` to the plant's ``frame``."""
    f = lambda x: jnp.asarray(x, dtype=jnp.result_type(float))  # noqa: E731
    return Spring(f(anchor), f(stiffness), f(damping), frame)


def contact_wrench_and_torque(env, plant, q, qd, frame: int | None = None):
    """(F_tip, J^T(q) F_tip): the wrench the tool applies to ``env`` (world frame, tool
    origin, ``[f; 0]``) and its joint torque, which :func:`robjax.simulate.simulate` subtracts
    from the actuator torque (M q'' + n = tau - J^T F_tip).  ``frame`` defaults to the
    environment's ``frame`` (the plant frame in contact, -1 the tool)."""
    frame = env.frame if frame is None else frame
    p = dyn.forward_kinematics(plant, q, frame)[:3, 3]
    J = dyn.jacobian(plant, q, frame)
    f = env.force(p, J[:3] @ qd)
    F = jnp.concatenate([f, jnp.zeros(3, f.dtype)])
    return F, J.T @ F


def contact_wrench(env, plant, q, qd, frame: int | None = None):
    """F_tip = [f; 0] (world frame, tool origin), the wrench the tool applies to ``env``."""
    return contact_wrench_and_torque(env, plant, q, qd, frame)[0]
