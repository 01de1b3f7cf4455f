"""The one pytree idiom of robjax: frozen dataclasses registered as pytrees, static fields
marked at the field.

    @pytree_dataclass
    class PID(ControlLaw):
        limit: Any = None                                   # a leaf (traced, vmapped, differentiated)
        anti_windup: str = static_field(default="none")     # metadata (part of the treedef)

Fields marked :func:`static_field` are hashed into the tree structure (strings, flags,
integers that shape the computation); every other field is a leaf, keyed by its name
(``jax.tree_util.GetAttrKey``).  Update with ``dataclasses.replace``.

Registered with ``jax.tree_util.register_pytree_with_keys``, not ``register_dataclass``: in
jaxlib 0.10 the tree structures of two *different* ``register_dataclass`` classes with the
same field names compare equal (only their hashes differ), so ``jax.jit``'s cache can hand
one class's executable to another: ``PDGravity(model)`` ran ``PDFeedforward(model)``'s
rollout in a CI run of experiments/taghirad.py.  tests/test_pytree.py checks that ours
keeps them apart.
"""
from __future__ import annotations

import dataclasses

import jax


def static_field(default=dataclasses.MISSING, **kwargs):
    """A dataclass field that is pytree metadata, not a leaf."""
    return dataclasses.field(default=default, metadata=dict(static=True), **kwargs)


def pytree_dataclass(cls):
    """Make ``cls`` a frozen dataclass and register it as a pytree (static fields by metadata):
    leaves are the other fields in declaration order, the tree structure holds the class and
    the static fields' values.  Unflattening sets the fields directly (no ``__init__`` or
    ``__post_init__``: JAX rebuilds trees with placeholder leaves)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = tuple(f.name for f in fields if not f.metadata.get("static", False))
    meta = tuple(f.name for f in fields if f.metadata.get("static", False))
    keys = tuple(jax.tree_util.GetAttrKey(n) for n in data)

    def flatten(obj):
        return tuple(getattr(obj, n) for n in data), tuple(getattr(obj, n) for n in meta)

    def flatten_with_keys(obj):
        children, aux = flatten(obj)
        return tuple(zip(keys, children)), aux

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for n, v in zip(data, children):
            object.__setattr__(obj, n, v)
        for n, v in zip(meta, aux):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


__all__ = ["pytree_dataclass", "static_field"]
