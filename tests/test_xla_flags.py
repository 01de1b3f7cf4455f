"""robjax._xla_flags: the XLA:CPU copy-insertion flag and the small-loop threshold are added to
XLA_FLAGS before a backend starts, never over a user's own setting, and not at all under
ROBJAX_KEEP_XLA_FLAGS=1."""
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from robjax import _xla_flags

FLAG = _xla_flags.CPU_FLAGS[0]
OPTION = _xla_flags.BACKEND_OPTIONS[0]
EXTRA = f"--xla_backend_extra_options={OPTION}"


def _fresh_env(**xla_flags):
    """The environment of a fresh CPU process in which robjax sets its own flags
    (``XLA_FLAGS=...`` to start from that instead of none)."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("ROBJAX_KEEP_XLA_FLAGS", None)
    env.pop("XLA_FLAGS", None)
    env.update(xla_flags)
    return env


def test_flag_added_only_where_the_user_has_not_set_it(monkeypatch):
    monkeypatch.setattr(_xla_flags, "_backend_started", lambda: False)
    env = {"XLA_FLAGS": "--xla_dump_to=/tmp/x"}
    assert _xla_flags.add_cpu_flags(env) == [FLAG, OPTION]
    assert env["XLA_FLAGS"] == f"--xla_dump_to=/tmp/x {FLAG} {EXTRA}"
    assert _xla_flags.add_cpu_flags(env) == [] and env["XLA_FLAGS"].count(OPTION) == 1  # idempotent
    own = {"XLA_FLAGS": "--xla_cpu_copy_insertion_use_region_analysis=false"}
    assert _xla_flags.add_cpu_flags(own) == [OPTION] and FLAG not in own["XLA_FLAGS"]
    keep = {"ROBJAX_KEEP_XLA_FLAGS": "1"}
    assert _xla_flags.add_cpu_flags(keep) == [] and "XLA_FLAGS" not in keep
    empty = {}
    assert _xla_flags.add_cpu_flags(empty) == [FLAG, OPTION] and empty["XLA_FLAGS"] == f"{FLAG} {EXTRA}"


def test_small_loop_threshold_joins_the_users_backend_options(monkeypatch):
    """XLA keeps one --xla_backend_extra_options: the threshold is appended to the user's list,
    and a threshold the user sets (0 turns the hoisting off) is left alone."""
    monkeypatch.setattr(_xla_flags, "_backend_started", lambda: False)
    theirs = {"XLA_FLAGS": f"--xla_backend_extra_options=xla_cpu_use_thunk_runtime=true {FLAG}"}
    assert _xla_flags.add_cpu_flags(theirs) == [OPTION]
    assert theirs["XLA_FLAGS"] == f"--xla_backend_extra_options=xla_cpu_use_thunk_runtime=true,{OPTION} {FLAG}"
    off = {"XLA_FLAGS": f"{FLAG} --xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"}
    assert _xla_flags.add_cpu_flags(off) == [] and off["XLA_FLAGS"].endswith("threshold=0")


_HOISTED = """
import json, sys
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from robjax import bench
plant = bench._robot("planar2", jnp.float64)
law, gains = bench._law("PD", plant, 2, jnp.float64)
_, ref = bench._setpoint(2, jnp.float64)
f = bench.rollout_fn(plant, law, gains, ref, 2, jnp.float64, 50)
q0 = bench._q0(4, 2, jnp.float64)
c = f.lower(q0).compile()
print(json.dumps(dict(hoisted=c.as_text().count("xla_cpu_small_call"), q=c(q0).tolist())))
"""


def test_small_loop_hoisting_gives_the_same_numbers():
    """The 2-link PD rollout compiled as one kernel (robjax's threshold) and kernel by kernel
    (threshold 0, set by the user), each in a fresh process: the same final state."""
    out = {}
    for name, flags in (("robjax", ""), ("off", "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0")):
        run = subprocess.run([sys.executable, "-c", _HOISTED], env=_fresh_env(XLA_FLAGS=flags), capture_output=True,
                             text=True, check=True)
        out[name] = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["robjax"]["hoisted"] >= 1 and out["off"]["hoisted"] == 0
    np.testing.assert_allclose(out["robjax"]["q"], out["off"]["q"], rtol=1e-13, atol=1e-15)


def test_nothing_added_once_a_backend_has_started():
    jnp.ones(1).block_until_ready()  # a backend runs in this process
    env = {}
    assert _xla_flags.add_cpu_flags(env) == [] and env == {}


def test_recording_loop_gives_the_same_numbers_with_and_without_region_analysis():
    """The flag changes where XLA copies buffers, never the numbers: a scan that records its
    carried state, compiled both ways (per-compilation options)."""
    def rollout(x):
        def body(c, _):
            q, qd = c
            qd = qd + 1e-2 * (-4.0 * q - 0.5 * qd)
            return (jnp.where(jnp.all(jnp.isfinite(qd)), q + 1e-2 * qd, q), qd), q
        return jax.lax.scan(body, (x, jnp.zeros_like(x)), None, length=50)

    x = jnp.linspace(-1.0, 1.0, 8)
    lowered = jax.jit(rollout).lower(x)
    key = FLAG.split("=")[0].lstrip("-")
    outs = [lowered.compile(compiler_options={key: v})(x) for v in (False, True)]
    for a, b in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(outs[1])):
        np.testing.assert_array_equal(a, b)


def test_a_flag_this_jaxlib_does_not_name_is_never_added(monkeypatch):
    """XLA aborts on an unknown flag at backend start: a jaxlib that lacks one is left alone."""
    monkeypatch.setattr(_xla_flags, "_backend_started", lambda: False)
    assert _xla_flags._jaxlib_knows(FLAG) and _xla_flags._jaxlib_knows(OPTION)  # this suite's jaxlib
    assert not _xla_flags._jaxlib_knows("--xla_cpu_no_such_flag_in_any_jaxlib=true")
    monkeypatch.setattr(_xla_flags, "CPU_FLAGS", (FLAG, "--xla_cpu_no_such_flag_in_any_jaxlib=true"))
    monkeypatch.setattr(_xla_flags, "BACKEND_OPTIONS", (OPTION, "xla_cpu_no_such_option_in_any_jaxlib=1"))
    env = {}
    assert _xla_flags.add_cpu_flags(env) == [FLAG, OPTION] and env["XLA_FLAGS"] == f"{FLAG} {EXTRA}"
    assert _xla_flags.add_cpu_flags({}, known=lambda f: False) == []


def test_tuning_threshold_grows_with_the_training_batch_and_the_joints():
    """samples x dof^2 x 2 KiB, between the import-time threshold and the cap."""
    t = _xla_flags.tuning_loop_bytes
    assert t(1, 1) == _xla_flags.SMALL_LOOP_BYTES and t(16, 3) == 16 * 9 * 2048 > _xla_flags.SMALL_LOOP_BYTES
    assert t(64, 3) == 4 * t(16, 3) and t(16, 6) == 4 * t(16, 3)
    assert t(10 ** 6, 6) == _xla_flags.MAX_TUNING_LOOP_BYTES


def test_set_small_loop_bytes_replaces_only_robjaxs_own_threshold(monkeypatch):
    monkeypatch.setattr(_xla_flags, "_backend_started", lambda: False)
    env = {"XLA_FLAGS": "--xla_backend_extra_options=xla_cpu_use_thunk_runtime=true"}
    _xla_flags.add_cpu_flags(env)
    assert _xla_flags.set_small_loop_bytes(1 << 20, env)
    assert env["XLA_FLAGS"] == (f"--xla_backend_extra_options=xla_cpu_use_thunk_runtime=true,"
                                f"xla_cpu_small_while_loop_byte_threshold={1 << 20} {FLAG}")
    theirs = {"XLA_FLAGS": "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"}
    assert not _xla_flags.set_small_loop_bytes(1 << 20, theirs) and theirs["XLA_FLAGS"].endswith("=0")
    assert not _xla_flags.set_small_loop_bytes(1 << 20, {})  # nothing of robjax's to replace
    keep = {"ROBJAX_KEEP_XLA_FLAGS": "1", "XLA_FLAGS": EXTRA}
    assert not _xla_flags.set_small_loop_bytes(1 << 20, keep) and keep["XLA_FLAGS"] == EXTRA
    monkeypatch.setattr(_xla_flags, "_backend_started", lambda: True)
    late = {"XLA_FLAGS": EXTRA}
    assert not _xla_flags.set_small_loop_bytes(1 << 20, late) and late["XLA_FLAGS"] == EXTRA


def test_the_cli_knows_each_plants_joints_before_jax_starts():
    from tuning import cli
    from tuning.config import PLANTS, load_tune_config

    assert set(cli.PLANT_DOF) == set(PLANTS)
    for name in PLANTS:
        assert cli.PLANT_DOF[name] == cli.make_plant(name).dof, name
    cfg = load_tune_config(None, {"samples": 64, "devices": 2})
    assert cli._tuning_loop_bytes(cfg) == _xla_flags.tuning_loop_bytes(32, cli.PLANT_DOF[cfg["plant"]])
    assert cli._tuning_loop_bytes(dict(cfg, backend="mjx")) is None


_TUNING_LOOPS = """
import json, sys
import jax
from tuning import cli
from tuning.config import load_tune_config
cfg = load_tune_config(None, {"samples": 24, "trajectory": {"steps": 40}})
if sys.argv[1] == "cli":
    cli._setup_jax(cfg["devices"], loop_bytes=cli._tuning_loop_bytes(cfg))
else:
    jax.config.update("jax_enable_x64", True)
from robjax import bench
from tuning.objective import make_loss_and_grad
_, prob, axes, n, n_real, args = bench.tuning_job_case("pid", {"samples": 24, "trajectory": {"steps": 40}})
c = jax.jit(make_loss_and_grad(prob, axes, n, n_real)).lower(*args).compile()
print(json.dumps([bool(l["hoisted"]) for l in bench.launch_count(c.as_text())["loops"]]))
"""


def test_the_cli_threshold_compiles_a_wider_training_batch_into_one_kernel_per_loop():
    """The default job at 24 samples (fresh processes): with the import-time threshold its
    reverse pass keeps a loop that XLA:CPU runs kernel by kernel; with the one robjax-tune sets
    for its batch every loop is one kernel."""
    hoisted = {}
    for mode in ("import", "cli"):
        run = subprocess.run([sys.executable, "-c", _TUNING_LOOPS, mode], env=_fresh_env(), capture_output=True,
                             text=True, check=True)
        hoisted[mode] = json.loads(run.stdout.strip().splitlines()[-1])
    assert not all(hoisted["import"]) and all(hoisted["cli"]) and hoisted["cli"], hoisted


_PUBLIC_HELPER = """
import json, os
import tuning
first = tuning.size_cpu_loops(64, 3)
import jax.numpy as jnp
jnp.ones(1).block_until_ready()
print(json.dumps([first, tuning.size_cpu_loops(64, 3), os.environ["XLA_FLAGS"]]))
"""


def test_size_cpu_loops_acts_before_the_backend_starts_only():
    run = subprocess.run([sys.executable, "-c", _PUBLIC_HELPER], env=_fresh_env(), capture_output=True, text=True,
                         check=True)
    first, late, flags = json.loads(run.stdout.strip().splitlines()[-1])
    assert first and not late
    assert f"xla_cpu_small_while_loop_byte_threshold={_xla_flags.tuning_loop_bytes(64, 3)}" in flags


def test_size_cpu_loops_names_a_bad_argument():
    import pytest

    import tuning

    with pytest.raises(ValueError, match="samples_per_device"):
        tuning.size_cpu_loops(0, 3)
    with pytest.raises(ValueError, match="dof"):
        tuning.size_cpu_loops(16, 2.5)
