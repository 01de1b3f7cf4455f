"""robjax: a differentiable JAX lab for robot-manipulator control.

``import robjax`` makes every submodule reachable as an attribute, bottom layer first:
``dynamics`` (one API for every plant), ``plants`` (the seeds' robots), ``actuators``
(DC motor), ``integrators`` (Euler, RK4), ``trajectory``, ``lie``, ``linalg``, ``control``
(control laws under one protocol, one gains family), ``simulate`` (lax.scan rollouts),
``fused_rollout`` (the whole-horizon GPU kernel), ``uncertainty``, ``metrics``, ``design`` (analytic designs and verification), ``sharding``
(the sample axis over many devices) and ``mjx``
(MuJoCo MJX backend, imported on first use so that ``import robjax`` stays light).
"""
import importlib as _importlib

from robjax import _xla_flags

_xla_flags.add_cpu_flags()  # before JAX starts a backend (robjax._xla_flags)

__version__ = "0.1.0"

_SUBMODULES = (
    "actuators", "control", "design", "dynamics", "fused_rollout", "integrators", "lie", "linalg", "metrics", "nn",
    "mjx", "plants", "sharding", "simulate", "trajectory", "uncertainty",
)
__all__ = list(_SUBMODULES)


def __getattr__(name):
    """Import ``robjax.<name>`` on first access (PEP 562), so ``robjax.mjx`` costs nothing
    until it is used."""
    if name in _SUBMODULES:
        module = _importlib.import_module(f"robjax.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module 'robjax' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_SUBMODULES))
