"""robjax._pytree: frozen-dataclass pytrees whose tree structure tells classes apart.

jaxlib 0.10's ``register_dataclass`` structures of two classes with the same field names
compare equal, so ``jax.jit`` ran one control law's compiled rollout for another (PD + gravity
got PD + feedforward's trajectory in a CI run): these tests pin our registration's behaviour."""
import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import pytest

from robjax import control, plants
from robjax._pytree import pytree_dataclass, static_field


def _family(n):
    """n classes with the same single field ``x``, each knowing its index ``k``."""
    return [pytree_dataclass(type(f"C{i}", (), {"__annotations__": {"x": Any}, "k": float(i)})) for i in range(n)]


def test_same_fields_different_classes_are_different_structures():
    a, b = _family(2)
    assert jax.tree.structure(a(1.0)) != jax.tree.structure(b(1.0))
    p = plants.planar(2)
    laws = (control.PDGravity(p), control.PDFeedforward(p), control.ComputedTorque(p))
    defs = [jax.tree.structure(law) for law in laws]
    assert all(defs[i] != defs[j] for i in range(3) for j in range(3) if i != j)


def test_jit_cache_never_hands_one_class_anothers_executable():
    classes = _family(300)  # with register_dataclass about 1 in 6 got another class's result
    f = jax.jit(lambda c: c.x + type(c).k)
    got = [float(f(C(jnp.zeros(())))) for C in classes]
    assert got == [float(i) for i in range(300)]


@pytree_dataclass
class _Law:
    gain: Any
    offset: Any = 0.0
    mode: str = static_field(default="a")

    def __post_init__(self):
        if self.mode not in ("a", "b"):
            raise ValueError(f"mode must be 'a' or 'b', got {self.mode!r}")


def test_leaves_keys_static_fields_and_roundtrip():
    law = _Law(jnp.asarray([1.0, 2.0]), 3.0, mode="b")
    leaves, treedef = jax.tree.flatten(law)
    assert len(leaves) == 2 and float(leaves[1]) == 3.0
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(law)[0]]
    assert paths == [".gain", ".offset"]
    assert treedef != jax.tree.structure(_Law(jnp.asarray([1.0, 2.0]), 3.0, mode="a"))  # static field in the structure
    back = treedef.unflatten(leaves)
    assert type(back) is _Law and back.gain is law.gain and back.offset == 3.0 and back.mode == "b"
    # unflattening with placeholder leaves does not run __post_init__'s checks on them
    marked = jax.tree.map(lambda _: object(), law)
    assert type(marked) is _Law and marked.mode == "b"
    with pytest.raises(dataclasses.FrozenInstanceError):
        law.gain = 0.0
    with pytest.raises(ValueError, match="mode"):
        _Law(1.0, mode="c")


def test_jit_vmap_grad_through_a_dataclass_law():
    def tau(law, e):
        return jnp.sum(law.gain * e + law.offset) * (2.0 if law.mode == "b" else 1.0)

    law = _Law(jnp.asarray([1.0, 2.0]), 0.5, mode="b")
    e = jnp.asarray([0.3, -0.1])
    assert jax.jit(tau)(law, e) == pytest.approx(2 * (0.3 - 0.2 + 1.0))
    g = jax.grad(tau)(law, e)
    assert type(g) is _Law and jnp.allclose(g.gain, 2 * e) and float(g.offset) == pytest.approx(4.0)
    batch = _Law(jnp.ones((5, 2)), jnp.zeros(5), mode="a")
    assert jax.vmap(tau, in_axes=(0, None))(batch, e).shape == (5,)
