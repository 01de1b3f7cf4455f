"""Closed-loop rollouts stepped by MuJoCo XLA (``mjx.step``), the twin of
:func:`robjax.simulate.simulate`.

One control period: measure, run ``law.step``, clip to ``torque_limit``, then hold the torque
(zero-order hold) in ``qfrc_applied`` over ``control_every`` calls of ``mjx.step`` of size
``dt`` (the model's ``opt.timestep`` is set to ``dt``).  ``integrator="euler"`` is MuJoCo's
semi-implicit Euler (with ``eulerdamp`` disabled, as in :mod:`robjax.mjx.mjcf`, identical to
robjax's ``"euler"``); ``"rk4"`` is MuJoCo's RK4; ``None`` keeps the model's.  Returns a
:class:`robjax.simulate.Trajectory`, so metrics and losses written for ``simulate`` apply.

The state carried between steps is (qpos, qvel) only: each step starts from fresh
``mjx.Data``, so the scan carry (and the memory reverse mode keeps) stays small and a
frictionloss solve starts from ``qacc_smooth`` (no warm start).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from robjax import _carry
from robjax.control.protocol import Measurement
from robjax.mjx.plant import MjxPlant, with_options
from robjax.simulate import (DEFAULT_STATE_BOUND, Trajectory, apply_law, check_horizon, check_rollout,
                             diverged_flag, end_state_record, guarded_step, jit_rollout, period_time, period_times, rollout_bound,
                             scan_periods, start_state_record, to_trajectory, warn_if_diverged)


def simulate_mjx(
    plant: MjxPlant,
    law,
    gains,
    reference,
    x0,
    *,
    dt: float,
    steps: int | None = None,
    duration: float | None = None,
    integrator: str | None = "euler",
    control_every: int = 1,
    torque_limit=None,
    record_every: int = 1,
    checkpoint_every: int | None = None,
    law_state=None,
    state_bound=DEFAULT_STATE_BOUND,
    unroll: int = 1,
) -> Trajectory:
    """Roll out ``law`` on the MJX ``plant``; arguments, entry checks and divergence handling
    (``state_bound``, ``Trajectory.diverged``) as :func:`robjax.simulate.simulate`
    (measurement noise, torque disturbances, DC-motor actuators and contact environments are
    not modelled here)."""
    if not isinstance(plant, MjxPlant):
        raise TypeError(f"simulate_mjx needs an MjxPlant, got {type(plant).__name__}")
    steps = check_horizon(dt, steps, duration, control_every, record_every, checkpoint_every)
    plant = with_options(plant, timestep=dt, integrator=integrator)
    m = plant.model
    q0, qd0 = check_rollout(plant, law, gains, reference, x0, state_bound)
    dtype = q0.dtype
    limit = None if torque_limit is None else jnp.asarray(torque_limit, dtype)
    if torque_limit is not None and not isinstance(torque_limit, jax.core.Tracer) \
            and np.any(np.asarray(torque_limit) <= 0):
        raise ValueError(f"torque_limit must be positive, got {torque_limit}")
    bound = rollout_bound(state_bound, dtype)

    def measure(k, q, qd):
        return Measurement(t=period_time(k, dt, control_every), q=q, qd=qd)

    def control_period(carry, k):
        q, qd, s, bad = carry
        meas = measure(k, q, qd)
        tau, s_new, record = apply_law(law, gains, s, meas, reference, limit, q, qd)

        def substep(c, _):
            q, qd, bad = c
            d = mjx.step(m, plant.data(q, qd, tau))
            (q, qd), bad = guarded_step(bad, (q, qd), (d.qpos, d.qvel), bound)
            return (q, qd, bad), None

        (q, qd, bad), _ = jax.lax.scan(substep, (q, qd, bad), None, length=control_every)
        return (q, qd, s_new, bad), end_state_record(record, q, qd)

    if law_state is None:
        law_state = law.init(gains, measure(0, q0, qd0))
    carry = _carry.like((q0, qd0, law_state, jnp.asarray(False)), (plant, law, gains, reference, x0, limit))
    final, rec = scan_periods(control_period, carry, jnp.arange(steps), steps, checkpoint_every, unroll)
    rec = start_state_record(rec, carry[0], carry[1], period_times(steps, dt, control_every), reference)
    traj = to_trajectory(rec, record_every, diverged=diverged_flag(final[-1], final[0], final[1], bound))
    warn_if_diverged(traj, "simulate_mjx")
    return traj


simulate_mjx_jit = jit_rollout(simulate_mjx)
"""``jax.jit(simulate_mjx, static_argnames=SIMULATE_STATIC_ARGNAMES)``, warning on divergence."""
