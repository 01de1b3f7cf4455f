"""experiments/reverse_profile.py on a small problem: every loop of the forward loss and of
its loss + gradient is profiled, compiled and in the jaxpr, with counts that add up."""
import pytest

from _shared import run_experiment

STEPS = 20


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    out = tmp_path_factory.mktemp("reverse_profile")
    _, s = run_experiment("reverse_profile.py", out, "--plant", "planar2", "--samples", "2",
                          "--steps", str(STEPS), "--controllers", "pid", timeout=300)
    s["md"] = (out / "summary.md").read_text()
    return s


def test_every_loop_profiled(summary):
    (r,) = summary["results"]
    assert r["controller"] == "pid" and r["samples"] == 2 and r["steps"] == STEPS
    # the time loop, with the RK4 stage loop inside it; the reverse pass runs the time loop
    # twice (forward, storing the residuals, then backward)
    for key, time_loops in (("forward", 1), ("reverse", 2)):
        hlo = r[key]["hlo"]
        assert sum(row["trip"] == STEPS for row in hlo) == time_loops, hlo
        assert sum(row["trip"] == 4 for row in hlo) >= time_loops, hlo
        assert sum(row["length"] == STEPS for row in r[key]["jaxpr"]) == time_loops
        for row in hlo:
            assert row["multiply"] >= 0 and row["fusions"] >= len(row["largest"])
            assert row["largest"] == sorted(row["largest"], reverse=True)
            assert all(m <= row["multiply"] for m in row["largest"])
        # every loop's arithmetic is counted: the RK4 stage of a 2-link does work
        assert max(row["multiply"] for row in hlo if row["trip"] == 4) > 10


def test_markdown_has_a_row_per_loop(summary):
    (r,) = summary["results"]
    rows = sum(len(r[k][src]) for k in ("forward", "reverse") for src in ("hlo", "jaxpr"))
    assert rows >= 6
    assert sum(line.startswith("| pid |") for line in summary["md"].splitlines()) == rows
