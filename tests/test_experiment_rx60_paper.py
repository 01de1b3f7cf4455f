"""experiments/rx60_paper.py --quick: files exist and the summary reproduces the RX-60 paper's
printed numbers (K1, K2, A, B digits; poles at -8 and -4), not only that it ran."""
import os

import numpy as np
import pytest

from _shared import run_experiment_once

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

FILES = ("rx60_linear.png", "rx60_computed_torque.png", "rx60_pva.png", "rx60_tuned.png", "summary.md",
         "summary.json")
PRINTED = 5e-5  # half of the paper's last printed digit
PAIR = [(0, 1), (1, 0)]  # the paper's asymmetric J12 / J21 (our J is symmetric)


@pytest.fixture(scope="module")
def run(tmp_path_factory, worker_id):
    return run_experiment_once(tmp_path_factory, worker_id, "rx60_paper.py", "--quick", timeout=600)


def test_files_exist(run):
    out, stdout, _ = run
    for name in FILES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]  # atomic writes left no temp files
    for name in FILES[:4]:
        with open(out / name, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n", name
    md = (out / "summary.md").read_text()
    assert md.strip() in stdout  # the table is printed too


def test_printed_gains_reproduced(run):
    _, stdout, s = run
    m = s["model"]
    paper_K1, paper_K2 = np.array(m["paper"]["K1"]), np.array(m["paper"]["K2"])
    K1, K2 = np.array(m["ours"]["K1"]), np.array(m["ours"]["K2"])
    assert paper_K1[0, 0] == -496.5120 and paper_K2[1, 1] == -99.5102  # the transcription
    for i in range(3):
        for j in range(3):
            if (i, j) in PAIR:
                continue
            assert abs(K1[i, j] - paper_K1[i, j]) <= PRINTED, (i, j)
            assert abs(K2[i, j] - paper_K2[i, j]) <= PRINTED, (i, j)
    # the asymmetric pair: ours holds the mean, residual ±0.8754 (K1), ±0.2189 (K2)
    assert K1[0, 1] == pytest.approx(0.5 * (2.5812 + 0.8304), abs=PRINTED)
    assert K2[0, 1] == pytest.approx(0.5 * (0.6453 + 0.2076), abs=PRINTED)
    assert m["max_abs_diff"]["K1"] == pytest.approx(0.8754, abs=1e-3)
    assert m["max_abs_diff"]["K2"] == pytest.approx(0.2189, abs=1e-3)
    # the printed digits appear in the table, ours formatted like the paper's
    md_ours = stdout.split("| K1 |")[1].split("|")[1]  # the "ours" cell of the K1 row
    for v in ("-496.5120", "-422.8159", "-35.0276", "-38.4448", "0.1257"):
        assert v in md_ours, v
    md_ours2 = stdout.split("| K2 |")[1].split("|")[1]
    for v in ("-124.1280", "-99.5102", "-8.7569", "-9.6112", "0.0314"):
        assert v in md_ours2, v


def test_linearisation_matches_A_B(run):
    _, _, s = run
    m = s["model"]
    A, B = np.array(m["ours"]["A"]), np.array(m["ours"]["B"])
    np.testing.assert_array_equal(A[:3], np.hstack([np.zeros((3, 3)), np.eye(3)]))
    for (i, j), v in {(4, 1): 4.3308, (5, 1): -3.9458}.items():
        assert A[i, j] == pytest.approx(v, abs=1e-4)
    for (i, j), v in {(3, 0): 0.1289, (4, 1): 0.1748, (5, 2): 1.8098, (4, 2): -0.1593, (5, 1): -0.1593}.items():
        assert B[i, j] == pytest.approx(v, abs=1e-4)
    assert m["max_abs_diff"]["B"] < 4e-4 and m["max_abs_diff"]["A"] < 8e-3  # only through J12 / J21
    assert m["controllability_rank"] == 6  # eq. 14: full rank
    # "always unstable in open loop": the paper's A and ours have the real pair ±2.081
    for key in ("open_loop_eigs_paper", "open_loop_eigs_ours"):
        re = max(z[0] for z in m[key])
        assert re == pytest.approx(2.08106, abs=1e-4), key
    assert m["open_loop_unstable"]


def test_closed_loop_poles(run):
    _, _, s = run
    for poles, target in ((s["model"]["closed_loop_poles"], -8.0),
                          (s["computed_torque"]["closed_loop_poles"], -4.0),
                          (s["computed_torque"]["pva"]["closed_loop_poles"], -4.0)):
        assert len(poles) == 6
        for re, im in poles:
            assert re == pytest.approx(target, abs=1e-5) and abs(im) < 1e-5
    assert s["model"]["lambda1"] == [16.0] * 3 and s["model"]["lambda2"] == [64.0] * 3
    ct = s["computed_torque"]
    assert ct["kp"] == [16.0] * 3 and ct["kd"] == [8.0] * 3  # Λ2 = 16 I, Λ1 = 8 I


def test_simulations(run):
    _, _, s = run
    lin = s["linear"]
    assert lin["max_final_error_deg"] < 1e-2 and not lin["diverged"]  # converges to 45°
    assert lin["overshoot_deg"] < 1e-3  # double pole at -8: no overshoot
    ct = s["computed_torque"]
    assert ct["horizon_s"] == 10.0
    np.testing.assert_allclose(ct["clean"]["final_deg"], 10.0, atol=1e-4)
    d = ct["disturbance"]
    np.testing.assert_allclose(d["std_Nm"], 0.4 * np.array(d["input_amplitude_Nm"]), rtol=1e-12)
    assert d["bandwidth_hz"] == 5.0 and not ct["disturbed"]["diverged"]
    assert max(abs(v - 10.0) for v in ct["disturbed"]["final_deg"]) < 10.0  # held near the target
    pva = ct["pva"]
    assert pva["clean_max_abs_diff_vs_ct_deg"] < 0.05  # "the same curves" (eq. 21: 1 ms hold)
    assert pva["disturbed_max_abs_diff_vs_ct_deg"] > 1.0  # not with the disturbance
    assert pva["sampled_backward_difference_diverged"]  # documented for K_A = I


def test_tuned_gains(run):
    _, _, s = run
    rows = s["tuned"]["rows"]
    analytic, here, stored = (rows[k] for k in ("analytic (poles −4)", "tuned here (equal effort)",
                                                "tuned by tune_robust (rx60_ct)"))
    assert analytic["kp"] == [16.0] * 3
    assert here["kp"] != analytic["kp"]  # the tuner moved
    assert here["effort_N2m2s"] < 1.05 * analytic["effort_N2m2s"]  # held-out, trained at equal effort
    assert here["rms_error_rad"] < 1.02 * analytic["rms_error_rad"]
    import tuning
    kept = np.asarray(tuning.load(os.path.join(ROOT, "experiments", "results",
                                               "tuning_robust_part_rx60_rx60_ct_result.json")).gains.kp)
    kept = np.diag(kept) if kept.ndim == 2 else kept
    assert stored["kp"] == pytest.approx(kept.tolist(), abs=0.01)  # tuning.load of the kept result
    assert stored["rms_error_rad"] < analytic["rms_error_rad"] < 10 * stored["rms_error_rad"]
    assert stored["effort_N2m2s"] > 10 * analytic["effort_N2m2s"]
