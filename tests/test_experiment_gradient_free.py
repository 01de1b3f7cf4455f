"""experiments/gradient_vs_gradient_free.py --quick: files, finite numbers, the gradient reaches a
lower loss than random search at equal rollouts, every method scored on the same objective."""
import math
import os

import numpy as np
import pytest

from _shared import run_experiment_once

METHODS = ("adam", "lbfgs", "cma-es", "random", "optuna")


@pytest.fixture(scope="module")
def run(tmp_path_factory, worker_id):
    return run_experiment_once(tmp_path_factory, worker_id, "gradient_vs_gradient_free.py", "--quick", timeout=400)


def test_files(run):
    out, stdout, _ = run
    for name in ("convergence.png", "summary.md", "summary.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]
    assert (out / "summary.md").read_text().strip() in stdout


def test_numbers_finite_and_same_objective(run):
    _, _, s = run
    assert s["settings"]["n_free"] == 9
    for m in METHODS:
        t, c = s["methods"][m], s["curves"][m]
        for k in ("final_train", "final_heldout", "wall_s", "compile_s"):
            assert math.isfinite(t[k]), (m, k)
        assert all(math.isfinite(v) for v in c["train"]), m
        assert t["record_mismatch"] < 1e-8, m  # its own record equals the common rescoring
        assert t["final_train"] <= s["design_train"] * (1 + 1e-12), m  # never worse than the start
        if m not in ("adam", "lbfgs"):
            assert t["rollouts"] <= s["settings"]["budget"], m


def test_gradient_beats_random_at_equal_rollouts(run):
    _, _, s = run
    a, r = s["curves"]["adam"], s["curves"]["random"]
    budget = r["rollouts"][-1]
    adam_at = np.asarray(a["train"])[np.asarray(a["rollouts"]) <= budget][-1]
    assert adam_at < r["train"][-1]
