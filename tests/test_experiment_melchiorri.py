"""experiments/melchiorri.py --quick: files exist and the summary reproduces the seed's numbers."""
import math
import os

import pytest

from _shared import run_experiment_once

FILES = ("cascade_disturbance.png", "position_loop_cases.png", "state_variable_filter.png",
         "reference_compensation.png", "decentralized_feedforward.png", "inverse_dynamics.png", "summary.md",
         "summary.json")


@pytest.fixture(scope="module")
def run(tmp_path_factory, worker_id):
    return run_experiment_once(tmp_path_factory, worker_id, "melchiorri.py", "--quick", timeout=300)


def test_files_exist(run):
    out, stdout, _ = run
    for name in FILES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]  # atomic writes left no temp files
    for name in FILES[:6]:
        with open(out / name, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n", name
    assert (out / "summary.md").read_text().strip() in stdout  # the table is printed too


def test_cascade_disturbance_reduction(run):
    _, _, s = run
    cd = s["cascade_disturbance"]
    st = cd["structures"]
    w, d, km = cd["omega_n"], cd["delta"], cd["km"]
    for name, c in st.items():
        # the seed's X_R and T_R formulas agree with the design, and ∫θ dt = −1/X_R for a unit step d'
        assert c["XR"] == pytest.approx(c["XR_seed_formula"], rel=1e-12), name
        assert c["TR"] == pytest.approx(c["TR_seed_formula"], rel=1e-12), name
        assert c["step_disturbance_integral"] == pytest.approx(-1 / c["XR"], rel=2e-3), name
        assert abs(c["impulse_final"]) < 1e-3  # the PI zero at s = 0: the disturbance is rejected
    assert st["position + velocity"]["XR"] == pytest.approx(w * w / km)  # K_P k_TP K_V = ω_n²/k_m
    assert st["position + velocity + acceleration"]["XR"] == pytest.approx(cd["XR_pva"])
    assert st["position (PI)"]["XR"] < st["position + velocity"]["XR"] < st["position + velocity + acceleration"]["XR"]
    assert st["position + velocity"]["TR"] == pytest.approx(max(cd["Tm"], 1 / (d * w)))
    assert cd["no_control"]["impulse_final"] == pytest.approx(-km, rel=1e-3)  # slide 29: offset without control


def test_position_loop_cases(run):
    _, _, s = run
    pc = s["position_loop_cases"]
    Tm = pc["Tm"]
    for name, c in pc["cases"].items():
        assert c["routh_stable"] == c["stable_iff_TP_gt_Tm"] == (c["TP"] > Tm), name  # Routh: stable iff T_P > T_m
        assert c["seed_claim_holds"], name
        assert c["asymptote_centroid"] == pytest.approx(-0.5 * (1 / Tm - 1 / c["TP"]))
        assert c["high_gain_real_part"] == pytest.approx(c["asymptote_centroid"], rel=0.1)  # locus at K = 1e4
    low, high = pc["cases"]["T_P > T_m (low gain)"], pc["cases"]["T_P >> T_m (high gain)"]
    assert low["delta_omega_n"] < 1 / low["TP"] < low["inv_tau"]
    assert high["inv_tau"] < high["delta_omega_n"] < 0.5 / Tm and high["inv_tau"] * high["TP"] == pytest.approx(1, abs=0.1)
    for c in (low, high):  # δω_n stays below 1/(2 T_m) along the whole locus
        assert c["max_delta_omega_n_on_locus"] < 0.5 / Tm
    assert pc["cases"]["T_P < T_m"]["routh_n_rhp"] == 2


def test_state_variable_filter(run):
    _, _, s = run
    f = s["state_variable_filter"]
    assert f["omega_nf"] == pytest.approx(10.0, rel=1e-12)  # sqrt(k1 k2), k1 = k2 = 10
    assert f["delta_f"] == pytest.approx(0.5, rel=1e-12)  # 0.5 sqrt(k1/k2)
    # "note the overshoot of the estimated acceleration": exp(−π δ/sqrt(1 − δ²)) = 16.3 %
    assert f["acc_overshoot_pct_predicted"] == pytest.approx(16.30, abs=5e-3)
    assert f["acc_overshoot_pct"] == pytest.approx(f["acc_overshoot_pct_predicted"], abs=0.3)
    for k in ("position", "velocity", "acceleration"):
        assert f["noise_std"][k] == pytest.approx(f["noise_std_predicted"][k], rel=0.1), k
    assert 100 < f["noise_max_abs_acc"] < 400  # the slide's axis: acceleration swamped by noise
    assert f["noise_std"]["position"] < 0.01 * f["trajectory"]["qf"]  # position still usable


def test_reference_compensation(run):
    _, _, s = run
    r = s["reference_compensation"]
    assert r["gains_full"] == pytest.approx([10.0, 1.0, 0.0])  # k_a,p = 10, k_a,v = 1
    assert r["gains_static"] == pytest.approx([10.0, 0.0, 0.0])
    assert r["none"]["continuous"]["final_error"] == pytest.approx(250.0, rel=1e-6)  # y = y_d / 2
    st = r["static"]["continuous"]
    assert abs(st["final_error"]) < 1e-6 and st["max_abs_error"] == pytest.approx(r["ramp_error_prediction"], rel=1e-2)
    assert st["max_abs_error"] < 4.0  # the slide's error axis 0..4
    assert r["full"]["error_tf_numerator"] == [0.0, 0.0]  # C_a = G^-1: perfect tracking
    assert r["full"]["continuous"]["max_abs_error"] < 1e-7
    assert r["full"]["digital"]["max_abs_error"] < 1e-2 * r["static"]["digital"]["max_abs_error"]


def test_decentralized_feedforward(run):
    _, _, s = run
    for name, c in s["decentralized_feedforward"]["structures"].items():
        limit = 0.05 if "acceleration" in name else 1e-3  # the filter's lag on θ̇, θ̈ stays
        assert c["ratio"] < limit, name


def test_inverse_dynamics_example(run):
    _, _, s = run
    idc = s["inverse_dynamics"]
    assert idc["omega_n"] == pytest.approx(10.0) and idc["delta"] == pytest.approx(0.7)  # k_P = 100, k_D = 14
    lo, hi = idc["position_error"]
    assert -4e-3 < lo < -2e-3 and 5e-4 < hi < 2e-3  # slide: −3e-3 .. 2e-3 rad
    lo, hi = idc["velocity_error"]
    assert -0.05 < lo < -0.02 and 0.01 < hi < 0.03  # slide: −0.04 .. 0.02 rad/s
    assert max(abs(x) for x in idc["acceleration_error"]) < 1.0  # slide: −0.2 .. 0.6 rad/s²
    assert math.isfinite(idc["max_abs_torque"])
