"""MuJoCo XLA (MJX) backend: MJX models as robjax plants, MJCF exported from the analytic
plants with exactly their parameters, closed-loop rollouts through ``mjx.step`` and batched
parameter variations.

* :func:`mjx_plant`, :class:`MjxPlant`, :func:`load_mjcf` - :mod:`robjax.mjx.plant`
* :func:`to_mjcf`, :func:`model_path`, :func:`load_model` - :mod:`robjax.mjx.mjcf`
* :func:`simulate_mjx` - :mod:`robjax.mjx.rollout`
* :func:`batch_plant`, :func:`recompute_derived` - :mod:`robjax.mjx.randomize`
* :func:`sample_plants`, :func:`sample_fields` - :mod:`robjax.mjx.samples` (the analytic
  Monte Carlo samples of :func:`robjax.uncertainty.sample` as MJX models)

Enable ``jax_enable_x64`` before building an MjxPlant for float64 (``mjx.put_model`` keeps
the dtype of the moment).
"""
import contextlib as _contextlib
import io as _io

# MuJoCo prints "Failed to import warp" on stdout when its optional GPU backend is absent;
# keep those lines off the user's terminal.
with _contextlib.redirect_stdout(_io.StringIO()):
    from mujoco import mjx as _mjx  # noqa: F401
from robjax.mjx.mjcf import SHIPPED, chain_to_mjcf, model_path, single_joint_to_mjcf, to_mjcf
from robjax.mjx.plant import (
    MjxPlant,
    apply_overrides,
    from_mjmodel,
    load_mjcf,
    mjx_plant,
    with_options,
)
from robjax.mjx.randomize import batch_plant, body_id, payload_mass, recompute_derived, scale_masses
from robjax.mjx.rollout import simulate_mjx, simulate_mjx_jit
from robjax.mjx.samples import sample_fields, sample_plants


def load_model(name: str) -> MjxPlant:
    """The shipped MJCF ``robjax/models/<name>.xml`` (one of :data:`SHIPPED`) as an MjxPlant."""
    return mjx_plant(model_path(name))


__all__ = [
    "SHIPPED", "MjxPlant", "apply_overrides", "batch_plant", "body_id", "chain_to_mjcf",
    "from_mjmodel", "load_mjcf", "load_model", "mjx_plant", "model_path", "payload_mass",
    "recompute_derived", "sample_fields", "sample_plants", "scale_masses", "simulate_mjx", "simulate_mjx_jit",
    "single_joint_to_mjcf", "to_mjcf", "with_options",
]
