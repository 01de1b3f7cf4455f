"""robjax.metrics: integral error metrics, effort, saturation, step_info and its surrogates.

References: python-control's ``step_info`` on second-order systems (fine grid), the analytic
second-order step response (overshoot 100 exp(-zeta pi / sqrt(1 - zeta^2)), peak time
pi / (wn sqrt(1 - zeta^2)), times scaling as 1/wn), and closed-form integrals.
"""
import functools

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import metrics

WN = 2.0
ZETAS = [0.1, 0.3, 0.5, 0.7, 1.0, 1.5]
KEYS = ["overshoot", "undershoot", "rise_time", "settling_time", "peak", "peak_time"]


def second_order(t, zeta, wn=WN):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), underdamped (zeta < 1)."""
    wd = wn * jnp.sqrt(1.0 - zeta**2)
    return 1.0 - jnp.exp(-zeta * wn * t) * (
        jnp.cos(wd * t) + zeta / jnp.sqrt(1.0 - zeta**2) * jnp.sin(wd * t)
    )


def analytic_overshoot(zeta):
    return 100.0 * np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2))


def analytic_peak_time(zeta, wn=WN):
    return np.pi / (wn * np.sqrt(1.0 - zeta**2))


def as_floats(info):
    return {k: float(v) for k, v in info.items()}


# --- step_info against python-control ------------------------------------------------------
@pytest.fixture(scope="module")
def fine_grid():
    return np.linspace(0.0, 30.0, 30001)  # dt = 1 ms, long enough for zeta = 0.1 to settle


@pytest.mark.parametrize("zeta", ZETAS)
def test_step_info_matches_python_control(zeta, fine_grid):
    t = fine_grid
    dt = t[1] - t[0]
    sys = control.tf([WN**2], [1.0, 2 * zeta * WN, WN**2])
    _, y = control.step_response(sys, T=t)
    ref = control.step_info(sys, T=t)
    ours = as_floats(metrics.step_info(t, y, yfinal=1.0))
    # python-control takes sample indices; ours interpolates: they differ by < one step.
    assert ours["rise_time"] == pytest.approx(ref["RiseTime"], abs=dt)
    assert ours["settling_time"] == pytest.approx(ref["SettlingTime"], abs=dt)
    assert ours["overshoot"] == pytest.approx(ref["Overshoot"], abs=1e-4)
    assert ours["undershoot"] == pytest.approx(ref["Undershoot"], abs=1e-9)
    assert ours["peak"] == pytest.approx(ref["Peak"], abs=1e-6)
    assert ours["steady_state_value"] == ref["SteadyStateValue"]
    if zeta < 1:  # monotone responses peak at the end of the record up to rounding
        assert ours["peak_time"] == pytest.approx(ref["PeakTime"], abs=dt)
    else:
        assert ours["overshoot"] < 1e-9


def test_step_info_default_yfinal_is_last_sample(fine_grid):
    t = fine_grid
    sys = control.tf([WN**2], [1.0, 2 * 0.5 * WN, WN**2])
    _, y = control.step_response(sys, T=t)
    ref = control.step_info(y, T=t)  # time-series data: python-control uses y[-1] too
    ours = as_floats(metrics.step_info(t, y))
    assert ours["steady_state_value"] == pytest.approx(y[-1])
    assert ours["rise_time"] == pytest.approx(ref["RiseTime"], abs=1e-3)
    assert ours["settling_time"] == pytest.approx(ref["SettlingTime"], abs=1e-3)
    assert ours["overshoot"] == pytest.approx(ref["Overshoot"], abs=1e-4)


def test_step_info_inverse_response_matches_python_control():
    # python-control's docstring example: a non-minimum-phase zero, the response starts
    # the wrong way (undershoot) before rising.
    t = np.linspace(0.0, 40.0, 40001)
    sys = control.tf([-1.0, 1.0], [1.0, 1.0, 1.0])
    _, y = control.step_response(sys, T=t)
    ref = control.step_info(sys, T=t)
    ours = as_floats(metrics.step_info(t, y, yfinal=1.0))
    assert ours["undershoot"] == pytest.approx(ref["Undershoot"], abs=1e-4)
    # python-control's docstring prints 27.88 from its default, coarser grid. On a 0.1 s
    # grid, interpolated crossings and refined extrema stay close to the fine-grid values,
    # sample indices do not.
    coarse = as_floats(metrics.step_info(t[::100], y[::100], yfinal=1.0))
    ref_coarse = control.step_info(y[::100], T=t[::100], yfinal=1.0)
    for key in ["undershoot", "overshoot", "rise_time", "settling_time", "peak_time"]:
        assert coarse[key] == pytest.approx(ours[key], abs=2e-3), key
    assert abs(ref_coarse["RiseTime"] - ours["rise_time"]) > 0.02
    assert ours["overshoot"] == pytest.approx(ref["Overshoot"], abs=1e-4)
    assert ours["peak"] == pytest.approx(ref["Peak"], abs=1e-6)
    for key, rkey in [("rise_time", "RiseTime"), ("settling_time", "SettlingTime"),
                      ("peak_time", "PeakTime")]:
        assert ours[key] == pytest.approx(ref[rkey], abs=1e-3)


def test_step_info_negative_step_matches_python_control(fine_grid):
    t = fine_grid
    zeta = 0.3
    sys = control.tf([-(WN**2)], [1.0, 2 * zeta * WN, WN**2])  # a step to -1
    _, y = control.step_response(sys, T=t)
    ref = control.step_info(sys, T=t)
    ours = as_floats(metrics.step_info(t, y, yfinal=-1.0))
    assert ours["overshoot"] == pytest.approx(ref["Overshoot"], abs=1e-4)
    assert ours["rise_time"] == pytest.approx(ref["RiseTime"], abs=1e-3)
    assert ours["settling_time"] == pytest.approx(ref["SettlingTime"], abs=1e-3)
    assert ours["peak_time"] == pytest.approx(ref["PeakTime"], abs=1e-3)
    assert ours["peak"] == pytest.approx(-ref["Peak"], abs=1e-6)  # signed, python-control |y|
    assert ours["steady_state_value"] == -1.0


# --- analytic values and grid independence -----------------------------------------------
@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.7])
def test_step_info_analytic_second_order_on_coarse_grid(zeta):
    t = np.linspace(0.0, 30.0, 601)  # dt = 50 ms, ~ 1/30 of the oscillation period
    info = as_floats(metrics.step_info(t, second_order(t, zeta), yfinal=1.0))
    assert info["overshoot"] == pytest.approx(analytic_overshoot(zeta), abs=2e-3)
    assert info["peak_time"] == pytest.approx(analytic_peak_time(zeta), abs=2e-3)
    assert info["peak"] == pytest.approx(1.0 + analytic_overshoot(zeta) / 100, abs=2e-5)


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.7])
def test_step_info_grid_independent(zeta):
    fine = np.linspace(0.0, 30.0, 60001)
    coarse = np.linspace(0.0, 30.0, 601)
    rng = np.random.default_rng(0)
    jittered = np.sort(np.concatenate([[0.0, 30.0], rng.uniform(0.0, 30.0, 599)]))
    ref = as_floats(metrics.step_info(fine, second_order(fine, zeta), yfinal=1.0))
    for t, tol in [(coarse, 3e-3), (jittered, 0.25 * np.diff(jittered).max())]:
        info = as_floats(metrics.step_info(t, second_order(t, zeta), yfinal=1.0))
        # Sample-index definitions are off by up to a whole step (here 50 ms or more).
        for key in ["rise_time", "settling_time", "peak_time"]:
            assert info[key] == pytest.approx(ref[key], abs=tol), key
        assert info["overshoot"] == pytest.approx(ref["overshoot"], abs=0.1)


def test_step_info_affine_invariance():
    """A step from y0 = 2 to 2 + b: same times and overshoot, peak mapped, any sign of b."""
    t = np.linspace(0.0, 30.0, 3001)
    y = second_order(t, 0.4)
    base = as_floats(metrics.step_info(t, y, yfinal=1.0))
    for b in [3.0, -0.5]:
        info = as_floats(metrics.step_info(t, 2.0 + b * y, yfinal=2.0 + b))
        for key in ["overshoot", "undershoot", "rise_time", "settling_time", "peak_time"]:
            assert info[key] == pytest.approx(base[key], rel=1e-9, abs=1e-9), key
        assert info["peak"] == pytest.approx(2.0 + b * base["peak"], rel=1e-12)
    # Explicit y0 (python-control's convention is y0 = 0).
    info = as_floats(metrics.step_info(t, 2.0 + y, yfinal=3.0, y0=2.0))
    assert info["rise_time"] == pytest.approx(base["rise_time"], rel=1e-9)


# --- edge cases --------------------------------------------------------------------------
def test_step_info_piecewise_linear_non_monotone_exact():
    # Rises to 50 %, falls back to 5 %, rises again: interpolation is exact here.
    t = np.arange(6.0)
    y = np.array([0.0, 0.5, 0.05, 0.95, 1.0, 1.0])
    info = as_floats(metrics.step_info(t, y, yfinal=1.0))
    assert info["rise_time"] == pytest.approx((2.0 + 0.85 / 0.9) - 0.2)  # first crossings
    assert info["settling_time"] == pytest.approx(3.6)  # -5 % -> 0 crosses -2 % at 0.6
    assert info["overshoot"] == 0.0
    assert info["peak"] == 1.0 and info["peak_time"] == 4.0  # a flat top is not refined


def test_step_info_never_settling_undamped():
    wn = 2.0
    t = np.linspace(0.0, 20.0, 2001)
    y = 1.0 - np.cos(wn * t)  # zeta = 0; the record ends outside the band
    assert abs(y[-1] - 1.0) > 0.02
    info = as_floats(metrics.step_info(t, y, yfinal=1.0))
    assert info["settling_time"] == np.inf
    assert info["overshoot"] == pytest.approx(100.0, abs=1e-6)
    assert info["peak"] == pytest.approx(2.0, abs=1e-8)
    assert info["peak_time"] == pytest.approx(np.pi / wn, abs=1e-5)
    rise = (np.arccos(0.1) - np.arccos(0.9)) / wn
    assert info["rise_time"] == pytest.approx(rise, abs=1e-4)
    # Default yfinal = y[-1]: the last sample is inside the band by construction, so the
    # settling time is the last band entry (documented); nothing is nan and nothing raises.
    info = as_floats(metrics.step_info(t, y))
    assert all(np.isfinite(v) for v in info.values())
    assert info["settling_time"] > t[-1] - np.pi / wn


def test_step_info_record_too_short():
    t = np.linspace(0.0, 0.3, 31)  # stops before reaching 90 %
    info = as_floats(metrics.step_info(t, second_order(t, 0.5), yfinal=1.0))
    assert info["rise_time"] == np.inf
    assert info["settling_time"] == np.inf
    assert info["overshoot"] == 0.0
    assert info["peak_time"] == pytest.approx(0.3)


def test_step_info_constant_response():
    t = np.linspace(0.0, 1.0, 11)
    y = np.full(11, 0.7)
    info = as_floats(metrics.step_info(t, y))  # no step: undefined
    assert info["steady_state_value"] == 0.7
    assert all(np.isnan(info[k]) for k in KEYS)
    info = as_floats(metrics.step_info(t, y, yfinal=1.7))  # a step that never starts
    assert info["rise_time"] == np.inf and info["settling_time"] == np.inf
    assert info["overshoot"] == 0.0 and info["undershoot"] == 0.0
    assert info["peak"] == 0.7 and info["peak_time"] == 0.0
    info = as_floats(metrics.step_info(t, y, yfinal=0.7, y0=0.0))  # already there
    assert info["settling_time"] == 0.0 and info["rise_time"] == 0.0


def test_step_info_short_records():
    one = as_floats(metrics.step_info([0.0], [1.0]))
    assert all(np.isnan(one[k]) for k in KEYS) and one["steady_state_value"] == 1.0
    one = as_floats(metrics.step_info([0.0], [0.0], yfinal=1.0))
    assert one["rise_time"] == np.inf and one["settling_time"] == np.inf
    assert one["peak"] == 0.0 and one["overshoot"] == 0.0
    ramp = as_floats(metrics.step_info([1.0, 3.0], [0.0, 1.0]))
    assert ramp["rise_time"] == pytest.approx(0.8 * 2.0)
    assert ramp["settling_time"] == pytest.approx(0.98 * 2.0)  # from t[0] = 1
    assert ramp["peak_time"] == pytest.approx(2.0) and ramp["overshoot"] == 0.0
    three = as_floats(metrics.step_info([0.0, 1.0, 2.0], [0.0, 1.2, 1.0]))
    assert all(np.isfinite(v) for v in three.values())
    with pytest.raises(ValueError, match="t must hold at least one sample"):
        metrics.step_info([], [])
    with pytest.raises(ValueError, match="y must have shape"):
        metrics.step_info([0.0, 1.0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="non-decreasing"):
        metrics.step_info([1.0, 0.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="rise_limits"):
        metrics.step_info([0.0, 1.0], [0.0, 1.0], rise_limits=(0.9, 0.1))
    with pytest.raises(ValueError, match="settling_threshold"):
        metrics.step_info([0.0, 1.0], [0.0, 1.0], settling_threshold=0.0)


def test_step_info_non_finite_response_gives_nan_not_error():
    t = np.linspace(0.0, 1.0, 5)
    for bad in [np.nan, np.inf]:
        y = np.array([0.0, 0.5, bad, 1.0, 1.0])
        info = as_floats(metrics.step_info(t, y))
        assert all(np.isnan(info[k]) for k in KEYS)
    info = as_floats(metrics.step_info(t, np.linspace(0, 1, 5), yfinal=np.nan))
    assert np.isnan(info["rise_time"])


@pytest.mark.parametrize("zeta", ZETAS)
def test_step_info_nan_free_on_ordinary_responses(zeta, fine_grid):
    t = fine_grid[::10]
    _, y = control.step_response(control.tf([WN**2], [1.0, 2 * zeta * WN, WN**2]), T=t)
    for kwargs in [{}, {"yfinal": 1.0}, {"settling_threshold": 0.05, "rise_limits": (0.0, 1.0)}]:
        info = as_floats(metrics.step_info(t, y, **kwargs))
        assert not any(np.isnan(v) for v in info.values()), kwargs


# --- jit / vmap / grad / dtype -----------------------------------------------------------
def test_step_info_jit_and_vmap():
    t = jnp.linspace(0.0, 30.0, 1501)
    zetas = jnp.array([0.2, 0.5, 0.8])
    Y = jax.vmap(lambda z: second_order(t, z))(zetas)  # (B, T)
    eager = [as_floats(metrics.step_info(t, y, yfinal=1.0)) for y in Y]
    batched = jax.jit(jax.vmap(lambda y: metrics.step_info(t, y, yfinal=1.0)))(Y)
    info_1 = functools.partial(metrics.step_info, yfinal=1.0)
    per_joint = jax.vmap(info_1, in_axes=(None, 1))(t, Y.T)  # Y.T: (T, n)
    for b, ref in enumerate(eager):
        for k in ref:
            assert float(batched[k][b]) == pytest.approx(ref[k], rel=1e-12)
            assert float(per_joint[k][b]) == pytest.approx(ref[k], rel=1e-12)
    # Traced thresholds work too.
    f = jax.jit(lambda thr: metrics.step_info(t, Y[0], yfinal=1.0, settling_threshold=thr))
    assert float(f(0.05)["settling_time"]) < float(f(0.02)["settling_time"])


def test_step_info_gradients_match_analytic():
    t = jnp.linspace(0.0, 30.0, 3001)
    zeta = 0.5

    def info_of(wn, z=zeta):
        return metrics.step_info(t, second_order(t, z, wn), yfinal=1.0)

    base = as_floats(info_of(WN))
    # Times scale as 1/wn at fixed zeta, so d(time)/d(wn) = -time/wn.
    grads = jax.jacfwd(info_of)(WN)
    for key in ["rise_time", "peak_time", "settling_time"]:
        assert float(grads[key]) == pytest.approx(-base[key] / WN, rel=2e-2), key
    assert float(grads["steady_state_value"]) == 0.0
    g = float(jax.grad(lambda z: info_of(WN, z)["overshoot"])(zeta))
    dos = -analytic_overshoot(zeta) * np.pi / (1 - zeta**2) ** 1.5
    assert g == pytest.approx(dos, rel=1e-3)


def test_step_info_gradients_finite_on_edge_cases():
    t = jnp.linspace(0.0, 2.0, 21)

    @jax.jit
    @jax.grad
    def grad_total(y, yfinal, y0):
        info = metrics.step_info(t, y, yfinal=yfinal, y0=y0)
        return sum(jnp.where(jnp.isfinite(v), v, 0.0) for v in info.values())

    cases = {
        "constant (nan entries)": (jnp.full_like(t, 0.7), 0.7, 0.7),
        "never settles (inf)": (jnp.sin(3 * t), 0.0, 1.0),
        "undamped": (1.0 - jnp.cos(3 * t), 1.0, 0.0),
        "ramp and hold (flat top)": (jnp.minimum(t, 1.0), 1.0, 0.0),
        "never starts": (jnp.zeros_like(t), 1.0, 0.0),
        "inverted": (-jnp.sin(2 * t) + t / 2, 1.0, 0.0),
    }
    for name, (y, yfinal, y0) in cases.items():
        g = grad_total(y, yfinal, y0)
        assert np.all(np.isfinite(np.asarray(g))), name
    g = jax.grad(lambda y: metrics.step_info(t, y)["rise_time"])(jnp.minimum(t, 1.0))
    assert np.all(np.isfinite(np.asarray(g)))


def test_step_info_float32():
    t = np.linspace(0.0, 30.0, 1501)
    y64 = second_order(t, 0.3)
    ref = as_floats(metrics.step_info(t, y64, yfinal=1.0))
    info = metrics.step_info(t.astype(np.float32), np.asarray(y64, np.float32), yfinal=1.0)
    for k, v in info.items():
        assert v.dtype == jnp.float32, k
        assert float(v) == pytest.approx(ref[k], rel=1e-4, abs=2e-4), k
    so = metrics.soft_overshoot(t.astype(np.float32), np.asarray(y64, np.float32), 1.0, 1e-2)
    st = metrics.soft_settling_time(t.astype(np.float32), np.asarray(y64, np.float32), 1.0)
    assert so.dtype == st.dtype == jnp.float32 and np.isfinite(so) and np.isfinite(st)


# --- smooth surrogates -------------------------------------------------------------------
TEMPERATURES = [1e-2, 1e-3, 1e-4, 1e-5]


@pytest.mark.parametrize("zeta", [0.3, 0.5, 0.7, 1.5])
def test_soft_overshoot_converges(zeta):
    t = np.linspace(0.0, 30.0, 3001)
    _, y = control.step_response(control.tf([WN**2], [1.0, 2 * zeta * WN, WN**2]), T=t)
    hard = float(metrics.step_info(t, y, yfinal=1.0)["overshoot"])
    errors = [abs(float(metrics.soft_overshoot(t, y, 1.0, T)) - hard) for T in TEMPERATURES]
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    # The limit is the sample maximum, within O(dt^2) of the refined peak; the error
    # decays like 100 T log((tf - t0)/dt) on the way.
    assert errors[-1] < 2e-2  # percent


@pytest.mark.parametrize("zeta", [0.3, 0.5, 0.7, 1.5])
def test_soft_settling_time_converges(zeta):
    t = np.linspace(0.0, 30.0, 3001)
    dt = t[1] - t[0]
    _, y = control.step_response(control.tf([WN**2], [1.0, 2 * zeta * WN, WN**2]), T=t)
    hard = float(metrics.step_info(t, y, yfinal=1.0)["settling_time"])
    soft = [float(metrics.soft_settling_time(t, y, 1.0, 0.02, T)) for T in TEMPERATURES]
    errors = [abs(s - hard) for s in soft]
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < dt  # the limit is the hard value to within half a sample interval


def test_soft_surrogates_gradients():
    t = jnp.linspace(0.0, 30.0, 3001)
    zeta = 0.5
    g = float(jax.grad(lambda z: metrics.soft_overshoot(t, second_order(t, z), 1.0, 1e-3))(zeta))
    dos = -analytic_overshoot(zeta) * np.pi / (1 - zeta**2) ** 1.5
    assert g == pytest.approx(dos, rel=2e-2)
    # Settling time scales as 1/wn; the surrogate's gradient has the right sign and size.
    ts = float(metrics.step_info(t, second_order(t, zeta), yfinal=1.0)["settling_time"])
    g = float(jax.grad(
        lambda wn: metrics.soft_settling_time(t, second_order(t, zeta, wn), 1.0, 0.02, 1e-3)
    )(WN))
    assert g == pytest.approx(-ts / WN, rel=0.2)
    # Smooth where the hard overshoot is flat: a monotone response still gets a gradient.
    y_of = lambda k: 1.0 - jnp.exp(-k * t)  # noqa: E731
    g = float(jax.grad(lambda k: metrics.soft_overshoot(t, y_of(k), 1.0, 1e-2))(1.0))
    assert np.isfinite(g) and g > 0
    assert np.isnan(float(metrics.soft_overshoot(t, jnp.zeros_like(t), 0.0)))
    assert np.isfinite(float(jax.grad(
        lambda a: metrics.soft_settling_time(t, a * jnp.ones_like(t), 1.0)
    )(0.5)))


def test_soft_surrogates_batch():
    t = jnp.linspace(0.0, 30.0, 1501)
    Y = jax.vmap(lambda z: second_order(t, z))(jnp.array([0.3, 0.6]))
    batched = jax.jit(jax.vmap(lambda y: metrics.soft_overshoot(t, y, 1.0, 1e-3)))(Y)
    assert float(batched[0]) == pytest.approx(float(metrics.soft_overshoot(t, Y[0], 1.0, 1e-3)))
    assert batched[0] > batched[1]


# --- integral error metrics --------------------------------------------------------------
def test_error_integrals_analytic():
    t = np.linspace(0.0, 30.0, 30001)
    e = np.exp(-t)
    assert float(metrics.ise(t, e)) == pytest.approx(0.5, rel=1e-6)
    assert float(metrics.iae(t, e)) == pytest.approx(1.0, rel=1e-6)
    assert float(metrics.iae(t, -e)) == pytest.approx(1.0, rel=1e-6)
    assert float(metrics.itae(t, e)) == pytest.approx(1.0, rel=1e-6)
    # ITAE measures time from t[0]: a shifted clock changes nothing.
    assert float(metrics.itae(t + 5.0, e)) == pytest.approx(1.0, rel=1e-6)
    ts = np.linspace(0.0, 2 * np.pi, 2001)
    assert float(metrics.ise(ts, np.sin(ts))) == pytest.approx(np.pi, rel=1e-6)
    assert float(metrics.rms_error(ts, np.sin(ts))) == pytest.approx(1 / np.sqrt(2), rel=1e-6)
    assert float(metrics.peak_error(ts, 3 * np.sin(ts))) == pytest.approx(3.0, rel=1e-6)


def test_error_integrals_non_uniform_grid():
    rng = np.random.default_rng(1)
    t = np.sort(np.concatenate([[0.0, 20.0], rng.uniform(0.0, 20.0, 4000)]))
    e = np.exp(-t)
    assert float(metrics.ise(t, e)) == pytest.approx(0.5, rel=1e-3)
    assert float(metrics.rms_error(t, np.ones_like(t))) == pytest.approx(1.0, rel=1e-12)
    # Dense sampling of one half does not bias the time average.
    t2 = np.concatenate([np.linspace(0.0, 1.0, 1001), np.linspace(1.01, 2.0, 11)])
    step = np.where(t2 <= 1.0, 0.0, 2.0)
    assert float(metrics.rms_error(t2, step)) == pytest.approx(np.sqrt(2.0), rel=2e-2)


def test_error_metrics_joints():
    t = np.linspace(0.0, 30.0, 30001)
    E = np.stack([np.exp(-t), 2 * np.exp(-2 * t)], axis=1)  # (T, 2)
    np.testing.assert_allclose(metrics.ise(t, E, per_joint=True), [0.5, 1.0], rtol=1e-5)
    assert float(metrics.ise(t, E)) == pytest.approx(1.5, rel=1e-5)
    np.testing.assert_allclose(metrics.iae(t, E, per_joint=True), [1.0, 1.0], rtol=1e-6)
    assert float(metrics.iae(t, E)) == pytest.approx(2.0, rel=1e-6)
    np.testing.assert_allclose(metrics.itae(t, E, per_joint=True), [1.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(metrics.peak_error(t, E, per_joint=True), [1.0, 2.0])
    assert float(metrics.peak_error(t, E)) == 2.0
    rms = metrics.rms_error(t, E, per_joint=True)
    np.testing.assert_allclose(rms, np.sqrt([0.5, 1.0]) / np.sqrt(30.0), rtol=1e-6)
    assert float(metrics.rms_error(t, E)) == pytest.approx(np.sqrt(1.5 / 30.0), rel=1e-6)


def test_error_metrics_short_records():
    assert float(metrics.ise([0.0], [2.0])) == 0.0  # a zero-length record
    assert float(metrics.rms_error([0.0], [-2.0])) == 2.0  # falls back to the sample
    assert float(metrics.rms_error([1.0, 1.0], [3.0, 4.0])) == pytest.approx(np.sqrt(12.5))
    with pytest.raises(ValueError, match="e must have shape"):
        metrics.ise(np.arange(3.0), np.ones(4))
    with pytest.raises(ValueError, match="t must be a 1-D"):
        metrics.iae(np.ones((3, 1)), np.ones(3))


def test_error_metrics_jit_vmap_grad():
    t = jnp.linspace(0.0, 30.0, 30001)
    ks = jnp.array([0.5, 1.0, 2.0])
    E = jnp.exp(-ks[:, None] * t[None, :])  # (B, T)
    batched = jax.jit(jax.vmap(metrics.ise, in_axes=(None, 0)))(t, E)
    np.testing.assert_allclose(batched, 1 / (2 * ks), rtol=1e-5)
    # ISE = 1/(2k), IAE = 1/k, ITAE = 1/k^2 for e = exp(-k t).
    for fn, dref in [(metrics.ise, -1 / (2 * ks**2)), (metrics.iae, -1 / ks**2),
                     (metrics.itae, -2 / ks**3)]:
        g = jax.vmap(jax.grad(lambda k, fn=fn: fn(t, jnp.exp(-k * t))))(ks)
        np.testing.assert_allclose(g, dref, rtol=1e-4)
    # No NaN gradient from sqrt or |.| at zero error.
    for fn in [metrics.rms_error, metrics.iae, metrics.peak_error, metrics.ise]:
        g = jax.grad(lambda a, fn=fn: fn(t, a * jnp.ones((t.shape[0], 2))))(0.0)
        assert np.isfinite(float(g)), fn.__name__
    x32 = metrics.ise(np.asarray(t, np.float32), np.ones(t.shape[0], np.float32))
    assert x32.dtype == jnp.float32 and float(x32) == pytest.approx(30.0, rel=1e-5)


# --- effort, energy, saturation ---------------------------------------------------------
def test_effort_and_energy():
    t = np.linspace(0.0, 2 * np.pi, 4001)
    tau = np.stack([np.ones_like(t), 2 * np.ones_like(t)], axis=1)
    qd = np.stack([np.cos(t), np.sin(t)], axis=1)
    assert float(metrics.control_effort(t, tau)) == pytest.approx(5 * 2 * np.pi, rel=1e-12)
    np.testing.assert_allclose(metrics.control_effort(t, tau, per_joint=True),
                               [2 * np.pi, 8 * np.pi], rtol=1e-12)
    # int cos = 0, int |cos| = 4; int 2 sin = 0, int |2 sin| = 8 over one period.
    assert float(metrics.mechanical_work(t, tau, qd)) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(metrics.energy(t, tau, qd, per_joint=True), [4.0, 8.0], rtol=1e-5)
    assert float(metrics.energy(t, tau, qd)) == pytest.approx(12.0, rel=1e-5)
    # Power-weighted: a unit torque that moves a joint at unit speed for 3 s does 3 J.
    t3 = np.linspace(0.0, 3.0, 4)
    assert float(metrics.mechanical_work(t3, np.ones(4), np.ones(4))) == pytest.approx(3.0)
    assert float(metrics.mechanical_work(t3, -np.ones(4), np.ones(4))) == pytest.approx(-3.0)
    assert float(metrics.energy(t3, -np.ones(4), np.ones(4))) == pytest.approx(3.0)
    g = jax.grad(lambda a: metrics.energy(t, a * tau, qd))(0.0)  # |.| at zero
    assert np.isfinite(float(g))
    with pytest.raises(ValueError, match="same shape"):
        metrics.energy(t, tau, qd[:, :1])


def test_saturation_fraction():
    t = np.linspace(0.0, 2 * np.pi, 60001)
    tau = np.stack([2 * np.sin(t), 2 * np.cos(t), 0.1 * np.ones_like(t)], axis=1)
    # |2 sin t| >= 1 for 2/3 of the period; likewise cos; never for the third joint.
    frac = metrics.saturation_fraction(t, tau, 1.0, per_joint=True)
    np.testing.assert_allclose(frac, [2 / 3, 2 / 3, 0.0], atol=1e-4)
    # Any joint: |sin| >= 1/2 or |cos| >= 1/2 always holds.
    assert float(metrics.saturation_fraction(t, tau, 1.0)) == pytest.approx(1.0)
    limits = np.array([1.0, 3.0, 0.1])  # per joint; a clipped value at the limit counts
    np.testing.assert_allclose(metrics.saturation_fraction(t, tau, limits, per_joint=True),
                               [2 / 3, 0.0, 1.0], atol=1e-4)
    clipped = np.clip(tau[:, 0], -1.0, 1.0)
    assert float(metrics.saturation_fraction(t, clipped, 1.0)) == pytest.approx(2 / 3, abs=1e-4)
    # Time-weighted: a grid dense where the torque is saturated is not biased.
    tg = np.concatenate([np.linspace(0.0, 1.0, 1001), np.linspace(1.1, 3.0, 20)])
    sat = np.where(tg <= 1.0, 5.0, 0.0)
    assert float(metrics.saturation_fraction(tg, sat, 1.0)) == pytest.approx(1 / 3, abs=0.02)
    with pytest.raises(ValueError, match="limit must be positive"):
        metrics.saturation_fraction(t, tau, 0.0)
    with pytest.raises(ValueError, match="limit must be a scalar or have shape"):
        metrics.saturation_fraction(t, tau, [1.0, 2.0])


def test_soft_saturation_fraction_converges_and_differentiates():
    t = np.linspace(0.0, 2 * np.pi, 6001)
    tau = np.stack([2 * np.sin(t), 2 * np.cos(t)], axis=1)
    hard_j = np.asarray(metrics.saturation_fraction(t, tau, 1.0, per_joint=True))
    hard = float(metrics.saturation_fraction(t, tau[:, :1] * 0.75, 1.0))
    err_j, err = [], []
    for T in [1e-1, 1e-2, 1e-3, 1e-4]:
        soft_j = np.asarray(metrics.soft_saturation_fraction(t, tau, 1.0, T, per_joint=True))
        err_j.append(np.abs(soft_j - hard_j).max())
        soft = float(metrics.soft_saturation_fraction(t, tau[:, :1] * 0.75, 1.0, T))
        err.append(abs(soft - hard))
    assert all(b < a for a, b in zip(err_j, err_j[1:])) and err_j[-1] < 1e-3
    assert all(b < a for a, b in zip(err, err[1:])) and err[-1] < 1e-3
    soft_any = float(metrics.soft_saturation_fraction(t, tau, 1.0, 1e-4))
    assert soft_any == pytest.approx(float(metrics.saturation_fraction(t, tau, 1.0)), abs=1e-3)
    clipped = np.clip(tau[:, 0], -1.0, 1.0)  # sitting on the limit counts (~0.98 at T -> 0)
    assert float(metrics.soft_saturation_fraction(t, clipped, 1.0, 1e-4)) == pytest.approx(
        2 / 3, abs=0.02)
    # A gradient that says "lower the gain to saturate less".
    g = float(jax.grad(lambda k: metrics.soft_saturation_fraction(t, k * jnp.sin(t), 1.0))(2.0))
    assert np.isfinite(g) and g > 0
    gb = jax.vmap(jax.grad(lambda k: metrics.soft_saturation_fraction(t, k * jnp.sin(t), 1.0)))(
        jnp.array([0.5, 1.5, 3.0]))
    assert np.all(np.isfinite(np.asarray(gb)))


# --- batch statistics and loss guards (issue 9) --------------------------------------------
def test_cvar_convention_tail_count_jit_and_grad():
    x = jnp.arange(1.0, 11.0)  # 1 .. 10
    assert float(metrics.cvar(x, 0.9)) == 10.0  # worst 10 % of 10 samples: the maximum
    assert float(metrics.cvar(x, 0.8)) == 9.5
    assert float(metrics.cvar(x, 0.0)) == pytest.approx(5.5)  # alpha = 0: the mean
    y = jnp.arange(30.0)
    assert float(metrics.cvar(y, 0.9)) == pytest.approx(28.0)  # k = 3, not 4 from 3.0000000000000004
    assert float(metrics.cvar(jnp.arange(64.0), 0.9)) == pytest.approx(np.mean(np.arange(57, 64)))  # k = 7
    assert float(jax.jit(metrics.cvar)(x, 0.8)) == 9.5  # traced alpha too
    g = jax.grad(lambda v: metrics.cvar(v, 0.8))(x)
    np.testing.assert_array_equal(g, np.r_[np.zeros(8), 0.5, 0.5])
    with pytest.raises(ValueError, match="alpha must be in"):
        metrics.cvar(x, 1.0)
    with pytest.raises(ValueError, match="empty"):
        metrics.cvar(jnp.zeros(0))


def test_bounded_is_a_smooth_finite_cap():
    cap = 10.0
    x = jnp.array([0.0, 0.1, 5.0, 1e3, jnp.inf])
    b = metrics.bounded(x, cap)
    assert np.all(np.isfinite(b)) and float(b[-1]) == cap and np.all(np.diff(np.asarray(b)) >= 0)
    assert float(b[1]) == pytest.approx(0.1, rel=1e-3)
    g = jax.vmap(jax.grad(lambda v: metrics.bounded(v, cap)))(x)
    assert np.all(np.isfinite(g)) and float(g[0]) == 1.0 and float(g[-1]) == 0.0
    with pytest.raises(ValueError, match="cap must be positive"):
        metrics.bounded(x, 0.0)


def test_penalise_divergence_and_count():
    values = jnp.array([1.0, jnp.nan, 3.0, jnp.inf, 5.0])
    diverged = jnp.array([False, False, True, False, False])
    out = metrics.penalise_divergence(values, diverged, 100.0)
    np.testing.assert_array_equal(out, [1.0, 100.0, 100.0, 100.0, 5.0])
    assert int(metrics.divergence_count(values, diverged)) == 3
    assert int(metrics.divergence_count(values)) == 2
    # gradient: finite, zero on penalised samples, one elsewhere (also under jit)
    g = jax.jit(jax.grad(lambda v: jnp.sum(metrics.penalise_divergence(v, diverged, 100.0))))(values)
    np.testing.assert_array_equal(g, [1.0, 0.0, 0.0, 0.0, 1.0])
    # per-sample rows: one bad entry penalises the whole sample
    rows = jnp.array([[1.0, 2.0], [jnp.nan, 0.0]])
    np.testing.assert_array_equal(metrics.penalise_divergence(rows, penalty=7.0), [[1.0, 2.0], [7.0, 7.0]])
    with pytest.raises(ValueError, match="diverged must have shape"):
        metrics.penalise_divergence(values, jnp.array([True]), 1.0)
    with pytest.raises(ValueError, match="penalty must be finite"):
        metrics.penalise_divergence(values, None, jnp.inf)
