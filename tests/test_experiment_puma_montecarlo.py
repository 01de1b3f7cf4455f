"""experiments/puma_montecarlo.py --quick: files, tuned beats analytic on CVaR (computed torque),
stable fractions in [0, 1], and an interrupted study resumes without recomputing its chunks."""
import os

import pytest

from _shared import run_experiment

FILES = ("histograms.png", "summary.md", "summary.json", "manifest.json")


def _run(out, *extra):
    return run_experiment("puma_montecarlo.py", out, "--quick", *extra, timeout=400)


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    out = tmp_path_factory.mktemp("puma_mc")
    stdout, summary = _run(out)
    return out, stdout, summary


def test_files_and_table(first):
    out, stdout, s = first
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    with open(out / "histograms.png", "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]
    assert (out / "summary.md").read_text().strip() in stdout
    chunks = sorted(os.listdir(out / "chunks"))
    assert chunks == [f"chunk_{i:05d}.npz" for i in range(s["chunks"]["n"])] and len(chunks) >= 2
    assert (out / "tuned" / "computed_torque.json").is_file()


def test_tuned_beats_analytic_and_fractions(first):
    _, _, s = first
    labs = s["labels"]
    assert labs["computed_torque.tuned"]["goals"]["rms"]["cvar90"] < labs["computed_torque.analytic"]["goals"]["rms"]["cvar90"]
    for lab, d in labs.items():
        assert 0.0 <= d["stable_fraction"] <= 1.0, lab
        assert d["n"] == s["settings"]["samples"]
        for g in d["goals"].values():
            assert g["mean"] <= g["cvar90"] <= g["worst"]


def test_resume_skips_completed_chunks(first):
    out, _, s0 = first
    n = s0["chunks"]["n"]
    chunk_dir = out / "chunks"
    kept = {p: (chunk_dir / p).stat().st_mtime_ns for p in sorted(os.listdir(chunk_dir))[: n // 2]}
    for i in range(n // 2, n):  # as if the run had been killed after the first half
        os.unlink(chunk_dir / f"chunk_{i:05d}.npz")
    os.unlink(out / "summary.json")
    _, s1 = _run(out)
    assert s1["chunks"]["reused_this_run"] == list(range(n // 2))
    assert s1["chunks"]["computed_this_run"] == list(range(n // 2, n))
    assert s1["chunks"]["computations_total"] == n + (n - n // 2)
    assert s1["tuning"]["computed_torque"]["reused"]  # the tuned gains were not tuned again
    for p, t in kept.items():
        assert (chunk_dir / p).stat().st_mtime_ns == t, p
    assert s1["labels"] == s0["labels"]  # same plants, same noise, same numbers
