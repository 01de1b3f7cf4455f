"""Default initial gains: the analytic design of the law, used when ``Problem(gains=None)``.

The rule (ζ = ``zeta`` = 1, ω_n = ``omega_n`` = 5 rad/s unless given; M_ii the diagonal
of the *nominal* model's inertia matrix - the law's own ``model`` when it has one, else the
problem's plant - at q0, the start of the first task; viscous friction is not subtracted,
b = 0):

=========================================  ===================================================
law                                        initial gains
=========================================  ===================================================
ComputedTorque                             ``design.computed_torque_gains(ζ, ω_n, n)``:
                                           K_P = ω_n² I, K_D = 2ζω_n I (unit-inertia loop)
PD, PDGravity, PDFeedforward               ``design.pd_gains(M_ii, 0, ζ, ω_n)``:
                                           K_P = M_ii ω_n², K_D = 2ζω_n M_ii (per joint)
PID                                        ``design.pid_gains(M_ii, 0, (−ω_n, −ω_n, −ω_n))``:
                                           triple real pole, K_P = 3M ω_n², K_I = M ω_n³,
                                           K_D = 3M ω_n, K_b = 0
RobustInverseDynamics                      the ch. 6 textbook values (Taghirad, robust IDC;
                                           tests/test_control_robust_adaptive.py): K_P = 25,
                                           K_D = 10 (ζ = 1, ω_n = 5), ρ = 10, ε_b = 0.002, Q = 1
AdaptiveInverseDynamics                    the ch. 6 textbook values (adaptive IDC): K_P = 25,
                                           K_D = 10, Γ = 0.05 per inertial parameter, Q = 1
=========================================  ===================================================

For the two ch. 6 laws K_P, K_D are the ζ = 1, ω_n = 5 computed-torque values whatever
``omega_n`` is (they are the seeds' examples, compared against in the tests); ``omega_n``
only moves the pole-placement designs.  Any other law raises ``ValueError`` naming
``gains``.
"""
from __future__ import annotations

import jax.numpy as jnp

from robjax import dynamics as dyn
from robjax.design import computed_torque_gains, pd_gains, pid_gains

TEXTBOOK_ROBUST = dict(kp=25.0, kd=10.0, rho=10.0, epsilon=0.002, Q=1.0)
TEXTBOOK_ADAPTIVE = dict(kp=25.0, kd=10.0, gamma=0.05, Q=1.0)


def nominal_model(plant, law):
    """The model the design uses: the law's ``model`` if it carries one, else ``plant``."""
    model = getattr(law, "model", None)
    return plant if model is None else model


def _diag_inertia(plant, law, q0):
    return jnp.diag(jnp.atleast_2d(dyn.mass_matrix(nominal_model(plant, law), jnp.asarray(q0))))


def initial_gains(plant, law, q0, *, zeta: float = 1.0, omega_n: float = 5.0):
    """The analytic design of ``law`` (see the module docstring for the rule)."""
    from robjax.control import PID, PD, ComputedTorque, PDFeedforward, PDGains, PDGravity, PIDGains
    from robjax.control.adaptive import AdaptiveGains, AdaptiveInverseDynamics
    from robjax.control.robust import RobustGains, RobustInverseDynamics

    q0 = jnp.atleast_1d(jnp.asarray(q0, dtype=jnp.result_type(float)))
    n = q0.shape[0]
    if isinstance(law, ComputedTorque):
        g = computed_torque_gains(zeta, omega_n, n)
        return PDGains(g.kp, g.kd)
    if isinstance(law, (PDGravity, PDFeedforward, PD)):
        g = pd_gains(_diag_inertia(plant, law, q0), 0.0, zeta, omega_n)
        return PDGains(jnp.asarray(g.kp), jnp.asarray(g.kd))
    if isinstance(law, PID):
        M = _diag_inertia(plant, law, q0)
        g = pid_gains(M, 0.0, jnp.full((3,), -float(omega_n)))
        return PIDGains(jnp.asarray(g.kp), jnp.asarray(g.ki), jnp.asarray(g.kd), 0.0)
    if isinstance(law, RobustInverseDynamics):
        t = TEXTBOOK_ROBUST
        return RobustGains(kp=jnp.full((n,), t["kp"]), kd=jnp.full((n,), t["kd"]), rho=jnp.asarray(t["rho"]),
                           epsilon=jnp.asarray(t["epsilon"]), Q=jnp.asarray(t["Q"]))
    if isinstance(law, AdaptiveInverseDynamics):
        t = TEXTBOOK_ADAPTIVE
        p = dyn.inertial_parameters(law.model).shape[0]
        return AdaptiveGains(kp=jnp.full((n,), t["kp"]), kd=jnp.full((n,), t["kd"]),
                             gamma=jnp.full((p,), t["gamma"]), Q=jnp.asarray(t["Q"]))
    raise ValueError(f"gains: no default design for law {type(law).__name__}; pass gains explicitly "
                     "(defaults exist for ComputedTorque, PD, PDGravity, PDFeedforward, PID, "
                     "RobustInverseDynamics, AdaptiveInverseDynamics)")
