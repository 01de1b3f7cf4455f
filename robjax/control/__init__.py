"""Control laws under one protocol (see :mod:`robjax.control.protocol`).

Gains: one family in :mod:`~robjax.control.gains` (``PGains``, ``PDGains``, ``PIGains``,
``PIDGains``, ``EquilibriumGains``; lower-case fields read by name), returned by
:mod:`robjax.design`.
Decentralized: P, PI, PID with anti-windup (``pid`` is the checked constructor),
:mod:`~robjax.control.cascade` (Melchiorri's cascades on the DC-motor joint, state-variable
filter, PIDD², pre-computed torque), :mod:`~robjax.control.reference_compensation`.
Centralized: :mod:`~robjax.control.centralized` (PD + gravity, PD + feedforward, computed
torque and its integral and acceleration-feedback variants, state feedback about an
equilibrium), :mod:`~robjax.control.robust`, :mod:`~robjax.control.adaptive`.
Task space and force: :mod:`~robjax.control.task_space`, :mod:`~robjax.control.force`.
"""
from robjax.control.cascade import (
    PIDD2,
    CascadeState,
    PIDD2Gains,
    PositionCascade,
    PositionVelocityAccelerationCascade,
    PositionVelocityCascade,
    PrecomputedTorque,
    StateVariableFilter,
    StateVariableFilterGains,
    state_variable_filter_discrete,
    state_variable_filter_matrices,
)
from robjax.control.adaptive import (
    AdaptiveGains,
    AdaptiveInverseDynamics,
    AdaptiveState,
    SlotineLi,
    SlotineLiGains,
    SlotineLiLog,
    adaptive_inverse_dynamics,
    slotine_li,
    slotine_li_regressor,
)
from robjax.control.centralized import (
    AccelerationFeedbackComputedTorque,
    AccelerationFeedbackGains,
    AccelerationState,
    ComputedTorque,
    EquilibriumStateFeedback,
    IntegralComputedTorque,
    IntegralState,
    PartialFeedbackLinearization,
    PDFeedforward,
    PDGravity,
)
from robjax.control.force import ForceControl, ForceGains, predicted_force_error
from robjax._pytree import static_field
from robjax.control._pid import PI, PID, P, PIDState, pid
from robjax.control.gains import EquilibriumGains, PDGains, PGains, PIDGains, PIGains
from robjax.control.protocol import (
    PD,
    ControlLaw,
    Measurement,
    Reference,
    Saturate,
    Sum,
    apply_gain,
    control_law,
    saturate,
    with_feedforward,
)
from robjax.control.robust import (
    RobustGains,
    RobustInverseDynamics,
    RobustLog,
    robust_inverse_dynamics,
    ultimate_bound,
)
from robjax.control.task_space import (
    OperationalSpace,
    TaskComputedTorque,
    TaskGains,
    TaskVelocity,
    TaskVelocityGains,
    damped_pinv_solve,
    kinematic_rollout,
    pose_reference,
    pose_setpoint,
)
from robjax.control.reference_compensation import (
    ReferenceCompensation,
    ReferenceCompensationGains,
    TransferFunctionController,
    TransferFunctionGains,
    reference_compensation_gains,
    transfer_function_discrete,
)

__all__ = [
    "PD", "ControlLaw", "Measurement", "PDGains", "Reference", "Saturate", "Sum",
    "apply_gain", "control_law", "static_field", "saturate", "with_feedforward",
    "P", "PI", "PID", "pid", "PGains", "PIGains", "PIDGains", "PIDState", "EquilibriumGains",
    "PositionCascade", "PositionVelocityCascade", "PositionVelocityAccelerationCascade",
    "PIDD2", "PIDD2Gains", "PrecomputedTorque", "StateVariableFilter",
    "StateVariableFilterGains", "state_variable_filter_matrices", "state_variable_filter_discrete",
    "CascadeState", "ReferenceCompensation", "ReferenceCompensationGains",
    "reference_compensation_gains", "TransferFunctionController", "TransferFunctionGains",
    "transfer_function_discrete",
    "PDGravity", "PartialFeedbackLinearization", "PDFeedforward", "ComputedTorque",
    "IntegralComputedTorque", "IntegralState", "AccelerationFeedbackComputedTorque",
    "AccelerationFeedbackGains", "AccelerationState", "EquilibriumStateFeedback",
    "RobustGains", "RobustInverseDynamics", "RobustLog", "robust_inverse_dynamics", "ultimate_bound",
    "AdaptiveGains", "AdaptiveInverseDynamics", "AdaptiveState", "SlotineLi", "SlotineLiGains",
    "SlotineLiLog", "adaptive_inverse_dynamics", "slotine_li", "slotine_li_regressor",
    "OperationalSpace", "TaskComputedTorque", "TaskGains", "TaskVelocity", "TaskVelocityGains",
    "damped_pinv_solve", "kinematic_rollout", "pose_reference", "pose_setpoint",
    "ForceControl", "ForceGains", "predicted_force_error",
]

# learning through differentiable rollouts (issue 11): gain schedules and learned residuals
from robjax.control.schedule import (  # noqa: E402
    MLPSchedule,
    RBFSchedule,
    ScheduleGains,
    Scheduled,
    grid_centers,
    mlp_schedule,
    rbf_schedule,
)
from robjax.control.residual import (  # noqa: E402
    LearnedResidual,
    computed_torque_with_residual,
    residual_network,
)

__all__ += [
    "MLPSchedule", "RBFSchedule", "ScheduleGains", "Scheduled", "grid_centers", "mlp_schedule",
    "rbf_schedule", "LearnedResidual", "computed_torque_with_residual", "residual_network",
]
