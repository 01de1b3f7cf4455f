"""experiments/run_all.py: discovery (--list), one real quick experiment (--only seed_loops
--quick writes run_all.json with status ok) and, on a folder of stand-in scripts that import
nothing heavy, a failing one not stopping the rest (exit 1, the table, run_all.json)."""
import importlib.util
import json
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXPERIMENTS = os.path.join(ROOT, "experiments")
RUN_ALL = os.path.join(EXPERIMENTS, "run_all.py")
_spec = importlib.util.spec_from_file_location("run_all", RUN_ALL)
run_all = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(run_all)


def _run(*argv, timeout=60):
    return subprocess.run([sys.executable, RUN_ALL, *argv], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _listed(stdout):
    return {ln.split()[0][:-3]: ln for ln in stdout.splitlines() if ln.strip()}


def test_list_prints_every_experiment_script():
    p = _run("--list")
    assert p.returncode == 0, p.stderr
    listed = _listed(p.stdout)
    for fn in sorted(os.listdir(EXPERIMENTS)):  # every script with a main(argv) and an --out option
        name, ext = os.path.splitext(fn)
        if ext != ".py" or name == "run_all":
            continue
        src = open(os.path.join(EXPERIMENTS, fn), encoding="utf-8").read()
        if re.search(r"^def main\(\s*argv", src, re.M) and re.search(r"add_argument\(\s*[\"']--out[\"']", src):
            if name in run_all.HELPERS:
                assert name not in listed, name
            else:
                assert name in listed and f"--out experiments/out/{name}" in listed[name], name
    for name in run_all.EXPECTED:  # the README's experiments: each listed, as run, skipped or missing
        assert name in listed, name
    assert not set(listed) & set(run_all.HELPERS)
    everything = _listed(_run("--list", "--all", "--quick").stdout)
    present = [n for n in run_all.HELPERS if os.path.exists(os.path.join(EXPERIMENTS, n + ".py"))]
    assert set(present) <= set(everything)
    if "seed_loops" in everything:
        assert everything["seed_loops"].rstrip().endswith("--quick")
    bad = _run("--only", "no_such_experiment")
    assert bad.returncode == 2 and "no_such_experiment" in bad.stderr and "Traceback" not in bad.stderr


def test_only_seed_loops_quick_writes_run_all_json(tmp_path):
    p = _run("--only", "seed_loops", "--quick", "--out-root", str(tmp_path), timeout=300)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-4000:]
    with open(tmp_path / "run_all.json") as f:
        doc = json.load(f)
    assert doc["quick"] and doc["failed"] == [] and len(doc["results"]) == 1
    row = doc["results"][0]
    assert row["name"] == "seed_loops" and row["status"] == "ok" and row["returncode"] == 0 and row["wall_s"] > 0
    assert "--quick" in row["command"]
    assert (tmp_path / "seed_loops" / "summary.json").is_file()  # the experiment wrote into OUT_ROOT/NAME
    assert (tmp_path / "run_all_logs" / "seed_loops.log").is_file()
    assert not [n for n in os.listdir(tmp_path) if n.endswith(".tmp")]
    table = p.stdout[p.stdout.index("script"):]
    assert re.search(r"experiments/seed_loops\.py\s+ok\s+\d+\.\d", table), table


STANDIN = '''import argparse, os, sys
def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out")
    ap.add_argument("{quick}", action="store_true")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    print("hello from {name}")
    {body}
if __name__ == "__main__":
    sys.exit(main())
'''


def test_a_failing_experiment_does_not_stop_the_rest(tmp_path):
    folder = tmp_path / "exp"
    folder.mkdir()
    (folder / "a_fails.py").write_text(STANDIN.format(name="a", quick="--quick", body="raise SystemExit(3)"))
    (folder / "b_ok.py").write_text(STANDIN.format(name="b", quick="--small",
                                                   body="open(os.path.join(a.out, 'x'), 'w').write('1')"))
    (folder / "c_no_out.py").write_text("def main(argv=None):\n    pass\n")
    (folder / "d_broken.py").write_text("def main(argv=None:\n")
    (folder / "_helper.py").write_text("X = 1\n")
    (folder / "util.py").write_text("def f():\n    return 1\n")
    out = tmp_path / "out"
    listed = _listed(_run("--list", "--experiments", str(folder)).stdout)
    assert sorted(listed) == ["a_fails", "b_ok", "c_no_out", "d_broken"]
    p = _run("--quick", "--experiments", str(folder), "--out-root", str(out))
    assert p.returncode == 1, p.stdout + p.stderr
    with open(out / "run_all.json") as f:
        doc = json.load(f)
    status = {r["name"]: r["status"] for r in doc["results"]}
    assert status == {"a_fails": "failed", "b_ok": "ok", "c_no_out": "skipped", "d_broken": "failed"}
    assert doc["failed"] == ["a_fails", "d_broken"]
    assert (out / "b_ok" / "x").read_text() == "1"  # run after the failure, with its quick flag (--small)
    assert "--small" in doc["results"][1]["command"] and "--quick" in doc["results"][0]["command"]
    assert "hello from a" in (out / "run_all_logs" / "a_fails.log").read_text()
    table = p.stdout[p.stdout.rindex("script"):]
    for name, st in status.items():
        assert re.search(rf"{name}\.py\s+{st}\b", table), (name, table)
