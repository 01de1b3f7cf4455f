"""Single joint under gravity, lecture 10 of Lee's MEEN 408 (lee-meen408 seed):

    tau = M theta'' + b theta' + m g r cos(theta),

M = 0.5 kg m^2 (inertia about the joint), m = 1 kg, r = 0.1 m, b = 0.1 N m s/rad,
g = 9.81 m/s^2; theta = 0 is horizontal.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from robjax._checks import as_float_array, require_finite, require_positive
from robjax.plants.base import Plant
from robjax._pytree import pytree_dataclass


@pytree_dataclass
class SingleJoint(Plant):
    M: jax.Array
    m: jax.Array
    r: jax.Array
    b: jax.Array
    g: jax.Array

    @property
    def dof(self) -> int:
        return 1

    def mass_matrix(self, q):
        return jnp.reshape(self.M, (1, 1))

    def coriolis(self, q, qd):
        return jnp.zeros((1, 1), dtype=q.dtype)

    def gravity(self, q):
        return self.m * self.g * self.r * jnp.cos(q)

    def potential_energy(self, q):
        return self.m * self.g * self.r * jnp.sin(q[0])

    def friction(self, qd):
        return self.b * qd

    def inertial_parameters(self):
        """theta = (M, b, m r): tau = [qdd, qd, g cos q] theta."""
        return jnp.stack([self.M, self.b, self.m * self.r])

    def with_inertial_parameters(self, theta):
        return dataclasses.replace(self, M=theta[0], b=theta[1], m=theta[2] / self.r)


def single_joint(M=0.5, m=1.0, r=0.1, b=0.1, g=9.81) -> SingleJoint:
    """The lecture-10 joint; every number is a pytree leaf (batch with vmap, differentiate)."""
    vals = {k: as_float_array(k, v, ()) for k, v in dict(M=M, m=m, r=r, b=b, g=g).items()}
    for k, v in vals.items():
        require_finite(k, v)
    require_positive("M", vals["M"])
    require_positive("m", vals["m"], strict=False)
    require_positive("r", vals["r"])
    require_positive("b", vals["b"], strict=False)
    return SingleJoint(**vals)
