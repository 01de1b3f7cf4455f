"""robjax-tune / robjax-montecarlo command lines (tuning.cli, tuning.config): a fuzz of bad
inputs (exit 2, one line on stderr, never a traceback), SIGKILL or Ctrl-C (exit 130, one line)
mid-run + --resume giving bitwise the uninterrupted gains, and the default job's configuration
and a tiny override of it."""
import fcntl
import json
import os
import pickle
import signal
import subprocess
import sys
import time

import pytest

from tuning import cli, config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUNE = os.path.join(ROOT, "scripts", "robjax_tune.py")
TINY = """plant = "single_joint"
controller = "pd"
uncertainty = "M=scale:0.8:1.2,b=scale:0.5:2.0"
samples = 4
heldout = 4
iters = {iters}
[trajectory]
q0 = 0.0
qf = 1.0
duration = 0.5
dt = 0.01
steps = 60
[tuning]
checkpoint_every = 1
"""


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def _bad_cases(tmp_path):
    """(argv, word the one-line message must contain)."""
    out = str(tmp_path / "o")
    blocker = _write(tmp_path, "afile", "x")
    done = tmp_path / "done"
    done.mkdir()
    (done / "result.json").write_text("{}")
    tiny = _write(tmp_path, "tiny.toml", TINY.format(iters=2))
    w = lambda name, text: _write(tmp_path, name, text)  # noqa: E731
    return [
        ([w("m1.toml", "samples = [1,\n")], "malformed TOML"),
        ([w("m2.toml", "plant = rx60\n")], "malformed TOML"),
        ([w("t1.toml", 'samples = "ten"\n')], "samples"),
        ([w("t2.toml", "iters = 2.5\n")], "iters"),
        ([w("t3.toml", "resume = 1\n")], "resume"),
        ([w("t4.toml", "[trajectory]\ndt = \"fast\"\n")], "trajectory.dt"),
        ([w("t5.toml", "trajectory = 3\n")], "trajectory"),
        ([w("u1.toml", "smaples = 3\n")], "smaples"),
        ([w("u2.toml", "[tuning]\nlearning_rate = 0.1\n")], "tuning.learning_rate"),
        ([w("r1.toml", "[tuning]\nrisk_alpha = 1.0\n")], "tuning.risk_alpha"),
        ([w("g1.toml", "[tuning]\ngradient = \"backward\"\n")], "tuning.gradient"),
        ([w("r2.toml", "[trajectory]\ndt = 0\n")], "trajectory.dt"),
        ([tiny, "--samples", "-3", "--out", out], "samples"),
        ([tiny, "--samples", "three"], "--samples"),
        ([tiny, "--iters", "-1", "--out", out], "iters"),
        ([tiny, "--plant", "r2d2", "--out", out], "plant"),
        ([tiny, "--controller", "pid,fuzzy", "--out", out], "controller"),
        ([tiny, "--backend", "gpu", "--out", out], "backend"),
        ([tiny, "--uncertainty", "mass", "--out", out], "uncertainty"),
        ([tiny, "--uncertainty", "M=wiggle:0:1", "--out", out], "uncertainty"),
        ([tiny, "--uncertainty", "M=scale:a:b", "--out", out], "uncertainty"),
        ([tiny, "--uncertainty", "M=scale:1.3:0.7", "--out", out], "uncertainty"),
        ([tiny, "--uncertainty", "M=scale:0:2", "--out", out], "uncertainty"),  # reaches 0
        ([tiny, "--uncertainty", "link_mass=scale:0.7:1.3", "--out", out], "uncertainty"),  # not a field
        ([tiny, "--plant", "planar2", "--backend", "mjx", "--uncertainty", "a=scale:0.9:1.1", "--out", out],
         "uncertainty"),  # a DH length: no MJX counterpart
        ([tiny, "--devices", "64", "--out", out], "devices"),
        ([w("q.toml", TINY.format(iters=2).replace("q0 = 0.0", "q0 = [0.0, 1.0]")), "--out", out], "trajectory.q0"),
        ([str(tmp_path / "missing.toml")], "no such file"),
        ([str(tmp_path)], "directory"),
        ([tiny, "--out", os.path.join(blocker, "sub")], "out"),  # unwritable (under a file)
        ([tiny, "--out", str(done)], "--force"),  # existing output
        ([tiny, "--resume", "--force", "--out", out], "resume"),
        ([tiny, "--frobnicate"], "frobnicate"),
        ([tiny, "extra.toml"], "unrecognized"),
    ]


def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # hermetic: the default out/ of the working directory is not ours
    cases = _bad_cases(tmp_path)
    assert len(cases) >= 15
    for argv, word in cases:
        rc = cli.tune_main(argv)
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2, (argv, err)
        assert len(lines) == 1, (argv, err)
        assert "Traceback" not in err and word in lines[0], (argv, lines[0])
        assert lines[0].startswith("robjax-tune: error: ")
    assert not os.path.exists(tmp_path / "o" / "result.json")


@pytest.mark.parametrize("argv, word", [
    ([], "gains"),
    (["--gains", "nope.json"], "no such file"),
    (["--gains", "{cfg}"], "not JSON"),
    (["--gains", "{json}"], "not a robjax-tune"),
    (["--gains", "{json}", "--chunk", "0"], "chunk"),
    (["--gains", "{json}", "--samples", "-1"], "samples"),
])
def test_montecarlo_bad_inputs(tmp_path, capsys, argv, word):
    cfg = _write(tmp_path, "c.toml", "a = 1\n")
    js = _write(tmp_path, "r.json", json.dumps({"kind": "other"}))
    argv = [a.format(cfg=cfg, json=js) for a in argv]
    rc = cli.montecarlo_main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and word in err and "Traceback" not in err


def test_subprocess_bad_config_one_line(tmp_path):
    bad = _write(tmp_path, "bad.toml", "samples = -4\n")
    p = subprocess.run([sys.executable, TUNE, bad], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "samples" in p.stderr and "Traceback" not in p.stderr


# ----------------------------------------------------------------------------- kill + resume
KILL_ITERS = 400


def _tuned(out):
    with open(os.path.join(out, "result.json")) as f:
        return json.load(f)["controllers"]["pd"]["tuned"]["gains"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory, worker_id):
    """The uninterrupted run the interrupted ones must match: (config path, tuned gains).  Made
    once for all pytest-xdist workers, in the folder they share, under a file lock."""
    shared = tmp_path_factory.getbasetemp() if worker_id == "master" else tmp_path_factory.getbasetemp().parent
    folder = shared / "cli_kill_reference"
    cfg, out = str(folder / "k.toml"), str(folder / "ref")
    with open(shared / "cli_kill_reference.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not os.path.exists(os.path.join(out, "result.json")):  # written last, atomically
            folder.mkdir(exist_ok=True)
            _write(folder, "k.toml", TINY.format(iters=KILL_ITERS))
            assert cli.tune_main([cfg, "--out", out, "--force"]) == 0
    return cfg, _tuned(out)


def _start_and_wait(cfg, out, stderr=subprocess.DEVNULL, min_it=10):
    """robjax-tune in a subprocess (Ctrl-C raising KeyboardInterrupt even where the parent
    ignores SIGINT, as a background job does; no progress bar): returns it, once its
    checkpoint is past ``min_it`` iterations, and that iteration."""
    ckpt = os.path.join(out, "pd", "checkpoint", "tune_state.pkl")
    boot = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')")
    proc = subprocess.Popen([sys.executable, "-c", boot, TUNE, cfg, "--out", out], stdout=subprocess.DEVNULL,
                            stderr=stderr, env=dict(os.environ, TQDM_DISABLE="1"))
    it, deadline = 0, time.time() + 150
    while time.time() < deadline and proc.poll() is None:
        if os.path.exists(ckpt):
            try:
                with open(ckpt, "rb") as f:
                    it = pickle.load(f)["it"]
            except (EOFError, pickle.UnpicklingError, OSError):
                it = 0
            if it >= min_it:
                break
        time.sleep(0.01)
    return proc, it, ckpt


def test_sigkill_then_resume_gives_the_uninterrupted_gains(tmp_path, reference):
    cfg, ref_gains = reference
    kill_out = str(tmp_path / "kill")
    proc, it, _ = _start_and_wait(cfg, kill_out)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 10 <= it < KILL_ITERS, f"killed at iteration {it}"
    assert not os.path.exists(os.path.join(kill_out, "result.json"))
    assert cli.tune_main([cfg, "--out", kill_out]) == 2  # existing output, no --resume/--force
    assert cli.tune_main([cfg, "--out", kill_out, "--resume"]) == 0
    assert _tuned(kill_out) == ref_gains  # bitwise (floats round-trip through JSON)
    with open(os.path.join(kill_out, "result.json")) as f:
        assert json.load(f)["controllers"]["pd"]["solver"]["iterations_run"] == KILL_ITERS


def test_ctrl_c_exits_130_keeps_the_checkpoint_and_resume_gives_the_uninterrupted_gains(tmp_path, reference):
    cfg, ref_gains = reference
    out = str(tmp_path / "int")
    with open(tmp_path / "stderr.txt", "w") as err_file:
        proc, it, ckpt = _start_and_wait(cfg, out, stderr=err_file)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=120)
    err = (tmp_path / "stderr.txt").read_text()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert 10 <= it < KILL_ITERS, f"interrupted at iteration {it}"
    assert rc == 130, err[-4000:]
    assert "Traceback" not in err and len(lines) == 1, err[-4000:]
    assert lines[0] == (f"robjax-tune: interrupted; the checkpoint in {os.path.join(out, 'pd', 'checkpoint')} "
                        "is kept: rerun with --resume to continue")
    with open(ckpt, "rb") as f:
        st = pickle.load(f)
    assert it <= st["it"] < KILL_ITERS and len(st["history"]) == st["it"]  # the half-done iteration dropped
    assert not os.path.exists(ckpt + ".tmp") and not os.path.exists(os.path.join(out, "result.json"))
    assert cli.tune_main([cfg, "--out", out, "--resume"]) == 0
    assert _tuned(out) == ref_gains  # bitwise


def test_ctrl_c_mid_iteration_drops_it(tmp_path, reference, capsys, monkeypatch):
    """Ctrl-C half-way through iteration 15 (its rollouts counted, its history not yet
    written), checkpoints every 5: the checkpoint written is iteration 14's, and --resume
    matches the reference bitwise, rollout count included."""
    from tuning import solver
    ref_cfg, ref_gains = reference
    cfg = _write(tmp_path, "every5.toml", TINY.format(iters=KILL_ITERS).replace("checkpoint_every = 1",
                                                                               "checkpoint_every = 5"))
    out = str(tmp_path / "mid")
    real, calls = solver._gains_lists, []

    def ctrl_c_in_iteration_15(gains):
        calls.append(1)
        if len(calls) == 15:
            raise KeyboardInterrupt
        return real(gains)

    monkeypatch.setattr(solver, "_gains_lists", ctrl_c_in_iteration_15)
    assert cli.tune_main([cfg, "--out", out]) == 130
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert lines[-1].startswith("robjax-tune: interrupted; the checkpoint in ") and "--resume" in lines[-1]
    with open(os.path.join(out, "pd", "checkpoint", "tune_state.pkl"), "rb") as f:
        st = pickle.load(f)
    assert st["it"] == 14 and len(st["history"]) == 14 and st["rollouts"] == 14 * 4  # 4 training samples
    monkeypatch.setattr(solver, "_gains_lists", real)
    assert cli.tune_main([cfg, "--out", out, "--resume"]) == 0
    assert _tuned(out) == ref_gains
    with open(os.path.join(out, "result.json")) as f, \
            open(os.path.join(os.path.dirname(ref_cfg), "ref", "result.json")) as g:
        assert json.load(f)["controllers"]["pd"]["solver"]["rollouts"] == \
            json.load(g)["controllers"]["pd"]["solver"]["rollouts"]


def test_montecarlo_ctrl_c_exits_130_keeps_the_chunks(tmp_path, reference, capsys, monkeypatch):
    from tuning import montecarlo
    cfg, _ = reference
    gains = os.path.join(os.path.dirname(cfg), "ref", "result.json")
    mc = str(tmp_path / "mc")
    save, calls = montecarlo._save_npz, []

    def ctrl_c_in_chunk_1(path, arrays):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt
        save(path, arrays)

    monkeypatch.setattr(montecarlo, "_save_npz", ctrl_c_in_chunk_1)
    argv = ["--gains", gains, "--samples", "8", "--chunk", "4", "--out", mc, "--devices", "1"]
    assert cli.montecarlo_main(argv) == 130
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]  # the message after the closed progress bar
    assert "Traceback" not in err and sum("robjax-montecarlo" in ln for ln in lines) == 1
    assert lines[-1] == (f"robjax-montecarlo: interrupted; 1 of 2 chunks in {os.path.join(mc, 'chunks')} "
                         "are kept: rerun with --resume to continue")
    assert sorted(os.listdir(os.path.join(mc, "chunks"))) == ["chunk_00000.npz"]
    assert cli.montecarlo_main(argv + ["--resume"]) == 0
    with open(os.path.join(mc, "manifest.json")) as f:
        assert json.load(f)["computations"] == 2  # chunk 0 kept, chunk 1 computed once more


# ----------------------------------------------------------------------------- default job
def test_default_config_parses_and_round_trips(tmp_path):
    cfg = config.default_config()
    assert cfg["plant"] == "rx60" and cfg["controller"] == ["computed_torque", "pid"]
    assert cfg["out"] == "out"
    spec = config.to_spec(cfg["uncertainty"])
    assert [p.field for p in spec.perturbations] == ["mass", "payload_mass"]
    assert spec.perturbations[0].also == ("inertia",)
    p = _write(tmp_path, "rt.toml", config.dumps_toml(cfg))
    assert config.load_tune_config(p) == cfg
    assert config.parse_spec("none") == [] and config.parse_spec("") == []
    it = config.parse_spec("M=normal:1:0.1, b=add:0:0.1:log_uniform:shared")
    assert it[0]["op"] == "set" and it[0]["distribution"] == "normal"
    assert it[1]["op"] == "add" and it[1]["shared"] and it[1]["distribution"] == "log_uniform"


def test_default_job_tiny_override_writes_documented_outputs(tmp_path):
    """The default job (both controllers, its uncertainty and trajectory) with a tiny budget;
    planar(2) stands in for the RX-60, whose XLA compile alone takes minutes on 2 cores."""
    out = str(tmp_path / "job")
    rc = cli.tune_main(["--iters", "2", "--samples", "2", "--heldout", "2", "--steps", "120",
                        "--plant", "planar2", "--out", out])
    assert rc == 0
    with open(os.path.join(out, "result.json")) as f:
        res = json.load(f)
    assert res["config"]["iters"] == 2 and res["config"]["trajectory"]["steps"] == 120
    assert set(res["controllers"]) == {"computed_torque", "pid"}
    for c, d in res["controllers"].items():
        for label in ("analytic", "tuned"):
            h = d[label]["heldout"]
            for key in ("cvar", "stable_fraction", "mean", "worst", "n"):
                assert key in h, (c, label, key)
            assert 0.0 <= h["stable_fraction"] <= 1.0
            assert "poles" in d[label] and "poles_error" in d[label]
            if c == "computed_torque":  # (PID's sampled-data poles: see tuning.evaluate)
                assert set(d[label]["poles"]) >= {"real", "imag", "damping", "natural_frequency"}
            assert d[label]["gains"]["kp"]
        for fig in d["figures"].values():
            assert os.path.getsize(os.path.join(out, fig)) > 0
    assert "CVaR" in open(os.path.join(out, "report.md")).read()
    assert config.load_tune_config(os.path.join(out, "config.toml")) == res["config"]
    assert cli.tune_main(["--iters", "2", "--plant", "planar2", "--out", out]) == 2  # no overwrite
    # the job kept its executables in the persistent compilation cache (conftest points it at a
    # temporary directory): a rerun loads them instead of compiling
    cache = cli.compilation_cache_dir()
    assert cache and os.path.isdir(cache) and os.listdir(cache)


def test_compilation_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    for var in ("JAX_COMPILATION_CACHE_DIR", "ROBJAX_CACHE_DIR", "ROBJAX_COMPILATION_CACHE", "XDG_CACHE_HOME"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert cli.compilation_cache_dir() == os.path.join(str(tmp_path), ".cache", "robjax", "xla")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cli.compilation_cache_dir() == os.path.join(str(tmp_path / "xdg"), "robjax", "xla")
    monkeypatch.setenv("ROBJAX_CACHE_DIR", str(tmp_path / "rc"))
    assert cli.compilation_cache_dir() == os.path.join(str(tmp_path / "rc"), "xla")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jc"))
    assert cli.compilation_cache_dir() == str(tmp_path / "jc")
    for off in ("0", "off", "false"):
        monkeypatch.setenv("ROBJAX_COMPILATION_CACHE", off)
        assert cli.compilation_cache_dir() is None


def test_devices_on_cpu_makes_host_devices_in_a_fresh_process(tmp_path):
    """``--devices 2`` on a CPU: the tuning package imports jax before the command line runs,
    but no backend has started, so the host devices are still made and the samples split over
    them (it failed with "devices: 2 requested, 1 available" while the guard looked for jax in
    sys.modules)."""
    cfg = _write(tmp_path, "tiny.toml", TINY.format(iters=2))
    out = str(tmp_path / "out")
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    p = subprocess.run([sys.executable, TUNE, cfg, "--devices", "2", "--out", out], capture_output=True, text=True,
                       timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    with open(os.path.join(out, "result.json")) as f:
        assert json.load(f)["devices"] == ["cpu:0", "cpu:1"]
