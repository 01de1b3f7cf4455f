"""MJCF (MuJoCo XML) generated from the analytic plants, with exactly their parameters.

Frames.  MuJoCo moves a body about / along a joint axis fixed in the body's own frame, so body
i's frame B_i is placed where joint i acts, and link i's DH frame F_i = B_i T_i is a fixed
transform of it:

* standard DH (joint i about z_{i-1}): B_i = F_{i-1} P_i with P_i = Rz(offset) (revolute) or
  Rz(theta) Tz(d + offset) (prismatic), and T_i = Tz(d) Tx(a) Rx(alpha) (revolute) or
  Tx(a) Rx(alpha) (prismatic);
* modified DH (joint i about z_i): B_i = F_i at q = 0, P_i = Rx(alpha) Tx(a) Rz(offset) Tz(d)
  (revolute) or Rx(alpha) Tx(a) Rz(theta) Tz(d + offset) (prismatic), T_i = I.

Body i is placed in body i-1 at T_{i-1} P_i (T_0 = the chain's ``base``), its hinge / slide is
the body's z axis through its origin and its ``<inertial>`` is link i's mass, centre of mass
T_i r_i and inertia R(T_i) I_i R(T_i)^T (about the centre of mass, ``fullinertia``).  The
payload is a jointless child body ``payload`` of the last link (welded, so MuJoCo lumps it
exactly as the analytic model does), the tool frame a site ``tool``.

Motor terms: ``armature`` = G^2 Jm, ``damping`` = G^2 B (viscous).  Coulomb friction is *not*
exported by default: MuJoCo's ``frictionloss`` is a soft constraint solved each step (a
dry-friction force bounded by |G| Tc, sticking at zero velocity), not robjax's smooth
tanh(qd / w) model, and it is symmetric (one value per joint, robjax has Tc+ != Tc-).  With
``coulomb=True`` the mean |G| (Tc+ - Tc-)/2 is written as ``frictionloss``; such a model
no longer matches the analytic one exactly and its gradients need forward mode (see
:mod:`robjax.mjx.plant`).

Contacts are disabled (``<flag contact="disable"/>``; the models have no geoms either) and
Euler's implicit damping is disabled (``eulerdamp="disable"``), so MuJoCo's Euler step is the
same semi-implicit Euler as :func:`robjax.simulate.simulate` with ``integrator="euler"``.

Inertias MuJoCo's compiler rejects.  MuJoCo requires each body's principal moments to obey
the triangle inequality A + B >= C; published data break it (Puma 560 link 1 is a lumped 0.35
kg m^2 about one axis, link 3 has 0.0125 + 0.066 < 0.086, see
:func:`robjax.plants.chain.triangle_inequality_violations`).  For such bodies the XML asks the
compiler to balance them (``<compiler balanceinertia="true"/>``, so plain MuJoCo still loads
the file, with averaged moments) and stores the exact inertia in a
``<custom><numeric name="robjax_inertia_<body>" data="Ixx Iyy Izz Ixy Ixz Iyz"/>``;
:func:`robjax.mjx.plant.load_mjcf` writes it back into ``body_inertia`` / ``body_iquat``
after compiling, which MuJoCo's runtime accepts (only the compiler checks).  Likewise a
massless moving body (Puma 560 link 1) is written with mass 1e-9 and an exact
``robjax_mass_<body>`` of 0, and zero principal moments (the planar arm's thin rods) as 1e-9
with the exact inertia in ``robjax_inertia_<body>``.
"""
from __future__ import annotations

import numpy as np

_TRIANGLE_TOL = 1e-12
_PLACEHOLDER_MASS = 1e-9
_PLACEHOLDER_MOMENT = 1e-9  # likewise for zero principal moments (thin rods)  # written for massless moving bodies, overridden to 0 on loading


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _tr(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _quat(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _num(x):
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _pose_attrs(T):
    return f'pos="{_num(T[:3, 3])}" quat="{_num(_quat(T[:3, :3]))}"'


def _violates_triangle(I):
    ev = np.linalg.eigvalsh(0.5 * (I + I.T))
    return ev[0] + ev[1] < ev[2] - _TRIANGLE_TOL * max(1.0, ev[2])


def _full(I):
    return np.array([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])


class _Writer:
    def __init__(self):
        self.lines, self.custom = [], []

    def inertial(self, body, mass, com, I, indent, moving=True):
        """``<inertial>`` with principal moments (``diaginertia``, plus ``quat`` unless I is
        diagonal); an inertia the compiler would reject is also stored exactly in ``<custom>``."""
        I = 0.5 * (I + I.T)
        scale = max(np.max(np.abs(I)), 1e-300)
        I = np.where(np.abs(I) < 1e-14 * scale, 0.0, I)
        if float(mass) == 0.0 and not np.any(I):
            return
        ev_exact = np.linalg.eigvalsh(I)
        exact_needed = _violates_triangle(I) or (moving and ev_exact[0] <= _PLACEHOLDER_MOMENT)
        if exact_needed:
            self.custom.append(f'    <numeric name="robjax_inertia_{body}" data="{_num(_full(I))}"/>')
        if moving and float(mass) == 0.0:  # the compiler wants mass > 0 on moving bodies
            self.custom.append(f'    <numeric name="robjax_mass_{body}" data="0.0"/>')
            mass = _PLACEHOLDER_MASS
        if np.any(I - np.diag(np.diag(I))):
            ev, V = np.linalg.eigh(I)
            if np.linalg.det(V) < 0:
                V[:, 0] = -V[:, 0]
            rot = f' quat="{_num(_quat(V))}"'
        else:
            ev, rot = np.diag(I), ""
        if exact_needed:  # what the compiler accepts; the exact value is restored on loading
            ev = np.maximum(ev, _PLACEHOLDER_MOMENT)
        self.lines.append(
            f'{indent}<inertial pos="{_num(com)}"{rot} mass="{float(mass)!r}" diaginertia="{_num(ev)}"/>'
        )


def _header(name, gravity, timestep, integrator):
    return [
        f'<mujoco model="{name}">',
        '  <compiler angle="radian" autolimits="true" balanceinertia="true"/>',
        f'  <option gravity="{_num(gravity)}" timestep="{float(timestep)!r}" integrator="{integrator}">',
        '    <flag contact="disable" eulerdamp="disable"/>',
        "  </option>",
        "  <worldbody>",
    ]


def _footer(w, nu_joints):
    out = ["  </worldbody>"]
    if w.custom:
        out += ["  <custom>"] + w.custom + ["  </custom>"]
    out.append("</mujoco>")
    return out


def joint_frames(chain):
    """(P, T): per joint the 4x4 numpy placement P_i of body i in link i-1's DH frame and the
    fixed transform T_i from body i's frame to link i's DH frame (module docstring; concrete
    kinematic parameters)."""
    g = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
    a, d, alpha, off, th = g(chain.a), g(chain.d), g(chain.alpha), g(chain.offset), g(chain.theta)
    std = chain.convention == "standard"
    P, T = [], []
    for i, jt in enumerate(chain.joint_types):
        if std:
            if jt == "R":
                P.append(_rz(off[i]))
                T.append(_tr(z=d[i]) @ _tr(x=a[i]) @ _rx(alpha[i]))
            else:
                P.append(_rz(th[i]) @ _tr(z=d[i] + off[i]))
                T.append(_tr(x=a[i]) @ _rx(alpha[i]))
        else:
            rot = _rz(off[i]) if jt == "R" else _rz(th[i])
            dist = d[i] if jt == "R" else d[i] + off[i]
            P.append(_rx(alpha[i]) @ _tr(x=a[i]) @ rot @ _tr(z=dist))
            T.append(np.eye(4))
    return P, T


def chain_to_mjcf(chain, *, timestep: float = 1e-3, integrator: str = "Euler",
                  coulomb: bool = False, name: str | None = None) -> str:
    """MJCF of a :class:`robjax.plants.chain.SerialChain` (concrete parameters)."""
    g = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
    n = chain.dof
    mass, com, inertia = g(chain.mass), g(chain.com), g(chain.inertia)
    G = g(chain.gear_ratio)
    armature, damping = G**2 * g(chain.motor_inertia), G**2 * g(chain.viscous)
    fc = np.abs(G)[:, None] * g(chain.coulomb)
    frictionloss = 0.5 * (fc[:, 0] - fc[:, 1]) if coulomb else np.zeros(n)
    P, T = joint_frames(chain)
    w = _Writer()
    lines = _header(name or chain.name, g(chain.gravity_vector), timestep, integrator)
    parent_T = g(chain.base)
    for i in range(n):
        ind = "    " + "  " * i
        lines.append(f'{ind}<body name="link{i + 1}" {_pose_attrs(parent_T @ P[i])}>')
        kind = "hinge" if chain.joint_types[i] == "R" else "slide"
        lines.append(
            f'{ind}  <joint name="joint{i + 1}" type="{kind}" axis="0 0 1" '
            f'armature="{float(armature[i])!r}" damping="{float(damping[i])!r}" '
            f'frictionloss="{float(frictionloss[i])!r}"/>'
        )
        R = T[i][:3, :3]
        w.lines = lines
        w.inertial(f"link{i + 1}", mass[i], T[i][:3, 3] + R @ com[i], R @ inertia[i] @ R.T, ind + "  ")
        parent_T = T[i]
    ind = "    " + "  " * n
    lines.append(f'{ind}<body name="payload" {_pose_attrs(T[-1])}>')
    w.inertial("payload", g(chain.payload_mass), g(chain.payload_com), g(chain.payload_inertia), ind + "  ",
               moving=False)
    lines.append(f'{ind}</body>')
    lines.append(f'{ind}<site name="tool" {_pose_attrs(T[-1] @ g(chain.tool))}/>')
    for i in reversed(range(n)):
        lines.append("    " + "  " * i + "</body>")
    return "\n".join(lines + _footer(w, n)) + "\n"


def single_joint_to_mjcf(plant, *, timestep: float = 1e-3, integrator: str = "Euler",
                         name: str = "single_joint") -> str:
    """MJCF of :class:`robjax.plants._single_joint.SingleJoint`: a hinge about z, gravity -g y,
    the mass m at (r, 0, 0) (so the gravity torque is m g r cos q) and the remaining inertia
    M - m r^2 about the centre of mass (so the inertia about the joint is M); viscous b."""
    M, m, r, b, gv = (float(np.asarray(x)) for x in (plant.M, plant.m, plant.r, plant.b, plant.g))
    Ic = M - m * r * r
    if Ic <= 0:
        raise ValueError(f"single joint needs M > m r^2 to be a rigid body, got M={M}, m r^2={m * r * r}")
    w = _Writer()
    lines = _header(name, (0.0, -gv, 0.0), timestep, integrator)
    lines.append('    <body name="link1" pos="0 0 0">')
    lines.append(f'      <joint name="joint1" type="hinge" axis="0 0 1" damping="{b!r}"/>')
    w.lines = lines
    w.inertial("link1", m, np.array([r, 0.0, 0.0]), np.diag([Ic, Ic, Ic]), "      ")
    lines.append("    </body>")
    return "\n".join(lines + _footer(w, 1)) + "\n"


def to_mjcf(plant, **kwargs) -> str:
    """MJCF of an analytic plant: a :class:`SerialChain` or a :class:`SingleJoint`."""
    from robjax.plants.chain import SerialChain
    from robjax.plants._single_joint import SingleJoint

    if isinstance(plant, SerialChain):
        return chain_to_mjcf(plant, **kwargs)
    if isinstance(plant, SingleJoint):
        return single_joint_to_mjcf(plant, **kwargs)
    raise TypeError(f"no MJCF export for {type(plant).__name__} (SerialChain or SingleJoint)")


def _shipped_plants():
    """The analytic plants whose MJCF ships in ``robjax/models`` (Coulomb friction zeroed:
    see the module docstring)."""
    from robjax.plants import planar, puma560, single_joint
    from robjax.plants._rx60 import rx60

    return {
        "single_joint": single_joint(),
        "planar2": planar(2),
        "puma560": puma560(coulomb=np.zeros((6, 2))),
        "rx60": rx60(),
    }


#: Names of the shipped models (``robjax/models/<name>.xml``).
SHIPPED = ("single_joint", "planar2", "puma560", "rx60")


def model_path(name: str):
    """Path of the shipped MJCF ``robjax/models/<name>.xml``."""
    from importlib import resources

    if name not in SHIPPED:
        raise ValueError(f"no shipped model {name!r}; choose from {SHIPPED}")
    return resources.files("robjax").joinpath("models", f"{name}.xml")


def write_shipped(directory=None) -> list:
    """(Re)generate the shipped MJCF files (``python -m robjax.mjx.mjcf``)."""
    import pathlib

    import jax

    jax.config.update("jax_enable_x64", True)
    out = pathlib.Path(directory) if directory else pathlib.Path(__file__).parents[1] / "models"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, plant in _shipped_plants().items():
        path = out / f"{name}.xml"
        path.write_text(to_mjcf(plant, name=name), encoding="utf-8")
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_shipped():
        print(p)
