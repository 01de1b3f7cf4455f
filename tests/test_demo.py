"""robjax-demo (robjax.demo.main) at small sizes: every step runs and its numbers hold the
properties it prints (g = dV/dq, the computed-torque error law, the kernel equal to simulate)."""
import json

from robjax import demo


def test_demo_steps_and_json(tmp_path, capsys):
    path = tmp_path / "demo.json"
    out = demo.main(["--samples", "4", "--kernel-samples", "16", "--json", str(path)])
    printed = capsys.readouterr().out
    for step in ("1. ", "2. ", "3. ", "4. ", "5. "):
        assert "\n" + step in "\n" + printed, step
    assert json.loads(path.read_text()) == json.loads(json.dumps(out))  # written atomically, complete
    assert max(out[f"gravity_{pose}_minus_dV_dq"] for pose in ("qz", "qr", "qn")) < 1e-10
    assert out["computed_torque_exact_deviation"] < 1e-3  # e'' + K_D e' + K_P e = 0 up to the 2 ms hold
    assert 0 < out["ise_mean"] <= out["ise_cvar10"] <= out["ise_worst"] * (1 + 1e-12)
    assert all(g < 0 for g in out["dISE_dKP"])  # stiffer gains, smaller tracking error
    assert out["kernel_vs_simulate_rel"] < 1e-10 and out["kernel_ise_cvar10"] > 0
    assert out["kernel_peak_torque"] > 0 and out["kernel_env_steps_per_s"] > 0
