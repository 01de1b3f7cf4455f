"""Gradient-based robust gain tuning through batched closed-loop rollouts.

* :class:`Problem`, :class:`Task` (:mod:`tuning.problem`) - what is tuned, on what, for what
* :mod:`tuning.defaults` - the analytic initial gains used when ``Problem(gains=None)``
* :mod:`tuning.params` - free mask and transforms over a gains pytree (fixed / positive /
  box; shared / per-joint / full)
* :mod:`tuning.goals` - the goal library; :mod:`tuning.risk` - aggregates over samples
* :func:`tune` (:mod:`tuning.solver`) - optax Adam / L-BFGS (:mod:`tuning.lbfgs`: one
  loss-and-gradient per line-search trial), reverse- or forward-mode gradients, rejection of
  bad steps, augmented Lagrangian, atomic checkpoints and bitwise resume
* :func:`evaluate` (:mod:`tuning.evaluate`) - held-out verification against the design
* :mod:`tuning.baselines` - CMA-ES, random search, Optuna under the same rollout budget
* :class:`Result`, :func:`load` (:mod:`tuning.result`); :mod:`tuning.plots`
* :func:`size_cpu_loops` - XLA:CPU's small-loop threshold sized to a training batch, as
  ``robjax-tune`` sets it (call it before JAX computes anything)
"""
from tuning import baselines, defaults, goals, params, plots, risk
from tuning.evaluate import evaluate
from tuning.goals import Constraint, Goal
from tuning.params import Param
from tuning.problem import Problem, Task
from tuning.result import Result, load
from tuning.solver import tune


def size_cpu_loops(samples_per_device: int, dof: int) -> bool:
    """Size XLA:CPU's small-loop threshold to a tuning batch of ``samples_per_device`` samples
    of a ``dof``-joint plant (:func:`robjax._xla_flags.tuning_loop_bytes`), so that the loss +
    gradient's loops each compile into one kernel, as ``robjax-tune`` does for its process.
    XLA reads the threshold once, when JAX starts its CPU backend: returns False (nothing
    changed) once it has started, where ``XLA_FLAGS`` holds a threshold of your own, or under
    ``ROBJAX_KEEP_XLA_FLAGS=1``."""
    from robjax import _xla_flags

    for name, v in (("samples_per_device", samples_per_device), ("dof", dof)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be a positive int, got {v!r}")
    return _xla_flags.set_small_loop_bytes(_xla_flags.tuning_loop_bytes(samples_per_device, dof))


__all__ = ["Problem", "Task", "tune", "evaluate", "Result", "load", "goals", "risk", "params",
           "baselines", "defaults", "plots", "Goal", "Constraint", "Param", "size_cpu_loops"]
