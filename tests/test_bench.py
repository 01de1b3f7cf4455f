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
    assert "state_bound=None" in names  # the unguarded rollout beside the hand loop
    assert res["unguarded"] and all(not r["guarded"] and r["env_steps_per_s"] > 0 for r in res["unguarded"])
    job = res["job"]  # the tiny default job, cold then warm compilation cache, in fresh processes
    assert set(job["cold"]["iterations_s"]) == {"computed_torque", "pid"}
    assert 0 < job["cold"]["job_s"] < job["cold"]["process_s"] and job["warm"]["precompile_s"] > 0
    for r in res["ratios"]:
        assert r["value"] is not None and math.isfinite(r["value"]) and r["value"] > 0, r
    assert "| ratio | value | target | met |" in (tmp_path / "bench_t.md").read_text()


def test_launch_count_multiplies_loop_bodies_by_trip_counts():
    """bench.launch_count: a scan's body kernels count once per iteration, nested loops
    multiply out, so doubling a horizon adds exactly T x (kernels per iteration)."""
    import jax
    import jax.numpy as jnp

    from robjax import bench

    def rollout(T, inner):
        def step(c, _):
            c = jax.lax.scan(lambda a, _: (jnp.sin(a) * 1.5 + jnp.cos(a), None), c, None, length=inner)[0]
            return jnp.tanh(c) + c[::-1], jnp.sum(c)
        return jax.jit(lambda x: jax.lax.scan(step, x, None, length=T))

    x = jnp.linspace(0.0, 1.0, 64)
    counts = {}
    for T, inner in ((10, 3), (20, 3), (10, 6)):
        r = bench.launch_count(rollout(T, inner).lower(x).compile().as_text())
        counts[T, inner] = r
        outer = [lp for lp in r["loops"] if lp["depth"] == 0]
        assert len(outer) == 1 and outer[0]["trip_count"] == T
    row = counts[10, 3]["loops"][0]
    per = row["kernels_per_iteration"] + row["condition_kernels"]
    assert row["kernels_per_iteration"] >= 2 and counts[20, 3]["launches"] - counts[10, 3]["launches"] == 10 * per
    assert counts[10, 6]["launches"] > counts[10, 3]["launches"]  # the inner loop multiplies out
