"""experiments/cartesian_parallel.py --quick: files exist and the four controllers behave as the
chapter says, on the analytic model and on the MJX closed chain, which agree."""
import os

import pytest

from _shared import run_experiment_once

FILES = ("cp_tracking.png", "cp_forces.png", "cp_computed_torque_error.png", "summary.md", "summary.json")
LAWS = ("PD", "PD + gravity", "PD + feedforward", "computed torque")


@pytest.fixture(scope="module")
def run(tmp_path_factory, worker_id):
    return run_experiment_once(tmp_path_factory, worker_id, "cartesian_parallel.py", "--quick", timeout=600)


def test_files_exist(run):
    out, stdout, _ = run
    for name in FILES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]
    for name in FILES[:3]:
        with open(out / name, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n", name
    assert (out / "summary.md").read_text().strip() in stdout


def test_chapter_claims_on_both_backends(run):
    _, _, s = run
    laws = s["laws"]
    assert tuple(laws) == LAWS
    for backend in ("analytic", "mjx"):
        rms = [laws[k][backend]["rms_error_mm"] for k in LAWS]
        # PD worst, PD + gravity still tracks with an error, the model-based laws ~ zero
        assert rms[0] > 5 * rms[1] > 5 * 10 * max(rms[2], rms[3]), backend
        assert rms[1] > 0.1  # "cannot guarantee perfect tracking" (mm)
        assert max(rms[2], rms[3]) < 0.02  # zero error up to the 1 ms hold (mm)
        # PD "overworks": the most effort and the largest peak force
        eff = [laws[k][backend]["effort_N2s"] for k in LAWS]
        peak = [laws[k][backend]["peak_force_N"] for k in LAWS]
        assert eff[0] == max(eff) and peak[0] == max(peak), backend


def test_mjx_closed_chain_matches_analytic(run):
    _, _, s = run
    for name, row in s["laws"].items():
        assert row["mjx_reference_matches"], name
        assert row["max_abs_q_mjx_minus_analytic_mm"] < 0.05, name
        assert row["max_abs_force_mjx_minus_analytic_N"] < 0.5, name
        assert row["closure_residual_mm"] < 1e-3, name  # loop-closure constraints hold
        a, m = row["analytic"], row["mjx"]
        assert m["effort_N2s"] == pytest.approx(a["effort_N2s"], rel=1e-3), name


def test_computed_torque_linearises(run):
    _, _, s = run
    c = s["ct_linear_error"]
    assert c["e0_mm"] == 5.0
    # e(t) = e0 (1 + w t) exp(-w t): within the 1 ms zero-order hold's O(dt) error (< 1 % of e0)
    assert c["max_abs_ct_minus_closed_form_mm"] < 0.01 * c["e0_mm"]
    assert c["max_abs_pdff_minus_closed_form_mm"] > c["max_abs_ct_minus_closed_form_mm"]
    w = s["omega_n"]
    import math
    assert c["closed_form_at_0.25s_mm"] == pytest.approx(5.0 * (1 + w * 0.25) * math.exp(-w * 0.25))
    for v in c["ct_error_at_0.25s_mm"]:
        assert v == pytest.approx(c["closed_form_at_0.25s_mm"], abs=0.01)
    assert s["skew_residual"] < 1e-12  # M' - 2G skew symmetric
    g = s["gains"]
    assert g["ct_kp"] == w * w and g["ct_kd"] == 2 * w
