"""The seeds' plants.  Each constructor returns a pytree whose physical parameters are
leaves (batch them with ``vmap``, differentiate them with ``grad``); see each module for
its source.

* :func:`single_joint` - lecture 10's joint under gravity (Lee, MEEN 408)
* :func:`scalar_nonlinear` - Melchiorri's inverse-dynamics example
* :func:`planar` - n-link arm in a vertical plane
* :func:`puma560` - Puma 560 as in Corke's Robotics Toolbox
* :func:`rx60` - Staubli RX-60, first three joints, fitted to the seed paper
* :func:`cartesian_parallel` - 3-DOF Cartesian parallel manipulator (seed chapter)
* :func:`serial_chain` - any DH chain
"""
from robjax.plants.base import Plant
from robjax.plants._cartesian_parallel import (
    LIMB_PLANE_U,
    LIMB_PLANE_V,
    CartesianParallel,
    cartesian_parallel,
    chapter_coefficients,
)
from robjax.plants.chain import SerialChain, serial_chain
from robjax.plants._planar import planar
from robjax.plants._puma560 import puma560
from robjax.plants._rx60 import rx60
from robjax.plants._scalar_nonlinear import ScalarNonlinear, scalar_nonlinear
from robjax.plants._single_joint import SingleJoint, single_joint

__all__ = [
    "Plant", "SerialChain", "serial_chain", "planar", "puma560", "rx60", "ScalarNonlinear",
    "scalar_nonlinear", "SingleJoint", "single_joint", "CartesianParallel", "cartesian_parallel", "chapter_coefficients",
    "LIMB_PLANE_U", "LIMB_PLANE_V",
]
