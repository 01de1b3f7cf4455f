"""The one pytree idiom of robjax: frozen dataclasses registered with
``jax.tree_util.register_dataclass``, static fields marked at the field.

    @pytree_dataclass
    class PID(ControlLaw):
        limit: Any = None                                   # a leaf (traced, vmapped, differentiated)
        anti_windup: str = static_field(default="none")     # metadata (part of the treedef)

Fields marked :func:`static_field` are hashed into the tree structure (strings, flags,
integers that shape the computation); every other field is a leaf.  Update with
``dataclasses.replace``.  (JAX's documented form: fields with ``metadata=dict(static=True)``
are inferred as meta fields.)
"""
from __future__ import annotations

import dataclasses

import jax


def static_field(default=dataclasses.MISSING, **kwargs):
    """A dataclass field that is pytree metadata, not a leaf."""
    return dataclasses.field(default=default, metadata=dict(static=True), **kwargs)


def pytree_dataclass(cls):
    """Make ``cls`` a frozen dataclass and register it as a pytree (static fields by metadata)."""
    return jax.tree_util.register_dataclass(dataclasses.dataclass(frozen=True)(cls))


__all__ = ["pytree_dataclass", "static_field"]
