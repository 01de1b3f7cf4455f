"""robjax-montecarlo (tuning.montecarlo): chunks are written as the study goes, --resume
computes only the missing ones, and the summary / CVaR table / histogram are written."""
import json
import os

from tuning import cli, montecarlo

TINY = """plant = "single_joint"
controller = "pd"
uncertainty = "M=scale:0.8:1.2,b=scale:0.5:2.0"
samples = 4
heldout = 4
iters = 2
[trajectory]
q0 = 0.0
qf = 1.0
duration = 0.5
dt = 0.01
steps = 40
"""


def test_chunks_written_as_it_goes_and_resume(tmp_path, capsys):
    cfg = tmp_path / "t.toml"
    cfg.write_text(TINY)
    run_dir = str(tmp_path / "run")
    assert cli.tune_main([str(cfg), "--out", run_dir]) == 0
    gains = os.path.join(run_dir, "result.json")
    mc = str(tmp_path / "mc")
    chunks = os.path.join(mc, "chunks")
    seen = []
    first_pass = True

    def on_chunk(i, path):  # when chunk i is reported it is on disk, the later ones are not
        assert os.path.exists(path)
        if first_pass:
            assert not os.path.exists(os.path.join(chunks, f"chunk_{i + 1:05d}.npz"))
        with open(os.path.join(mc, "manifest.json")) as f:
            assert i in json.load(f)["completed"]
        seen.append(i)

    base = dict(gains=gains, samples=10, chunk=4, out=mc)
    s1 = montecarlo.run(dict(base), on_chunk=on_chunk)
    assert seen == [0, 1, 2]
    assert set(s1["labels"]) == {"pd.analytic", "pd.tuned"}
    for d in s1["labels"].values():
        assert d["n"] == 10 and 0.0 <= d["stable_fraction"] <= 1.0 and "cvar" in d
    table = open(os.path.join(mc, "cvar.md")).read()
    assert "| pd.tuned | 10 |" in table and "CVaR" in table
    assert os.path.getsize(os.path.join(mc, "histograms.png")) > 0

    # an interrupted study: chunk 1 missing; resume recomputes it alone
    mtimes = {i: os.stat(os.path.join(chunks, f"chunk_{i:05d}.npz")).st_mtime_ns for i in (0, 2)}
    os.unlink(os.path.join(chunks, "chunk_00001.npz"))
    seen.clear()
    first_pass = False
    assert cli.montecarlo_main(["--gains", gains, "--samples", "10", "--chunk", "4", "--out", mc]) == 2
    assert "--resume" in capsys.readouterr().err
    s2 = montecarlo.run(dict(base, resume=True), on_chunk=on_chunk)
    assert seen == [1]
    with open(os.path.join(mc, "manifest.json")) as f:
        m = json.load(f)
    assert m["computations"] == 4 and m["completed"] == [0, 1, 2]
    for i, t in mtimes.items():
        assert os.stat(os.path.join(chunks, f"chunk_{i:05d}.npz")).st_mtime_ns == t
    assert s2["labels"] == s1["labels"]  # same samples, same numbers
    # resuming with a different study is refused, naming the key
    rc = cli.montecarlo_main(["--gains", gains, "--samples", "12", "--chunk", "4", "--out", mc, "--resume"])
    assert rc == 2 and "samples" in capsys.readouterr().err
