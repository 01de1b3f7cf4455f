"""A tiny multilayer perceptron in pure JAX, as a pytree of arrays.

    h_0 = x,   h_{l+1} = σ(W_l h_l + b_l)  (l < L − 1),   y = W_{L−1} h_{L−1} + b_{L−1},

σ = tanh (smooth, so gradients through rollouts and second derivatives stay bounded) or
softplus.  Pure JAX, no flax/equinox: robjax gains are pytrees the caller owns, and an
:class:`MLP` *is* one (a frozen dataclass of weight and bias tuples, the activation a static
field), so it slots into a law's gains, ``tuning.params`` masks, ``jax.grad`` and
``tuning.Result`` JSON without adapters and without an extra dependency.

Initialisation (:func:`mlp`): LeCun normal W ~ N(0, 1/fan_in) for the hidden layers, biases
zero, and the *last* layer zero by default (``zero_last=True``), so a fresh network outputs
exactly 0 and a law built on it starts as the classical law it corrects.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from robjax._pytree import pytree_dataclass, static_field

_ACTIVATIONS = {"tanh": jnp.tanh, "softplus": jax.nn.softplus}


@pytree_dataclass
class MLP:
    """Weights ``W_l`` of shape (out, in) and biases ``b_l`` (out,), one entry per layer."""

    weights: tuple
    biases: tuple
    activation: str = static_field(default="tanh")

    @property
    def in_dim(self) -> int:
        return int(jnp.shape(self.weights[0])[-1])

    @property
    def out_dim(self) -> int:
        return int(jnp.shape(self.biases[-1])[-1])

    def __call__(self, x):
        return apply(self, x)


def apply(net: MLP, x):
    """y = MLP(x) for x of shape (in,) (see the module docstring); vmap for batches."""
    act = _ACTIVATIONS[net.activation]
    h = jnp.asarray(x)
    last = len(net.weights) - 1
    for k, (W, b) in enumerate(zip(net.weights, net.biases)):
        h = jnp.asarray(W) @ h + jnp.asarray(b)
        if k < last:
            h = act(h)
    return h


def mlp(key, sizes, *, activation: str = "tanh", zero_last: bool = True, dtype: Any = None) -> MLP:
    """An MLP with layer widths ``sizes = (in, hidden..., out)`` initialised from ``key``."""
    sizes = tuple(int(s) for s in sizes)
    if len(sizes) < 2 or any(s < 1 for s in sizes):
        raise ValueError(f"sizes must hold at least (in, out), each >= 1, got {sizes}")
    if activation not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {tuple(_ACTIVATIONS)}, got {activation!r}")
    dtype = jnp.result_type(float) if dtype is None else dtype
    keys = jax.random.split(key, len(sizes) - 1)
    weights, biases = [], []
    for k, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        if zero_last and k == len(sizes) - 2:
            W = jnp.zeros((n_out, n_in), dtype)
        else:
            W = jax.random.normal(keys[k], (n_out, n_in), dtype) / jnp.sqrt(jnp.asarray(n_in, dtype))
        weights.append(W)
        biases.append(jnp.zeros((n_out,), dtype))
    return MLP(tuple(weights), tuple(biases), activation)


def n_params(net: MLP) -> int:
    """Number of scalars in the network."""
    return int(sum(jnp.size(a) for a in jax.tree.leaves(net)))


__all__ = ["MLP", "apply", "mlp", "n_params"]
