"""Analytic controller design and verification.

* :mod:`~robjax.design._routh` — Routh–Hurwitz table (``routh``) with both special cases.
* :mod:`~robjax.design.joint_gains` — single-joint PD/PID gains by pole placement,
  critical damping, the PID Routh–Hurwitz region, computed-torque gains (lee-meen408
  lecture 10; melchiorri "Inverse dynamics control").
* :mod:`~robjax.design.cascade` — Melchiorri's DC-motor cascade designs (position,
  position+velocity, position+velocity+acceleration loops) with X_R, T_R and exact
  closed-loop transfer functions.
* :mod:`~robjax.design._linearize` — open-loop (A, B) about an equilibrium (rx60 eqs. 8-12),
  controllability, closed-loop matrices and poles by ``jax.jacfwd`` (batched over plants).
* :mod:`~robjax.design.siso` — root loci, step and impulse responses of SISO loops.
* :mod:`~robjax.design._verify` — ``verify``: poles (about the closed-loop equilibrium found
  by Newton, ``closed_loop_equilibrium``), margins, Routh, stable fraction and rollout
  metrics (CVaR from :func:`robjax.metrics.cvar`) side by side, the form every tuned result
  is published in.
* :mod:`~robjax.design.state_feedback` — ``place`` (KNV robust pole placement), ``lqr`` /
  ``care`` (differentiable Riccati), ``lyap`` and the rx60 paper's ``equilibrium_gains``.

Everything is pure JAX: ``jit``, ``vmap`` and ``grad`` with respect to the design
parameters (ζ, ω_n, poles, weights, model matrices) work.
"""
from robjax.design.cascade import (
    ClosedLoopTF,
    DCMotorJoint,
    PositionLoop,
    PositionVelocityAccelerationLoops,
    PositionVelocityLoops,
    closed_loop,
    dc_motor_joint,
    position_loop,
    position_velocity_acceleration_loops,
    position_velocity_loops,
    state_variable_filter_damping,
    state_variable_filter_gains,
)
from robjax.control.gains import EquilibriumGains, PDGains, PIDGains
from robjax.design.joint_gains import (
    computed_torque_gains,
    lambda_from_poles,
    pd_critical_kd,
    pd_critical_kp,
    pd_damping,
    pd_gains,
    pid_characteristic_polynomial,
    pid_gains,
    pid_ki_max,
    pid_stable,
)
from robjax.design._linearize import (
    Linearization,
    PoleSummary,
    batched_closed_loop_poles,
    closed_loop_matrix,
    closed_loop_poles,
    controllability_matrix,
    controllability_rank,
    linearize,
    match_poles,
    pole_summary,
    sampled_closed_loop,
)
from robjax.design._routh import RouthResult, routh
from robjax.design.siso import impulse_response, root_locus, roots, step_response
from robjax.design.state_feedback import (
    equilibrium_design,
    LQRResult,
    care,
    equilibrium_gains,
    lqr,
    lyap,
    place,
)

from robjax.design._verify import Verification, closed_loop_equilibrium, format_report, verify

__all__ = [
    "Linearization", "PoleSummary", "batched_closed_loop_poles", "closed_loop_matrix",
    "closed_loop_poles", "controllability_matrix", "controllability_rank", "linearize",
    "match_poles", "pole_summary", "sampled_closed_loop", "impulse_response", "root_locus",
    "roots", "step_response", "Verification", "closed_loop_equilibrium", "format_report",
    "verify",
    "ClosedLoopTF",
    "DCMotorJoint",
    "EquilibriumGains",
    "LQRResult",
    "PDGains",
    "PIDGains",
    "PositionLoop",
    "PositionVelocityAccelerationLoops",
    "PositionVelocityLoops",
    "RouthResult",
    "care",
    "closed_loop",
    "computed_torque_gains",
    "dc_motor_joint",
    "equilibrium_design",
    "equilibrium_gains",
    "lambda_from_poles",
    "lqr",
    "lyap",
    "pd_critical_kd",
    "pd_critical_kp",
    "pd_damping",
    "pd_gains",
    "pid_characteristic_polynomial",
    "pid_gains",
    "pid_ki_max",
    "pid_stable",
    "place",
    "position_loop",
    "position_velocity_acceleration_loops",
    "position_velocity_loops",
    "routh",
    "state_variable_filter_damping",
    "state_variable_filter_gains",
]
