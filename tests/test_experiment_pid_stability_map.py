"""experiments/pid_stability_map.py --quick: a (K_P, K_I) grid of PID rollouts in one
whole-horizon kernel call (batched gains) reproduces the Routh region of lecture 10 /
taghirad ch. 6 point by point, the rollouts are the discrete loop's recursion, and that
loop's stability edge is the Routh bound itself."""
import os

import pytest

from _shared import run_experiment_once


@pytest.fixture(scope="module")
def run(tmp_path_factory, worker_id):
    return run_experiment_once(tmp_path_factory, worker_id, "pid_stability_map.py", "--quick", timeout=300)


def test_files_exist(run):
    out, stdout, _ = run
    for name in ("pid_stability_map.png", "summary.md", "summary.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]
    assert (out / "summary.md").read_text().strip() in stdout


def test_rollouts_reproduce_the_routh_region(run):
    _, _, s = run
    assert s["points"] == 256 and s["mass_matrix"] == pytest.approx(0.5, rel=1e-12)  # lecture 10's M
    assert s["counted"] >= 0.95 * s["points"]  # few left out as marginal or too slow for the windows
    assert s["agree_routh"] == s["counted"] and s["agree_discrete"] == s["counted"]
    assert 0 < s["stable_points"] < s["points"]  # the grid straddles the boundary
    assert s["routh_vs_discrete"] == 0
    # the rollout is the discrete loop x_{k+1} = A x_k, and its decay rate is ln(rho) / h
    assert s["recursion_max_rel"] < 1e-7
    assert s["rate_median_abs_err"] < 0.02
    # semi-implicit Euler with the PID core keeps the continuous Routh edge K_I = (b + K_D) K_P / M
    assert s["edge_discrete_vs_routh_max_rel"] < 1e-9
    assert s["edge_columns"] >= 10 and s["edge_sim_vs_discrete_max_rel"] < 0.05
    assert s["timing"]["kernel_vs_simulate_max_rel_q"] < 1e-9
