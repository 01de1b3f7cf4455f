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
"""
from tuning import baselines, defaults, goals, params, plots, risk
from tuning.evaluate import evaluate
from tuning.goals import Constraint, Goal
from tuning.params import Param
from tuning.problem import Problem, Task
from tuning.result import Result, load
from tuning.solver import tune

__all__ = ["Problem", "Task", "tune", "evaluate", "Result", "load", "goals", "risk", "params",
           "baselines", "defaults", "plots", "Goal", "Constraint", "Param"]
