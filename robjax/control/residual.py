"""A learned residual torque, added to a classical law with :class:`~robjax.control.Sum`:

    τ_r = s_τ ⊙ MLP((x − x₀) ⊘ s_x),   x = [q, q̇, q_d, q̇_d, q̈_d]   (default features),

so that computed torque on a wrong model plus the residual,

    τ = M̂(q)(q̈_d + K_D ė + K_P e) + n̂(q, q̇) + τ_r,

can learn the model error (M − M̂) q̈ + (n − n̂) that plain computed torque leaves
(taghirad ch. 6, IDC with mismatch) from closed-loop rollouts on training plants and
trajectories.  The network's last layer starts at zero (:func:`robjax.nn.mlp`), so an
untrained residual outputs exactly 0 and the sum *is* the classical law (x + 0 = x).

The gains are the network itself (a :class:`robjax.nn.MLP`, a pytree of arrays);
the input offset x₀ and scales s_x, s_τ are fixed fields of the law (not tuned), chosen
so the network sees O(1) inputs and outputs.
"""
from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from robjax.control.centralized import ComputedTorque
from robjax.control.protocol import ControlLaw, Sum
from robjax.nn import MLP, mlp
from robjax._pytree import pytree_dataclass, static_field

FEATURES = ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "e", "ed")
DEFAULT_FEATURES = ("q", "qd", "q_ref", "qd_ref", "qdd_ref")


def _feature(name, measurement, reference):
    return {
        "q": lambda: measurement.q, "qd": lambda: measurement.qd,
        "q_ref": lambda: reference.q, "qd_ref": lambda: reference.qd, "qdd_ref": lambda: reference.qdd,
        "e": lambda: reference.q - measurement.q, "ed": lambda: reference.qd - measurement.qd,
    }[name]()


@pytree_dataclass
class LearnedResidual(ControlLaw):
    """τ_r = output_scale ⊙ MLP((x − input_offset) ⊘ input_scale) (module docstring).

    features: the blocks of x, each (n,), from ("q", "qd", "q_ref", "qd_ref", "qdd_ref",
    "e", "ed"); input_offset, input_scale: scalars or (len(features) n,) vectors;
    output_scale: scalar or (n,).  Gains: a :class:`robjax.nn.MLP` with
    len(features) n inputs and n outputs."""

    gains_type = MLP

    input_offset: Any = 0.0
    input_scale: Any = 1.0
    output_scale: Any = 1.0
    features: tuple = static_field(default=DEFAULT_FEATURES)

    def __post_init__(self):
        object.__setattr__(self, "features", tuple(self.features))
        bad = [f for f in self.features if f not in FEATURES]
        if bad or not self.features:
            raise ValueError(f"features must be a non-empty subset of {FEATURES}, got {self.features}")

    def check_gains(self, gains, n):
        if not isinstance(gains, MLP):
            raise ValueError(f"gains for LearnedResidual must be a robjax.nn.MLP, got {type(gains).__name__}")
        super().check_gains(gains, n)
        want = len(self.features) * n
        if gains.in_dim != want or gains.out_dim != n:
            raise ValueError(f"gains (MLP) must map {want} inputs ({len(self.features)} features x {n} "
                             f"joints) to {n} torques, got {gains.in_dim} -> {gains.out_dim}")

    def inputs(self, measurement, reference):
        """The network's normalised input (x − x₀) ⊘ s_x."""
        q = jnp.asarray(measurement.q)
        n = q.shape[-1]
        x = jnp.concatenate([jnp.broadcast_to(jnp.asarray(_feature(f, measurement, reference), q.dtype), (n,))
                             for f in self.features])
        return (x - self.input_offset) / self.input_scale

    def step(self, gains, state, measurement, reference):
        return self.output_scale * gains(self.inputs(measurement, reference)), state


def residual_network(key, n: int, hidden=(32,), *, features=DEFAULT_FEATURES, activation="tanh",
                     dtype=None) -> MLP:
    """A zero-output residual network for ``n`` joints (len(features) n -> hidden -> n)."""
    return mlp(key, (len(features) * n, *hidden, n), activation=activation, zero_last=True, dtype=dtype)


def computed_torque_with_residual(model, **residual) -> Sum:
    """Sum((ComputedTorque(model), LearnedResidual(**residual))); gains (PDGains, MLP)."""
    return Sum((ComputedTorque(model), LearnedResidual(**residual)))


__all__ = ["FEATURES", "DEFAULT_FEATURES", "LearnedResidual", "residual_network", "computed_torque_with_residual"]
