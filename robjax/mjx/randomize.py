"""Batches of MJX models with perturbed physical parameters (domain randomisation), and the
derived fields MuJoCo's compiler would have recomputed.

:func:`batch_plant` replaces chosen ``mjx.Model`` fields (``body_mass``, ``body_inertia``,
``body_ipos``, ``dof_damping``, ``dof_armature``, ``dof_frictionloss`` ...) with arrays of a
leading batch axis and returns the batched :class:`MjxPlant` with its ``in_axes`` tree, for
``jax.vmap(f, in_axes=(in_axes, ...))``; the payload is the body named ``payload``
(:func:`payload_mass`).

Stale derived fields.  MJX has no ``mj_setConst``: changing masses or armature leaves the
constants the compiler derived from them at their nominal values.  For these fixed-base,
contact-free robots:

* ``body_subtreemass``: used by MJX only in ``subtree_vel`` (subtree momentum sensors), *not*
  by ``com_pos`` / ``crb`` / ``rne``; so M(q), bias and gravity are unaffected;
* ``dof_invweight0`` (diag M(qpos0)^-1): scales the regularisation of the ``frictionloss``
  constraint, so it matters once ``dof_frictionloss > 0``;
* ``body_invweight0``: contacts and equality constraints only (unused here): left stale;
* ``stat.meaninertia``: only scales the constraint solver's convergence tolerance: left stale
  (a first attempt, trace(M0)/nv, did not reproduce C's value, so it is not offered).

:func:`recompute_derived` recomputes the first two in JAX (vmap it over a batch), matching C
MuJoCo compiled with the perturbed values; :func:`batch_plant` applies it by default.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from robjax.mjx.plant import MjxPlant

def body_id(plant: MjxPlant, name: str) -> int:
    """Index of the MuJoCo body called ``name``."""
    return int(mjx.name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, name))


def _subtreemass(m):
    parent = np.asarray(m.body_parentid)
    total = m.body_mass
    for b in range(m.nbody - 1, 0, -1):  # children have larger ids than their parents
        total = total.at[parent[b]].add(total[b])
    return total


def recompute_derived(plant: MjxPlant) -> MjxPlant:
    """``body_subtreemass`` and ``dof_invweight0`` = diag(M(qpos0)^-1) recomputed from the
    model's current masses, inertias and armature, as ``mj_setConst`` does (tested against C
    MuJoCo compiled with the perturbed values).  ``body_invweight0`` and ``stat.meaninertia``
    are left nominal (see the module docstring)."""
    m = plant.model
    d = mjx.make_data(m).replace(qpos=m.qpos0)
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.crb(m, d)
    M0 = mjx.full_m(m, d)
    new = m.replace(body_subtreemass=_subtreemass(m), dof_invweight0=jnp.diagonal(jnp.linalg.inv(M0)))
    return dataclasses.replace(plant, model=new)


def batch_plant(plant: MjxPlant, fields: dict, *, derived: bool = True):
    """(batched plant, in_axes): ``fields`` maps mjx.Model field names (dotted paths allowed,
    e.g. ``"opt.gravity"``) to arrays with a leading batch axis of common size B.  With
    ``derived`` the stale derived fields are recomputed per sample (:func:`recompute_derived`).

    Use as ``jax.vmap(lambda p, x: f(p, x), in_axes=(in_axes, None))(batched, x)``."""
    sizes = {np.shape(v)[0] for v in fields.values()}
    if len(sizes) != 1:
        raise ValueError(f"all batched fields need one leading batch size, got {sorted(sizes)}")
    (B,) = sizes
    model = plant.model
    reps = {}
    for k, v in fields.items():
        ref = model
        for part in k.split("."):
            ref = getattr(ref, part)
        v = jnp.asarray(v, dtype=jnp.asarray(ref).dtype)
        if v.shape[1:] != jnp.shape(ref):
            raise ValueError(f"{k} samples must have shape {(B,) + tuple(jnp.shape(ref))}, got {v.shape}")
        reps[k] = v
    batched = dataclasses.replace(plant, model=model.tree_replace(reps))
    names = tuple(sorted(reps))
    if not derived:
        return batched, _axes(batched, names)
    return _recompute_batch(batched, names=names), _axes(batched, names + _DERIVED)


_DERIVED = ("body_subtreemass", "dof_invweight0")
"""The derived fields :func:`recompute_derived` recomputes (batched once it has)."""


def _axes(plant: MjxPlant, names):
    """The plant's ``in_axes`` tree: 0 at the model fields ``names`` (dotted paths), None elsewhere."""
    none = jax.tree.map(lambda _: None, plant.model)
    return dataclasses.replace(plant, model=none.tree_replace({k: 0 for k in names}))


@functools.partial(jax.jit, static_argnames=("names",))
def _recompute_batch(batched: MjxPlant, names: tuple):
    """:func:`recompute_derived` over a batch whose fields ``names`` carry the batch axis,
    compiled once per structure and batch size (op by op, MJX's kinematics and CRBA under vmap
    dispatch ~250 small programs, ~20 s on a CPU)."""
    return jax.vmap(recompute_derived, in_axes=(_axes(batched, names),),
                    out_axes=_axes(batched, names + _DERIVED))(batched)


def payload_mass(plant: MjxPlant, masses):
    """``body_mass`` samples (B, nbody) with the ``payload`` body's mass set to ``masses`` (B,)."""
    b = body_id(plant, "payload")
    masses = jnp.asarray(masses, plant.model.body_mass.dtype)
    return jnp.broadcast_to(plant.model.body_mass, masses.shape + plant.model.body_mass.shape).at[:, b].set(masses)


def scale_masses(plant: MjxPlant, key, n: int, rel_std: float = 0.1):
    """``body_mass`` and ``body_inertia`` samples scaled together by lognormal factors
    exp(rel_std xi) per body (a body keeps its shape, so its inertia stays physical)."""
    s = jnp.exp(rel_std * jax.random.normal(key, (n, plant.model.nbody), plant.model.body_mass.dtype))
    return {"body_mass": plant.model.body_mass * s,
            "body_inertia": plant.model.body_inertia * s[..., None]}
