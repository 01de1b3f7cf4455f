"""Generic serial chain: Denavit-Hartenberg kinematics, recursive Newton-Euler
inverse dynamics and the composite-rigid-body mass matrix.

Each link i carries a frame F_i placed by the DH parameters (a, d, alpha, offset):

* standard DH (Corke, Spong): F_i = F_{i-1} Rz(theta) Tz(d) Tx(a) Rx(alpha),
  joint i moves about / along z_{i-1};
* modified DH (Craig): F_i = F_{i-1} Rx(alpha) Tx(a) Rz(theta) Tz(d),
  joint i moves about / along z_i;

with theta = q_i + offset (revolute) or d = q_i + offset (prismatic).

Link i has mass m_i, centre of mass r_i and inertia I_i about its centre of mass,
both in F_i.  The motor of joint i adds the armature G_i^2 Jm_i, viscous friction
G_i^2 B_i qd_i and Coulomb friction |G_i| Tc_i (Tc = (Tc+, Tc-), the value used for
positive / negative velocity, as in Corke's Robotics Toolbox).  The Coulomb step is
smoothed as

    f_c(qd) = s ( (Tc+ - Tc-)/2 + (Tc+ + Tc-)/2 s ),   s = tanh(qd / coulomb_width),

which equals Tc+ for qd >> w, Tc- for qd << -w, vanishes at qd = 0 and is smooth,
so gradients exist; ``coulomb_width`` w (rad/s, default 0.02) is the documented width.  Its
slope |G| Tc / w at rest acts as a stiff damper: w = 0.02 keeps explicit Euler and RK4 stable
at dt = 1 ms on the Puma 560 (w = 1e-3 does not, and long-horizon gradients overflow), while
the model still equals the step to 1e-12 relative for |qd| >= 0.3 rad/s.

An end-effector payload (mass, centre of mass and inertia in the last link frame)
is lumped into the last link.  The inverse dynamics are linear in the barycentric
parameters of each link (m, m r, I about the frame origin) and in the armature and
friction coefficients: 14 per link, the vector ``inertial_parameters``.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

import numpy as np

from robjax._checks import (
    as_float_array,
    is_concrete,
    require_finite,
    require_inertia,
    require_positive,
)
from robjax._pytree import pytree_dataclass, static_field
from robjax.plants.base import Plant

PARAMS_PER_LINK = 14  # m, m r (3), I_O (xx, xy, xz, yy, yz, zz), armature, Fv, Fc+, Fc-


def _skew(v):
    return jnp.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]], dtype=v.dtype)


def _transform(R, p):
    top = jnp.concatenate([R, p[:, None]], axis=1)
    bottom = jnp.array([[0.0, 0.0, 0.0, 1.0]], dtype=R.dtype)
    return jnp.concatenate([top, bottom], axis=0)


@pytree_dataclass
class SerialChain(Plant):
    """Serial manipulator; see the module docstring for the model.

    Shapes (n joints): a, d, alpha, offset, mass, motor_inertia, gear_ratio, viscous: (n,);
    com: (n, 3); inertia: (n, 3, 3) about the centre of mass in the link frame;
    coulomb: (n, 2) = (Tc+, Tc-) motor side; gravity_vector: (3,), e.g. (0, 0, -9.81);
    payload_mass: (); payload_com: (3,); payload_inertia: (3, 3); base, tool: (4, 4).
    """

    a: jax.Array
    d: jax.Array
    alpha: jax.Array
    offset: jax.Array
    theta: jax.Array
    mass: jax.Array
    com: jax.Array
    inertia: jax.Array
    motor_inertia: jax.Array
    gear_ratio: jax.Array
    viscous: jax.Array
    coulomb: jax.Array
    gravity_vector: jax.Array
    payload_mass: jax.Array
    payload_com: jax.Array
    payload_inertia: jax.Array
    base: jax.Array
    tool: jax.Array
    coulomb_width: jax.Array
    joint_types: tuple = static_field(default=())
    convention: str = static_field(default="standard")
    name: str = static_field(default="chain")

    # ------------------------------------------------------------------ basics
    @property
    def dof(self) -> int:
        return len(self.joint_types)

    def _revolute(self, like):
        """Static 0/1 mask of revolute joints (joint types are metadata, not traced), in the
        floating dtype of ``like`` so that float32 plants stay float32."""
        return np.array([1.0 if j == "R" else 0.0 for j in self.joint_types], dtype=jnp.result_type(like))

    def _joint_transforms(self, q):
        """All DH transforms F_{i-1} -> F_i at once, as (R (n, 3, 3), p (n, 3)).
        Revolute: theta = q + offset, d fixed; prismatic: theta = ``theta``, d = d + q + offset."""
        rev = self._revolute(self.offset)
        theta = rev * (q + self.offset) + (1 - rev) * self.theta
        dist = self.d + (1 - rev) * (q + self.offset)
        ct, st, ca, sa = jnp.cos(theta), jnp.sin(theta), jnp.cos(self.alpha), jnp.sin(self.alpha)
        o, z = jnp.ones_like(ct), jnp.zeros_like(ct)
        Rz = jnp.stack([jnp.stack([ct, -st, z], -1), jnp.stack([st, ct, z], -1), jnp.stack([z, z, o], -1)], -2)
        Rx = jnp.stack([jnp.stack([o, z, z], -1), jnp.stack([z, ca, -sa], -1), jnp.stack([z, sa, ca], -1)], -2)
        if self.convention == "standard":
            p = jnp.stack([self.a * ct, self.a * st, dist], -1)
            return Rz @ Rx, p
        p = jnp.stack([self.a, -sa * dist, ca * dist], -1)
        return Rx @ Rz, p

    def link_frames(self, q):
        """World poses (R_i, p_i) of F_0 (the base) .. F_n, and joint axes (z_i, o_i) in world.

        Returns Rs (n+1, 3, 3), ps (n+1, 3), axes (n, 3), axis_points (n, 3).
        """
        Rj, pj = self._joint_transforms(q)
        R, p = self.base[:3, :3], self.base[:3, 3]
        Rs, ps = [R], [p]
        for i in range(self.dof):
            R, p = R @ Rj[i], p + R @ pj[i]
            Rs.append(R)
            ps.append(p)
        Rs, ps = jnp.stack(Rs), jnp.stack(ps)
        if self.convention == "standard":
            return Rs, ps, Rs[:-1, :, 2], ps[:-1]
        return Rs, ps, Rs[1:, :, 2], ps[1:]

    def forward_kinematics(self, q, frame: int = -1):
        """Pose of link frame ``frame`` (0 = base, 1..n = links) or the tool (-1)."""
        Rs, ps, _, _ = self.link_frames(q)
        if frame == -1:
            return _transform(Rs[-1], ps[-1]) @ self.tool
        return _transform(Rs[frame], ps[frame])

    def jacobian(self, q, frame: int = -1):
        """Geometric Jacobian [v; omega] of the frame origin (world frame), from the joint axes:
        revolute column [z x (p - o); z], prismatic [z; 0], zero for joints beyond the frame."""
        T = self.forward_kinematics(q, frame)
        _, _, z, o = self.link_frames(q)
        rev = self._revolute(self.offset)[:, None]
        k = self.dof if frame == -1 else frame
        active = (np.arange(self.dof) < k)[:, None]
        lin = rev * jnp.cross(z, T[:3, 3] - o) + (1 - rev) * z
        return (active * jnp.concatenate([lin, rev * z], axis=1)).T

    # -------------------------------------------------- inertial parameters
    def _link_barycentric(self):
        """(m, m r, I_O) per link in its own frame, the payload lumped into the last link."""
        m = self.mass
        mr = self.mass[:, None] * self.com

        def about_origin(I_c, mass, r):
            return I_c + mass * (jnp.dot(r, r) * jnp.eye(3, dtype=r.dtype) - jnp.outer(r, r))

        IO = jax.vmap(about_origin)(self.inertia, self.mass, self.com)
        pm, pc = self.payload_mass, self.payload_com
        m = m.at[-1].add(pm)
        mr = mr.at[-1].add(pm * pc)
        IO = IO.at[-1].add(about_origin(self.payload_inertia, pm, pc))
        return m, mr, IO

    def _joint_side_motor(self):
        G = self.gear_ratio
        return G**2 * self.motor_inertia, G**2 * self.viscous, jnp.abs(G)[:, None] * self.coulomb

    def inertial_parameters(self):
        """theta (14 n,): per link [m, m rx, m ry, m rz, Ixx, Ixy, Ixz, Iyy, Iyz, Izz (about the
        link-frame origin, payload included), G^2 Jm, G^2 B, |G| Tc+, |G| Tc-]."""
        m, mr, IO = self._link_barycentric()
        arm, fv, fc = self._joint_side_motor()
        I6 = jnp.stack(
            [IO[:, 0, 0], IO[:, 0, 1], IO[:, 0, 2], IO[:, 1, 1], IO[:, 1, 2], IO[:, 2, 2]], axis=1
        )
        return jnp.concatenate(
            [m[:, None], mr, I6, arm[:, None], fv[:, None], fc], axis=1
        ).reshape(-1)

    def with_inertial_parameters(self, theta):
        """A plant with the given theta: masses, COMs, COM inertias and motor terms recovered
        (payload folded into the last link, unit gear ratio)."""
        th = theta.reshape(self.dof, PARAMS_PER_LINK)
        m, mr = th[:, 0], th[:, 1:4]
        I6 = th[:, 4:10]
        IO = jnp.stack(
            [
                jnp.stack([I6[:, 0], I6[:, 1], I6[:, 2]], -1),
                jnp.stack([I6[:, 1], I6[:, 3], I6[:, 4]], -1),
                jnp.stack([I6[:, 2], I6[:, 4], I6[:, 5]], -1),
            ],
            axis=1,
        )
        safe_m = jnp.where(m == 0, 1.0, m)
        r = mr / safe_m[:, None]
        Ic = IO - jax.vmap(lambda mm, rr: mm * (rr @ rr * jnp.eye(3, dtype=rr.dtype) - jnp.outer(rr, rr)))(m, r)
        one = jnp.ones_like(self.gear_ratio)
        return dataclasses.replace(
            self,
            mass=m, com=r, inertia=Ic,
            motor_inertia=th[:, 10], gear_ratio=one, viscous=th[:, 11], coulomb=th[:, 12:14],
            payload_mass=jnp.zeros_like(self.payload_mass),
            payload_com=jnp.zeros_like(self.payload_com),
            payload_inertia=jnp.zeros_like(self.payload_inertia),
        )

    def regressor(self, q, qd, qdd):
        """Y with inverse_dynamics = Y theta: jacfwd of RNEA in the barycentric parameters."""
        theta = self.inertial_parameters()
        return jax.jacfwd(lambda th: self._rnea_theta(th, q, qd, qdd, True))(theta)

    # ------------------------------------------------------------- dynamics
    def friction(self, qd):
        _, fv, fc = self._joint_side_motor()
        return fv * qd + self._coulomb(fc, qd)

    def _coulomb(self, fc, qd):
        s = jnp.tanh(qd / self.coulomb_width)
        return s * (0.5 * (fc[:, 0] - fc[:, 1]) + 0.5 * (fc[:, 0] + fc[:, 1]) * s)

    @staticmethod
    def _unpack(theta, n):
        th = theta.reshape(n, PARAMS_PER_LINK)
        I6 = th[:, 4:10]
        IO = jnp.stack(
            [
                jnp.stack([I6[:, 0], I6[:, 1], I6[:, 2]], -1),
                jnp.stack([I6[:, 1], I6[:, 3], I6[:, 4]], -1),
                jnp.stack([I6[:, 2], I6[:, 4], I6[:, 5]], -1),
            ],
            axis=1,
        )
        return th[:, 0], th[:, 1:4], IO, th[:, 10], th[:, 11], th[:, 12:14]

    def _rnea_theta(self, theta, q, qd, qdd, with_friction):
        """Recursive Newton-Euler in world coordinates, vectorised over links.

        Outward recursion (written as cumulative sums over joints k <= i):
            omega_i = omega_{i-1} + z_i qd_i,
            alpha_i = alpha_{i-1} + z_i qdd_i + omega_{i-1} x z_i qd_i     (revolute),
            a_{O_i} = a_{O_{i-1}} + alpha_{i-1} x (O_i - O_{i-1}) + omega_{i-1} x (omega_{i-1} x (O_i - O_{i-1}))
                      + [revolute]  (alpha_i - alpha_{i-1}) x (O_i - o_i) + omega_i x (omega_i x (O_i - o_i))
                                    - omega_{i-1} x (omega_{i-1} x (O_i - o_i))
                      + [prismatic] 2 omega_{i-1} x z_i qd_i + z_i qdd_i,
        the base accelerating at -g so that gravity enters every link.  Inward recursion (reverse
        cumulative sums): each link's Newton-Euler wrench about its frame origin O_k,
            f_k = m a_O + alpha x (m r) + omega x (omega x m r),
            n_k = I_O alpha + omega x I_O omega + (m r) x a_O,
        summed over links k >= i as a force F_i and a moment about the world origin, then
        projected on joint i's axis: tau_i = z_i . (N_i - o_i x F_i) (revolute) or z_i . F_i.
        """
        n = self.dof
        m, mr_l, IO_l, arm, fv, fc = self._unpack(theta, n)
        Rs, ps, z, o = self.link_frames(q)
        R, O = Rs[1:], ps[1:]
        rev = self._revolute(self.offset)[:, None]
        dt = Rs.dtype
        zero = jnp.zeros((1, 3), dtype=dt)
        w = jnp.cumsum(rev * z * qd[:, None], axis=0)
        w_prev = jnp.concatenate([zero, w[:-1]], axis=0)
        wd = jnp.cumsum(rev * (z * qdd[:, None] + jnp.cross(w_prev, z * qd[:, None])), axis=0)
        wd_prev = jnp.concatenate([zero, wd[:-1]], axis=0)
        O_prev = ps[:-1]
        dO = O - O_prev
        r = O - o

        def ww(a, b):
            return jnp.cross(a, jnp.cross(a, b))

        increments = (
            jnp.cross(wd_prev, dO) + ww(w_prev, dO)
            + rev * (jnp.cross(wd - wd_prev, r) + ww(w, r) - ww(w_prev, r))
            + (1 - rev) * (2.0 * jnp.cross(w_prev, z * qd[:, None]) + z * qdd[:, None])
        )
        a_O = -self.gravity_vector.astype(dt) + jnp.cumsum(increments, axis=0)
        mr = jnp.einsum("nij,nj->ni", R, mr_l)
        IO = jnp.einsum("nij,njk,nlk->nil", R, IO_l, R)
        f = m[:, None] * a_O + jnp.cross(wd, mr) + ww(w, mr)
        n_O = (jnp.einsum("nij,nj->ni", IO, wd) + jnp.cross(w, jnp.einsum("nij,nj->ni", IO, w))
               + jnp.cross(mr, a_O))
        n_0 = n_O + jnp.cross(O, f)  # about the world origin

        def tail_sum(x):
            return jnp.flip(jnp.cumsum(jnp.flip(x, 0), axis=0), 0)

        F, N = tail_sum(f), tail_sum(n_0)
        tau = jnp.sum(z * (rev * (N - jnp.cross(o, F)) + (1 - rev) * F), axis=1) + arm * qdd
        if with_friction:
            tau = tau + fv * qd + self._coulomb(fc, qd)
        return tau

    def rigid_inverse_dynamics(self, q, qd, qdd):
        """RNEA without friction (armature G^2 Jm qdd included)."""
        return self._rnea_theta(self.inertial_parameters(), q, qd, qdd, False)

    def gravity(self, q):
        z = jnp.zeros_like(q)
        return self._rnea_theta(self.inertial_parameters(), q, z, z, False)

    def mass_matrix(self, q):
        """Composite-rigid-body algorithm in world coordinates, vectorised:
        M_ij = S_i^T I^c_max(i,j) S_j, with S_i the joint's unit twist [z; o x z] (revolute) or
        [0; z] (prismatic) at the world origin, I^c_k = sum_{l >= k} I_l the composite spatial
        inertia (about the world origin) of links k..n, and the armature on the diagonal."""
        n = self.dof
        Rs, ps, z, o = self.link_frames(q)
        m, mr_l, IO_l = self._link_barycentric()
        R, p = Rs[1:], ps[1:]
        dt = Rs.dtype
        mr = jnp.einsum("nij,nj->ni", R, mr_l)
        I_O = jnp.einsum("nij,njk,nlk->nil", R, IO_l, R)
        sp, smr = jax.vmap(_skew)(p), jax.vmap(_skew)(mr)
        # shift each link's inertia from its origin p to the world origin: h = m p + m r
        I_0 = I_O - m[:, None, None] * sp @ sp - sp @ smr - smr @ sp
        h = jax.vmap(_skew)(m[:, None] * p + mr)
        eye = jnp.broadcast_to(jnp.eye(3, dtype=dt), (n, 3, 3))
        spatial = jnp.concatenate(
            [jnp.concatenate([I_0, h], 2), jnp.concatenate([-h, m[:, None, None] * eye], 2)], 1
        )
        composite = jnp.flip(jnp.cumsum(jnp.flip(spatial, 0), axis=0), 0)
        rev = self._revolute(self.offset)[:, None]
        S = jnp.concatenate([rev * z, rev * jnp.cross(o, z) + (1 - rev) * z], axis=1)
        idx = np.maximum.outer(np.arange(n), np.arange(n))
        M = jnp.einsum("ia,ijab,jb->ij", S, composite[idx], S)
        arm, _, _ = self._joint_side_motor()
        return M + jnp.diag(arm)

    def potential_energy(self, q):
        """V = -sum_i g^T (m_i p_i + R_i m_i r_i) (payload included)."""
        Rs, ps, _, _ = self.link_frames(q)
        m, mr, _ = self._link_barycentric()
        com_moment = m[:, None] * ps[1:] + jnp.einsum("nij,nj->ni", Rs[1:], mr)
        return -jnp.sum(com_moment @ self.gravity_vector)


def serial_chain(
    *,
    a,
    d,
    alpha,
    mass,
    com,
    inertia,
    offset=None,
    theta=None,
    joint_types=None,
    convention: str = "standard",
    motor_inertia=None,
    gear_ratio=None,
    viscous=None,
    coulomb=None,
    gravity=(0.0, 0.0, -9.81),
    payload_mass=0.0,
    payload_com=(0.0, 0.0, 0.0),
    payload_inertia=None,
    base=None,
    tool=None,
    coulomb_width=0.02,
    name: str = "chain",
) -> SerialChain:
    """Build and validate a :class:`SerialChain`.  ``inertia`` may be (n, 3, 3) or (n, 6) as
    (Ixx, Iyy, Izz, Ixy, Iyz, Ixz); joint_types is a string like "RRP" (default all revolute)."""
    a = as_float_array("a", a)
    if a.ndim != 1 or a.shape[0] < 1:
        raise ValueError(f"a must be a non-empty vector of DH link lengths, got shape {a.shape}")
    n = a.shape[0]
    joint_types = tuple(joint_types or "R" * n)
    if len(joint_types) != n or any(j not in ("R", "P") for j in joint_types):
        raise ValueError(f"joint_types must be {n} letters R or P, got {joint_types!r}")
    if convention not in ("standard", "modified"):
        raise ValueError(f"convention must be 'standard' or 'modified', got {convention!r}")

    def vec(name_, x, default=0.0):
        x = default * jnp.ones(n) if x is None else x
        return as_float_array(name_, x, (n,))

    inertia = as_float_array("inertia", inertia)
    if inertia.shape == (n, 6):
        xx, yy, zz, xy, yz, xz = (inertia[:, k] for k in range(6))
        inertia = jnp.stack(
            [jnp.stack([xx, xy, xz], -1), jnp.stack([xy, yy, yz], -1), jnp.stack([xz, yz, zz], -1)], 1
        )
    if inertia.shape != (n, 3, 3):
        raise ValueError(f"inertia must have shape ({n}, 3, 3) or ({n}, 6), got {inertia.shape}")
    chain = SerialChain(
        a=a,
        d=vec("d", d),
        alpha=vec("alpha", alpha),
        offset=vec("offset", offset),
        theta=vec("theta", theta),
        mass=vec("mass", mass),
        com=as_float_array("com", com, (n, 3)),
        inertia=inertia,
        motor_inertia=vec("motor_inertia", motor_inertia),
        gear_ratio=vec("gear_ratio", gear_ratio, 1.0),
        viscous=vec("viscous", viscous),
        coulomb=as_float_array("coulomb", jnp.zeros((n, 2)) if coulomb is None else coulomb, (n, 2)),
        gravity_vector=as_float_array("gravity", gravity, (3,)),
        payload_mass=as_float_array("payload_mass", payload_mass, ()),
        payload_com=as_float_array("payload_com", payload_com, (3,)),
        payload_inertia=as_float_array(
            "payload_inertia", jnp.zeros((3, 3)) if payload_inertia is None else payload_inertia, (3, 3)
        ),
        base=as_float_array("base", jnp.eye(4) if base is None else base, (4, 4)),
        tool=as_float_array("tool", jnp.eye(4) if tool is None else tool, (4, 4)),
        coulomb_width=as_float_array("coulomb_width", coulomb_width, ()),
        joint_types=joint_types,
        convention=convention,
        name=name,
    )
    validate_chain(chain)
    return chain


def validate_chain(chain: SerialChain) -> None:
    """Raise ``ValueError`` naming the first physically invalid parameter (concrete values only)."""
    for field in dataclasses.fields(chain):
        value = getattr(chain, field.name)
        if isinstance(value, jax.Array) and is_concrete(value):
            require_finite(field.name, value)
    require_positive("mass", chain.mass, strict=False)
    if is_concrete(chain.mass) and float(jnp.sum(chain.mass)) <= 0:
        raise ValueError("mass must have at least one positive link mass")
    # Symmetric positive semi-definite is required; the triangle inequality is not, because
    # published data violate it (Puma 560 link 3: 0.0125 + 0.066 < 0.086, Armstrong 1986).
    # ``triangle_inequality_violations`` reports it; fitted models (RX-60) enforce it.
    require_inertia("inertia", chain.inertia, triangle=False, mass=chain.mass)
    require_positive("motor_inertia", chain.motor_inertia, strict=False)
    require_positive("viscous", chain.viscous, strict=False)
    require_positive("payload_mass", chain.payload_mass, strict=False)
    require_inertia("payload_inertia", chain.payload_inertia, triangle=False)
    require_positive("coulomb_width", chain.coulomb_width)
    if is_concrete(chain.coulomb):
        c = np.asarray(chain.coulomb)
        if np.any(c[:, 0] < 0) or np.any(c[:, 1] > 0):
            raise ValueError(f"coulomb must be (Tc+ >= 0, Tc- <= 0) per joint, got {c}")


def triangle_inequality_violations(chain: SerialChain) -> list[int]:
    """Indices of links with positive mass whose principal moments break I1 + I2 >= I3."""
    bad = []
    for k, (m, I) in enumerate(zip(np.asarray(chain.mass), np.asarray(chain.inertia))):
        ev = np.linalg.eigvalsh(I)
        if m > 0 and ev[0] + ev[1] < ev[2] * (1 - 1e-9):
            bad.append(k)
    return bad
