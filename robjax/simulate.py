"""Closed-loop rollouts with ``lax.scan``: plant + control law + reference (+ environment).

One control period is: measure (plus noise; the contact wrench F_tip when an environment is
given), run ``law.step``, saturate, then hold the torque (zero-order hold) over
``control_every`` integration steps of size ``dt`` while a torque disturbance d and the
contact torque act,

    M(q) q'' + c(q, q') + g(q) + b(q') = tau + d - J^T(q) F_tip(q, q')      (Lee, lecture 10),

integrated by :mod:`robjax.integrators` (semi-implicit Euler or RK4).  Every argument that
is an array or pytree (plant, law, gains, reference, initial state, environment, noise
levels, key) is traced, so ``simulate`` jits once and then vmaps over plants, gains, keys
and initial states and differentiates with respect to all of them; the static options are
:data:`SIMULATE_STATIC_ARGNAMES`.  ``checkpoint_every`` rematerialises segments of the
rollout in the backward pass (``jax.checkpoint``), trading compute for memory on long
horizons.

Divergence.  A rollout *diverges* when a state becomes non-finite or |q| or |q'| exceeds
``state_bound`` (default 1e6, in the joints' units).  From that integration step on the
plant state is held at its last bounded value (``jnp.where``; the integrator is only ever
fed bounded states, so values and gradients stay finite) and ``Trajectory.diverged`` is
True for that rollout (one flag per sample under ``vmap``; :func:`divergence_report`).
``state_bound=None`` turns the guard off (the hand-written loop's cost).  Called outside a
trace, :func:`simulate` and :data:`simulate_jit` warn (``RuntimeWarning``).
"""
from __future__ import annotations

import functools
import math
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robjax import dynamics as dyn
from robjax import _carry, integrators
from robjax._checks import require_finite
from robjax.control.protocol import Measurement, Reference, check_gains
from robjax.plants import _unrolled
from robjax._ldlt import solve_spd
from robjax._pytree import pytree_dataclass, static_field

SIMULATE_STATIC_ARGNAMES = ("steps", "duration", "dt", "integrator", "control_every",
                            "record_every", "checkpoint_every", "unroll")
"""The static (compile-time) options of :func:`simulate` and
:func:`robjax.mjx.simulate_mjx`: pass them to ``jax.jit(..., static_argnames=...)``."""

DEFAULT_STATE_BOUND = 1e6
"""Default ``state_bound``: |q| or |q'| above it counts as divergence."""


class Trajectory(NamedTuple):
    """A recorded rollout; every field but ``diverged`` has a leading time axis of the recorded
    samples (``q_ref``, ``qd_ref``, ``qdd_ref`` are (T, n) like ``q``)."""

    t: Any
    q: Any
    qd: Any
    tau: Any  # torque applied to the plant (after saturation)
    tau_command: Any  # torque the law asked for (before saturation)
    q_ref: Any
    qd_ref: Any
    qdd_ref: Any
    log: Any  # what the control law chose to log (``law.log``)
    actuator_state: Any = None  # e.g. DC-motor armature currents
    contact_wrench: Any = None  # F_tip (6,) per sample when an environment is given
    diverged: Any = None  # bool per rollout (no time axis): a state left the bound


@pytree_dataclass
class Noise:
    """Gaussian measurement noise (std of q and qd, sampled each control period) and a torque
    disturbance of std ``torque_std``: white per integration step when ``bandwidth_hz`` is
    None, else band-limited white noise, a first-order low-pass (Ornstein-Uhlenbeck) process
    with cut-off ``bandwidth_hz`` (-3 dB) and stationary std ``torque_std``, discretised
    exactly: d_{k+1} = a d_k + sqrt(1 - a^2) torque_std xi_k, a = exp(-2 pi f_c dt), started
    from its stationary distribution (see :func:`band_limited_noise`)."""

    q_std: Any = 0.0
    qd_std: Any = 0.0
    torque_std: Any = 0.0
    bandwidth_hz: Any = None


def noise(q_std=0.0, qd_std=0.0, torque_std=0.0, bandwidth_hz=None) -> Noise:
    for name, v in dict(q_std=q_std, qd_std=qd_std, torque_std=torque_std).items():
        require_finite(name, jnp.asarray(v))
        if not isinstance(v, jax.core.Tracer) and np.any(np.asarray(v) < 0):
            raise ValueError(f"{name} must be non-negative, got {v}")
    if bandwidth_hz is not None and not isinstance(bandwidth_hz, jax.core.Tracer):
        if not float(bandwidth_hz) > 0:
            raise ValueError(f"bandwidth_hz must be positive, got {bandwidth_hz}")
    f = lambda v: jnp.asarray(v, dtype=jnp.result_type(float))  # noqa: E731
    return Noise(f(q_std), f(qd_std), f(torque_std), None if bandwidth_hz is None else f(bandwidth_hz))


@pytree_dataclass
class Actuator:
    """DC motors in the loop, one per joint (a :class:`robjax.actuators.DCMotor` batched over
    joints).  The law's output is the amplifier command v_c; the joint torque is
    K_r (k_t i - b w_m) with w_m = K_r qd, and K_r^2 I is added to M(q) (rigid transmission).
    In voltage mode the armature current obeys L_A i' = G_v v_c - R_A i - k_v w_m and is
    advanced exactly over each step with w_m held (the electrical pole is stiff)."""

    motors: Any
    mode: str = static_field(default="voltage")


def _actuator_torque(act: Actuator, current, command, qd):
    m = act.motors
    i_a = current if act.mode == "voltage" else m.Gi * command
    return m.Kr * (m.kt * i_a - m.b * m.Kr * qd)


def _advance_current(act: Actuator, current, command, qd, h):
    m = act.motors
    if act.mode != "voltage":
        return current
    i_ss = (m.Gv * command - m.kv * m.Kr * qd) / m.RA
    return i_ss + (current - i_ss) * jnp.exp(-h * m.RA / m.LA)


def _accel(plant, act, q, qd, tau):
    if act is None:
        return dyn.forward_dynamics(plant, q, qd, tau)
    M = dyn.mass_matrix(plant, q) + jnp.diag(act.motors.Kr**2 * act.motors.I)
    return solve_spd(M, tau - dyn.bias(plant, q, qd))


def disturbance_key(key):
    """The key :func:`simulate` derives from its ``key`` for the torque disturbance, so that
    ``band_limited_noise(disturbance_key(key), ...)`` reproduces a rollout's disturbance."""
    return jax.random.fold_in(key, 1)


def band_limited_noise(key, n: int, steps: int, dt: float, std, bandwidth_hz=None, dtype=None):
    """A ``(steps, n)`` torque-disturbance sequence sampled every ``dt`` seconds.

    ``bandwidth_hz=None``: white Gaussian noise, d_k = std xi_k.  Otherwise band-limited white
    noise: the first-order low-pass (Ornstein-Uhlenbeck) process with -3 dB cut-off
    f_c = ``bandwidth_hz`` and stationary std ``std``, discretised exactly,

        d_0 = std xi_0,   d_{k+1} = a d_k + sqrt(1 - a^2) std xi_{k+1},   a = exp(-2 pi f_c dt),

    so it is stationary from the first sample, its autocorrelation is a^|k| =
    exp(-2 pi f_c |tau|) (correlation time 1 / (2 pi f_c)) and its one-sided PSD is
    2 std^2 dt (1 - a^2) / |1 - a e^{-i w dt}|^2, down 3 dB at f_c for f_c dt << 1.  This is the
    disturbance of the RX-60 seed ("band limited white noise"; Simulink's block of that name
    holds white noise over a sample time, whose spectrum is flat up to about 1/(2 T_s)).
    ``std`` may be a scalar or per channel (n,); xi_k are i.i.d. standard normal drawn from
    ``key`` (deterministic for a given key).  Used by :func:`simulate`.
    """
    for name, v in dict(n=n, steps=steps).items():
        if not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if not isinstance(dt, (int, float)) or not dt > 0:
        raise ValueError(f"dt must be a positive number (static), got {dt!r}")
    dtype = jnp.result_type(float) if dtype is None else dtype
    if not isinstance(std, jax.core.Tracer) and np.any(np.asarray(std) < 0):
        raise ValueError(f"std must be non-negative, got {std}")
    std = jnp.asarray(std, dtype)
    xi = jax.random.normal(key, (steps, n), dtype)
    if bandwidth_hz is None:
        return std * xi
    if not isinstance(bandwidth_hz, jax.core.Tracer) and not np.all(np.asarray(bandwidth_hz) > 0):
        raise ValueError(f"bandwidth_hz must be positive, got {bandwidth_hz}")
    f_c = jnp.asarray(bandwidth_hz, dtype)
    a = jnp.exp(-2.0 * math.pi * f_c * dt)
    c = jnp.sqrt(-jnp.expm1(-4.0 * math.pi * f_c * dt)) * std  # sqrt(1 - a^2) std, accurate

    def step(d, x):
        d = a * d + c * x
        return d, d

    d0 = std * xi[0]
    _, rest = jax.lax.scan(step, d0, xi[1:])
    return jnp.concatenate([d0[None], rest], axis=0)


def check_horizon(dt, steps, duration, control_every, record_every, checkpoint_every=None) -> int:
    """Validate the static rollout sizes shared by every backend; returns ``steps``.
    Give exactly one of ``steps`` (control periods) and ``duration`` (s, rounded to
    ``round(duration / (dt * control_every))`` periods)."""
    if not isinstance(dt, (int, float)) or not dt > 0:
        raise ValueError(f"dt must be a positive number (static), got {dt!r}")
    for name, v in dict(control_every=control_every, record_every=record_every).items():
        if not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if steps is not None and duration is not None:
        raise ValueError(f"give steps (control periods) or duration (s), not both: got steps={steps!r} "
                         f"and duration={duration!r}")
    if steps is None:
        if duration is None:
            raise ValueError("give steps (control periods) or duration (s)")
        if not isinstance(duration, (int, float)) or not duration > 0:
            raise ValueError(f"duration must be a positive number (static), got {duration!r}")
        steps = int(round(duration / (dt * control_every)))
        if steps < 1:
            raise ValueError(f"duration ({duration}) is shorter than one control period "
                             f"({dt * control_every}): no steps")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    if steps % record_every:
        raise ValueError(f"steps ({steps}) must be a multiple of record_every ({record_every})")
    if checkpoint_every is not None:
        if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
            raise ValueError(f"checkpoint_every must be a positive integer or None, got {checkpoint_every!r}")
        if steps % checkpoint_every:
            raise ValueError(f"steps ({steps}) must be a multiple of checkpoint_every ({checkpoint_every})")
    return steps


_REFERENCE_OUTPUTS = ("q_d", "qd_d", "qdd_d")


def check_reference(reference, n: int, dtype) -> None:
    """``reference`` must be a callable ``t -> (q_d, qd_d, qdd_d)`` whose outputs broadcast to
    (n,) (a scalar or (1,) serves every joint; a one-joint plant takes a scalar
    :mod:`robjax.trajectory`).  Static: the call is traced once by ``jax.eval_shape``."""
    if not callable(reference):
        raise ValueError(f"reference must be a callable t -> (q_d, qd_d, qdd_d) (e.g. a "
                         f"robjax.trajectory), got {type(reference).__name__}: {reference!r}")
    out = jax.eval_shape(reference, jax.ShapeDtypeStruct((), dtype))
    if not isinstance(out, (tuple, list)) or len(out) != 3:
        raise ValueError(f"reference(t) must return (q_d, qd_d, qdd_d), got {out!r}")
    for name, o in zip(_REFERENCE_OUTPUTS, out):
        shape = tuple(getattr(o, "shape", (None,)))
        try:
            ok = np.broadcast_shapes(shape, (n,)) == (n,)
        except (ValueError, TypeError):
            ok = False
        if not ok:
            raise ValueError(f"reference output {name} must have shape () or ({n},) for a {n}-joint "
                             f"plant, got {o!r}")


def reference_at(reference, t, n: int, dtype) -> Reference:
    """``reference(t)`` with each output cast to ``dtype`` and broadcast to (n,)."""
    return Reference(*(jnp.broadcast_to(jnp.asarray(x, dtype), (n,)) for x in reference(t)))


def check_rollout(plant, law, gains, reference, x0, state_bound):
    """The entry checks shared by every rollout backend: ``x0`` a pair of (n,) vectors, the
    ``law`` and its ``gains`` (:func:`robjax.control.protocol.check_gains`), the
    ``reference`` (:func:`check_reference`) and ``state_bound``.  Returns (q0, qd0)."""
    try:
        q0, qd0 = x0
    except (TypeError, ValueError):
        raise ValueError(f"x0 must be a pair (q0, qd0), got {x0!r}") from None
    n = plant.dof
    q0 = dyn._v(plant, "x0[0] (q0)", q0)
    qd0 = dyn._v(plant, "x0[1] (qd0)", qd0)
    if not (callable(getattr(law, "init", None)) and callable(getattr(law, "step", None))):
        raise ValueError(f"law must be a control law with init and step (robjax.control), got {law!r}")
    if hasattr(law, "check_gains"):
        with jax.ensure_compile_time_eval():  # concrete leaves (Python floats) checked under jit too
            check_gains(law, gains, n)
    check_reference(reference, n, q0.dtype)
    if state_bound is not None and not isinstance(state_bound, jax.core.Tracer):
        b = np.asarray(state_bound)
        if b.shape != () or not b > 0:
            raise ValueError(f"state_bound must be a positive scalar (inf allowed), got {state_bound!r}")
        if not isinstance(q0, jax.core.Tracer) and not isinstance(qd0, jax.core.Tracer) and \
                (np.abs(np.asarray(q0)).max() > b or np.abs(np.asarray(qd0)).max() > b):
            raise ValueError(f"x0 exceeds state_bound ({state_bound}): |q0|, |qd0| must be within it")
    return q0, qd0


def within_bound(q, qd, bound):
    """True when q and qd are finite and |q|, |qd| <= bound (elementwise, all joints)."""
    ok = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qd))
    return ok & jnp.all(jnp.abs(q) <= bound) & jnp.all(jnp.abs(qd) <= bound)


def guarded_step(bad, old, new, bound):
    """Accept the step ``new`` = (q, qd, ...) unless the rollout has diverged (``bad``) or
    ``new`` leaves the bound; then hold ``old``.  Returns (state, bad).  ``old`` is always a
    bounded state, so the discarded branch is finite and its zero cotangent stays zero.
    ``bound=None`` (``state_bound=None``): no guard, ``new`` is taken as it is."""
    if bound is None:
        return new, bad
    bad = bad | ~within_bound(new[0], new[1], bound)
    masks = {}  # one broadcast flag per shape: a reverse pass stores each select's mask per step

    def hold(o, x):
        shape = jnp.shape(x)
        if shape not in masks:
            masks[shape] = jnp.broadcast_to(bad, shape)
        return jnp.where(masks[shape], o, x)
    return jax.tree.map(hold, old, new), bad


def rollout_bound(state_bound, dtype):
    """The guard's bound as an array of ``dtype``, or None for ``state_bound=None`` (no guard)."""
    return None if state_bound is None else jnp.asarray(state_bound, dtype)


def diverged_flag(bad, q, qd, bound):
    """``Trajectory.diverged``: the guard's flag; unguarded (``bound`` None) a final state
    (q, qd) that is not finite or exceeds :data:`DEFAULT_STATE_BOUND` (inf and NaN persist
    through the dynamics once they appear)."""
    return bad if bound is not None else ~within_bound(q, qd, DEFAULT_STATE_BOUND)


REMAT_LAW = True
"""Whether ``simulate`` recomputes the control law in the backward pass (``jax.checkpoint``)
instead of storing its intermediates.  On the CPU a model-based law (computed torque: M(q)
and the bias terms, unrolled) otherwise stores some 80 small arrays per period, each a kernel
in the reverse pass's forward loop (default job, computed torque on the RX-60, 2 CPU cores:
reverse launches 110k -> 92k, loss + gradient 43.8 -> 38.2 ms; PID unchanged).  On a GPU the
recomputed law is traced with its own pins (:data:`LAW_GPU_PIN_MIN_DOF`).  ``False`` stores it."""

LAW_GPU_PIN_MIN_DOF = 3
"""Off the CPU, the law recomputed in the backward pass (:data:`REMAT_LAW`) is traced pinning
its joint trig and model from this many joints on (:func:`robjax.plants._unrolled.gpu_pins_from`;
the plant keeps :data:`robjax.plants._unrolled.GPU_PIN_MIN_DOF`); ``None``: as the plant.
Unpinned, XLA:GPU fuses the recomputed law of a 3-joint chain into the backward loop's kernels
in a way that at 64 samples runs 3x slower.  Default job, computed torque on the RX-60, H100,
loss + gradient in ms at 16 / 32 / 64 samples (experiments/results/gpu_s30/README.md):
recomputed, unpinned 27.2 / 26.4 / 91.6; recomputed, law pinned 27.4 / 26.7 / 31.3 (loss
8.80 / 9.19 / 10.45 against 8.74 / 8.47 / 10.29 unpinned); stored 32.1 / 31.5 / 35.2 (another
H100, where recomputed unpinned was 25.8 / 25.6 / 88.9)."""


def apply_law(law, gains, state, meas, reference, limit, q, qd):
    """One control instant: the reference at ``meas.t`` (broadcast to (n,)), the law's command
    from the (possibly noisy) measurement, the limit.  Returns (tau applied, new law state,
    record (t, q, qd, tau, tau_command, ref, log)) with the true state (q, qd) recorded."""
    n, dtype = q.shape[0], q.dtype
    r = reference_at(reference, meas.t, n, dtype)
    tau_cmd, s_new = law.step(gains, state, meas, r)
    tau_cmd = jnp.asarray(tau_cmd, dtype) * jnp.ones(n, dtype)
    tau = tau_cmd if limit is None else jnp.clip(tau_cmd, -limit, limit)
    return tau, s_new, (meas.t, q, qd, tau, tau_cmd, r, law.log(gains, s_new, meas, r))


def scan_periods(control_period, carry, xs, steps: int, checkpoint_every: int | None, unroll: int = 1):
    """``lax.scan`` over control periods; with ``checkpoint_every`` the scan runs over
    segments whose bodies are rematerialised (``jax.checkpoint``) in the backward pass.
    ``unroll`` periods share one loop iteration (on a GPU XLA fuses their elementwise work
    into fewer kernels: fewer launches per step).  Returns (final carry, stacked records)."""
    if checkpoint_every is None:
        return jax.lax.scan(control_period, carry, xs, unroll=unroll)

    @jax.checkpoint
    def segment(c, xseg):
        return jax.lax.scan(control_period, c, xseg, unroll=unroll)

    xs = jax.tree.map(lambda x: x.reshape((-1, checkpoint_every) + x.shape[1:]), xs)
    carry, rec = jax.lax.scan(segment, carry, xs)
    return carry, jax.tree.map(lambda x: x.reshape((steps,) + x.shape[2:]), rec)


def end_state_record(record, q, qd):
    """What the loop stores of :func:`apply_law`'s record: the state-dependent part (tau,
    tau_command, log) with the period's end state (q, qd) in place of its start state.
    :func:`start_state_record` shifts the stacked states back and adds the times and the
    reference, which depend on the period index only and are computed once, outside the loop.
    A loop that stores the carry it is about to overwrite makes XLA copy that carry every
    iteration (2-link PD, batch 16, 2 CPU cores: 1.03 -> 0.97 us per step); each stored
    array is one more kernel per period (the reference's: 2-link PD, batch 64, 8 -> 7)."""
    _, _, _, tau, tau_cmd, _, log = record
    return q, qd, tau, tau_cmd, log


def start_states(x0, x_end):
    """The states at the start of each period from the initial state and the (T, ...) end
    states: [x0, x_end[0], ..., x_end[T-2]]."""
    return jnp.concatenate([x0[None], x_end[:-1]], axis=0)


def period_time(k, dt: float, control_every: int):
    """t_k = k dt control_every: the control instant of period ``k`` (an index or an array of
    them), as the loop's measurement and the record (:func:`period_times`) both compute it."""
    return k * (dt * control_every)


def period_times(steps: int, dt: float, control_every: int):
    """:func:`period_time` of k = 0 .. steps - 1."""
    return period_time(jnp.arange(steps), dt, control_every)


def start_state_record(rec, q0, qd0, t, reference):
    """Stacked :func:`end_state_record` records with the start states restored, and the
    times ``t`` (:func:`period_times`) and the reference at them (as :func:`apply_law`
    evaluates it) added: the full (t, q, qd, tau, tau_command, r, log) of every period."""
    q_end, qd_end, tau, tau_cmd, log = rec
    n, dtype = q0.shape[0], q0.dtype
    r = jax.vmap(lambda tk: reference_at(reference, tk, n, dtype))(t)
    return t, start_states(q0, q_end), start_states(qd0, qd_end), tau, tau_cmd, r, log


def to_trajectory(record, record_every: int, actuator_state=None, contact_wrench=None,
                  diverged=None) -> Trajectory:
    """Assemble a :class:`Trajectory` from the per-period records, keeping every k-th."""
    t, q, qd, tau, tau_cmd, r, log = jax.tree.map(lambda x: x[::record_every], record)
    keep = lambda x: None if x is None else x[::record_every]  # noqa: E731
    return Trajectory(t=t, q=q, qd=qd, tau=tau, tau_command=tau_cmd, q_ref=r.q, qd_ref=r.qd,
                      qdd_ref=r.qdd, log=log, actuator_state=keep(actuator_state),
                      contact_wrench=keep(contact_wrench), diverged=diverged)


def divergence_report(traj: Trajectory):
    """(count, indices) of the diverged rollouts of a (batched) trajectory: ``indices`` are
    the flat sample indices (1-D batch) or rows of ``np.argwhere`` (more batch axes).
    Eager only (returns NumPy)."""
    d = np.asarray(traj.diverged, dtype=bool)
    idx = np.flatnonzero(d) if d.ndim <= 1 else np.argwhere(d)
    return int(d.sum()), idx


def warn_if_diverged(traj: Trajectory, who: str = "simulate", stacklevel: int = 3) -> None:
    """A ``RuntimeWarning`` when a concrete (not traced) trajectory has diverged samples."""
    d = traj.diverged
    if d is None or isinstance(d, jax.core.Tracer):
        return
    count, idx = divergence_report(traj)
    if count:
        where = "" if np.ndim(d) == 0 else f" in {count} of {np.size(d)} samples (indices {idx.tolist()[:10]})"
        warnings.warn(
            f"{who}: the rollout diverged{where}: a state became non-finite or exceeded "
            "state_bound, and was held from there (Trajectory.diverged).  The step dt may be too "
            "coarse for the gains: check the sampled-data closed loop with "
            "robjax.design.sampled_closed_loop (|eig Phi| < 1), or reduce dt / the gains.",
            RuntimeWarning, stacklevel=stacklevel)


def jit_rollout(fn):
    """``jax.jit(fn, static_argnames=SIMULATE_STATIC_ARGNAMES)`` that also warns (outside a
    trace) when the returned trajectory diverged; the jitted function is ``.jitted``."""
    jitted = jax.jit(fn, static_argnames=SIMULATE_STATIC_ARGNAMES)

    @functools.wraps(fn)
    def run(*args, **kwargs):
        traj = jitted(*args, **kwargs)
        warn_if_diverged(traj, fn.__name__)
        return traj

    run.jitted = jitted
    run.lower = jitted.lower
    return run


def simulate(
    plant,
    law,
    gains,
    reference,
    x0,
    *,
    dt: float,
    steps: int | None = None,
    duration: float | None = None,
    integrator: str = "rk4",
    control_every: int = 1,
    torque_limit=None,
    noise: Noise | None = None,
    key=None,
    actuator: Actuator | None = None,
    environment=None,
    record_every: int = 1,
    checkpoint_every: int | None = None,
    law_state=None,
    state_bound=DEFAULT_STATE_BOUND,
    unroll: int = 1,
) -> Trajectory:
    """Roll out ``law`` on ``plant`` tracking ``reference`` (module docstring).

    Args:
      plant: true plant pytree (any :mod:`robjax.plants` model).
      law, gains: a control law (see :mod:`robjax.control`) and its gains (the law's gains
        type, e.g. ``PDGains``; checked by :func:`robjax.control.protocol.check_gains`).
      reference: callable ``t -> (q_d, qd_d, qdd_d)`` (e.g. a :mod:`robjax.trajectory`);
        scalar outputs are broadcast to every joint, so ``Trajectory.q_ref`` is (T, n).
      x0: initial ``(q0, qd0)``.
      dt: integration step (s); the control period is ``control_every * dt`` (zero-order hold).
      steps or duration: number of *control periods*, or the duration (s); not both.
      integrator: ``"euler"`` (semi-implicit) or ``"rk4"`` (:mod:`robjax.integrators`).
      torque_limit: symmetric actuator limit applied after the law (scalar or per joint).
      noise, key: :class:`Noise` levels and a PRNG key (deterministic for a given key).
      actuator: :class:`Actuator` (DC motors in the loop); the law then outputs commands.
      environment: a contact model of :mod:`robjax.environment` (``Wall``, ``Spring``): its
        wrench F_tip on the tool adds -J^T F_tip to the joint torque at every integrator
        stage, the law measures it (``Measurement.force``, an ideal wrist sensor) and the
        trajectory records it (``Trajectory.contact_wrench``).
      record_every: keep every k-th control sample (the first sample is t = 0).
      checkpoint_every: rematerialise segments of this many control periods under ``grad``.
      law_state: initial controller state (default ``law.init(gains, measurement at t=0)``).
      state_bound: |q| or |qd| above it (or a non-finite state) is divergence: the state is
        held from there and ``Trajectory.diverged`` set (default 1e6; ``jnp.inf`` keeps only
        the finiteness test).  ``None``: no guard (the hand-written loop's cost: on 2 CPU
        cores the 2-link PD step at batch 16 takes half the time); a diverging rollout then
        runs into inf / NaN, and ``diverged`` flags a final state that is non-finite or
        beyond the default bound.
      unroll: control periods per loop iteration of the scan (``lax.scan(unroll=...)``):
        same numbers, fewer kernel launches per step on a GPU, longer compile.

    Returns a :class:`Trajectory` of ``steps // record_every`` samples, each taken at the
    start of a control period (state, reference and the torque applied over that period).
    """
    steps = check_horizon(dt, steps, duration, control_every, record_every, checkpoint_every)
    integrators.check_integrator(integrator)
    if actuator is not None and actuator.mode not in ("voltage", "current"):
        raise ValueError(f"actuator.mode must be 'voltage' or 'current', got {actuator.mode!r}")
    if environment is not None and not callable(getattr(environment, "force", None)):
        raise ValueError(f"environment must be a contact model with force(p, pd) "
                         f"(robjax.environment.wall / spring), got {environment!r}")
    q0, qd0 = check_rollout(plant, law, gains, reference, x0, state_bound)
    n = plant.dof
    dtype = q0.dtype
    if noise is not None and key is None:
        raise ValueError("noise needs a PRNG key: pass key=jax.random.key(...)")
    if key is None:
        key = jax.random.key(0)
    limit = None if torque_limit is None else jnp.asarray(torque_limit, dtype)
    if torque_limit is not None and not isinstance(torque_limit, jax.core.Tracer) \
            and np.any(np.asarray(torque_limit) <= 0):
        raise ValueError(f"torque_limit must be positive, got {torque_limit}")
    bound = rollout_bound(state_bound, dtype)

    if environment is not None:
        from robjax.environment import contact_wrench_and_torque

    def wrench(q, qd):
        return None if environment is None else contact_wrench_and_torque(environment, plant, q, qd)[0]

    def measure(k, q, qd):
        t = period_time(k, dt, control_every)
        if noise is None:
            return Measurement(t=t, q=q, qd=qd, force=wrench(q, qd))
        kq, kd = jax.random.split(jax.random.fold_in(jax.random.fold_in(key, 0), k))
        return Measurement(
            t=t,
            q=q + noise.q_std * jax.random.normal(kq, (n,), dtype),
            qd=qd + noise.qd_std * jax.random.normal(kd, (n,), dtype),
            force=wrench(q, qd),
        )

    # torque disturbance, one value per integration step: (steps, control_every, n) or None
    if noise is None:
        dist = None
    else:
        dist = band_limited_noise(disturbance_key(key), n, steps * control_every, dt,
                                  noise.torque_std, noise.bandwidth_hz, dtype)
        dist = dist.reshape(steps, control_every, n)

    def control_period(carry, xs):
        k, d_period = xs
        q, qd, s, cur, bad = carry
        meas = measure(k, q, qd)
        def law_now(gains, s, meas, q, qd):  # the reference may be a function: closed over
            return apply_law(law, gains, s, meas, reference, limit, q, qd)

        if REMAT_LAW:
            def law_pinned(*a):
                with _unrolled.gpu_pins_from(LAW_GPU_PIN_MIN_DOF):
                    return law_now(*a)
            tau, s_new, record = jax.checkpoint(law_pinned)(gains, s, meas, q, qd)
        else:
            tau, s_new, record = law_now(gains, s, meas, q, qd)
        record = (record, cur, meas.force)

        def substep(c, d):
            q, qd, cur, bad = c
            if d is None:
                d = jnp.zeros(n, dtype)

            def accel(q, qd):
                tau_j = tau if actuator is None else _actuator_torque(actuator, cur, tau, qd)
                tau_j = tau_j + d
                if environment is not None:
                    tau_j = tau_j - contact_wrench_and_torque(environment, plant, q, qd)[1]
                return _accel(plant, actuator, q, qd, tau_j)

            new = integrators.step(accel, q, qd, dt, integrator)
            if actuator is not None:
                new = new + (_advance_current(actuator, cur, tau, qd, dt),)
            else:
                new = new + (cur,)
            (q, qd, cur), bad = guarded_step(bad, (q, qd, cur), new, bound)
            return (q, qd, cur, bad), None

        c = (q, qd, cur, bad)
        if control_every == 1:  # one integration step per period: no inner loop to launch
            c, _ = substep(c, None if d_period is None else d_period[0])
        elif d_period is None:
            c, _ = jax.lax.scan(lambda c, _: substep(c, None), c, None, length=control_every)
        else:
            c, _ = jax.lax.scan(substep, c, d_period)
        q, qd, cur, bad = c
        return (q, qd, s_new, cur, bad), (end_state_record(record[0], q, qd), cur, record[2])

    if law_state is None:
        law_state = law.init(gains, measure(0, q0, qd0))
    cur0 = jnp.zeros(n, dtype) if actuator is not None and actuator.mode == "voltage" else jnp.zeros(0, dtype)
    carry = _carry.like((q0, qd0, law_state, cur0, jnp.asarray(False)),
                        (plant, law, gains, reference, x0, noise, key, actuator, environment, limit))
    if not (isinstance(unroll, int) and unroll >= 1):
        raise ValueError(f"unroll must be a positive int, got {unroll!r}")
    final, (rec, cur, force) = scan_periods(control_period, carry, (jnp.arange(steps), dist), steps,
                                            checkpoint_every, unroll)
    rec = start_state_record(rec, carry[0], carry[1], period_times(steps, dt, control_every), reference)
    cur = start_states(carry[3], cur)
    traj = to_trajectory(rec, record_every, cur if actuator is not None else None, force,
                         diverged_flag(final[-1], final[0], final[1], bound))
    warn_if_diverged(traj, "simulate")
    return traj


simulate_jit = jit_rollout(simulate)
"""``jax.jit(simulate, static_argnames=SIMULATE_STATIC_ARGNAMES)``, warning on divergence."""
