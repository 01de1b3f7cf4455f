"""A tuning problem: plant, law, initial gains, free mask, tasks, horizon, uncertainty, goals.

Everything the loss needs, validated once at construction (``ValueError`` naming the
argument).  The loss of gains g over the training samples P_i (i = 1..n_train) is

    L(g) = Σ_k w_k R_k({J_k(g; P_i)}_i) + Σ_c (1/2μ) (max(0, λ_c + μ (C_c(g) + b_c))² − λ_c²),
    C_c(g) = R_c({J_c(g; P_i)}_i) − upper_c,

J_k a goal (:mod:`tuning.goals`, averaged over the tasks), R a risk aggregate
(:mod:`tuning.risk`), and the last term the Powell–Hestenes–Rockafellar augmented
Lagrangian of the hard constraints C_c <= 0 (b_c >= 0 the constraint's ``backoff``).

The Monte Carlo plants P_i of a :class:`robjax.uncertainty.Spec` differ only in the fields
it perturbs; the rollouts take every other field from the nominal plant as a constant
(:func:`tuning.objective.fold_nominal`), so a serial chain's kinematics are folded at
trace time.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from tuning import params as _params
from tuning import risk as _risk
from tuning.goals import Constraint, Goal

BACKENDS = ("analytic", "mjx")
SIM_OPTIONS = ("integrator", "control_every", "torque_limit", "noise", "key", "actuator", "unroll",
               "record_every", "checkpoint_every")


def resolve_devices(devices=None) -> list:
    """The devices a tuning run splits its samples over: None (or "all") for every local
    device, an int k for the first k, or a list of devices."""
    local = jax.local_devices()
    if devices is None or devices == "all":
        return local
    if isinstance(devices, bool) or not (isinstance(devices, int) or isinstance(devices, (list, tuple))):
        raise ValueError(f"devices must be None, 'all', a positive int or a list of devices, got {devices!r}")
    if isinstance(devices, int):
        if not 1 <= devices <= len(local):
            raise ValueError(f"devices: {devices} requested, {len(local)} local device(s) available")
        return local[:devices]
    if not devices:
        raise ValueError("devices: an empty list")
    return list(devices)


class Task(NamedTuple):
    """A reference ``t -> (q_d, qd_d, qdd_d)`` (a robjax.trajectory pytree) and x0 = (q0, qd0)."""

    reference: Any
    x0: Any


def _stack(tasks):
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *tasks)


_FIELDS = ("plant", "law", "gains", "tasks", "dt", "steps", "goals", "constraints", "free",
           "backend", "sim", "uncertainty", "n_train", "n_heldout", "key_train", "key_heldout",
           "risk", "q_eq", "divergence_bound", "name")


@dataclasses.dataclass(frozen=True, init=False, eq=False)
class Problem:
    """See the module docstring.  Fields:

    plant: nominal true plant (analytic pytree, or an MjxPlant with ``backend="mjx"``).
    law: control law (it carries its own, possibly wrong, model).
    gains: initial gains pytree; None (the default) = the law's analytic design at the first
      task's start, :func:`tuning.defaults.initial_gains` (computed torque / PD / PD+gravity /
      PD+FF: pole placement ζ = 1, ω_n = 5 rad/s on the nominal model's diagonal inertia; PID:
      triple pole at −ω_n; robust / adaptive IDC: the Taghirad ch. 6 textbook values).
    tasks: a :class:`Task` or a sequence of them (same pytree structure; stacked and vmapped).
    dt, steps: integration step (s) and number of control periods (static).
    goals: soft :class:`~tuning.goals.Goal` s; constraints: hard :class:`~tuning.goals.Constraint` s.
    free: :mod:`tuning.params` mask (None = every leaf positive per joint; an all-zero leaf fixed).
    sim: extra options of the simulator (integrator, torque_limit, control_every, unroll, ...;
      ``unroll=2`` on a GPU: the reverse pass 13-23 % faster, 2.3-2.7x the unroll-1 loss against
      2.9-3.2x, but the 64-sample loss 27 % slower and compiles twice as long,
      experiments/results/gpu_s31); with
      ``noise`` and ``key`` each sample and task draws its own noise from ``key``
      (:func:`tuning.objective.sample_key`), the same at every iteration.
    uncertainty: None (nominal only), a robjax.uncertainty.Spec, or a callable
      ``(plant, key, n) -> (batched plant, in_axes)`` (e.g. MJX ``batch_plant``).
    n_train, n_heldout, key_train, key_heldout: Monte Carlo sizes and integer seeds.
    risk: default risk aggregate (tuning.risk), q_eq: equilibrium for model goals
      (default q0 of the first task), divergence_bound: |e| beyond which a sample diverged.
    """

    plant: Any
    law: Any
    gains: Any
    tasks: Any
    dt: float
    steps: int
    goals: tuple
    constraints: tuple
    free: Any
    backend: str
    sim: dict
    uncertainty: Any
    n_train: int
    n_heldout: int
    key_train: int
    key_heldout: int
    risk: Any
    q_eq: Any
    divergence_bound: float
    name: str

    def __init__(self, **kwargs):
        unknown = [k for k in kwargs if k not in _FIELDS]
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown Problem field (valid: {', '.join(_FIELDS)})")
        for req in ("plant", "law", "tasks", "dt", "steps", "goals"):
            if req not in kwargs:
                raise ValueError(f"{req}: required Problem field missing")
        d = dict(gains=None, constraints=(), free=None, backend="analytic", sim={}, uncertainty=None,
                 n_train=1, n_heldout=1, key_train=0, key_heldout=1, risk=_risk.mean, q_eq=None,
                 divergence_bound=10.0, name="")
        d.update(kwargs)
        d["goals"] = tuple(d["goals"]) if isinstance(d["goals"], (list, tuple)) else (d["goals"],)
        d["constraints"] = tuple(d["constraints"]) if isinstance(d["constraints"], (list, tuple)) \
            else (d["constraints"],)
        tasks = d["tasks"]
        if isinstance(tasks, Task):
            tasks = (tasks,)
        d["tasks"] = tuple(Task(*t) for t in tasks) if isinstance(tasks, (list, tuple)) else tasks
        d["sim"] = dict(d["sim"])
        if d["gains"] is None:
            from tuning.defaults import initial_gains
            if not d["tasks"] or not isinstance(d["tasks"], tuple):
                raise ValueError("tasks: give a Task or a non-empty sequence of Tasks")
            d["gains"] = initial_gains(d["plant"], d["law"], d["tasks"][0].x0[0])
        for k, v in d.items():
            object.__setattr__(self, k, v)
        self._validate()

    # ------------------------------------------------------------------ validation
    def _validate(self):
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if not isinstance(self.dt, (int, float)) or not self.dt > 0:
            raise ValueError(f"dt must be a positive number, got {self.dt!r}")
        if not isinstance(self.steps, int) or isinstance(self.steps, bool) or self.steps < 1:
            raise ValueError(f"steps must be a positive integer (the horizon), got {self.steps!r}")
        for name in ("n_train", "n_heldout"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if self.key_train == self.key_heldout:
            raise ValueError(f"key_heldout must differ from key_train (both {self.key_train})")
        bad = [k for k in self.sim if k not in SIM_OPTIONS]
        if bad:
            raise ValueError(f"sim: unknown simulator option {bad[0]!r} (valid: {', '.join(SIM_OPTIONS)})")
        if not self.goals:
            raise ValueError("goals: give at least one tuning.goals.Goal")
        for g in self.goals:
            if not isinstance(g, Goal):
                raise ValueError(f"goals: every goal must be a tuning.goals.Goal, got {g!r}")
        for c in self.constraints:
            if not isinstance(c, Constraint):
                raise ValueError(f"constraints: every entry must be a tuning.goals.Constraint, got {c!r}")
        names = [g.name for g in self.all_goals]
        if len(set(names)) != len(names):
            raise ValueError(f"goals: names must be unique, got {names}")
        for r in [self.risk] + [g.risk for g in self.all_goals if g.risk is not None]:
            if not _risk.is_risk(r):
                raise ValueError(f"risk: must be a tuning.risk aggregate, got {r!r}")
        if not isinstance(self.tasks, tuple) or not self.tasks:
            raise ValueError("tasks: give a Task or a non-empty sequence of Tasks")
        try:
            object.__setattr__(self, "_stacked", _stack(self.tasks))
        except (ValueError, TypeError) as e:
            raise ValueError(f"tasks: every task must have the same pytree structure ({e})") from None
        _params.resolve(self.free, self.gains)
        _params.init_params(self.free, self.gains)
        if self.uncertainty is not None and not callable(self.uncertainty):
            from robjax import uncertainty as unc
            if not isinstance(self.uncertainty, unc.Spec):
                raise ValueError("uncertainty must be None, a robjax.uncertainty.Spec or a callable")
            try:
                unc.sample(self.plant, self.uncertainty, jax.random.key(0), 1)
            except ValueError as e:
                raise ValueError(f"uncertainty: {e}") from None
        self._check_goals_scalar()

    def _check_goals_scalar(self):
        """Every goal returns a scalar: shape-only evaluation (nothing runs), the rollout
        traced once and each goal evaluated on its abstract trajectory."""
        from tuning.objective import control_period, rollout
        gains = self.gains
        task0 = jax.tree.map(lambda a: a[0], self._stacked)
        roll = [g for g in self.all_goals if g.kind == "rollout"]
        try:
            traj = jax.eval_shape(lambda: rollout(self, self.plant, gains, task0)) if roll else None
        except ValueError as e:
            raise ValueError(f"goals: the rollout the goals evaluate failed: {e}") from None
        for g in self.all_goals:
            try:
                if g.kind == "rollout":
                    out = jax.eval_shape(lambda tr: jnp.asarray(g.fn(tr, gains)), traj)
                else:
                    out = jax.eval_shape(lambda: jnp.asarray(g.fn(self.plant, self.law, gains, self.equilibrium,
                                                                  control_period(self))))
            except ValueError as e:
                raise ValueError(f"goals: goal {g.name!r} failed to evaluate: {e}") from None
            if out.shape != ():
                raise ValueError(f"goals: goal {g.name!r} must return a scalar per sample, got shape {out.shape}")

    # ------------------------------------------------------------------ views
    @property
    def all_goals(self) -> tuple:
        return tuple(self.goals) + tuple(c.goal for c in self.constraints)

    @property
    def stacked_tasks(self):
        return self._stacked

    @property
    def equilibrium(self):
        if self.q_eq is not None:
            return jnp.asarray(self.q_eq)
        return jnp.asarray(self.tasks[0].x0[0])

    def risk_of(self, goal_or_constraint):
        r = goal_or_constraint.risk
        if r is None and isinstance(goal_or_constraint, Constraint):
            r = goal_or_constraint.goal.risk
        return self.risk if r is None else r

    def samples(self, which: str = "train", key=None):
        """(plants, in_axes, n): the training or held-out Monte Carlo plants (in_axes None
        and n = 1 without uncertainty).  ``key`` overrides the seed (resampling)."""
        n = self.n_train if which == "train" else self.n_heldout
        seed = self.key_train if which == "train" else self.key_heldout
        if self.uncertainty is None:
            return self.plant, None, 1
        k = jax.random.key(seed) if key is None else key
        if callable(self.uncertainty):
            plants, axes = self.uncertainty(self.plant, k, n)
            return plants, axes, n
        from robjax import uncertainty as unc
        return unc.sample(self.plant, self.uncertainty, k, n), 0, n

    def placed_samples(self, which: str = "train", devices=None, key=None):
        """(plants, in_axes, m, n): :meth:`samples` with the sample axis split over ``devices``
        (an int, a list of devices, or None for every local device; :mod:`robjax.sharding`).
        A count that does not divide the device count is padded to ``m`` by repeating the
        last sample; the first ``n`` are the real ones (pass ``n_real=n`` to the objective).
        One device (or no uncertainty): the plain samples, ``m == n``."""
        plants, axes, n = self.samples(which, key=key)
        devs = resolve_devices(devices)
        if axes is None or len(devs) == 1:
            return plants, axes, n, n
        if axes != 0:
            raise ValueError(f"devices: sharding needs samples batched along axis 0, the uncertainty gave in_axes={axes!r}")
        from robjax import sharding
        padded, _ = sharding.pad_samples(plants, len(devs))
        m = int(jax.tree.leaves(padded)[0].shape[0])
        return sharding.shard_samples(padded, sharding.sample_mesh(devs)), 0, m, n

    def describe(self) -> dict:
        """A JSON-able description (stored in a Result)."""
        def r(x):
            return x.to_dict() if hasattr(x, "to_dict") else repr(x)
        return dict(
            name=self.name, plant=type(self.plant).__name__, law=type(self.law).__name__,
            backend=self.backend, dt=self.dt, steps=self.steps, n_tasks=len(self.tasks),
            n_train=self.n_train, n_heldout=self.n_heldout, key_train=self.key_train,
            key_heldout=self.key_heldout, risk=r(self.risk),
            goals=[dict(name=g.name, kind=g.kind, weight=g.weight, risk=r(self.risk_of(g)), params=g.params)
                   for g in self.goals],
            constraints=[dict(name=c.name, upper=c.upper, risk=r(self.risk_of(c))) for c in self.constraints],
            free=[p.to_dict() for p in _params.resolve(self.free, self.gains)],
            sim={k: repr(v) for k, v in self.sim.items()},
            uncertainty=repr(self.uncertainty) if self.uncertainty is not None else None,
            divergence_bound=self.divergence_bound,
        )

    def replace(self, **kw) -> "Problem":
        d = {k: getattr(self, k) for k in _FIELDS}
        d.update(kw)
        return Problem(**d)
