"""Regenerate every experiment with one command.

    python experiments/run_all.py [--quick] [--only NAME[,NAME...]] [--all] [--list]
                                  [--force] [--timeout S] [--out-root DIR]

Discovery reads each ``experiments/*.py`` with ``ast`` (nothing is imported): an experiment
is a script with a top-level ``main(argv...)`` whose argparse declares ``--out``.  The
helpers (``HELPERS``: HLO dumps, the sharding and checkpoint-memory measurements, the RX-60
fit) are left out unless ``--all`` is given or ``--only`` names them.  A script with a
``main(argv)`` but no ``--out`` option is listed as *skipped* (it would write outside
``--out-root``), one that does not parse is run anyway (and fails, with its error in the
log), and a script of ``EXPECTED`` not yet in the folder is listed as *missing*; neither
counts as a failure.

Each experiment runs in its own subprocess (from the repository root) as
``python experiments/NAME.py --out OUT_ROOT/NAME``, plus its quick flag under ``--quick``
(``--quick``, or ``--small`` where that is the script's name for it) and ``--force`` under
``--force`` where the script takes it; its stdout and stderr go to
``OUT_ROOT/run_all_logs/NAME.log``.  A failing (or timed-out) one does not stop the rest.
At the end a table (script, status, wall s) is printed and ``OUT_ROOT/run_all.json`` is
written atomically (temporary file, then ``os.replace``; also after every script, so an
interrupted run leaves what was done).  Exit status: 0, 1 if any experiment failed or timed
out, 2 for a bad option, 130 on Ctrl-C.
"""
from __future__ import annotations

import argparse
import ast
import datetime
import os
import platform
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:  # loaded by file path (the tests), not run as a script
    sys.path.append(HERE)
from _common import ROOT, write_json  # noqa: E402

OUT_ROOT = os.path.join(HERE, "out")
# the experiments of the README, in the order they are run; others found are run after them
EXPECTED = ("seed_loops", "pid_stability_map", "melchiorri", "taghirad", "rx60_paper", "cartesian_parallel", "puma_montecarlo",
            "gradient_vs_gradient_free", "learning_puma", "tune_robust", "tune_textbook")
HELPERS = ("gpu_hlo_dump", "sharding_overhead", "fit_rx60", "checkpoint_memory", "reverse_profile")
QUICK_FLAGS = ("--quick", "--small")
FAILED = ("failed", "timeout", "interrupted")


# ----------------------------------------------------------------------------- discovery
def inspect_script(path: str) -> dict:
    """What a script offers, read from its source: ``main`` (a top-level ``main`` taking
    arguments), ``options`` (the ``--flags`` of its ``add_argument`` calls), ``error``."""
    try:
        with open(path, encoding="utf-8") as f:
            tree = ast.parse(f.read(), path)
    except (OSError, SyntaxError, ValueError) as e:
        return dict(main=None, options=set(), error=f"{type(e).__name__}: {e}")
    main = any(isinstance(n, ast.FunctionDef) and n.name == "main"
               and (n.args.posonlyargs or n.args.args or n.args.vararg) for n in tree.body)
    options = {a.value for n in ast.walk(tree)
               if isinstance(n, ast.Call) and getattr(n.func, "attr", None) == "add_argument"
               for a in n.args if isinstance(a, ast.Constant) and isinstance(a.value, str) and a.value.startswith("--")}
    return dict(main=main, options=options, error=None)


def discover(folder: str = HERE, expected=EXPECTED) -> list[dict]:
    """Every experiment of ``folder`` (helpers included, marked), EXPECTED order first:
    dicts of name, script, helper, options, status ("run", "skipped", "missing") and note."""
    found = {}
    for fn in sorted(os.listdir(folder)):
        name, ext = os.path.splitext(fn)
        if ext != ".py" or name.startswith("_") or name == "run_all":
            continue
        info = inspect_script(os.path.join(folder, fn))
        if info["error"] is None and not info["main"] and name not in expected and name not in HELPERS:
            continue  # a module, not a script
        e = dict(name=name, script=os.path.join(folder, fn), helper=name in HELPERS, options=info["options"],
                 status="run", note="")
        if info["error"] is not None:
            e["note"] = f"does not parse ({info['error']}); run anyway"
        elif not info["main"]:
            e["status"], e["note"] = "skipped", "no main(argv)"
        elif "--out" not in info["options"]:
            e["status"], e["note"] = "skipped", "no --out option"
        found[name] = e
    order = [n for n in expected if n in found] + sorted(n for n in found if n not in expected and n not in HELPERS)
    order += [n for n in HELPERS if n in found]
    out = [found[n] for n in order]
    out += [dict(name=n, script=os.path.join(folder, n + ".py"), helper=False, options=set(), status="missing",
                 note="not written yet") for n in expected if n not in found]
    return out


def select(experiments: list[dict], only=None, everything: bool = False) -> list[dict]:
    """The experiments to run: ``only`` (names, with or without .py) in that order, or all but
    the helpers (with them under ``everything``).  An unknown name raises ValueError."""
    if not only:
        return [e for e in experiments if everything or not e["helper"]]
    by_name = {e["name"]: e for e in experiments}
    names = [n[:-3] if n.endswith(".py") else n for n in only]
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise ValueError(f"--only: no experiment named {unknown[0]!r} (found: {', '.join(by_name)})")
    return [by_name[n] for n in dict.fromkeys(names)]


def command(e: dict, out_root: str, quick: bool, force: bool) -> tuple[list[str], str]:
    """(argv, note) for one experiment."""
    argv = [sys.executable, e["script"], "--out", os.path.join(out_root, e["name"])]
    note = e["note"]
    if quick:
        flag = next((f for f in QUICK_FLAGS if f in e["options"]), None)
        if flag is not None:
            argv.append(flag)
        elif e["note"] == "":
            note = "no quick option: full run"
    if force and "--force" in e["options"]:
        argv.append("--force")
    return argv, note


# ----------------------------------------------------------------------------- running
def _show(path: str) -> str:
    """A path as printed and recorded: relative to the repository root where it lies under it."""
    if not os.path.isabs(path):
        return path
    rel = os.path.relpath(path, ROOT)
    return path if rel.startswith("..") else rel


def _tail(path: str, n: int = 12) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return "".join(f.readlines()[-n:])
    except OSError:
        return ""


def run_one(e: dict, out_root: str, quick: bool, force: bool, timeout: float | None) -> dict:
    """Run one experiment in a subprocess; its row of run_all.json."""
    row = dict(name=e["name"], script=_show(e["script"]), status=e["status"], wall_s=None,
               returncode=None, command=None, out=None, log=None, note=e["note"])
    if e["status"] != "run":
        return row
    argv, row["note"] = command(e, out_root, quick, force)
    log = os.path.join(out_root, "run_all_logs", e["name"] + ".log")
    os.makedirs(os.path.dirname(log), exist_ok=True)
    row.update(command=[argv[0]] + [_show(a) for a in argv[1:]], out=_show(argv[3]), log=_show(log))
    t0 = time.perf_counter()
    with open(log, "w", encoding="utf-8") as f:
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))
        try:
            row["returncode"] = proc.wait(timeout=timeout)
            row["status"] = "ok" if row["returncode"] == 0 else "failed"
        except subprocess.TimeoutExpired:
            proc.kill()
            row["returncode"] = proc.wait()
            row["status"], row["note"] = "timeout", f"killed after {timeout:g} s"
        except KeyboardInterrupt:  # a terminal's Ctrl-C reached the child too: let it stop, then stop
            try:
                try:
                    row["returncode"] = proc.wait(timeout=5)
                except subprocess.TimeoutExpired:  # (a SIGINT sent to run_all alone)
                    proc.send_signal(signal.SIGINT)
                    row["returncode"] = proc.wait(timeout=30)
            except (KeyboardInterrupt, subprocess.TimeoutExpired):
                proc.kill()
                row["returncode"] = proc.wait()
            row["status"] = "interrupted"
            row["wall_s"] = time.perf_counter() - t0
            raise _Interrupted(row) from None
    row["wall_s"] = time.perf_counter() - t0
    return row


class _Interrupted(Exception):
    def __init__(self, row):
        super().__init__(row["name"])
        self.row = row


def table(rows: list[dict]) -> str:
    """The end-of-run table: script, status, wall s (and a note where there is one)."""
    w = max([len("script")] + [len(r["script"]) for r in rows])
    lines = [f"{'script':<{w}}  {'status':<11}  {'wall s':>8}", f"{'-' * w}  {'-' * 11}  {'-' * 8}"]
    for r in rows:
        wall = "" if r["wall_s"] is None else f"{r['wall_s']:.1f}"
        note = f"  {r['note']}" if r["note"] else ""
        lines.append(f"{r['script']:<{w}}  {r['status']:<11}  {wall:>8}{note}")
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    lines.append(", ".join(f"{v} {k}" for k, v in counts.items()))
    return "\n".join(lines)


def run_all(selected: list[dict], out_root: str, *, quick=False, force=False, timeout=None,
            argv=()) -> tuple[dict, int]:
    """Run every selected experiment in turn (writing run_all.json after each); returns
    (the run_all.json content, exit status)."""
    doc = dict(kind="robjax experiments run_all", argv=list(argv), quick=quick, out_root=out_root,
               started=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
               python=sys.version.split()[0], platform=platform.platform(), wall_s=None, results=[], failed=[])
    path = os.path.join(out_root, "run_all.json")
    os.makedirs(out_root, exist_ok=True)
    t0 = time.perf_counter()
    todo = [e for e in selected if e["status"] == "run"]
    status = 0
    try:
        for e in selected:
            if e["status"] == "run":
                i = todo.index(e) + 1
                print(f"[{i}/{len(todo)}] {_show(e['script'])} ...", flush=True)
            row = run_one(e, out_root, quick, force, timeout)
            doc["results"].append(row)
            if row["status"] in FAILED:
                print(f"    {row['status']} (exit {row['returncode']}); last lines of {row['log']}:", flush=True)
                print("    " + _tail(os.path.join(ROOT, row["log"])).rstrip().replace("\n", "\n    "), flush=True)
            elif row["status"] == "ok":
                print(f"    ok ({row['wall_s']:.1f} s)", flush=True)
            doc["failed"] = [r["name"] for r in doc["results"] if r["status"] in FAILED]
            doc["wall_s"] = time.perf_counter() - t0
            write_json(path, doc)
    except _Interrupted as ie:
        doc["results"].append(ie.row)
        status = 130
    except KeyboardInterrupt:  # between two experiments
        status = 130
    doc["failed"] = [r["name"] for r in doc["results"] if r["status"] in FAILED]
    doc["wall_s"] = time.perf_counter() - t0
    write_json(path, doc)
    print()
    print(table(doc["results"]))
    print(f"wrote {_show(path)}")
    return doc, status or (1 if doc["failed"] else 0)


# ----------------------------------------------------------------------------- command line
def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="run_all.py", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="each experiment's quick version (--quick or --small)")
    p.add_argument("--only", action="append", metavar="NAME[,NAME]",
                   help="run only these (repeat, or comma-separated; helpers allowed)")
    p.add_argument("--all", action="store_true", help=f"also the helpers ({', '.join(HELPERS)})")
    p.add_argument("--list", action="store_true", help="print the experiments found and exit")
    p.add_argument("--force", action="store_true", help="pass --force to the experiments that take it")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="per-experiment limit (s)")
    p.add_argument("--out-root", default=OUT_ROOT,
                   help="each experiment writes OUT_ROOT/NAME (default experiments/out)")
    p.add_argument("--experiments", default=HERE, help=argparse.SUPPRESS)  # another folder of scripts (tests)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    folder = os.path.abspath(args.experiments)
    expected = EXPECTED if folder == HERE else ()
    only = [n.strip() for o in args.only or () for n in o.split(",") if n.strip()]
    try:
        if args.timeout is not None and not args.timeout > 0:
            raise ValueError(f"--timeout: must be positive, got {args.timeout:g}")
        selected = select(discover(folder, expected), only, args.all)
    except (OSError, ValueError) as e:
        print(f"run_all.py: error: {e}", file=sys.stderr)
        return 2
    out_root = os.path.abspath(args.out_root)
    if args.list:
        w = max([0] + [len(e["name"]) + 3 for e in selected])
        for e in selected:
            if e["status"] == "run":
                cmd, note = command(e, out_root, args.quick, args.force)
                what = " ".join(_show(a) for a in cmd[2:])
                what += f"  ({note})" if note else ""
            else:
                what = f"{e['status']}: {e['note']}"
            print(f"{e['name'] + '.py':<{w}}  {what}")
        return 0
    _, status = run_all(selected, out_root, quick=args.quick, force=args.force, timeout=args.timeout,
                        argv=sys.argv[1:] if argv is None else argv)
    return status


if __name__ == "__main__":
    sys.exit(main())
