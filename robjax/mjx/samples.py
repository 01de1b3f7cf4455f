"""The Monte Carlo plants of :func:`robjax.uncertainty.sample` on MuJoCo's side: the
``mjx.Model`` fields of each analytic sample, written the way :mod:`robjax.mjx.mjcf` writes
the nominal plant, so the MJX batch and the analytic batch are the same robots.

Serial chain, body i = link i (module docstring of :mod:`robjax.mjx.mjcf`):

* ``body_mass`` = m_i; ``body_ipos`` = T_i r_i (centre of mass in the body frame);
* ``body_inertia``, ``body_iquat``: the principal moments and axes V of R(T_i) I_i R(T_i)^T
  (``body_iquat`` = quat(V), det V = +1);
* the ``payload`` body: its mass, centre of mass and inertia in link n's frame;
* ``dof_armature`` = G^2 Jm, ``dof_damping`` = G^2 B; ``opt.gravity`` = the gravity vector.

Single joint: ``body_mass`` = m, ``body_ipos`` = (r, 0, 0), ``body_inertia`` = (M - m r^2)
(1, 1, 1), ``dof_damping`` = b, ``opt.gravity`` = (0, -g, 0).

Fields that move the kinematics (DH parameters, base, tool), and Coulomb friction (MuJoCo's
``frictionloss`` is another friction model, see :mod:`robjax.mjx.mjcf`), have no MJX
counterpart here: a spec that perturbs them is refused, naming the field.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from robjax.mjx.plant import MjxPlant
from robjax.mjx.randomize import batch_plant, body_id

CHAIN_FIELDS = ("mass", "com", "inertia", "motor_inertia", "gear_ratio", "viscous", "gravity_vector",
                "payload_mass", "payload_com", "payload_inertia")
"""The serial-chain fields a sample may perturb on the MJX side."""

SINGLE_JOINT_FIELDS = ("M", "m", "r", "b", "g")
"""The single-joint fields a sample may perturb on the MJX side."""


def quat_from_matrix(R):
    """Unit quaternion (w, x, y, z) of rotation matrices R (..., 3, 3): Shepperd's method, the
    branch of the largest of 1 + tr R, 1 + 2 R_ii - tr R chosen per matrix (no division by a
    small number)."""
    R = jnp.asarray(R)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cands = jnp.stack([  # 4 q_k q = row k of the outer product 4 q q^T, from R's entries
        jnp.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1),
        jnp.stack([R[..., 2, 1] - R[..., 1, 2], 1 + 2 * R[..., 0, 0] - tr, R[..., 0, 1] + R[..., 1, 0],
                   R[..., 0, 2] + R[..., 2, 0]], -1),
        jnp.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1 + 2 * R[..., 1, 1] - tr,
                   R[..., 1, 2] + R[..., 2, 1]], -1),
        jnp.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1],
                   1 + 2 * R[..., 2, 2] - tr], -1),
    ], -2)
    diag = jnp.stack([R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]], -1)
    k = jnp.argmax(jnp.concatenate([tr[..., None], 2 * diag - tr[..., None]], -1), -1)
    q = jnp.take_along_axis(cands, k[..., None, None], -2)[..., 0, :]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


@jax.custom_jvp
def _eigh(I):
    ev, V = jnp.linalg.eigh(I)
    return ev, V


@_eigh.defjvp
def _eigh_jvp(primals, tangents):
    """d ev = diag(A), dV = V (F o A), A = V^T dI V, F_ij = 1 / (ev_j - ev_i) off a
    degenerate pair and 0 on one (JAX's own rule divides by zero there: a thin rod's or a
    zero payload's equal moments would give NaN gradients).  Exact wherever the
    eigendecomposition is differentiable and wherever dI keeps a degenerate block's
    eigenspaces (scaling an inertia); otherwise no derivative of V exists and the block's
    mixing part of dI is dropped."""
    (I,), (dI,) = primals, tangents
    ev, V = jnp.linalg.eigh(I)
    A = jnp.swapaxes(V, -1, -2) @ dI @ V
    gap = ev[..., None, :] - ev[..., :, None]
    # moments equal to rounding (1e3 eps of the largest) count as degenerate
    tol = 1e3 * jnp.finfo(ev.dtype).eps * jnp.maximum(jnp.max(jnp.abs(ev), -1), jnp.finfo(ev.dtype).tiny)[..., None, None]
    F = jnp.where(jnp.abs(gap) > tol, 1.0 / jnp.where(jnp.abs(gap) > tol, gap, 1.0), 0.0)
    return (ev, V), (jnp.diagonal(A, axis1=-2, axis2=-1), V @ (F * A))


def principal(I):
    """(principal moments (..., 3), body_iquat (..., 4)) of symmetric inertias I (..., 3, 3):
    I = V diag(ev) V^T with det V = +1, iquat = quat(V).  Differentiable where moments are
    equal too (:func:`_eigh_jvp`)."""
    ev, V = _eigh(0.5 * (I + jnp.swapaxes(I, -1, -2)))
    flip = jnp.where(jnp.linalg.det(V) < 0, -1.0, 1.0)
    V = V.at[..., :, 0].multiply(flip[..., None])
    return ev, quat_from_matrix(V)


def check_fields(nominal, fields):
    """Raise ValueError naming any of ``fields`` (analytic field names) that has no MJX
    counterpart for ``nominal``'s plant type (TypeError for a type the module does not map)."""
    from robjax.plants._single_joint import SingleJoint
    from robjax.plants.chain import SerialChain

    if isinstance(nominal, SerialChain):
        _refuse_unmapped(fields, CHAIN_FIELDS, "serial chain")
    elif isinstance(nominal, SingleJoint):
        _refuse_unmapped(fields, SINGLE_JOINT_FIELDS, "single joint")
    else:
        raise TypeError(f"nominal must be a SerialChain or a SingleJoint, got {type(nominal).__name__}")


def _refuse_unmapped(fields, allowed, kind):
    bad = sorted(set(fields) - set(allowed))
    if bad:
        raise ValueError(f"uncertainty: {', '.join(bad)} of a {kind} has no MJX counterpart here "
                         f"(MJX samples map {', '.join(allowed)})")


def _model_arrays(mplant: MjxPlant):
    m = mplant.model
    return dict(body_mass=m.body_mass, body_ipos=m.body_ipos, body_inertia=m.body_inertia, body_iquat=m.body_iquat)


@functools.partial(jax.jit, static_argnames=("bodies",))
def _chain_math(m, R, p, s, bodies):
    """The chain's fields (module docstring); ``m``: the nominal model's body arrays, ``R``,
    ``p``: rotation and offset of T_i per link, ``bodies``: the links' and the payload's
    body indices (static)."""
    dt = m["body_mass"].dtype
    B = s.mass.shape[0]
    cast = lambda x: jnp.asarray(x, dt)  # noqa: E731
    ipos_links = p + jnp.einsum("nij,bnj->bni", R, cast(s.com))
    I_links = jnp.einsum("nij,bnjk,nlk->bnil", R, cast(s.inertia), R)
    ev, quat = principal(jnp.concatenate([I_links, cast(s.payload_inertia)[:, None]], 1))
    idx = jnp.asarray(bodies)
    tile = lambda a: jnp.broadcast_to(a, (B,) + a.shape)  # noqa: E731
    G2 = cast(s.gear_ratio) ** 2
    return {
        "body_mass": tile(m["body_mass"]).at[:, idx].set(
            jnp.concatenate([cast(s.mass), cast(s.payload_mass)[:, None]], 1)),
        "body_ipos": tile(m["body_ipos"]).at[:, idx].set(jnp.concatenate([ipos_links, cast(s.payload_com)[:, None]], 1)),
        "body_inertia": tile(m["body_inertia"]).at[:, idx].set(ev),
        "body_iquat": tile(m["body_iquat"]).at[:, idx].set(quat),
        "dof_armature": G2 * cast(s.motor_inertia),
        "dof_damping": G2 * cast(s.viscous),
        "opt.gravity": cast(s.gravity_vector),
    }


def _chain_fields(mplant: MjxPlant, nominal, s):
    from robjax.mjx.mjcf import joint_frames

    _, T = joint_frames(nominal)
    dt = mplant.model.body_mass.dtype
    R = jnp.asarray(np.stack([t[:3, :3] for t in T]), dt)
    p = jnp.asarray(np.stack([t[:3, 3] for t in T]), dt)
    bodies = tuple(body_id(mplant, f"link{i + 1}") for i in range(nominal.dof)) + (body_id(mplant, "payload"),)
    return _chain_math(_model_arrays(mplant), R, p, s, bodies=bodies)


@functools.partial(jax.jit, static_argnames=("b",))
def _single_joint_math(m, s, b):
    dt = m["body_mass"].dtype
    B = s.M.shape[0]
    M, mass, r = (jnp.asarray(x, dt) for x in (s.M, s.m, s.r))
    Ic = M - mass * r * r
    tile = lambda a: jnp.broadcast_to(a, (B,) + a.shape)  # noqa: E731
    zero = jnp.zeros_like(r)
    return {
        "body_mass": tile(m["body_mass"]).at[:, b].set(mass),
        "body_ipos": tile(m["body_ipos"]).at[:, b].set(jnp.stack([r, zero, zero], -1)),
        "body_inertia": tile(m["body_inertia"]).at[:, b].set(jnp.stack([Ic, Ic, Ic], -1)),
        "dof_damping": jnp.asarray(s.b, dt)[:, None],
        "opt.gravity": jnp.stack([zero, -jnp.asarray(s.g, dt), zero], -1),
    }


def _single_joint_fields(mplant: MjxPlant, s):
    _check_rigid_single_joints(s)
    return _single_joint_math(_model_arrays(mplant), s, b=body_id(mplant, "link1"))


def _check_rigid_single_joints(s):
    """Raise ValueError where a concrete sample has M <= m r^2: its link would need a
    non-positive inertia about the centre of mass, which MuJoCo cannot take (the nominal is
    checked the same way by ``mjcf``).  Traced samples are not checked."""
    leaves = (s.M, s.m, s.r)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return
    M, m, r = (np.asarray(x, np.float64) for x in leaves)
    bad = np.flatnonzero(M - m * r * r <= 0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"samples: {bad.size} single-joint sample(s) have M <= m r^2 (no rigid link has them), "
                         f"e.g. sample {i}: M={M[i]:.6g}, m r^2={m[i] * r[i] * r[i]:.6g}; narrow the spread of M, m or r")


def sample_fields(mplant: MjxPlant, nominal, samples, fields=None) -> dict:
    """``mjx.Model`` fields (leading batch axis) of the analytic ``samples`` (a batch of
    ``nominal``'s type, leading axis B, e.g. from :func:`robjax.uncertainty.sample`);
    ``mplant`` is the MJX model of ``nominal`` (:func:`robjax.mjx.mjx_plant` or a shipped
    model).  ``fields``: the analytic fields that vary (default: every field the module maps);
    any other varying field raises ValueError naming it."""
    check_fields(nominal, fields or ())
    return _fields(mplant, nominal, samples)


def _fields(mplant: MjxPlant, nominal, samples) -> dict:
    """:func:`sample_fields` once the fields are checked."""
    from robjax.plants.chain import SerialChain

    if not isinstance(mplant, MjxPlant):
        raise TypeError(f"mplant must be an MjxPlant, got {type(mplant).__name__}")
    if mplant.nv != nominal.dof:
        raise ValueError(f"mplant has {mplant.nv} joints, the nominal plant {nominal.dof}")
    if isinstance(nominal, SerialChain):
        return _chain_fields(mplant, nominal, samples)
    return _single_joint_fields(mplant, samples)


def check_spec(nominal, spec):
    """Raise ValueError where ``spec`` asks for what the MJX samples cannot give: sensor noise
    (``simulate_mjx`` takes none) or a field :func:`check_fields` refuses."""
    from robjax import uncertainty as unc

    if spec.noise is not None:
        raise ValueError("uncertainty: sensor noise is not simulated on the MJX backend (simulate_mjx)")
    check_fields(nominal, unc.perturbed_fields(spec))


def sample_plants(mplant: MjxPlant, nominal, spec, key, n: int):
    """(batched MjxPlant, in_axes): the ``n`` plants :func:`robjax.uncertainty.sample` draws
    from ``nominal`` with ``spec`` and ``key``, as MJX models (:func:`sample_fields`,
    :func:`robjax.mjx.batch_plant` with the derived fields recomputed).  The same ``key``
    gives the same robots as the analytic batch.  ``spec`` is checked first
    (:func:`check_spec`), before anything is drawn."""
    from robjax import uncertainty as unc

    check_spec(nominal, spec)
    return batch_plant(mplant, _fields(mplant, nominal, unc.sample(nominal, spec, key, n)))


__all__ = ["CHAIN_FIELDS", "SINGLE_JOINT_FIELDS", "check_fields", "check_spec", "principal", "quat_from_matrix", "sample_fields",
           "sample_plants"]
