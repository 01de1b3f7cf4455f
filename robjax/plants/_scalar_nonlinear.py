"""Melchiorri's scalar nonlinear plant for inverse-dynamics control (melchiorri seed,
"inverse dynamics control" example, simulated with kp = 100, kd = 14):

    (a0 + a1 sin q) q'' + c q'^3 sqrt(1 - k cos q) + d sqrt(1 + q^2) = u,

with a0 = 2, a1 = 1, c = 1, k = 0.5, d = 1.  It is an abstract SISO nonlinear system, not a
Lagrangian mechanism: the velocity term is not derived from M, so M' - 2C = 0 (the scalar
skew-symmetry) and energy balance do not hold for it.  Here M(q) = a0 + a1 sin q, the velocity
term is C(q, q') q' with C = c q'^2 sqrt(1 - k cos q), and g(q) = d sqrt(1 + q^2).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from robjax._checks import as_float_array, require_finite, require_positive
from robjax.plants.base import Plant
from robjax._pytree import pytree_dataclass


@pytree_dataclass
class ScalarNonlinear(Plant):
    a0: jax.Array
    a1: jax.Array
    c: jax.Array
    k: jax.Array
    d: jax.Array

    @property
    def dof(self) -> int:
        return 1

    def mass_matrix(self, q):
        return jnp.reshape(self.a0 + self.a1 * jnp.sin(q[0]), (1, 1))

    def coriolis(self, q, qd):
        return jnp.reshape(self.c * qd[0] ** 2 * jnp.sqrt(1.0 - self.k * jnp.cos(q[0])), (1, 1))

    def gravity(self, q):
        return self.d * jnp.sqrt(1.0 + q**2)

    def potential_energy(self, q):
        """V = d/2 (q sqrt(1 + q^2) + asinh q), so that dV/dq = g(q)."""
        x = q[0]
        return 0.5 * self.d * (x * jnp.sqrt(1.0 + x**2) + jnp.arcsinh(x))

    def inertial_parameters(self):
        """theta = (a0, a1, c, d): u = [q'', sin q q'', q'^3 sqrt(1 - k cos q), sqrt(1 + q^2)] theta."""
        return jnp.stack([self.a0, self.a1, self.c, self.d])

    def with_inertial_parameters(self, theta):
        return dataclasses.replace(self, a0=theta[0], a1=theta[1], c=theta[2], d=theta[3])


def scalar_nonlinear(a0=2.0, a1=1.0, c=1.0, k=0.5, d=1.0) -> ScalarNonlinear:
    """Melchiorri's example plant; requires a0 > |a1| (M > 0) and |k| <= 1."""
    vals = {n: as_float_array(n, v, ()) for n, v in dict(a0=a0, a1=a1, c=c, k=k, d=d).items()}
    for n, v in vals.items():
        require_finite(n, v)
    require_positive("a0 - |a1|", vals["a0"] - jnp.abs(vals["a1"]))
    require_positive("1 - |k|", 1.0 - jnp.abs(vals["k"]), strict=False)
    return ScalarNonlinear(**vals)
