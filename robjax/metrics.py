"""Performance metrics of a recorded rollout: tracking error, control effort, saturation,
and step-response characteristics with smooth surrogates for gradient tuning.

Conventions (all functions):

* ``t`` is the time grid, shape ``(T,)``, non-decreasing; it need not be uniform.
  Every signal has time on axis 0: ``(T,)`` for one joint or ``(T, n)`` for ``n`` joints.
* Integrals use the trapezoid rule on ``t``: int f dt = sum_k w_k f_k with
  w_k = (t_{k+1} - t_{k-1}) / 2 (halved at the ends). Time averages divide by the
  record length t[-1] - t[0], so they do not depend on how densely the record is sampled
  (a record of one sample falls back to the plain sample value).
* Times (``itae``'s weight, ``peak_time``, ``settling_time``) are measured from ``t[0]``,
  taken as the instant of the step.
* For ``(T, n)`` signals a metric is summed over joints (``ise`` = int ||e||^2 dt,
  ``iae`` = sum_i int |e_i| dt, ...) unless ``per_joint=True``, which returns shape ``(n,)``.
* One trajectory per call; a batch is ``jax.vmap`` over the leading axis, e.g.
  ``jax.vmap(ise, in_axes=(None, 0))(t, E)`` for ``E`` of shape ``(B, T, n)``.
* Everything is pure ``jax.numpy``: it works under ``jit``, ``vmap`` and ``grad`` and in
  float32 or float64 (the result takes the inputs' float dtype). Divisions that may be
  by zero are made safe *before* the guarding ``jnp.where``, so no NaN leaks into
  gradients.

Step-response characteristics (:func:`step_info`) follow python-control's
``step_info`` (same defaults: 2 % settling band, 10-90 % rise time) but are defined on the
piecewise-linear interpolant of the samples rather than on sample indices, so they do not
depend on the grid beyond interpolation error, and they never raise on odd responses
(python-control issues #337, #440, #554, #591): an undefined quantity is ``nan``, an event
that does not happen within the record is ``inf``. :func:`soft_overshoot` and
:func:`soft_settling_time` are smooth surrogates that converge to the hard values as their
temperature goes to zero.

Batch statistics and loss guards (one value per Monte Carlo sample, shape ``(B,)``):
:func:`cvar` (conditional value at risk of the worst tail), :func:`bounded` (a smooth,
finite cap on a loss), :func:`penalise_divergence` (a finite penalty with zero gradient in
place of diverged or non-finite samples) and :func:`divergence_count`.  They take plain
arrays (values, and optionally a per-sample ``diverged`` flag such as a rollout's), so they
do not depend on any trajectory type.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from robjax._checks import is_concrete
from robjax._max import max_at_argmax

__all__ = [
    "ise",
    "iae",
    "itae",
    "rms_error",
    "peak_error",
    "control_effort",
    "energy",
    "mechanical_work",
    "saturation_fraction",
    "soft_saturation_fraction",
    "step_info",
    "soft_overshoot",
    "soft_settling_time",
    "cvar",
    "bounded",
    "penalise_divergence",
    "divergence_count",
]

# Soft saturation indicator sigma((|tau|/limit - 1)/temperature + _SAT_MARGIN): equals
# sigma(4) ~ 0.982 at the limit, so torques clipped exactly to the limit count as saturated.
_SAT_MARGIN = 4.0


# --- helpers ------------------------------------------------------------------------------
def _float_dtype(*xs):
    dtype = jnp.result_type(*xs)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    return dtype


def _check_time(t):
    t = jnp.asarray(t)
    if t.ndim != 1:
        raise ValueError(f"t must be a 1-D time grid, got shape {tuple(t.shape)}")
    if t.shape[0] < 1:
        raise ValueError("t must hold at least one sample, got an empty array")
    if is_concrete(t):
        a = np.asarray(t)
        if not np.all(np.isfinite(a)):
            raise ValueError("t must be finite")
        if np.any(np.diff(a) < 0):
            raise ValueError("t must be non-decreasing")
    return t


def _check_signals(t, **signals):
    """``t`` and signals with time on axis 0, all cast to one float dtype."""
    t = _check_time(t)
    arrs = {k: jnp.asarray(v) for k, v in signals.items()}
    for name, x in arrs.items():
        if x.ndim not in (1, 2) or x.shape[0] != t.shape[0]:
            raise ValueError(
                f"{name} must have shape (T,) or (T, n) with T = len(t) = {t.shape[0]}, "
                f"got {tuple(x.shape)}"
            )
    dtype = _float_dtype(t, *arrs.values())
    return t.astype(dtype), *(x.astype(dtype) for x in arrs.values())


def _trapezoid_weights(t):
    """w with sum_k w_k f_k the trapezoid rule for int f dt (all zero for one sample)."""
    dt = jnp.diff(t)
    zero = jnp.zeros((1,), t.dtype)
    return 0.5 * (jnp.concatenate([dt, zero]) + jnp.concatenate([zero, dt]))


def _average_weights(t):
    """Trapezoid weights normalised to sum 1 (uniform if the record has zero length)."""
    w = _trapezoid_weights(t)
    total = jnp.sum(w)
    positive = total > 0
    return jnp.where(positive, w / jnp.where(positive, total, 1.0), 1.0 / t.shape[0])


def _integrate(t, f):
    return jnp.tensordot(_trapezoid_weights(t), f, axes=(0, 0))


def _time_average(t, f):
    return jnp.tensordot(_average_weights(t), f, axes=(0, 0))


def _joint_sum(x, per_joint):
    return x if (per_joint or x.ndim == 1) else jnp.sum(x, axis=1)


def _safe_sqrt(x):
    """sqrt with gradient 0 (not inf * 0 = nan) at x = 0."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


# --- tracking error -----------------------------------------------------------------------
def ise(t, e, *, per_joint=False):
    """Integral of squared error, ISE = int_{t0}^{tf} ||e(t)||^2 dt (trapezoid rule).

    ``e`` is ``(T,)`` or ``(T, n)`` (e.g. q_ref - q); summed over joints unless
    ``per_joint``. Example: e = exp(-t) on [0, inf) gives 1/2.
    """
    t, e = _check_signals(t, e=e)
    return _integrate(t, _joint_sum(e**2, per_joint))


def iae(t, e, *, per_joint=False):
    """Integral of absolute error, IAE = sum_i int |e_i(t)| dt (= int ||e||_1 dt).

    Example: e = exp(-t) on [0, inf) gives 1.
    """
    t, e = _check_signals(t, e=e)
    return _integrate(t, _joint_sum(jnp.abs(e), per_joint))


def itae(t, e, *, per_joint=False):
    """Integral of time-weighted absolute error, ITAE = sum_i int (t - t0) |e_i(t)| dt.

    Time is measured from ``t[0]`` (the step instant). Example: e = exp(-t) gives 1.
    """
    t, e = _check_signals(t, e=e)
    tau = t - t[0]
    weighted = jnp.abs(e) * (tau if e.ndim == 1 else tau[:, None])
    return _integrate(t, _joint_sum(weighted, per_joint))


def rms_error(t, e, *, per_joint=False):
    """Time-weighted RMS error, sqrt( int ||e||^2 dt / (tf - t0) ).

    Overall: RMS of the error norm ||e(t)||_2; ``per_joint``: sqrt(int e_i^2 dt / (tf - t0))
    per joint. The time average makes it independent of the sampling density (a
    non-uniform grid is weighted correctly); a one-sample record gives |e[0]|.
    Example: e = sin(t) over whole periods gives 1/sqrt(2).
    """
    t, e = _check_signals(t, e=e)
    return _safe_sqrt(_time_average(t, _joint_sum(e**2, per_joint)))


def peak_error(t, e, *, per_joint=False):
    """Peak absolute error, max_t max_i |e_i(t)| (``per_joint``: max_t |e_i(t)| per joint).

    A sample maximum (no interpolation). ``t`` is only checked against ``e``.
    """
    t, e = _check_signals(t, e=e)
    a = jnp.abs(e)
    return max_at_argmax(a, axis=0) if per_joint else max_at_argmax(a)  # robjax._max: why


# --- control effort -----------------------------------------------------------------------
def control_effort(t, tau, *, per_joint=False):
    """Control effort int ||tau(t)||^2 dt (``per_joint``: int tau_i^2 dt per joint)."""
    t, tau = _check_signals(t, tau=tau)
    return _integrate(t, _joint_sum(tau**2, per_joint))


def energy(t, tau, qd, *, per_joint=False):
    """Actuator energy without regeneration, int sum_i |tau_i(t) qd_i(t)| dt.

    Each joint's absolute mechanical power |tau_i qd_i| is integrated, so braking costs
    energy like driving does and joints cannot cancel one another's power; always
    >= |mechanical_work|. Copper losses are not included (see :func:`control_effort`,
    proportional to them for a DC motor). Use :func:`mechanical_work` for the signed,
    net energy int tau . qd dt.
    """
    t, tau, qd = _check_signals(t, tau=tau, qd=qd)
    if tau.shape != qd.shape:
        raise ValueError(f"tau and qd must have the same shape, got {tau.shape} and {qd.shape}")
    return _integrate(t, _joint_sum(jnp.abs(tau * qd), per_joint))


def mechanical_work(t, tau, qd, *, per_joint=False):
    """Net mechanical energy delivered by the actuators, W = int tau(t) . qd(t) dt.

    Signed: negative power (braking) is returned to the supply (ideal regeneration).
    For a frictionless robot it equals the change of kinetic plus potential energy.
    """
    t, tau, qd = _check_signals(t, tau=tau, qd=qd)
    if tau.shape != qd.shape:
        raise ValueError(f"tau and qd must have the same shape, got {tau.shape} and {qd.shape}")
    return _integrate(t, _joint_sum(tau * qd, per_joint))


# --- saturation ---------------------------------------------------------------------------
def _check_limit(limit, tau):
    limit = jnp.asarray(limit, tau.dtype)
    n = 1 if tau.ndim == 1 else tau.shape[1]
    if limit.ndim > 1 or (limit.ndim == 1 and limit.shape[0] != n):
        raise ValueError(f"limit must be a scalar or have shape ({n},), got {tuple(limit.shape)}")
    if is_concrete(limit) and np.any(np.asarray(limit) <= 0):
        raise ValueError(f"limit must be positive, got {np.asarray(limit)}")
    if tau.ndim == 1 and limit.ndim == 1:
        limit = limit[0]
    return limit


def saturation_fraction(t, tau, limit, *, per_joint=False):
    """Share of the record's time with |tau_i| >= limit_i.

    ``limit`` is a scalar or per joint ``(n,)``. Overall (default): the share of time during
    which *any* joint is saturated; ``per_joint``: one share per joint. Time-weighted by the
    trapezoid rule, so a non-uniform grid counts time, not samples. Piecewise constant (zero
    gradient): use :func:`soft_saturation_fraction` for tuning. Pass the commanded torque,
    or the applied one (clipped torques sit exactly at the limit and count as saturated).
    """
    t, tau = _check_signals(t, tau=tau)
    limit = _check_limit(limit, tau)
    sat = (jnp.abs(tau) >= limit).astype(tau.dtype)
    if tau.ndim == 2 and not per_joint:
        sat = jnp.max(sat, axis=1)
    return _time_average(t, sat)


def soft_saturation_fraction(t, tau, limit, temperature=0.01, *, per_joint=False):
    """Smooth :func:`saturation_fraction`: time average of a sigmoid saturation indicator.

    p_i(t) = sigmoid((|tau_i|/limit_i - 1)/temperature + 4): ~0.98 at the limit, ~0 below
    ``1 - 8 temperature`` of it, and -> the indicator of |tau_i| >= limit_i as
    temperature -> 0 (``temperature`` is relative to the limit). Overall: time average of
    1 - prod_i (1 - p_i), the smooth "any joint saturated". Gradients come from torques
    near or beyond the limit, so pass the commanded (pre-saturation) torque.
    """
    t, tau = _check_signals(t, tau=tau)
    limit = _check_limit(limit, tau)
    temperature = jnp.asarray(temperature, tau.dtype)
    safe_limit = jnp.where(limit > 0, limit, 1.0)
    p = jax.nn.sigmoid((jnp.abs(tau) / safe_limit - 1.0) / temperature + _SAT_MARGIN)
    if tau.ndim == 2 and not per_joint:
        p = 1.0 - jnp.prod(1.0 - p, axis=1)
    return _time_average(t, p)


# --- step response ------------------------------------------------------------------------
def _step_args(t, y, yfinal, y0):
    """Validated ``t``, ``y`` and the scalars ``yfinal``, ``y0`` (defaults y[-1], y[0])."""
    t = _check_time(t)
    y = jnp.asarray(y)
    if y.ndim != 1 or y.shape[0] != t.shape[0]:
        raise ValueError(
            f"y must have shape (T,) with T = len(t) = {t.shape[0]}, got {tuple(y.shape)} "
            "(vmap over joints or batches)"
        )
    dtype = _float_dtype(t, y)
    t, y = t.astype(dtype), y.astype(dtype)
    yf = y[-1] if yfinal is None else jnp.asarray(yfinal, dtype)
    yi = y[0] if y0 is None else jnp.asarray(y0, dtype)
    for name, v in (("yfinal", yf), ("y0", yi)):
        if v.ndim != 0:
            raise ValueError(f"{name} must be a scalar, got shape {tuple(v.shape)}")
    return t, y, yf, yi


def _normalise(t, y, yf, yi):
    """Relative time tau = t - t0, progress s = (y - y0)/(yfinal - y0), step amplitude, ok."""
    amp = yf - yi
    ok = (amp != 0) & jnp.isfinite(amp) & jnp.all(jnp.isfinite(y))
    s = (y - yi) / jnp.where(ok, amp, 1.0)
    return t - t[0], s, amp, ok


def _first_crossing(tau, s, level):
    """First time the linear interpolant of s reaches ``level``; (time, found)."""
    above = s >= level
    found = jnp.any(above)
    k = jnp.argmax(above)
    km = jnp.maximum(k - 1, 0)
    s0, s1 = s[km], s[k]
    ds = s1 - s0
    interior = (k > 0) & (ds > 0)
    frac = jnp.where(interior, (level - s0) / jnp.where(interior, ds, 1.0), 0.0)
    frac = jnp.clip(frac, 0.0, 1.0)
    return tau[km] + frac * (tau[k] - tau[km]), found


def _settling(tau, s, threshold):
    """Time the interpolant last enters |s - 1| <= threshold for good; (time, settled)."""
    n = tau.shape[0]
    err = s - 1.0
    outside = jnp.abs(err) > threshold
    any_out = jnp.any(outside)
    last = n - 1 - jnp.argmax(outside[::-1])
    nxt = jnp.minimum(last + 1, n - 1)
    e0, e1 = err[last], err[nxt]
    level = jnp.where(e0 > 0, threshold, -threshold)
    de = e0 - e1
    interior = (last < n - 1) & (de != 0)
    frac = jnp.where(interior, (e0 - level) / jnp.where(interior, de, 1.0), 0.0)
    frac = jnp.clip(frac, 0.0, 1.0)
    ts = jnp.where(any_out, tau[last] + frac * (tau[nxt] - tau[last]), 0.0)
    settled = ~(any_out & (last == n - 1))
    return ts, settled


def _peak(tau, s):
    """First maximum of s, refined by the parabola through the samples around it."""
    n = tau.shape[0]
    k = jnp.argmax(s)
    s_k, t_k = s[k], tau[k]
    if n < 3:
        return s_k, t_k
    km, kp = jnp.maximum(k - 1, 0), jnp.minimum(k + 1, n - 1)
    h1, h2 = tau[k] - tau[km], tau[kp] - tau[k]
    interior = (k >= 1) & (k <= n - 2) & (h1 > 0) & (h2 > 0) & (s[kp] < s_k)
    h1 = jnp.where(interior, h1, 1.0)
    h2 = jnp.where(interior, h2, 1.0)
    d1 = (s_k - s[km]) / h1
    d2 = (s[kp] - s_k) / h2
    c = (d2 - d1) / (h1 + h2)  # second divided difference: p(u) = s_k + b u + c u^2
    use = interior & (c < 0)
    c = jnp.where(use, c, -1.0)
    b = d1 + c * h1
    u = jnp.clip(-b / (2.0 * c), -h1, h2)
    return jnp.where(use, s_k + b * u + c * u * u, s_k), jnp.where(use, t_k + u, t_k)


def step_info(t, y, *, yfinal=None, y0=None, settling_threshold=0.02, rise_limits=(0.1, 0.9)):
    """Step-response characteristics of a sampled response ``y(t)`` (shape ``(T,)``).

    The step goes from ``y0`` (default ``y[0]``; python-control assumes 0) to ``yfinal``
    (default ``y[-1]``, like python-control for data; pass it, e.g. the reference or the DC
    gain, when the record may not have settled). All quantities are defined on the
    normalised progress s(t) = (y(t) - y0)/(yfinal - y0), which goes from 0 to 1 whatever the
    step's sign, on the piecewise-linear interpolant of the samples, with time measured from
    ``t[0]``:

    * ``rise_time``: t(s first reaches hi) - t(s first reaches lo), (lo, hi) = ``rise_limits``,
      crossings linearly interpolated.
    * ``settling_time``: the last time |y - yfinal| crosses into the band
      ``settling_threshold * |yfinal - y0|`` and stays inside it to the end of the record
      (linearly interpolated); 0 if always inside. With the default ``yfinal = y[-1]`` the
      last sample is always inside, so an unsettled record (e.g. undamped) reports its last
      band entry: pass ``yfinal`` to detect it.
    * ``peak``, ``peak_time``: the signed value of y where s is largest and when it first
      occurs, refined by the parabola through the three samples around a strict sample
      maximum (python-control reports max |y| at a sample). For a monotone response this is
      the end of the record (up to rounding).
    * ``overshoot`` = 100 max(0, s_peak - 1) [%]; ``undershoot`` = 100 max(0, -s_min) [%]
      (motion opposite to the step, as of a non-minimum-phase plant), with s_min refined
      like the peak.
    * ``steady_state_value`` = ``yfinal``.

    Undefined and missing values: ``inf`` means "does not happen within the record"
    (``rise_time`` if s never reaches hi, ``settling_time`` if the last sample is outside the
    band). ``nan`` means undefined: every key but ``steady_state_value`` is ``nan`` when
    there is no step (yfinal == y0, e.g. a constant or one-sample record with default
    ``yfinal``) or y is not finite. It never raises on a response's values; it raises
    ``ValueError`` only for bad shapes, a decreasing or empty ``t`` or bad parameters.

    Pure ``jnp``: jit-able, returns a dict of scalar arrays, and is differentiable where the
    quantities are (rise, settling and peak times move continuously with y between grid
    events); an ``inf``/``nan`` entry has zero gradient. For several joints or a batch, vmap:
    ``jax.vmap(step_info, in_axes=(None, 1))(t, Y)``. For tuning prefer the smooth
    :func:`soft_overshoot` and :func:`soft_settling_time`.
    """
    t, y, yf, yi = _step_args(t, y, yfinal, y0)
    lo, hi = (jnp.asarray(r, t.dtype) for r in rise_limits)
    threshold = jnp.asarray(settling_threshold, t.dtype)
    if is_concrete(threshold) and not float(threshold) > 0:
        raise ValueError(f"settling_threshold must be positive, got {settling_threshold}")
    if is_concrete(lo) and is_concrete(hi) and not float(lo) < float(hi):
        raise ValueError(
            f"rise_limits must be (lower, upper) with lower < upper, got {rise_limits}"
        )
    return _step_info(t, y, yf, yi, threshold, lo, hi)


@jax.jit
def _step_info(t, y, yf, yi, threshold, lo, hi):
    tau, s, amp, ok = _normalise(t, y, yf, yi)
    t_lo, _ = _first_crossing(tau, s, lo)
    t_hi, rose = _first_crossing(tau, s, hi)
    rise_time = jnp.where(rose, t_hi - t_lo, jnp.inf)
    ts, settled = _settling(tau, s, threshold)
    settling_time = jnp.where(settled, ts, jnp.inf)
    s_peak, t_peak = _peak(tau, s)
    s_dip, _ = _peak(tau, -s)

    out = {
        "overshoot": 100.0 * jnp.maximum(s_peak - 1.0, 0.0),
        "undershoot": 100.0 * jnp.maximum(s_dip, 0.0),
        "rise_time": rise_time,
        "settling_time": settling_time,
        "peak": yi + amp * s_peak,
        "peak_time": t_peak,
    }
    out = {k: jnp.where(ok, v, jnp.nan) for k, v in out.items()}
    out["steady_state_value"] = yf
    return out


def soft_overshoot(t, y, yfinal=None, temperature=0.01, *, y0=None):
    """Smooth overshoot [%], -> ``step_info(...)["overshoot"]`` as temperature -> 0.

    The peak of s(t) = (y - y0)/(yfinal - y0) becomes a time-weighted log-mean-exp,
    s_max ~ T log( int exp(s/T) dt / (tf - t0) ) (<= max s, independent of the sampling
    density), and max(0, .) a softplus: overshoot ~ 100 T softplus((s_max - 1)/T), with
    ``temperature`` T in units of the step (fraction of |yfinal - y0|). The error decays
    like 100 T log((tf - t0)/width of the peak), then 100 T log((tf - t0)/dt) once the peak
    is resolved by a single sample; the limit is the sample maximum, within O(dt^2) of
    step_info's refined peak. A monotone response gets a small positive value with a
    gradient (push it further from overshoot). ``nan`` if there is no step (yfinal == y0).
    """
    t, y, yf, yi = _step_args(t, y, yfinal, y0)
    return _soft_overshoot(t, y, yf, yi, jnp.asarray(temperature, t.dtype))


@jax.jit
def _soft_overshoot(t, y, yf, yi, temperature):
    tau, s, _, ok = _normalise(t, y, yf, yi)
    w = _average_weights(tau)
    positive = w > 0
    log_w = jnp.where(positive, jnp.log(jnp.where(positive, w, 1.0)), -jnp.inf)
    s_max = temperature * jax.nn.logsumexp(s / temperature + log_w)
    os = 100.0 * temperature * jax.nn.softplus((s_max - 1.0) / temperature)
    return jnp.where(ok, os, jnp.nan)


def soft_settling_time(t, y, yfinal=None, threshold=0.02, temperature=0.002, *, y0=None):
    """Smooth settling time, -> ``step_info(...)["settling_time"]`` as temperature -> 0.

    The hard settling time is int 1[ max_{t' >= t} |s(t') - 1| > threshold ] dt: the
    indicator is 1 until the response enters the band for good. Here the future maximum
    becomes a time-weighted log-mean-exp over the rest of the record,
    m(t) = T log( int_t^tf exp(|s - 1|/T) dt' / (tf - t) ), and the indicator a sigmoid
    sigma((m - threshold)/T); the result is its trapezoid integral from t[0]. ``threshold``
    and ``temperature`` T are fractions of the step |yfinal - y0|. The limit T -> 0 is the
    hard value to within half a sample interval. A never-settling response gives about
    the record length (a finite penalty) instead of ``inf``; ``nan`` if there is no step.
    """
    t, y, yf, yi = _step_args(t, y, yfinal, y0)
    dtype = t.dtype
    return _soft_settling_time(
        t, y, yf, yi, jnp.asarray(threshold, dtype), jnp.asarray(temperature, dtype)
    )


def _reverse_logcumsumexp(x):
    """r_k = log sum_{j >= k} exp(x_j), by a sequential scan: jax.lax.cumlogsumexp (an
    associative scan) is as accurate but its gradient takes seconds to compile."""

    def step(carry, xk):
        carry = jnp.logaddexp(carry, xk)
        return carry, carry

    _, r = jax.lax.scan(step, jnp.asarray(-jnp.inf, x.dtype), x, reverse=True)
    return r


@jax.jit
def _soft_settling_time(t, y, yf, yi, threshold, temperature):
    tau, s, _, ok = _normalise(t, y, yf, yi)
    w = _trapezoid_weights(tau)
    # Weight every sample (even a zero-width end one) so each tail has positive weight.
    w = jnp.maximum(w, jnp.finfo(w.dtype).tiny)
    a = jnp.abs(s - 1.0)
    log_tail = _reverse_logcumsumexp(a / temperature + jnp.log(w))
    log_len = jnp.log(jnp.cumsum(w[::-1])[::-1])
    m = temperature * (log_tail - log_len)
    outside = jax.nn.sigmoid((m - threshold) / temperature)
    ts = _integrate(tau, outside)
    return jnp.where(ok, ts, jnp.nan)


# --- batch statistics and loss guards ---------------------------------------------------
def cvar(x, alpha=0.9):
    """Conditional value at risk CVaR_alpha: the mean of the worst (largest) ``1 - alpha``
    fraction of the samples of ``x`` (any shape, flattened; larger is worse, as for a loss).

    Convention (Rockafellar & Uryasev; as ``tuning.risk.cvar``): ``alpha`` is the confidence
    level, 0 <= alpha < 1, so ``alpha = 0.9`` averages the worst 10 %; ``alpha = 0`` is the
    mean.  Tail count: with the n samples sorted in decreasing order x_(1) >= x_(2) >= ...,

        CVaR_alpha = (1/k) sum_{i <= k} x_(i),   k = max(1, ceil((1 - alpha) n)),

    with (1 - alpha) n rounded to 9 decimals first, so that e.g. alpha = 0.9, n = 30 gives
    k = 3 (not 4 from the float 3.0000000000000004).  No interpolation between samples:
    n = 10, alpha = 0.9 gives the maximum; n = 64, alpha = 0.9 the mean of the worst 7.

    Differentiable almost everywhere (the gradient is 1/k on each tail sample, 0 elsewhere)
    and jit-able; ``alpha`` may be traced.  A NaN sample makes the result NaN (NaN sorts into
    the tail); guard losses with :func:`penalise_divergence` first.
    """
    x = jnp.ravel(jnp.asarray(x))
    if x.shape[0] == 0:
        raise ValueError("cvar: x must hold at least one sample, got an empty array")
    x = x.astype(_float_dtype(x))
    if is_concrete(alpha):
        a = float(np.asarray(alpha))
        if not 0.0 <= a < 1.0:
            raise ValueError(f"cvar: alpha must be in [0, 1) (0.9 = worst 10 %), got {alpha}")
    n = x.shape[0]
    k = jnp.maximum(1.0, jnp.ceil(jnp.round((1.0 - jnp.asarray(alpha, x.dtype)) * n, 9)))
    xs = jnp.sort(x)[::-1]
    tail = jnp.arange(n) < k
    return jnp.sum(jnp.where(tail, xs, 0.0)) / k


def bounded(x, cap):
    """Smooth saturation of a loss, cap * tanh(x / cap): finite for finite or infinite x.

    For 0 <= x << cap it is x (slope 1 at 0, relative error ~ (x/cap)^2 / 3), it is monotone
    increasing and tends to ``cap`` as x -> +inf (``inf`` maps to ``cap`` with zero gradient),
    so one blown-up sample cannot dominate a batch mean or its gradient.  Odd in x (a
    negative input is bounded by -cap).  NaN stays NaN: replace it with
    :func:`penalise_divergence`.  ``cap`` > 0 (checked when concrete).
    """
    x = jnp.asarray(x)
    x = x.astype(_float_dtype(x))
    cap = jnp.asarray(cap, x.dtype)
    if is_concrete(cap) and not bool(np.all(np.asarray(cap) > 0)):
        raise ValueError(f"bounded: cap must be positive, got {np.asarray(cap)}")
    return cap * jnp.tanh(x / cap)


def _bad_samples(name, values, diverged):
    """(values, bad): bad[i] = diverged[i] or any value of sample i not finite."""
    values = jnp.asarray(values)
    if values.ndim < 1:
        raise ValueError(f"{name}: values must have a leading sample axis, got a scalar")
    values = values.astype(_float_dtype(values))
    finite = jnp.isfinite(values)
    bad = ~jnp.all(finite.reshape(values.shape[0], -1), axis=1) if values.ndim > 1 else ~finite
    if diverged is not None:
        diverged = jnp.asarray(diverged)
        if diverged.shape != (values.shape[0],):
            raise ValueError(f"{name}: diverged must have shape ({values.shape[0]},) (one flag "
                             f"per sample), got {tuple(diverged.shape)}")
        bad = bad | diverged.astype(bool)
    return values, bad


def penalise_divergence(values, diverged=None, penalty=1e3):
    """``values`` with every diverged or non-finite sample replaced by ``penalty``.

    ``values`` has the sample axis first, ``(B,)`` or ``(B, ...)``; sample i is *bad* if
    ``diverged[i]`` (optional bool ``(B,)``, e.g. a rollout's divergence flag) or any of its
    values is NaN or +-inf, and then all of its values become ``penalty`` (finite, checked when
    concrete).  The result is finite wherever the good samples are, and its gradient with
    respect to ``values`` is exactly zero on bad samples (the unsafe branch is replaced
    before differentiation, so NaN does not leak through this function).  Note that NaN
    produced *inside* a computation upstream of ``values`` can still reach parameter
    gradients there (0 x inf); stop such samples early (or ``stop_gradient`` them) too.

    Typical loss: ``jnp.mean(bounded(penalise_divergence(ise_b, tr.diverged, 10.0), 10.0))``.
    """
    values, bad = _bad_samples("penalise_divergence", values, diverged)
    penalty = jnp.asarray(penalty, values.dtype)
    if penalty.ndim != 0:
        raise ValueError(f"penalise_divergence: penalty must be a scalar, got shape "
                         f"{tuple(penalty.shape)}")
    if is_concrete(penalty) and not bool(np.isfinite(np.asarray(penalty))):
        raise ValueError(f"penalise_divergence: penalty must be finite, got {np.asarray(penalty)}")
    mask = bad.reshape(bad.shape + (1,) * (values.ndim - 1))
    safe = jnp.where(mask, jnp.zeros((), values.dtype), values)
    return jnp.where(mask, penalty, safe)


def divergence_count(values, diverged=None):
    """Number of bad samples (as :func:`penalise_divergence` defines them): diverged or with a
    non-finite value. An int32 array (jit-able); ``int(...)`` it for reports."""
    _, bad = _bad_samples("divergence_count", values, diverged)
    return jnp.sum(bad.astype(jnp.int32))
