"""The Stäubli RX-60, first three joints, wrist held at zero (seed: rx60-computed-torque-...).

The seed paper (Computed torque control of the Stäubli RX-60, IJSET vol. 7, 2019, section III)
linearises the first three joints about theta_eq = (45°, 45°, 45°) with the wrist fixed at
theta4 = theta5 = theta6 = 0, and places the poles at -8 (Λ1 = 16 I, Λ2 = 64 I):

    K1 = -J(theta_eq) Λ2 + (dG/dtheta)_eq,      K2 = -J(theta_eq) Λ1,          (17)
    A = [[0, I], [-J^-1 dG/dtheta, 0]],          B = [[0], [J^-1]].             (11), (12)

Its inertial parameters are not printed, but the printed K1 and K2 pin down
J(theta_eq) = -K2 / 16 and dG/dtheta = K1 - 4 K2 = diag(0, -24.775, 0).  This module's inertial
parameters were identified from those numbers by ``experiments/fit_rx60.py`` and are loaded
from ``robjax/data/rx60_fit.json`` (provenance, loss and per-entry residuals are stored there).

Kinematics: modified (Craig) DH, the convention of Stäubli's own RX/TX documentation, with the
RX-60's public dimensions as quoted for its data sheet (shoulder height 341 mm, shoulder to
elbow 290 mm, elbow to wrist centre 310 mm, lateral offset 49 mm between the shoulder and the
elbow; taken from the issue, not re-checked against the sheet here).  The frame layout is the
one the Stäubli family uses in the ``robotkinematicscatalogue`` package (its TX60L / TX40 /
RX160 tables: alpha = (0, -π/2, 0, -π/2), offsets (0, -π/2, -π/2), lateral offset in a d),
with the RX-60 lengths:

    joint  alpha_{i-1}  a_{i-1}   d_i     offset
      1      0          0        0.341    0
      2     -π/2        0        0        -π/2
      3      0          0.290    0.049    -π/2
    (wrist centre: 0.310 m along y_3, the tool frame)

At q = 0 the arm stands upright (Stäubli's zero); joint 1 is vertical, joints 2 and 3 are
horizontal and parallel, so G1 ≡ 0, link 2's gravity torque goes like sin(q2) and link 3's
like sin(q2 + q3), which vanishes in slope at q2 + q3 = 90° (forearm horizontal) exactly as
the paper's dG/dtheta demands.  (The 49 mm offset is put in d_3; d_2 would give the same
kinematics since z_2 ∥ z_3.)  The wrist (links 4-6 at zero) is lumped into link 3.

The paper's J is not symmetric (J12 = -0.6453/16 but J21 = -0.2076/16; its A and B are
consistent with that asymmetric J).  A physical mass matrix is symmetric, so the fit takes
the least-squares symmetric value (the mean) and the residual on that pair, ±0.2189 on K2
and ±0.8754 on K1, is recorded in the json (``residual``); every other entry of K1 and K2
is reproduced to the printed digits.  The seven numbers the paper pins down (a symmetric J
and dG22) leave most of the 33 unknowns to the fit's weak prior (see the json's
``identifiability``); J11 = 7.76 and J22 = 6.22 kg m^2 are mostly motor armature.
"""
from __future__ import annotations

import functools
import json
import math
from importlib import resources

import numpy as np

from robjax.plants.chain import SerialChain, serial_chain

_PI2 = math.pi / 2

#: Equilibrium of the paper's linearisation, 45° on each joint (rad).
THETA_EQ = np.deg2rad(np.array([45.0, 45.0, 45.0]))
#: Pole placement of section III: all poles at -8.
LAMBDA1 = 16.0
LAMBDA2 = 64.0

# Modified DH (see module docstring).
ALPHA = (0.0, -_PI2, 0.0)
A = (0.0, 0.0, 0.290)
D = (0.341, 0.0, 0.049)
OFFSET = (0.0, -_PI2, -_PI2)
WRIST_CENTRE = (0.0, 0.310, 0.0)  # in F_3
GRAVITY = (0.0, 0.0, -9.81)

#: The paper's printed gains (section III, "The simulation results").
PAPER_K1 = np.array([
    [-496.5120, 2.5812, 0.1257],
    [0.8304, -422.8159, -35.0276],
    [0.1257, -35.0276, -38.4448],
])
PAPER_K2 = np.array([
    [-124.1280, 0.6453, 0.0314],
    [0.2076, -99.5102, -8.7569],
    [0.0314, -8.7569, -9.6112],
])
#: The paper's printed state matrix A (6 x 6) and input matrix B (6 x 3); the PDF extraction
#: lists their lower blocks column by column.
PAPER_A = np.array([
    [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
    [0.0, 0.0215, 0.0, 0.0, 0.0, 0.0],
    [0.0, 4.3308, 0.0, 0.0, 0.0, 0.0],
    [0.0, -3.9458, 0.0, 0.0, 0.0, 0.0],
])
PAPER_B = np.array([
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.1289, 0.0009, -0.0004],
    [0.0003, 0.1748, -0.1593],
    [0.0002, -0.1593, 1.8098],
])
#: What the printed gains imply (eq. 17): J(theta_eq) = -K2 / Λ1, dG/dtheta = K1 + Λ2 J.
IMPLIED_J = -PAPER_K2 / LAMBDA1
IMPLIED_DG = PAPER_K1 + LAMBDA2 * IMPLIED_J
for _arr in (THETA_EQ, PAPER_K1, PAPER_K2, PAPER_A, PAPER_B, IMPLIED_J, IMPLIED_DG):
    _arr.setflags(write=False)  # shared constants: read-only
del _arr

#: Where each link's centre of mass may lie (the link's extent), in its own frame, (lo, hi) per
#: axis in metres.  F_1: turret, z_1 vertical, origin at shoulder height; F_2: x_2 along the
#: upper arm (0 .. 0.290), z_2 the shoulder axis (the 49 mm offset is towards +z); F_3: y_3
#: along the forearm to the wrist centre (0.310) and the lumped wrist, z_3 the elbow axis.
COM_BOUNDS = (
    ((-0.10, 0.10), (-0.10, 0.10), (-0.30, 0.05)),
    ((0.0, 0.290), (-0.06, 0.06), (-0.03, 0.08)),
    ((-0.05, 0.05), (-0.08, 0.39), (-0.06, 0.06)),
)

FIT_FILE = "rx60_fit.json"


@functools.lru_cache(maxsize=1)
def _fit_text() -> str:
    return resources.files("robjax").joinpath("data", FIT_FILE).read_text(encoding="utf-8")


def load_fit() -> dict:
    """The stored identification (``robjax/data/rx60_fit.json``) as a fresh dict."""
    return json.loads(_fit_text())


def rx60(**overrides) -> SerialChain:
    """Stäubli RX-60 joints 1-3 (wrist at zero, lumped into link 3), modified DH, with the
    inertial parameters identified from the seed paper's K1, K2 (see the module docstring).

    The motor armature G^2 Jm is stored joint-side: ``motor_inertia`` = armature and
    ``gear_ratio`` = 1.  No friction is identified (the paper's model has none).  The tool
    frame is the wrist centre.  Keyword overrides are passed to
    :func:`robjax.plants.chain.serial_chain` (e.g. ``payload_mass=1.0``, ``viscous=...``).
    """
    p = load_fit()["parameters"]
    return rx60_chain(p["mass"], p["com"], p["inertia"], p["armature"], **overrides)


def rx60_chain(mass, com, inertia, armature, **overrides) -> SerialChain:
    """The RX-60 kinematics with given inertial parameters: ``mass`` (3,), ``com`` (3, 3),
    ``inertia`` (3, 3, 3) about the centres of mass, ``armature`` G^2 Jm (3,), joint side.
    Used by :func:`rx60` and by the identification script (traced values allowed)."""
    tool = np.eye(4)
    tool[:3, 3] = WRIST_CENTRE
    params = dict(
        a=A, d=D, alpha=ALPHA, offset=OFFSET, convention="modified",
        mass=mass, com=com, inertia=inertia,
        motor_inertia=armature, gear_ratio=(1.0, 1.0, 1.0),
        gravity=GRAVITY, tool=tool, name="rx60",
    )
    params.update(overrides)
    return serial_chain(**params)
