"""experiments/taghirad.py --quick: files exist and the summary reproduces the seed's numbers."""
import os

import pytest

from _shared import run_experiment_once

FILES = ("cubic.png", "pid_windup.png", "joint_space_laws.png", "task_space_ct.png", "robust_idc.png",
         "adaptive_idc.png", "summary.md", "summary.json")


@pytest.fixture(scope="module")
def run(tmp_path_factory, worker_id):
    return run_experiment_once(tmp_path_factory, worker_id, "taghirad.py", "--quick", timeout=300)


def test_files_exist(run):
    out, stdout, _ = run
    for name in FILES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]  # atomic writes left no temp files
    for name in FILES[:6]:
        with open(out / name, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n", name
    assert (out / "summary.md").read_text().strip() in stdout


def test_cubic_example(run):
    out, _, s = run
    c = s["cubic"]
    # θ = 15 + 20 t² − 4.44 t³, θ̇ = 40 t − 13.33 t², θ̈ = 40 − 26.66 t (seed, two decimals, truncated)
    for k, v in c["seed"].items():
        assert c["ours_truncated_2dp"][k] == pytest.approx(v, abs=1e-12), k
    assert c["coefficients"] == pytest.approx([15.0, 0.0, 20.0, -40.0 / 9.0], rel=1e-12)
    assert c["theta_end"] == pytest.approx([15.0, 75.0]) and c["velocity_end"] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert c["acceleration_end"] == pytest.approx([40.0, -40.0])  # not zero at the ends
    assert c["max_velocity"] == pytest.approx(30.0) and c["t_max_velocity"] == pytest.approx(1.5)
    md = (out / "summary.md").read_text()
    assert "-4.44" in md and "-13.33" in md and "-26.66" in md


def test_pid_windup(run):
    _, _, s = run
    p = s["pid_windup"]
    g = p["gains"]
    assert (g["kp"], g["ki"], g["kd"]) == pytest.approx((24.0, 32.0, 5.9))  # roots at −4
    assert p["ki_max_routh"] == pytest.approx((p["be"] + g["kd"]) * g["kp"] / p["Ie"], rel=1e-12)
    assert p["pd_steady_state"]["e_ss"] == pytest.approx(p["pd_steady_state"]["g_over_kp"], rel=1e-6)  # e_ss = g/k_p
    c = p["cases"]
    plain, clamp, back = (c[f"saturated, {k}"] for k in ("no anti-windup", "clamping", "back-calculation"))
    assert plain["overshoot_pct"] > 2 * c["unsaturated"]["overshoot_pct"]  # windup
    assert plain["max_abs_integral"] > 2 * c["unsaturated"]["max_abs_integral"]
    for aw in (clamp, back):
        assert aw["overshoot_pct"] < 0.25 * plain["overshoot_pct"]
        assert aw["settling_time_2pct"] < plain["settling_time_2pct"]
    for v in c.values():
        assert abs(v["final_error"]) < 1e-6  # integral action removes the gravity error


def test_joint_space_laws(run):
    _, _, s = run
    js = s["joint_space"]["laws"]
    ct, ff, pfl = js["computed torque (IDC)"], js["PD + FF"], js["partial feedback linearisation (PD + ĝ)"]
    assert ct["exact model"]["max_dev_from_analytic"] < 1e-3  # ë + K_d ė + K_p e = 0 (ZOH O(dt))
    assert ct["exact model"]["max_error_norm_after_0.5s"] < ff["exact model"]["max_error_norm_after_0.5s"] \
        < pfl["exact model"]["max_error_norm_after_0.5s"]
    assert ct["exact model"]["final_error_norm"] < 1e-6
    for law in (ct, ff, pfl):  # a wrong model leaves an error the exact model does not
        assert law["model mass ×1.2"]["final_error_norm"] > 100 * law["exact model"]["final_error_norm"]


def test_task_space_ct(run):
    _, _, s = run
    ts = s["task_space"]
    assert ts["omega_n"] == pytest.approx(5.0) and ts["zeta"] == pytest.approx(1.0)
    assert ts["max_dev_from_analytic"] < 5e-4  # decoupled linear task error dynamics
    assert ts["max_task_error_after_2s"] < 1e-3 and ts["max_distance_from_line_after_2s"] < 1e-3


def test_robust_idc(run):
    _, _, s = run
    c = s["robust"]["cases"]
    ct, sw, bl = c["IDC (ρ = 0)"], c["switching (ε = 0)"], c["boundary layer (ε = 0.002)"]
    assert sw["delta_a_sign_flips_per_s"] > 100 and bl["delta_a_sign_flips_per_s"] < 5  # chattering vs smooth
    assert sw["torque_total_variation_per_s"] > 50 * bl["torque_total_variation_per_s"]
    assert bl["max_error_norm"] < bl["ultimate_bound"]
    assert bl["max_error_norm_second_half"] < 0.2 * ct["max_error_norm_second_half"]  # robustness helps


def test_adaptive_idc(run):
    _, _, s = run
    a = s["adaptive"]
    assert a["max_abs_error_last_1s"] < 0.2 * a["max_abs_error_first_1s"]
    assert a["max_abs_error_last_1s"] < 0.05 * a["idc_fixed_model_max_abs_error_last_1s"]
    rel0, rel1 = a["relative_error_initial"], a["relative_error_final"]
    assert rel1[0] < 0.05 and rel1[2] < 0.1  # inertia and gravity load converge
    assert all(r1 < r0 for r0, r1 in zip(rel0, rel1))
