"""3-DOF Cartesian parallel manipulator (seed chapter "Cartesian Parallel Manipulator Modeling,
Control and Simulation", section 3.2, eqs. 30-39), in the chapter's form

    F = M(q) q'' + G(q, q') q' + K(q),
    M(q) = 2 A I + Gamma^T 2B Gamma,      G(q, q') = Gamma^T 2B Gamma',
    K(q) = -[0, 0, E] + Gamma^T C [-cos th_11, sin th_21, 0],

with q = [x, y, z] the actuated joint displacements, F the actuator forces and
[th_11', th_21', th_31'] = Gamma(q) q' (eq. 30).

Geometry (our choice, documented because the seed extraction starts at eq. 30 and omits the
chapter's geometry section).  A 3-PRRR architecture (the Kim & Tsai style of Cartesian parallel
manipulator; not checked against the missing section), chosen because it gives exactly the
chapter's structure - one link angle th_i1 per limb, a scalar A and B, gravity acting through
th_11 and th_21 only.  z is vertical (gravity -g z), and limb i (i = 1, 2, 3 along x, y, z) is

    actuated slider along axis e_i  ->  revolute R1 (axis || e_i, on the slider)
    ->  proximal link, length L1, angle th_i1  ->  elbow revolute (|| e_i)
    ->  distal link, length L2  ->  revolute (|| e_i) on the moving platform.

All revolute axes of limb i are parallel to its slider, so the limb moves the platform along
e_i exactly as far as the slider moves, and is a planar 2R chain in the plane normal to e_i.
The three limbs together keep the platform from rotating, so the platform translates and
q = [x, y, z] is both the vector of slider displacements and the platform position (each
slider's zero chosen at the platform origin).  Limb i's plane has coordinates (u, v) = (q_{i+1}, q_{i+2})
(indices cyclic: limb 1 uses (y, z), limb 2 (z, x), limb 3 (x, y)); th_i1 is measured from the
u axis towards the v axis.  The vector from R1 to the platform revolute is, in that plane,

    r_i = (q_{i+1}, q_{i+2}) + o_i,          o_i = ``offsets[i]`` (a constant 2-vector).

Inverse kinematics of the 2R chain (elbow ``branch`` sigma = +-1):

    th_i1 = atan2(r_iv, r_iu) - sigma arccos((L1^2 + |r_i|^2 - L2^2) / (2 L1 |r_i|)).

Derivation of Gamma.  With the elbow e_i = L1 (cos th_i1, sin th_i1) and the distal link
w_i = r_i - e_i, |w_i| = L2 is constant, so w_i . (r_i' - e_i') = 0 and, since
e_i' = th_i1' (-e_iv, e_iu),

    th_i1' = (w_i . r_i') / (e_i x w_i),    e x w = e_u w_v - e_v w_u,

so row i of Gamma has w_iu / (e_i x w_i) in column i+1, w_iv / (e_i x w_i) in column i+2 and
0 in column i.  It is singular where e_i x w_i = 0 (limb stretched or folded, |r_i| = L1 + L2 or
|L1 - L2|): keep q in the reachable set, which the defaults put around q = 0.

Lagrangian (what A, B, C, E are).  Each slider (mass m_s) translates with q_i'; each proximal
link (mass m_1, centre of mass at c_1 from R1, inertia I_c1 about its centre) translates with
q_i' and rotates with th_i1' about an axis parallel to that translation, so
T_link = 1/2 m_1 q_i'^2 + 1/2 (I_c1 + m_1 c_1^2) th_i1'^2 exactly (no cross term).  Each distal
link (mass m_2) is modelled as two point masses m_2/2 at its end joints - exact for a link
whose mass sits in its joints, an approximation for a uniform rod (it gives the rod
m_2 L2^2/4 instead of m_2 L2^2/12 about its centre) that keeps one angle per limb: one on the
elbow, |v|^2 = q_i'^2 + L1^2 th_i1'^2, one on the platform (mass m_p).  Hence

    T = A (x'^2 + y'^2 + z'^2) + B (th_11'^2 + th_21'^2 + th_31'^2),
    2A = m_p + 3 m_2/2 + m_s + m_1 + m_2/2,     2B = I_c1 + m_1 c_1^2 + m_2 L1^2 / 2.

Heights: the platform and all of limb 3 move with z; the links of limb 1 (plane (y, z)) are
at height c sin th_11, those of limb 2 (plane (z, x)) at c cos th_21, those of limb 3 do not
change height; so V = -E z - C (sin th_11 + cos th_21) + const with

    E = -2A g,       C = -g (m_1 c_1 + m_2 L1 / 2),

which reproduces the chapter's K(q) = dV/dq term for term.

Coriolis.  Because Gamma = d th / dq is an exact Jacobian, Gamma' q' = d/dq(Gamma q') q' and the
chapter's G = Gamma^T 2B Gamma' is not merely a valid factorisation (G q' = the Christoffel
C q', M' - 2G skew): it *is* the Christoffel matrix.  With M = 2A I + 2B Gamma^T Gamma the
Christoffel symbols 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) collapse to
2B sum_l Gamma_li d^2 th_l/dq_j dq_k, whose contraction with q' is 2B (Gamma^T Gamma')_ij.
The protocol's generic Christoffel matrix (``Plant.coriolis``, a jacfwd of M) and
:meth:`chapter_coriolis_matrix` therefore agree as matrices (the tests check the product C q'
and the matrices), and this plant's ``coriolis`` returns the cheaper chapter form.

Friction: viscous F_f = f_v * q' per slider (default 0: the chapter's eq. 39 has none).
Inertial parameters theta = [A, B, C, E, f_v1, f_v2, f_v3]: the inverse dynamics
2A q'' + 2B Gamma^T (Gamma q'' + Gamma' q') - [0, 0, E] + C Gamma^T [-cos, sin, 0] + f_v q' are
linear in theta (Gamma depends only on the geometry L1, L2, o_i).

Default numbers (illustrative, a desktop-size machine; the seed gives none): L1 = L2 = 0.25 m,
o_i = (0.2, 0.2) m (|r_i| = 0.28 m at q = 0), m_p = 1.5 kg, m_s = 0.8 kg, m_1 = 0.4 kg uniform
rod (c_1 = L1/2, I_c1 = m_1 L1^2/12), m_2 = 0.3 kg, g = 9.81 m/s^2.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from robjax._checks import as_float_array, require_finite, require_positive
from robjax.plants.base import Plant
from robjax._pytree import pytree_dataclass, static_field

# Limb i (0-based, slider along e_i) moves in the plane of the coordinates
# (q[LIMB_PLANE_U[i]], q[LIMB_PLANE_V[i]]) = (q_{i+1}, q_{i+2}) (indices mod 3).
LIMB_PLANE_U = (1, 2, 0)
LIMB_PLANE_V = (2, 0, 1)


@pytree_dataclass
class CartesianParallel(Plant):
    """The chapter's coefficients A [kg], B [kg m^2], C [N m], E [N]; geometry
    ``link_lengths`` = (L1, L2) [m], ``offsets`` (3, 2) [m]; ``viscous`` (3,) [N s/m];
    ``branch`` (static) = +1 or -1 elbow configuration.  See the module docstring."""

    A: jax.Array
    B: jax.Array
    C: jax.Array
    E: jax.Array
    link_lengths: jax.Array
    offsets: jax.Array
    viscous: jax.Array
    branch: int = static_field(default=1)

    @property
    def dof(self) -> int:
        return 3

    # --- kinematics ---------------------------------------------------------
    def limb_vectors(self, q):
        """r_i (3, 2): in-plane vector from each limb's slider revolute to its platform revolute."""
        q = jnp.asarray(q)
        return jnp.stack([q[jnp.array(LIMB_PLANE_U)], q[jnp.array(LIMB_PLANE_V)]], axis=-1) + self.offsets

    def link_angles(self, q):
        """[th_11, th_21, th_31]: proximal-link angles from the 2R inverse kinematics."""
        r = self.limb_vectors(q)
        L1, L2 = self.link_lengths[0], self.link_lengths[1]
        d2 = jnp.sum(r * r, axis=-1)
        d = jnp.sqrt(d2)
        beta = jnp.arccos((L1 * L1 + d2 - L2 * L2) / (2.0 * L1 * d))
        return jnp.arctan2(r[:, 1], r[:, 0]) - self.branch * beta

    def gamma(self, q):
        """Gamma(q) (3 x 3), th' = Gamma q' (eq. 30): row i = w_i / (e_i x w_i) in limb i's plane."""
        r = self.limb_vectors(q)
        th = self.link_angles(q)
        L1 = self.link_lengths[0]
        e = L1 * jnp.stack([jnp.cos(th), jnp.sin(th)], axis=-1)
        w = r - e
        cross = e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0]
        eye = jnp.eye(3, dtype=r.dtype)
        Su, Sv = eye[jnp.array(LIMB_PLANE_U)], eye[jnp.array(LIMB_PLANE_V)]  # row i selects q_{i+1}, q_{i+2}
        return (w[:, 0] / cross)[:, None] * Su + (w[:, 1] / cross)[:, None] * Sv

    def gamma_dot(self, q, qd):
        """Gamma'(q, q') = d/dt Gamma(q(t)) along q' (by a forward-mode derivative)."""
        return jax.jvp(self.gamma, (q,), (qd,))[1]

    def forward_kinematics(self, q, frame: int = -1):
        """Pose of the (translating) platform: identity rotation, position q."""
        q = jnp.asarray(q)
        T = jnp.eye(4, dtype=q.dtype)
        return T.at[:3, 3].set(q)

    # --- dynamics (the chapter's eq. 39) -----------------------------------
    def mass_matrix(self, q):
        """M(q) = 2A I + Gamma^T 2B Gamma."""
        G = self.gamma(q)
        return 2.0 * self.A * jnp.eye(3, dtype=G.dtype) + 2.0 * self.B * G.T @ G

    def chapter_coriolis_matrix(self, q, qd):
        """The chapter's G(q, q') = Gamma^T 2B Gamma' (equal to the Christoffel matrix)."""
        return 2.0 * self.B * self.gamma(q).T @ self.gamma_dot(q, qd)

    def coriolis(self, q, qd):
        """C(q, q'): the chapter's G, which for this plant *is* the Christoffel matrix (module
        docstring), so it replaces the protocol default (a jacfwd of M) at a fraction of the
        cost.  ``Plant.coriolis(plant, q, qd)`` still gives the generic form for comparison."""
        return self.chapter_coriolis_matrix(q, qd)

    def gravity(self, q):
        """K(q) = -[0, 0, E] + Gamma^T C [-cos th_11, sin th_21, 0] = dV/dq."""
        return self._gravity(self.link_angles(q), self.gamma(q))

    def _gravity(self, th, G):
        dV_dth = self.C * jnp.stack([-jnp.cos(th[0]), jnp.sin(th[1]), jnp.zeros_like(th[2])])
        return G.T @ dV_dth - self.E * jnp.eye(3, dtype=G.dtype)[2]

    def rigid_inverse_dynamics(self, q, qd, qdd):
        """F = 2A q'' + Gamma^T 2B (Gamma q'' + Gamma' q') + K(q): eq. 39 in one pass
        (Gamma and Gamma' from a single jvp; equal to the protocol's M qdd + C qd + g)."""
        G, Gd = jax.jvp(self.gamma, (q,), (qd,))
        thdd = G @ qdd + Gd @ qd  # th''
        return (2.0 * self.A * qdd + 2.0 * self.B * G.T @ thdd
                + self._gravity(self.link_angles(q), G))

    def potential_energy(self, q):
        """V = -E z - C (sin th_11 + cos th_21)."""
        th = self.link_angles(q)
        return -self.E * jnp.asarray(q)[2] - self.C * (jnp.sin(th[0]) + jnp.cos(th[1]))

    def kinetic_energy(self, q, qd):
        """T = A |q'|^2 + B |th'|^2 with th' = Gamma q' (= 1/2 q'^T M q')."""
        thd = self.gamma(q) @ qd
        return self.A * qd @ qd + self.B * thd @ thd

    def friction(self, qd):
        """Viscous slider friction f_v * q'."""
        return self.viscous * qd

    # --- inertial parameters ----------------------------------------------
    def inertial_parameters(self):
        """theta = [A, B, C, E, f_v1, f_v2, f_v3]."""
        return jnp.concatenate([jnp.stack([self.A, self.B, self.C, self.E]), self.viscous])

    def with_inertial_parameters(self, theta):
        return dataclasses.replace(self, A=theta[0], B=theta[1], C=theta[2], E=theta[3],
                                   viscous=theta[4:7])


def chapter_coefficients(platform_mass, slider_mass, link_mass, link_com, link_inertia,
                         distal_mass, L1, g):
    """(A, B, C, E) from the physical masses (module docstring, "Lagrangian")."""
    two_A = platform_mass + 1.5 * distal_mass + slider_mass + link_mass + 0.5 * distal_mass
    two_B = link_inertia + link_mass * link_com**2 + 0.5 * distal_mass * L1**2
    C = -g * (link_mass * link_com + 0.5 * distal_mass * L1)
    return 0.5 * two_A, 0.5 * two_B, C, -g * two_A


def cartesian_parallel(platform_mass=1.5, slider_mass=0.8, link_mass=0.4, distal_mass=0.3,
                       link_com=None, link_inertia=None, link_lengths=(0.25, 0.25),
                       offsets=None, viscous=(0.0, 0.0, 0.0), g=9.81,
                       branch: int = 1) -> CartesianParallel:
    """The 3-PRRR Cartesian parallel manipulator of the module docstring.

    ``platform_mass`` m_p [kg] (platform, tool and joints; the distal-link halves are added),
    ``slider_mass`` m_s, ``link_mass`` m_1 and ``distal_mass`` m_2 per limb [kg];
    ``link_com`` c_1 [m] (default L1/2), ``link_inertia`` I_c1 about the proximal link's centre
    of mass [kg m^2] (default m_1 L1^2 / 12, a uniform rod); ``link_lengths`` (L1, L2) [m];
    ``offsets`` (3, 2) [m] (default 0.2 m in every entry); ``viscous`` (3,) [N s/m]; ``g``.
    Every number becomes a leaf of the returned plant (via the chapter's A, B, C, E), so
    ``jax.vmap(lambda m: cartesian_parallel(platform_mass=m))(ms)`` is a batch of plants and
    ``jax.grad`` flows to the physical masses.  Negative masses, inertias or friction and
    non-positive lengths raise ``ValueError`` naming the argument (when concrete).
    """
    if branch not in (1, -1):
        raise ValueError(f"branch must be +1 or -1, got {branch!r}")
    scal = dict(platform_mass=platform_mass, slider_mass=slider_mass, link_mass=link_mass,
                distal_mass=distal_mass, g=g)
    scal = {k: as_float_array(k, v, ()) for k, v in scal.items()}
    for k, v in scal.items():
        require_finite(k, v)
    require_positive("platform_mass", scal["platform_mass"])
    for k in ("slider_mass", "link_mass", "distal_mass", "g"):
        require_positive(k, scal[k], strict=False)
    link_lengths = as_float_array("link_lengths", link_lengths, (2,))
    require_finite("link_lengths", link_lengths)
    require_positive("link_lengths", link_lengths)
    L1 = link_lengths[0]
    link_com = 0.5 * L1 if link_com is None else as_float_array("link_com", link_com, ())
    require_finite("link_com", link_com)
    require_positive("link_com", link_com, strict=False)
    m1 = scal["link_mass"]
    link_inertia = (m1 * L1**2 / 12.0 if link_inertia is None
                    else as_float_array("link_inertia", link_inertia, ()))
    require_finite("link_inertia", link_inertia)
    require_positive("link_inertia", link_inertia, strict=False)
    offsets = (jnp.full((3, 2), 0.2, dtype=link_lengths.dtype) if offsets is None
               else as_float_array("offsets", offsets, (3, 2)))
    require_finite("offsets", offsets)
    viscous = as_float_array("viscous", viscous, (3,))
    require_finite("viscous", viscous)
    require_positive("viscous", viscous, strict=False)
    A, B, C, E = chapter_coefficients(scal["platform_mass"], scal["slider_mass"], m1, link_com,
                                      link_inertia, scal["distal_mass"], L1, scal["g"])
    return CartesianParallel(A=A, B=B, C=C, E=E, link_lengths=link_lengths, offsets=offsets,
                             viscous=viscous, branch=branch)
