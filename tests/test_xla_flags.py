"""robjax._xla_flags: the XLA:CPU copy-insertion flag is added to XLA_FLAGS before a backend
starts, never over a user's own setting, and not at all under ROBJAX_KEEP_XLA_FLAGS=1."""
import jax
import jax.numpy as jnp
import numpy as np

from robjax import _xla_flags

FLAG = _xla_flags.CPU_FLAGS[0]


def test_flag_added_only_where_the_user_has_not_set_it(monkeypatch):
    monkeypatch.setattr(_xla_flags, "_backend_started", lambda: False)
    env = {"XLA_FLAGS": "--xla_dump_to=/tmp/x"}
    assert _xla_flags.add_cpu_flags(env) == [FLAG]
    assert env["XLA_FLAGS"] == f"--xla_dump_to=/tmp/x {FLAG}"
    assert _xla_flags.add_cpu_flags(env) == [] and env["XLA_FLAGS"].count(FLAG) == 1  # idempotent
    own = {"XLA_FLAGS": "--xla_cpu_copy_insertion_use_region_analysis=false"}
    assert _xla_flags.add_cpu_flags(own) == [] and own["XLA_FLAGS"].endswith("=false")
    keep = {"ROBJAX_KEEP_XLA_FLAGS": "1"}
    assert _xla_flags.add_cpu_flags(keep) == [] and "XLA_FLAGS" not in keep
    empty = {}
    assert _xla_flags.add_cpu_flags(empty) == [FLAG] and empty["XLA_FLAGS"] == FLAG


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
    assert _xla_flags._jaxlib_knows(FLAG)  # the jaxlib this suite runs on has it
    assert not _xla_flags._jaxlib_knows("--xla_cpu_no_such_flag_in_any_jaxlib=true")
    monkeypatch.setattr(_xla_flags, "CPU_FLAGS", (FLAG, "--xla_cpu_no_such_flag_in_any_jaxlib=true"))
    env = {}
    assert _xla_flags.add_cpu_flags(env) == [FLAG] and env["XLA_FLAGS"] == FLAG
    assert _xla_flags.add_cpu_flags({}, known=lambda f: False) == []
