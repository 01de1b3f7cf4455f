"""Fast path for :class:`robjax.plants.SerialChain`: RNEA and CRBA unrolled over the links at
trace time, in link-local coordinates, as elementwise scalar code.

The reference implementation (``SerialChain.rigid_inverse_dynamics`` / ``mass_matrix``) works
in world coordinates with arrays over the links (cumulative sums, 3x3 and 6x6 einsums).  That
is compact but compiles into many small kernels, and under ``vmap`` every (n, 3, 3) array is
a strided batch of tiny matrices.  Here the number of joints n and the joint types are static,
so each link is written out once: every quantity is a scalar (a batch vector under ``vmap``)
and the whole step is one fusible elementwise graph (:mod:`robjax._scalar`, which also prunes
structural zeros).

**Joint frames.** Both DH conventions are rewritten as one chain of *joint frames* J_i whose
z axis is joint i's axis:

    J_i = J_{i-1} Rx(alpha') Tx(a') Rz(theta_i) Tz(d_i),     J_0 = base,

with (a', alpha') = (a_i, alpha_i) for modified DH (J_i = F_i, Craig) and (a_{i-1},
alpha_{i-1}) for standard DH (J_i = F_{i-1} Rz Tz, so F_i = J_i Tx(a_i) Rx(alpha_i); a'_1 =
alpha'_1 = 0).  The parent-to-child rotation and the child origin in the parent are

    R_i = Rx(alpha') Rz(theta_i),   p_i = (a', -sin(alpha') d_i, cos(alpha') d_i).

Each link's barycentric parameters (m, h = m c, I_O about the frame origin; payload lumped
into the last link) are moved once from F_i into J_i (:func:`to_parent`).  Only the
gravity direction of the base pose matters: a_0 = -R_base^T g.

**RNEA** (Luh, Walker & Paul 1980; Featherstone, *Rigid Body Dynamics Algorithms* (2008)
table 5.1, Pinocchio ``rnea``), in J_i coordinates with z = (0, 0, 1):

    omega_i  = R_i^T omega_{i-1} + z qd_i                                   [R]
    omegad_i = R_i^T omegad_{i-1} + z qdd_i + (R_i^T omega_{i-1}) x z qd_i  [R]
    a_i      = R_i^T (a_{i-1} + omegad_{i-1} x p_i + omega_{i-1} x (omega_{i-1} x p_i))
               + [P] 2 omega_i x z qd_i + z qdd_i
    f_i = m a_i + omegad_i x h + omega_i x (omega_i x h) + R_{i+1} f_{i+1}
    n_i = I_O omegad_i + omega_i x I_O omega_i + h x a_i
          + R_{i+1} n_{i+1} + p_{i+1} x R_{i+1} f_{i+1}
    tau_i = z . n_i [R]  or  z . f_i [P],   plus the armature G_i^2 Jm_i qdd_i.

**CRBA** (Walker & Orin 1982; Featherstone table 6.2, Pinocchio ``crba``): composite inertias
I^c_i = I_i + X_{i+1} I^c_{i+1} (:func:`to_parent`), then for each i the spatial force
F = I^c_i S_i (S = [z; 0] revolute, [0; z] prismatic) is carried to the root,
M_ji = S_j . F in J_j, and the armature is added on the diagonal.

Numbers equal the reference implementation to rounding (tests/test_fast_paths.py, 1e-10 in
float64, values and gradients, for every plant).
"""
from __future__ import annotations

import contextlib
import contextvars

import jax
import jax.numpy as jnp
import numpy as np

from robjax import _scalar as s
from robjax._checks import is_concrete

_SNAP_ULPS = 8  # cos(pi/2) = 6e-17 (float64), -4e-8 (float32) in a constant plant is a structural zero


class PerEnvLeaf:
    """A plant leaf that varies over a batch of environments, as this module's scalar code
    reads it: element ``idx`` (:func:`_at`) is one array over the environments, e.g. a kernel
    block's payload masses (:mod:`robjax.fused_rollout`).  ``shape``: one plant's."""

    def __init__(self, elements: dict, shape: tuple, dtype):
        self.elements, self.shape, self.dtype, self.ndim = elements, tuple(shape), dtype, len(shape)

    def __getitem__(self, idx):
        return self.elements[idx if isinstance(idx, tuple) else (idx,)]


def _leaf(x):
    """A plant leaf as float64 NumPy when concrete (constant-folded and pruned at trace
    time), else the tracer or :class:`PerEnvLeaf`."""
    return np.asarray(x, dtype=np.float64) if is_concrete(x) and not isinstance(x, PerEnvLeaf) else x


def _at(x, *idx):
    return float(x[idx]) if isinstance(x, np.ndarray) else x[idx]


def rotation(ca, sa, ct, st):
    """R = Rx(alpha) Rz(theta) from the cosines and sines."""
    return (
        (ct, s.neg(st), 0.0),
        (s.mul(ca, st), s.mul(ca, ct), s.neg(sa)),
        (s.mul(sa, st), s.mul(sa, ct), ca),
    )


def rotate_sym(R, I):
    """R I R^T for symmetric I (3x3 tuples), upper triangle computed once."""
    T = [s.matvec(I, R[j]) for j in range(3)]  # I r_j
    out = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            out[i][j] = out[j][i] = s.dot(R[i], T[j])
    return tuple(tuple(r) for r in out)


def to_parent(R, p, m, h, I):
    """Barycentric parameters (m, h = m c, I_O) of a body given in a child frame, expressed in
    the parent frame whose child origin sits at p with rotation R (parallel-axis theorem
    without dividing by m):  h' = R h + m p,
    I' = R I R^T + (m p.p + 2 p.Rh) E - m p p^T - p (Rh)^T - (Rh) p^T."""
    hr = s.matvec(R, h)
    Ir = rotate_sym(R, I)
    diag = s.add(s.mul(m, s.dot(p, p)), s.mul(2.0, s.dot(p, hr)))
    out = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            v = s.sub(Ir[i][j], s.add(s.mul(m, s.mul(p[i], p[j])), s.mul(p[i], hr[j]), s.mul(hr[i], p[j])))
            out[i][j] = out[j][i] = s.add(v, diag) if i == j else v
    return m, s.vadd(hr, s.vscale(m, p)), tuple(tuple(r) for r in out)


def link_data(chain):
    """Per-joint static structure and parameters in joint frames (module docstring):
    a list of dicts (rev, ca, sa, a, d, offset, theta, m, h, I, arm) and the base-frame
    acceleration a_0 = -R_base^T g.  Constant plants give Python floats (pruned)."""
    n = chain.dof
    L = {k: _leaf(getattr(chain, k)) for k in (
        "a", "d", "alpha", "offset", "theta", "mass", "com", "inertia", "motor_inertia",
        "gear_ratio", "gravity_vector", "payload_mass", "payload_com", "payload_inertia", "base")}

    def vec(x, i=None):
        return tuple(s.constant(_at(x, i, k) if i is not None else _at(x, k)) for k in range(3))

    def mat(x, i=None):
        return tuple(tuple(s.constant(_at(x, i, r, c) if i is not None else _at(x, r, c))
                           for c in range(3)) for r in range(3))

    def about_origin(m, c, Ic):
        """(m, h = m c, I_O = I_c + m (|c|^2 E - c c^T))."""
        h = s.vscale(m, c)
        cc = s.dot(c, c)
        I = tuple(tuple(s.add(Ic[r][k], s.mul(m, s.sub(cc if r == k else 0.0, s.mul(c[r], c[k]))))
                        for k in range(3)) for r in range(3))
        return m, h, I

    snap = _SNAP_ULPS * float(np.finfo(chain.alpha.dtype).eps)

    def cs(alpha):
        alpha = s.constant(alpha)
        return s.constant(s.cos(alpha), snap), s.constant(s.sin(alpha), snap)

    links = []
    for i in range(n):
        m, h, I = about_origin(s.constant(_at(L["mass"], i)), vec(L["com"], i), mat(L["inertia"], i))
        if i == n - 1:
            pm, ph, pI = about_origin(s.constant(_at(L["payload_mass"])), vec(L["payload_com"]),
                                      mat(L["payload_inertia"]))
            m, h = s.add(m, pm), s.vadd(h, ph)
            I = tuple(tuple(s.add(x, y) for x, y in zip(r1, r2)) for r1, r2 in zip(I, pI))
        ca_i, sa_i = cs(_at(L["alpha"], i))
        a_i = s.constant(_at(L["a"], i))
        if chain.convention == "standard":  # F_i = J_i Tx(a_i) Rx(alpha_i)
            m, h, I = to_parent(rotation(ca_i, sa_i, 1.0, 0.0), (a_i, 0.0, 0.0), m, h, I)
            if i == 0:
                ca, sa, a = 1.0, 0.0, 0.0
            else:
                ca, sa = cs(_at(L["alpha"], i - 1))
                a = s.constant(_at(L["a"], i - 1))
        else:
            ca, sa, a = ca_i, sa_i, a_i
        G = s.constant(_at(L["gear_ratio"], i))
        links.append(dict(
            rev=chain.joint_types[i] == "R", ca=ca, sa=sa, a=a,
            d=s.constant(_at(L["d"], i)), offset=s.constant(_at(L["offset"], i)),
            theta=s.constant(_at(L["theta"], i)), m=m, h=h, I=I,
            arm=s.mul(s.mul(G, G), s.constant(_at(L["motor_inertia"], i))),
        ))
    Rb = mat(L["base"])  # rows of the base rotation; R_base^T g
    g = vec(L["gravity_vector"])
    a0 = tuple(s.neg(x) for x in s.matvec(s.transpose(Rb), g))
    return links, a0


PIN_TRIG_MIN_DOF = 3
"""Chains of at least this many joints :func:`materialize` each joint's cos and sin
(:func:`joint_trig`)."""

PIN_MODEL_MIN_DOF = 3
"""Chains of at least this many joints :func:`materialize` M and the bias n before the LDL^T
solve (:func:`mass_matrix_and_bias`).  A 2-link's re-derived entries cost less than the
divisions (2 CPU cores, one-process A/B, PD rollout float32: 0.29 -> 0.26 / 13.3 -> 10.9 /
37.4 -> 29.0 us per step at batch 16 / 1024 / 4096; tuning loss + gradient at batch 256 2.30
-> 2.18 ms); from 3 joints pinning wins (float64 PD rollout at batch 256, every
:func:`materialize` pin on against none: planar 3-link 38-51 against 65-90 us per step,
RX-60 45-47 against 79-83, Puma 560 140-260 against 358-382)."""


GPU_PIN_MIN_DOF = 4
"""Off the CPU (where :func:`materialize` is an optimisation barrier), the joint trig and M, n
are pinned from this many joints on (at least :data:`PIN_TRIG_MIN_DOF` /
:data:`PIN_MODEL_MIN_DOF`): the barriers rescue the Puma 560 (float64 PD rollout at batch 1024,
H200: 259 -> 32 us per step) but slow a 3-joint chain, which XLA:GPU fuses well without them
(RX-60 PD rollout, barrier -> none, H200, session 27: float64 12.7 -> 10.6 / 14.3 -> 12.6 us
per step at batch 1024 / 16384, float32 10.2 -> 9.0 / 10.7 -> 9.9; the default robjax-tune
job's forward-mode gradient, session 26: 18.7 -> 16.3 ms PID, 16.7 -> 14.0 ms computed
torque; experiments/results/gpu_pins_s27.md)."""


_gpu_pin_min_dof = contextvars.ContextVar("gpu_pin_min_dof", default=None)


@contextlib.contextmanager
def gpu_pins_from(dof: int | None):
    """Code traced inside this context pins from ``dof`` joints on off the CPU instead of
    :data:`GPU_PIN_MIN_DOF` (``None``: no change); the CPU's pins are unchanged."""
    token = _gpu_pin_min_dof.set(dof)
    try:
        yield
    finally:
        _gpu_pin_min_dof.reset(token)


def pin_min_dof(cpu_min: int) -> int:
    """The fewest joints a chain needs for :func:`materialize`'s pins on this backend:
    ``cpu_min`` on CPU, at least :data:`GPU_PIN_MIN_DOF` elsewhere (or :func:`gpu_pins_from`'s)."""
    if jax.default_backend() == "cpu":
        return cpu_min
    gpu = _gpu_pin_min_dof.get()
    return max(cpu_min, GPU_PIN_MIN_DOF if gpu is None else gpu)


REUSE_TRIG = True
"""The forward-dynamics tangent reads the primal's joint cos and sin (:func:`joint_trig`,
kept with the LDL^T factors) instead of recomputing them: a reverse pass then evaluates no
sine or cosine.  2 CPU cores, A/B in one process, results bit-identical: PD rollout loss +
gradient at batch 64, 200 steps, planar 2-link 0.67 -> 0.63 ms, RX-60 2.21 -> 1.96, Puma 560
18.1 -> 15.2; forward-mode Jacobian (2 gains) 1.11 -> 1.00, 4.35 -> 2.97, 15.4 -> 14.3 ms;
the default robjax-tune job's loss + gradient 4.83 -> 4.61 ms (PID), 6.18 -> 6.00 ms
(computed torque)."""

PIN_RNEA_DOF = (3, 4)
"""Chains whose number of joints lies in this range (inclusive) pin :func:`rnea`'s branch
points in the forward-dynamics tangent (:func:`_fd_tangent`).  PD rollout loss + gradient at
batch 64, 200 steps, 2 CPU cores, unpinned -> pinned: planar 2-link 0.66 -> 0.74 ms, 3-link
1.84 -> 1.39, 4-link 3.77 -> 3.17, 5-link 6.2 -> 6.3; the Puma 560 17.9 -> 12.1 ms, but its
rollout + gradient then compiles 4.2 -> 5.8 s (the issue's bound is 5 s) and its forward-mode
Jacobian runs 16 -> 430 ms.  The default robjax-tune job (RX-60 joints 1-3, 16 samples, 300
RK4 steps, both timed in one process in alternation): loss + gradient 7.02 -> 5.51 ms (PID),
8.29 -> 6.80 ms (computed torque)."""


@jax.custom_jvp
def _given_trig(th, c, sn):
    """(cos th, sin th), given as (c, sn) = :func:`joint_trig` of the same th: no sine or
    cosine evaluated.  Tangent d cos th = -sin th dth, d sin th = cos th dth, from dth alone:
    inside the forward-dynamics tangent c and sn are residuals without a tangent while th
    carries dq; where they do carry one (higher derivatives) it equals this one."""
    return c, sn


@_given_trig.defjvp
def _given_trig_jvp(primals, tangents):
    th, c, sn = primals
    dth = tangents[0]
    return (c, sn), (-sn * dth, c * dth)


def joint_trig(links, q, pin=True):
    """[(cos, sin)] of each revolute joint's angle q_i + offset_i (None for a prismatic
    joint); with ``pin``, from :data:`PIN_TRIG_MIN_DOF` joints on (:func:`pin_min_dof`) each pair is
    :func:`materialize`-d: XLA's CPU fusion otherwise recomputes them in every fusion that
    reads them (Puma 560 PD step: 67 sines and 63 cosines for 6 joints); a 2-link's few
    duplicates cost less than the divisions.  ``pin=False`` inside a Pallas kernel, which has
    no optimisation barrier (:mod:`robjax.fused_rollout`)."""
    pin = pin and len(links) >= pin_min_dof(PIN_TRIG_MIN_DOF)
    out = []
    for lk, qi in zip(links, q):
        if not lk["rev"]:
            out.append(None)
            continue
        th = s.add(qi, lk["offset"])
        ct, st = s.cos(th), s.sin(th)
        out.append(materialize((ct, st), qi) if pin else (ct, st))
    return out


def kinematics(links, q, snap=1e-15, trig=None, pin=True):
    """(R_i, p_i) of every joint frame in its parent, for joint values q (list of scalars).
    ``trig``: the :func:`joint_trig` of q computed before (a reverse pass then reads the
    primal's instead of recomputing them; their tangent is still -sin dq, cos dq); else
    :func:`joint_trig`'s, with ``pin``."""
    given = trig is not None
    trig = trig if given else joint_trig(links, q, pin)
    out = []
    for lk, qi, cs in zip(links, q, trig):
        if lk["rev"]:
            th, d = s.add(qi, lk["offset"]), lk["d"]
            ct, st = _given_trig(th, *cs) if given else cs
        else:
            th, d = lk["theta"], s.add(lk["d"], qi, lk["offset"])
            ct, st = s.constant(s.cos(th), snap), s.constant(s.sin(th), snap)
        R = rotation(lk["ca"], lk["sa"], ct, st)
        p = (lk["a"], s.neg(s.mul(lk["sa"], d)), s.mul(lk["ca"], d))
        out.append((R, p))
    return out


def rnea(links, a0, kin, qd, qdd, gravity=True, pin=None):
    """Rigid-body inverse dynamics (module docstring), armature included, as a list of
    scalars.  ``qd`` / ``qdd`` entries may be 0.0 (pruned); ``gravity=False`` drops g.

    ``pin``: None, or a traced scalar giving the shape: each link's (omega, omegad, a) carried
    into its frame and the wrench (F, N) it passes to its parent are then :func:`materialize`-d,
    and so, in a reverse pass, are their cotangents (a division transposes into a division).
    These are the recursions' branch points: every joint's cotangent depends on them.
    Unpinned, XLA's CPU fusion re-derives them in each of the kernels that write the joints'
    cotangents (the default robjax-tune job's backward RK4 stage: 852 multiplies per sample
    against ~340 in its jaxpr, 720 pinned; tests/test_fast_paths.py).  Off the CPU the pins
    are no-ops (:func:`materialize_on_cpu`)."""
    w, wd, acc = (0.0,) * 3, (0.0,) * 3, (a0 if gravity else (0.0,) * 3)
    wrench = []
    for lk, (R, p), v, a in zip(links, kin, qd, qdd):
        RT = s.transpose(R)
        acc = s.matvec(RT, s.vadd(acc, s.cross(wd, p), s.cross(w, s.cross(w, p))))
        w, wd = s.matvec(RT, w), s.matvec(RT, wd)
        if pin is not None:
            w, wd, acc = materialize_on_cpu((w, wd, acc), pin)
        wxz = (s.mul(w[1], v), s.neg(s.mul(w[0], v)), 0.0)  # omega x z qd
        if lk["rev"]:
            wd = (s.add(wd[0], wxz[0]), s.add(wd[1], wxz[1]), s.add(wd[2], a))
            w = (w[0], w[1], s.add(w[2], v))
        else:
            acc = (s.add(acc[0], s.mul(2.0, wxz[0])), s.add(acc[1], s.mul(2.0, wxz[1])), s.add(acc[2], a))
        m, h, I = lk["m"], lk["h"], lk["I"]
        f = s.vadd(s.vscale(m, acc), s.cross(wd, h), s.cross(w, s.cross(w, h)))
        nn = s.vadd(s.matvec(I, wd), s.cross(w, s.matvec(I, w)), s.cross(h, acc))
        wrench.append((f, nn))
    tau = [None] * len(links)
    F, N = (0.0,) * 3, (0.0,) * 3
    for i in reversed(range(len(links))):
        f, nn = wrench[i]
        if i + 1 < len(links):
            R, p = kin[i + 1]
            RF = s.matvec(R, F)
            F, N = s.vadd(f, RF), s.vadd(nn, s.matvec(R, N), s.cross(p, RF))
        else:
            F, N = f, nn
        if pin is not None:
            F, N = materialize_on_cpu((F, N), pin)
        t = N[2] if links[i]["rev"] else F[2]
        tau[i] = s.add(t, s.mul(links[i]["arm"], qdd[i]))
    return tau


def crba(links, kin):
    """Joint-space inertia (module docstring) as nested lists of scalars, M[i][j]."""
    n = len(links)
    comp = [None] * n
    for i in reversed(range(n)):
        m, h, I = links[i]["m"], links[i]["h"], links[i]["I"]
        if i + 1 < n:
            R, p = kin[i + 1]
            mc, hc, Ic = to_parent(R, p, *comp[i + 1])
            m, h = s.add(m, mc), s.vadd(h, hc)
            I = tuple(tuple(s.add(x, y) for x, y in zip(r1, r2)) for r1, r2 in zip(I, Ic))
        comp[i] = (m, h, I)
    M = [[None] * n for _ in range(n)]
    for i in range(n):
        m, h, I = comp[i]
        if links[i]["rev"]:  # F = I^c [z; 0]: n = I_O z, f = z x h
            nn, f = (I[0][2], I[1][2], I[2][2]), (s.neg(h[1]), h[0], 0.0)
        else:  # F = I^c [0; z]: n = h x z, f = m z
            nn, f = (h[1], s.neg(h[0]), 0.0), (0.0, 0.0, m)
        M[i][i] = s.add(nn[2] if links[i]["rev"] else f[2], links[i]["arm"])
        for j in reversed(range(i)):
            R, p = kin[j + 1]
            f = s.matvec(R, f)
            nn = s.vadd(s.matvec(R, nn), s.cross(p, f))
            M[i][j] = M[j][i] = nn[2] if links[j]["rev"] else f[2]
    return M


# ------------------------------------------------------------------ array entry points
def _dtype(chain, *xs):
    return jnp.result_type(*xs, chain.mass)


def _split(x, n):
    return [x[i] for i in range(n)]


def pack(xs, dtype, by_column: bool = True):
    """Scalars (JAX or Python floats) into an array of ``dtype``.

    ``by_column``: write each entry with its own update-slice.  A ``stack`` of n deep
    elementwise trees becomes one XLA fusion rooted at a concatenate along the minor
    (joint) axis of the (batch, n) result, which XLA CPU emits element by element with a
    branch per joint: unvectorised, ~10x slower for the Puma RNEA.  Column updates are
    vectorised loops over the batch.  ``False`` (a plain stack) suits cheap entries."""
    xs = [jnp.asarray(x, dtype) for x in xs]
    if not by_column:
        return jnp.stack(xs)
    out = jnp.zeros(len(xs), dtype)
    for i, x in enumerate(xs):
        out = out.at[i].set(x)
    return out


def pack_matrix(M, dtype):
    n = len(M)
    out = jnp.zeros((n, n), dtype)
    for i in range(n):
        for j in range(n):
            out = out.at[i, j].set(jnp.asarray(M[i][j], dtype))
    return out


def mass_matrix(chain, q):
    links, _ = link_data(chain)
    return pack_matrix(crba(links, kinematics(links, _split(q, chain.dof))), _dtype(chain, q))


def rigid_inverse_dynamics(chain, q, qd, qdd, gravity=True, pin=False, trig=None):
    """``pin``: :func:`rnea`'s pins, ``trig``: :func:`kinematics`' (for the forward-dynamics
    tangent, :func:`_fd_tangent`)."""
    n = chain.dof
    links, a0 = link_data(chain)
    kin = kinematics(links, _split(q, n), trig=trig)
    tau = rnea(links, a0, kin, _split(qd, n), _split(qdd, n), gravity, pin=q[0] if pin else None)
    return pack(tau, _dtype(chain, q, qd, qdd))


def gravity(chain, q):
    n = chain.dof
    links, a0 = link_data(chain)
    kin = kinematics(links, _split(q, n))
    return pack(rnea(links, a0, kin, [0.0] * n, [0.0] * n), _dtype(chain, q))


def bias_rigid(chain, q, qd):
    """C(q, qd) qd + g(q) (no friction) as an array."""
    n = chain.dof
    links, a0 = link_data(chain)
    kin = kinematics(links, _split(q, n))
    return pack(rnea(links, a0, kin, _split(qd, n), [0.0] * n), _dtype(chain, q, qd))


def materialize(tree, like):
    """Make XLA keep the traced scalars of ``tree`` in memory instead of re-deriving them
    inside every consumer.  On CPU, XLA's fusion duplicates cheap elementwise producers into
    each consumer (IEEE rules forbid it from pruning x * 0, and an optimisation barrier is
    dropped before fusion), so the LDL^T solve, whose every entry depends on all of M and n,
    would recompute the CRBA and RNEA ~3 times over; it never duplicates a division, so
    dividing by a runtime one (1 + 0 * like) pins each value (one vectorised divide each,
    :func:`divide_by_one`).  Elsewhere (GPU) an optimisation barrier (:func:`barrier`), which
    XLA:GPU keeps through fusion, splits the step's kernels at the same points: Puma 560 PD
    rollout, us per step unpinned -> barrier (H100 / H200): float64 at batch 1024 256 -> 34 /
    260 -> 33 (unpinned, XLA:GPU fused that step unlike batch 16384's, nearly all its time in
    one large state-update fusion), float32 at 1024 29 -> 20 / 29 -> 20, but float64 at
    16384 24 -> 29 on both (experiments/results/gpu_pins_s24.md).  ``like`` gives the shape
    only (its tangent is stopped: a value's tangent is d x / one, without a term in 0 * d
    like)."""
    return divide_by_one(tree, like) if jax.default_backend() == "cpu" else barrier(tree)


def materialize_on_cpu(tree, like):
    """:func:`materialize` on CPU, ``tree`` unchanged elsewhere: the forward-dynamics
    tangent's RNEA pins (:data:`PIN_RNEA_DOF`), not measured with barriers on a GPU."""
    return divide_by_one(tree, like) if jax.default_backend() == "cpu" else tree


def barrier(tree):
    """``tree`` through ``jax.lax.optimization_barrier`` (its traced leaves; Python floats,
    the chain's structural constants, pass as they are): XLA computes them before anything
    that reads them and does not fuse across."""
    leaves, td = jax.tree.flatten(tree)
    at = [i for i, x in enumerate(leaves) if type(x) is not float]
    for i, x in zip(at, jax.lax.optimization_barrier([leaves[i] for i in at])):
        leaves[i] = x
    return jax.tree.unflatten(td, leaves)


def divide_by_one(tree, like):
    """:func:`materialize`'s pins on any backend: each traced leaf of ``tree`` divided by a
    runtime one shaped like ``like``."""
    leaves, td = jax.tree.flatten(tree)
    one = 1.0 + 0.0 * jax.lax.stop_gradient(like)
    return jax.tree.unflatten(td, [x if type(x) is float else x / one for x in leaves])


def mass_matrix_and_bias(chain, q, qd):
    """(M, n_rigid, trig) as scalar lists from one shared kinematics pass (trig and rotations
    computed once): the inputs of a forward-dynamics solve (:func:`materialize`-d from
    :data:`PIN_MODEL_MIN_DOF` joints on, :func:`pin_min_dof`), and the :func:`joint_trig` used."""
    n = chain.dof
    links, a0 = link_data(chain)
    trig = joint_trig(links, _split(q, n))
    kin = kinematics(links, _split(q, n), trig=trig)
    M, bias = crba(links, kin), rnea(links, a0, kin, _split(qd, n), [0.0] * n)
    if n >= pin_min_dof(PIN_MODEL_MIN_DOF):
        M, bias = materialize((M, bias), q[0])
    return M, bias, trig


def friction(chain, qd):
    """``chain.friction(qd)`` as one scalar per joint: G^2 B qd + tanh(qd / w) ((Fc+ - Fc-) / 2
    + (Fc+ + Fc-) / 2 tanh(qd / w)), Fc = |G| Tc (viscous plus the smoothed Coulomb term of
    :mod:`robjax.plants.chain`).  With concrete friction parameters (floats, or
    :class:`PerEnvLeaf` arrays) each joint's terms are written out and the zero ones pruned:
    XLA may not drop tanh(.) * 0 (IEEE), so a frictionless arm would still pay one tanh per
    joint and step."""
    n = chain.dof
    params = (chain.gear_ratio, chain.viscous, chain.coulomb, chain.coulomb_width)
    if not all(is_concrete(x) for x in params):
        f = chain.friction(qd)
        return [f[i] for i in range(n)]
    G, B, Tc, w = (_leaf(x) for x in params)
    w = s.constant(_at(w))
    out = []
    for i in range(n):
        g = s.constant(_at(G, i))
        ag = abs(g)
        fp, fm = s.mul(ag, s.constant(_at(Tc, i, 0))), s.mul(ag, s.constant(_at(Tc, i, 1)))
        odd, even = s.mul(0.5, s.sub(fp, fm)), s.mul(0.5, s.add(fp, fm))
        f = s.mul(s.mul(s.mul(g, g), s.constant(_at(B, i))), qd[i])
        if not (s.is_zero(odd) and s.is_zero(even)):
            t = jnp.tanh(qd[i] / w)
            f = s.add(f, s.mul(t, s.add(odd, s.mul(even, t))))
        out.append(f)
    return out


def friction_array(chain, qd):
    """:func:`friction` as an (n,) array."""
    return pack(friction(chain, qd), _dtype(chain, qd), by_column=False)


# ---------------------------------------------------------------- forward dynamics
def _fd_primal(chain, q, qd, tau):
    """qdd = M^-1 (tau - n), the LDL^T factors of M and the joints' :func:`joint_trig`."""
    from robjax import _ldlt

    M, n_rigid, trig = mass_matrix_and_bias(chain, q, qd)
    b = [s.sub(s.sub(tau[i], f_i), n_i) for i, (f_i, n_i) in enumerate(zip(friction(chain, qd), n_rigid))]
    L, Dinv = _ldlt.ldlt_factor_scalars(M)
    dtype = jnp.result_type(q, qd, tau, chain.mass)
    qdd = pack(_ldlt.ldlt_solve_factored(L, Dinv, b), dtype, by_column=False)
    return qdd, (L, Dinv, dtype, trig if REUSE_TRIG else None)


def _fd_tangent(chain, q, qd, d_params, dq, dqd, dtau, qdd, factors):
    """Implicit differentiation of ID(q, qd, qdd) = tau (Carpentier & Mansard, "Analytical
    derivatives of rigid body dynamics algorithms", RSS 2018):
        d qdd = M^-1 (d tau - d ID |_{qdd fixed}),
    with the RNEA's tangent (friction included) and the factors of the primal solve, so the
    derivative graph is one RNEA tangent and one triangular solve instead of the tangents of
    the CRBA and the factorisation.  ``d_params``: None (the plant is constant) or a pair
    (rebuild, traced, d_traced) - the plant rebuilt from its traced leaves and their tangents.
    The RNEA pins its branch points (:data:`PIN_RNEA_DOF`): on CPU the transposed tangent,
    ~2/3 of the default robjax-tune job's gradient, otherwise fuses with much re-derivation."""
    from robjax import _ldlt

    L, Dinv, dtype, trig = factors  # _fd_primal's
    pin = PIN_RNEA_DOF[0] <= chain.dof <= PIN_RNEA_DOF[1]

    def inv_dyn(p, a, b):
        return rigid_inverse_dynamics(p, a, b, qdd, pin=pin, trig=trig) + friction_array(p, b)

    if d_params is None:
        d_id = jax.jvp(lambda a, b: inv_dyn(chain, a, b), (q, qd), (dq, dqd))[1]
    else:
        rebuild, traced, d_traced = d_params
        d_id = jax.jvp(lambda tr, a, b: inv_dyn(rebuild(tr), a, b), (traced, q, qd), (d_traced, dq, dqd))[1]
    r = dtau - d_id
    return pack(_ldlt.ldlt_solve_factored(L, Dinv, [r[i] for i in range(len(L))]), dtype, by_column=False)


def forward_dynamics(chain, q, qd, tau):
    """qdd = M^-1 (tau - n(q, qd)) by CRBA + RNEA + LDL^T, with the implicit-function JVP
    (:func:`_fd_tangent`); reverse mode transposes it.  The tangent is rematerialised
    (``jax.checkpoint``): a reverse pass keeps q, qd, qdd and the LDL^T factors per step and
    recomputes the RNEA's partials, instead of storing ~100 of them per step and sample (Puma
    560 PD rollout gradient on 2 CPU cores: compile 5.7 -> 2.1 s, run time x0.6); it keeps the
    joints' cos and sin too (:data:`REUSE_TRIG`).  Concrete
    leaves stay closed over (constant-folded and pruned at trace time); only traced ones (a
    batch of sampled masses, a parameter being differentiated) are arguments of the custom
    rule, and a parameter tangent that is a symbolic zero (tuning gains, not the plant) adds
    nothing to it."""
    leaves, treedef = jax.tree.flatten(chain)
    traced_at = [i for i, x in enumerate(leaves) if not is_concrete(x)]  # none for a constant plant

    def rebuild(traced):
        full = list(leaves)
        for i, x in zip(traced_at, traced):
            full[i] = x
        return treedef.unflatten(full)

    @jax.custom_jvp
    def fd_traced(traced, q, qd, tau):
        return _fd_primal(rebuild(traced), q, qd, tau)[0]

    def jvp(primals, tangents):
        traced, q, qd, tau = primals
        d_traced, dq, dqd, dtau = tangents
        qdd, factors = _fd_primal(rebuild(traced), q, qd, tau)
        dq, dqd, dtau = (_zeros_if_symbolic(t, x) for t, x in ((dq, q), (dqd, qd), (dtau, tau)))
        L, Dinv, dtype, trig = factors
        with_params = not all(type(t) is jax.custom_derivatives.SymbolicZero for t in d_traced)
        d_traced = [_zeros_if_symbolic(t, x) for t, x in zip(d_traced, traced)] if with_params else []
        packed, unpack = _pack_solution(qdd, L, Dinv, dtype, trig)

        @jax.checkpoint
        def tangent(traced, d_traced, q, qd, packed, dq, dqd, dtau):
            d_params = (rebuild, traced, d_traced) if with_params else None
            qdd, L, Dinv, trig = unpack(packed)
            return _fd_tangent(rebuild(traced), q, qd, d_params, dq, dqd, dtau, qdd, (L, Dinv, dtype, trig))
        return qdd, tangent(traced, d_traced, q, qd, packed, dq, dqd, dtau)

    fd_traced.defjvp(jvp, symbolic_zeros=True)
    return fd_traced([leaves[i] for i in traced_at], q, qd, tau)


def _pack_solution(qdd, L, Dinv, dtype, trig=None):
    """(one array: qdd and the traced entries of the LDL^T factors and of the joints' cos and
    sin, unpack) with ``unpack(packed) -> (qdd, L, Dinv, trig)``, the constant entries
    (structural zeros, a constant plant's) kept as Python floats.  The tangent takes this one
    array instead of ~n^2/2 scalars: a reverse pass stores one array per step, one kernel,
    where it stored one per factor entry (Puma 560: 22 arrays per step)."""
    n = qdd.shape[0]
    traced = []

    def slot(x):
        if type(x) is float:
            return x
        traced.append(x)
        return n + len(traced) - 1  # index into packed
    L_slots = [[slot(x) for x in row] for row in L]
    D_slots = [slot(x) for x in Dinv]
    T_slots = None if trig is None else [None if cs is None else tuple(slot(x) for x in cs) for cs in trig]
    packed = jnp.concatenate([qdd.astype(dtype), jnp.stack([jnp.asarray(x, dtype) for x in traced])]) if traced else qdd

    def unpack(p):
        get = lambda k: k if type(k) is float else p[k]  # noqa: E731
        trig = None if T_slots is None else [None if cs is None else tuple(get(k) for k in cs) for cs in T_slots]
        return p[:n], [[get(k) for k in row] for row in L_slots], [get(k) for k in D_slots], trig
    return packed, unpack


def _zeros_if_symbolic(t, x):
    return jnp.zeros_like(x) if type(t) is jax.custom_derivatives.SymbolicZero else t
