"""Fixed-step integrators, chosen by name (as MJX's ``IntegratorType`` selects ``euler`` or
``rungekutta4`` in ``mjx/_src/forward.py``).  Everything in robjax that steps a system in
time calls these: :func:`robjax.simulate.simulate` (the plant, contact included),
:func:`robjax.control.task_space.kinematic_rollout` and
:func:`robjax.design.sampled_closed_loop`.

Mechanical system q'' = a(q, q') (:func:`step`), step h:

* ``"euler"``, semi-implicit (symplectic) Euler, first order:

      q'_{k+1} = q'_k + h a(q_k, q'_k),      q_{k+1} = q_k + h q'_{k+1};

* ``"rk4"``, the classical fourth-order Runge-Kutta method on x = (q, q'),
  f(t, x) = (q', a(q, q')) (:func:`rk4`).

First-order system x' = f(t, x) with x any pytree (:func:`ode_step`): ``"euler"`` is
explicit Euler x_{k+1} = x_k + h f(t_k, x_k), and ``"rk4"``

    k1 = f(t, x),  k2 = f(t + h/2, x + h/2 k1),  k3 = f(t + h/2, x + h/2 k2),
    k4 = f(t + h, x + h k3),  x_{k+1} = x + h/6 (k1 + 2 k2 + 2 k3 + k4)

(Hairer, Norsett & Wanner, *Solving Ordinary Differential Equations I*, II.1).
The integrator name is static (a Python string): it selects code, not values.
"""
from __future__ import annotations

import jax

from robjax import _carry

INTEGRATORS = ("euler", "rk4")

__all__ = ["INTEGRATORS", "check_integrator", "euler", "rk4", "semi_implicit_euler", "step",
           "ode_step"]


def check_integrator(integrator) -> str:
    """``integrator`` if it is one of :data:`INTEGRATORS`, else ValueError naming it."""
    if not isinstance(integrator, str) or integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    return integrator


def _axpy(x, k, s):
    """x + s k, leaf by leaf."""
    return jax.tree.map(lambda a, b: a + s * b, x, k)


def euler(f, t, x, h):
    """Explicit Euler x + h f(t, x) (x a pytree)."""
    return _axpy(x, f(t, x), h)


_RK4_NODES = (0.0, 0.5, 0.5, 1.0)  # c_i: stage i evaluates f at t + c_i h, x + c_i h k_{i-1}
_RK4_WEIGHTS = (1 / 6, 1 / 3, 1 / 3, 1 / 6)  # b_i


def rk4(f, t, x, h):
    """Classical RK4 step of x' = f(t, x) (x a pytree; module docstring), written as a loop
    over the four stages, k_i = f(t + c_i h, x + c_i h k_{i-1}), x_{k+1} = x + h sum b_i k_i,
    so ``f`` (a whole forward-dynamics pass) is traced and differentiated once, not four
    times.  Off the CPU the loop is unrolled when lowered (``lax.scan(unroll=4)``), where
    fused kernels matter more than compile time.  On the CPU it stays a loop: unrolled, the
    default robjax-tune RX-60 problem (B = 16, 2 cores) once ran 108 -> 41 kernels per time
    step and ~20 % faster, but since the value pins and the small-loop threshold it is slower
    (session 24, computed torque, alternating fresh processes: loss 1.7-1.8 -> 2.6-2.9 ms,
    loss + gradient 6.3-6.4 -> 12-15 ms), and every RK4 program compiles ~50 % longer."""
    dtype = jax.numpy.result_type(*jax.tree.leaves(x))
    nodes = jax.numpy.asarray(_RK4_NODES, dtype)
    weights = jax.numpy.asarray(_RK4_WEIGHTS, dtype)

    def stage(carry, cb):
        k_prev, acc = carry
        c, b = cb
        k = f(t + c * h, _axpy(x, k_prev, c * h))
        return (k, _axpy(acc, k, b * h)), None

    k0 = _carry.like(jax.tree.map(jax.numpy.zeros_like, x), x)  # batched / with a tangent like x
    unroll = 1 if jax.default_backend() == "cpu" else len(_RK4_NODES)
    (_, out), _ = jax.lax.scan(stage, (k0, x), (nodes, weights), unroll=unroll)
    return out


def ode_step(f, t, x, h, integrator: str = "rk4"):
    """One step of x' = f(t, x): ``"euler"`` (explicit) or ``"rk4"``."""
    if check_integrator(integrator) == "euler":
        return euler(f, t, x, h)
    return rk4(f, t, x, h)


def semi_implicit_euler(accel, q, qd, h):
    """qd' = qd + h a(q, qd), q' = q + h qd' (module docstring)."""
    qd_new = qd + h * accel(q, qd)
    return q + h * qd_new, qd_new


def step(accel, q, qd, h, integrator: str = "rk4"):
    """One step of the mechanical system q'' = accel(q, qd): ``"euler"`` (semi-implicit) or
    ``"rk4"``.  Returns (q, qd) after h."""
    if check_integrator(integrator) == "euler":
        return semi_implicit_euler(accel, q, qd, h)
    return rk4(lambda t, x: (x[1], accel(x[0], x[1])), 0.0, (q, qd), h)
