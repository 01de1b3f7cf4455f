"""experiments/seed_loops.py --quick: files exist and the summary numbers match the seeds."""
import math
import os

import pytest

from _shared import run_experiment_once

FILES = ("pd_root_locus.png", "pd_vs_pid_step.png", "pid_routh.png", "cascade_steps.png", "summary.md",
         "summary.json")


@pytest.fixture(scope="module")
def run(tmp_path_factory, worker_id):
    return run_experiment_once(tmp_path_factory, worker_id, "seed_loops.py", "--quick", timeout=300)


def test_files_exist(run):
    out, stdout, _ = run
    for name in FILES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]  # atomic writes left no temp files
    with open(out / "pd_root_locus.png", "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    md = (out / "summary.md").read_text()
    assert md.strip() in stdout  # the table is printed too


def test_lecture10_numbers(run):
    out, _, s = run
    l10 = s["lecture10"]
    kd = 2 * math.sqrt(0.5 * 9) - 0.1
    assert l10["critical_kd"] == pytest.approx(kd, rel=1e-12)
    assert l10["critical_kd"] == pytest.approx(4.1426, abs=1e-4)  # lecture 10: k_D at k_P = 9
    assert "4.142641" in (out / "summary.md").read_text()
    for re_, im in l10["critical_poles"]:  # double pole at -sqrt(kP/M)
        assert re_ == pytest.approx(-math.sqrt(9 / 0.5), rel=1e-6) and abs(im) < 1e-6
    assert l10["example"]["pd_zeta"] == pytest.approx(1.0, rel=1e-12)  # kp = 2.205 is critical for kd = 2
    # transfer function and rollout agree where the loop is linear
    for k in ("pd", "pid"):
        assert l10[k]["max_abs_tf_minus_sim"] < 2e-3
        assert l10[k]["sim"]["overshoot"] == pytest.approx(l10[k]["tf"]["overshoot"], abs=0.05)
        assert l10[k]["sim"]["settling_time"] == pytest.approx(l10[k]["tf"]["settling_time"], abs=0.02)
    assert l10["pd"]["tf"]["overshoot"] < 1e-6  # critically damped: no overshoot
    assert l10["pid"]["tf"]["overshoot"] > 1.0
    # with gravity, PD keeps an offset (m g r / kP ~ 0.36 rad from horizontal); PID removes it
    assert l10["pd"]["gravity_final_error"] > 0.2
    assert abs(l10["pid"]["gravity_final_error"]) < l10["pd"]["gravity_final_error"] / 3


def test_routh_numbers(run):
    out, _, s = run
    rr = s["routh"]
    M, b, kP, kD = 0.5, 0.1, 2.205, 2.0
    bound = (b + kD) * kP / M
    assert rr["ki_max"] == pytest.approx(bound, rel=1e-12)
    assert rr["ki_max"] == pytest.approx(9.261, abs=1e-9)  # (0.1 + 2) 2.205 / 0.5
    assert f"{bound:.6f}" in (out / "summary.md").read_text()
    assert rr["ki_zero_crossing"] == pytest.approx(bound, rel=1e-3)
    assert rr["sweep_matches_pid_stable"]
    inside, outside = rr["cases"]["inside"], rr["cases"]["outside"]
    assert inside["routh_stable"] and inside["pid_stable"] and inside["routh_n_rhp"] == 0
    assert inside["max_real_pole"] < 0 < outside["max_real_pole"]
    assert not outside["routh_stable"] and not outside["pid_stable"] and outside["routh_n_rhp"] == 2
    assert inside["envelope_ratio"] < 1 < outside["envelope_ratio"]  # simulated decay / growth


def test_cascade_numbers(run):
    _, _, s = run
    cc = s["cascades"]
    d, w = cc["delta"], cc["omega_n"]
    pair = complex(-d * w, w * math.sqrt(1 - d * d))
    assert len(cc["structures"]) == 3
    for name, st in cc["structures"].items():
        poles = [complex(*p) for p in st["poles"]]
        assert len(poles) == 3 and all(p.real < 0 for p in poles), name
        assert min(abs(p - pair) for p in poles) < 1e-6 * w, name  # designed complex pair
        assert st["dc_gain"] == pytest.approx(1.0)  # unit position transducer
        assert 0 <= st["step"]["overshoot"] < 100 and math.isfinite(st["step"]["settling_time"])
    st = cc["structures"]
    assert st["position + velocity"]["XR"] == pytest.approx(w * w / cc["km"])
    assert st["position + velocity + acceleration"]["XR"] == pytest.approx(cc["XR_pva"])
    assert [p[0] for p in st["position + velocity"]["poles"]][0] == pytest.approx(-1 / cc["Tm"])
