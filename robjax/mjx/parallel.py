"""The 3-PRRR Cartesian parallel manipulator (:mod:`robjax.plants._cartesian_parallel`) as a
closed kinematic chain in MuJoCo: a translating platform, three open limbs, and three
``<equality><connect>`` constraints closing the loops.

Model (``cartesian_parallel_mjcf``).  World frame = the analytic plant's frame (z up,
gravity -g z); every body frame is world-aligned at the reference configuration q = 0, which
is a consistent (closed) configuration, so ``qpos0 = 0`` satisfies the constraints and the
hinge angles are the analytic angles minus their values at q = 0.

* ``platform``: three slide joints ``px``, ``py``, ``pz`` (x, y, z) - the platform only
  translates (in the real machine the three limbs keep it from rotating; here the joints do,
  so the closure constraints are not redundant: 12 dofs - 9 constraint rows = 3 dofs).
  Its mass is m_p; the three platform-end halves m_2/2 of the distal links are point-mass
  child bodies ``tip<i>`` at the platform origin.
* limb i (i = 1, 2, 3 along x, y, z): ``slider<i>`` (slide joint ``s<i>`` along e_i, mass
  m_s, its revolute R1 at (-o_i) in limb i's plane (e_{i+1}, e_{i+2})) -> ``prox<i>`` (hinge
  ``r<i>`` about e_i; uniform-rod mass m_1 at c_1 along the link, moment I_c1 about e_i) with
  the point-mass child body ``elbow<i>`` (m_2/2 at distance L1) -> ``dist<i>`` (hinge ``e<i>``
  about e_i at the elbow; the distal link is massless in the analytic model, so it carries a
  placeholder mass/inertia of ``placeholder`` = 1e-8) whose far end is tied to the platform
  origin by ``<connect body1="dist<i>" body2="platform">``.
  MuJoCo's point-mass child bodies carry a tiny isotropic inertia (``placeholder``) because a
  welded body needs none but the compiler wants positive moments when it has a mass.
* Contacts disabled, Euler with ``eulerdamp`` off; the equality constraints use
  ``solref = (2 dt, 1)`` (the stiffest MuJoCo allows: time constant 2 timesteps) and
  ``solimp = (0.9999, 0.9999, ...)`` (nearly hard).
* The physical masses are not in the analytic plant (it stores only the chapter's A, B, C,
  E), so they are passed as ``cartesian_parallel`` keyword arguments (default: its defaults)
  and checked to reproduce the plant's A, B, C, E (ValueError otherwise).

Joint order (qpos = qvel, nq = nv = 12): px py pz, then per limb s_i r_i e_i.  The analytic
state is q = platform position = (s1, s2, s3); :func:`closed_chain_qpos` maps q to a
consistent qpos (2R inverse kinematics, the plant's elbow branch).

What tests/test_mjx_parallel.py checks (its tolerances and measured values live there, not
here, so that nothing in this docstring goes stale): under gravity with zero actuation, C
MuJoCo rollouts (Euler and RK4) of the closed chain reproduce RK4 of
``robjax.dynamics.forward_dynamics`` on the analytic plant, with a small closure-constraint
violation (the residual is the soft-constraint compliance and the placeholder inertias);
MJX (``impl="jax"``) supports equality ``connect`` and agrees with C MuJoCo; with only
equality constraints one solver iteration (``opt.iterations = 1``) gives the same
trajectory, and reverse-mode ``jax.grad`` needs it (the default solver's ``while_loop`` is
not reverse-differentiable; ``jax.jacfwd`` works with the default iterations); both match
central finite differences.
"""
from __future__ import annotations

import numpy as np

from robjax.plants import LIMB_PLANE_U, LIMB_PLANE_V, chapter_coefficients

_PHYSICAL_DEFAULTS = dict(platform_mass=1.5, slider_mass=0.8, link_mass=0.4, distal_mass=0.3,
                          link_com=None, link_inertia=None, g=9.81)
_AXES = ("x", "y", "z")


def _num(x):
    return " ".join(repr(float(v)) for v in np.ravel(x))


def physical_parameters(plant, **physical):
    """The physical masses (``cartesian_parallel`` keyword arguments, defaults filled in),
    checked to reproduce ``plant``'s A, B, C, E (ValueError otherwise)."""
    unknown = set(physical) - set(_PHYSICAL_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown physical parameters {sorted(unknown)}")
    p = {**_PHYSICAL_DEFAULTS, **physical}
    L1 = float(np.asarray(plant.link_lengths)[0])
    p = {k: (None if v is None else float(v)) for k, v in p.items()}
    if p["link_com"] is None:
        p["link_com"] = 0.5 * L1
    if p["link_inertia"] is None:
        p["link_inertia"] = p["link_mass"] * L1**2 / 12.0
    want = chapter_coefficients(p["platform_mass"], p["slider_mass"], p["link_mass"],
                                p["link_com"], p["link_inertia"], p["distal_mass"], L1, p["g"])
    have = [float(np.asarray(x)) for x in (plant.A, plant.B, plant.C, plant.E)]
    for name, a, b in zip("ABCE", have, want):
        if abs(a - b) > 1e-9 * max(1.0, abs(b)):
            raise ValueError(f"physical parameters give {name} = {b!r}, the plant has {a!r}: "
                             "pass the masses the plant was built from")
    return p


def reference_angles(plant, q):
    """(th_i1, phi_i) of each limb at q: proximal-link and distal-link angles in limb i's plane."""
    r = np.asarray(plant.limb_vectors(np.asarray(q, dtype=np.float64)))
    th = np.asarray(plant.link_angles(np.asarray(q, dtype=np.float64)))
    L1 = float(np.asarray(plant.link_lengths)[0])
    w = r - L1 * np.stack([np.cos(th), np.sin(th)], axis=-1)
    return th, np.arctan2(w[:, 1], w[:, 0])


def closed_chain_qpos(plant, q):
    """Consistent qpos (12,) of the closed chain for platform position / slider vector q."""
    q = np.asarray(q, dtype=np.float64)
    th0, phi0 = reference_angles(plant, np.zeros(3))
    th, phi = reference_angles(plant, q)
    out = list(q)
    for i in range(3):
        out += [q[i], th[i] - th0[i], (phi[i] - th[i]) - (phi0[i] - th0[i])]
    return np.array(out)


def cartesian_parallel_mjcf(plant, *, timestep: float = 1e-4, integrator: str = "Euler",
                            placeholder: float = 1e-8, solimp: float = 0.9999,
                            name: str = "cartesian_parallel", **physical) -> str:
    """Closed-chain MJCF of a :class:`robjax.plants._cartesian_parallel.CartesianParallel`
    (concrete parameters).  ``physical``: the ``cartesian_parallel`` mass arguments the plant
    was built from (default its defaults; checked against A, B, C, E).  See the module
    docstring for the bodies, joints and constraints."""
    p = physical_parameters(plant, **physical)
    L1 = float(np.asarray(plant.link_lengths)[0])
    off = np.asarray(plant.offsets, dtype=np.float64)
    visc = np.asarray(plant.viscous, dtype=np.float64)
    th0, _ = reference_angles(plant, np.zeros(3))
    eye = np.eye(3)
    ph = float(placeholder)
    iso = _num([ph] * 3)

    def point_body(bname, pos, mass, ind):
        if mass == 0.0:
            return []
        return [f'{ind}<body name="{bname}" pos="{_num(pos)}">',
                f'{ind}  <inertial pos="0 0 0" mass="{mass!r}" diaginertia="{iso}"/>',
                f'{ind}</body>']

    L = [f'<mujoco model="{name}">',
         '  <compiler angle="radian" autolimits="true"/>',
         f'  <option gravity="0 0 {-p["g"]!r}" timestep="{float(timestep)!r}" integrator="{integrator}">',
         '    <flag contact="disable" eulerdamp="disable"/>',
         '  </option>',
         '  <worldbody>',
         '    <body name="platform" pos="0 0 0">']
    for k, ax in enumerate(_AXES):
        L.append(f'      <joint name="p{ax}" type="slide" axis="{_num(eye[k])}"/>')
    L.append(f'      <inertial pos="0 0 0" mass="{p["platform_mass"]!r}" diaginertia="{_num([1e-3] * 3)}"/>')
    for i in range(3):
        L += point_body(f"tip{i + 1}", np.zeros(3), 0.5 * p["distal_mass"], "      ")
    L.append('    </body>')
    eq = []
    for i in range(3):
        eu, ev, ei = eye[LIMB_PLANE_U[i]], eye[LIMB_PLANE_V[i]], eye[i]
        R1 = -off[i, 0] * eu - off[i, 1] * ev
        d = np.cos(th0[i]) * eu + np.sin(th0[i]) * ev  # proximal link direction at q = 0
        elbow = L1 * d
        n = i + 1
        Ic1 = p["link_inertia"]
        L += [f'    <body name="slider{n}" pos="{_num(R1)}">',
              f'      <joint name="s{n}" type="slide" axis="{_num(ei)}" damping="{float(visc[i])!r}"/>',
              f'      <inertial pos="0 0 0" mass="{max(p["slider_mass"], ph)!r}" diaginertia="{iso}"/>',
              f'      <body name="prox{n}" pos="0 0 0">',
              f'        <joint name="r{n}" type="hinge" axis="{_num(ei)}"/>']
        if p["link_mass"] > 0 or Ic1 > 0:
            L.append(f'        <inertial pos="{_num(p["link_com"] * d)}" mass="{max(p["link_mass"], ph)!r}" '
                     f'diaginertia="{_num([max(Ic1, ph)] * 3)}"/>')
        L += point_body(f"elbow{n}", elbow, 0.5 * p["distal_mass"], "        ")
        L += [f'        <body name="dist{n}" pos="{_num(elbow)}">',
              f'          <joint name="e{n}" type="hinge" axis="{_num(ei)}"/>',
              f'          <inertial pos="0 0 0" mass="{ph!r}" diaginertia="{iso}"/>',
              '        </body>',
              '      </body>',
              '    </body>']
        # distal end = platform origin; anchor in dist<i>'s frame (world-aligned, at the elbow)
        anchor = -(R1 + elbow)
        eq.append(f'    <connect name="close{n}" body1="dist{n}" body2="platform" anchor="{_num(anchor)}" '
                  f'solref="{2.0 * float(timestep)!r} 1" solimp="{solimp!r} {solimp!r} 0.001 0.5 2"/>')
    L += ['  </worldbody>', '  <equality>'] + eq + ['  </equality>']
    L += ['  <actuator>'] + [f'    <motor name="f{k + 1}" joint="s{k + 1}"/>' for k in range(3)] + ['  </actuator>']
    L.append('</mujoco>')
    return "\n".join(L) + "\n"


def write_shipped(path=None):
    """(Re)generate ``robjax/models/cartesian_parallel.xml`` (``python -m robjax.mjx.parallel``)."""
    import pathlib

    import jax

    jax.config.update("jax_enable_x64", True)
    from robjax.plants import cartesian_parallel

    out = pathlib.Path(path) if path else pathlib.Path(__file__).parents[1] / "models" / "cartesian_parallel.xml"
    out.write_text(cartesian_parallel_mjcf(cartesian_parallel()), encoding="utf-8")
    return out


if __name__ == "__main__":
    print(write_shipped())
