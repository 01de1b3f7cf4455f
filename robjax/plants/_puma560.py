"""The Unimation Puma 560, standard DH, as shipped in Peter Corke's Robotics Toolbox.

Kinematics: standard DH of Corke's ``Puma560`` (a2 = 0.4318, a3 = 0.0203, d1 = 0.67183,
d3 = 0.15005, d4 = 0.4318 m).  Link masses, centres of mass and inertias from Armstrong,
Khatib & Burdick, "The explicit dynamic model and inertial parameters of the PUMA 560 arm"
(ICRA 1986); motor inertias Jm, gear ratios G, viscous B and Coulomb Tc friction (motor side)
from Corke & Armstrong-Helouvry, "A search for consensus among model parameters reported for
the PUMA 560 robot" (ICRA 1994).  Link 1 is massless: its 0.35 kg m^2 about z is the lumped
inertia of the shoulder about joint 1.  Gravity (0, 0, -9.81) m/s^2.

Armstrong's link-3 inertia (index 2: Ixx, Iyy, Izz = 0.066, 0.086, 0.0125 kg m^2) violates
the triangle inequality of a rigid body (0.066 + 0.0125 < 0.086).  It is kept, as published
(the toolbox ships it), and :func:`puma560` lets the chain's ``UserWarning`` naming link 2
through (once per process); link 1's massless lumped
inertia (index 0) is exempt and not warned about.
"""
from __future__ import annotations

import math
import warnings

from robjax._checks import is_concrete
from robjax.plants.chain import SerialChain, serial_chain

_PI2 = math.pi / 2

A = (0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0)
D = (0.67183, 0.0, 0.15005, 0.4318, 0.0, 0.0)
ALPHA = (_PI2, 0.0, -_PI2, _PI2, -_PI2, 0.0)
MASS = (0.0, 17.4, 4.8, 0.82, 0.34, 0.09)
COM = (
    (0.0, 0.0, 0.0),
    (-0.3638, 0.006, 0.2275),
    (-0.0203, -0.0141, 0.070),
    (0.0, 0.019, 0.0),
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 0.032),
)
# (Ixx, Iyy, Izz, Ixy, Iyz, Ixz) about the centre of mass
INERTIA = (
    (0.0, 0.35, 0.0, 0.0, 0.0, 0.0),
    (0.13, 0.524, 0.539, 0.0, 0.0, 0.0),
    (0.066, 0.086, 0.0125, 0.0, 0.0, 0.0),
    (1.8e-3, 1.3e-3, 1.8e-3, 0.0, 0.0, 0.0),
    (0.3e-3, 0.4e-3, 0.3e-3, 0.0, 0.0, 0.0),
    (0.15e-3, 0.15e-3, 0.04e-3, 0.0, 0.0, 0.0),
)
MOTOR_INERTIA = (200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6)
GEAR_RATIO = (-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686)
VISCOUS = (1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6)
COULOMB = (
    (0.395, -0.435),
    (0.126, -0.071),
    (0.132, -0.105),
    (11.2e-3, -16.9e-3),
    (9.26e-3, -14.5e-3),
    (3.96e-3, -10.5e-3),
)


_SHOWN: set = set()  # warnings already shown: each once per process


def puma560(**overrides) -> SerialChain:
    """Puma 560 with motor armature G^2 Jm, viscous G^2 B and Coulomb |G| Tc friction.

    Keyword overrides are passed to :func:`robjax.plants.chain.serial_chain`
    (e.g. ``payload_mass=2.0``, ``viscous=..., coulomb=...`` or ``coulomb_width``).
    """
    params = dict(
        a=A, d=D, alpha=ALPHA, mass=MASS, com=COM, inertia=INERTIA,
        motor_inertia=MOTOR_INERTIA, gear_ratio=GEAR_RATIO, viscous=VISCOUS, coulomb=COULOMB,
        gravity=(0.0, 0.0, -9.81), name="puma560",
    )
    params.update(overrides)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chain = serial_chain(**params)
    for w in caught:
        massless_rotor = ("(link 0, 0-based)" in str(w.message) and is_concrete(chain.mass)
                          and float(chain.mass[0]) == 0.0)
        if not massless_rotor and str(w.message) not in _SHOWN:
            _SHOWN.add(str(w.message))
            warnings.warn(w.message, stacklevel=2)
    return chain
