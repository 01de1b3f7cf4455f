"""robjax-bench --quick: runs, writes the JSON/markdown, and every ratio is finite and positive
(no timing thresholds: CI machines vary)."""
import json
import math

from robjax import bench


def test_quick_bench_schema(tmp_path):
    assert bench.main(["--quick", "--out", str(tmp_path), "--tag", "t"]) == 0
    res = json.loads((tmp_path / "bench_t.json").read_text())
    assert res["schema"] == bench.SCHEMA and res["quick"] is True
    for key in ("env", "config", "rollouts", "mjx", "baselines", "gradients", "compile", "memory", "ratios", "errors"):
        assert key in res, key
    assert {"jax", "platform", "device", "python"} <= set(res["env"])
    assert res["rollouts"] and all(r["env_steps_per_s"] > 0 and r["first_call_s"] > 0 for r in res["rollouts"])
    assert res["baselines"]["hand_two_link"]
    assert res["ratios"], "no ratio computed"
    names = " ".join(r["name"] for r in res["ratios"])
    assert "hand-written" in names and "reverse-mode" in names and "robjax-tune job" in names
    job = res["job"]  # the tiny default job, cold then warm compilation cache, in fresh processes
    assert set(job["cold"]["iterations_s"]) == {"computed_torque", "pid"}
    assert 0 < job["cold"]["job_s"] < job["cold"]["process_s"] and job["warm"]["precompile_s"] > 0
    for r in res["ratios"]:
        assert r["value"] is not None and math.isfinite(r["value"]) and r["value"] > 0, r
    assert "| ratio | value | target | met |" in (tmp_path / "bench_t.md").read_text()
