"""n-link planar arm in a vertical plane (the x-y plane, gravity along -y).

Standard DH with a_i = l_i, alpha_i = 0; q = 0 is the arm stretched along +x.  Default
links are uniform thin rods: l_i = 1 m, m_i = 1 kg, centre of mass at mid-length
(r_i = (-l_i/2, 0, 0) in the distal frame), inertia diag(0, m l^2/12, m l^2/12) about
the centre of mass.  The classic textbook double pendulum (e.g. Spong, Hutchinson &
Vidyasagar, ch. 7) is planar(2).
"""
from __future__ import annotations

import jax.numpy as jnp

from robjax._checks import as_float_array
from robjax.plants.chain import SerialChain, serial_chain


def planar(
    n: int = 2,
    lengths=None,
    masses=None,
    *,
    viscous=None,
    coulomb=None,
    motor_inertia=None,
    payload_mass=0.0,
    gravity: float = 9.81,
    **overrides,
) -> SerialChain:
    """Planar n-link arm of uniform rods (lengths ``lengths`` m, masses ``masses`` kg)."""
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    lengths = as_float_array("lengths", jnp.ones(n) if lengths is None else lengths, (n,))
    masses = as_float_array("masses", jnp.ones(n) if masses is None else masses, (n,))
    rod = masses * lengths**2 / 12.0
    zeros = jnp.zeros(n, dtype=lengths.dtype)
    inertia = jnp.stack([zeros, rod, rod, zeros, zeros, zeros], axis=1)
    com = jnp.stack([-0.5 * lengths, zeros, zeros], axis=1)
    params = dict(
        a=lengths, d=zeros, alpha=zeros, mass=masses, com=com, inertia=inertia,
        viscous=viscous, coulomb=coulomb, motor_inertia=motor_inertia,
        payload_mass=payload_mass, gravity=(0.0, -gravity, 0.0), name=f"planar{n}",
    )
    params.update(overrides)
    return serial_chain(**params)
