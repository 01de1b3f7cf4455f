"""XLA options robjax sets when it is imported.

XLA:CPU's copy insertion by default copies a ``while`` loop's carried state every iteration
when the loop also stores that state (a scan that records the state it is about to
overwrite, the residuals a reverse pass keeps).  Its region analysis
(``--xla_cpu_copy_insertion_use_region_analysis``) proves most of those copies unneeded:
2-link PD rollout at batch 16 on 2 CPU cores 0.40 -> 0.17 ms for 200 steps, numbers unchanged.

XLA:CPU runs a ``while`` loop by dispatching every kernel of its body, every iteration
(~0.1-0.3 us each on 2 cores): a rollout at a small batch is dispatch bound.  A loop whose body
accesses fewer bytes per iteration than ``xla_cpu_small_while_loop_byte_threshold`` (an
``--xla_backend_extra_options`` entry; XLA's default 1024 bytes) is compiled into one kernel
instead, run on one thread.  robjax raises it to :data:`SMALL_LOOP_BYTES` (256 KiB): the
2-link at batch <= ~1024 and the 6-dof arms at batch <= ~64 take one kernel per loop, larger
batches keep the per-kernel thread pool (on 2 cores the Puma 560 at batch 1024 ran 1.6x slower
as one kernel).  Measured on 2 cores (robjax.bench cases, one process per setting):
2-link PD batch 16 0.16 -> 0.095 ms for 200 steps; its loss + reverse-mode gradient at batch 64
1.81 -> 1.04 ms; the default ``robjax-tune`` job's loss + gradient (RX-60, batch 16, 300 RK4
steps) 38-54 -> 12-15 ms; the Puma 560 PD rollout + gradient compile 5.9 -> 4.7 s.
The threshold is one number for every loop, and a reverse pass's backward loop reads more
bytes per iteration than its forward: at 64 samples that job's backward loop no longer fits
(float32: 76k launches against 119 at 16 samples, loss + gradient 29-32 ms, 6.7-7.2x its loss;
float64, as robjax-tune runs it: 88k launches, 5.2x).  At 1 MiB it fits again (float32 18-20
ms), but the float32 PD rollouts of the 2-link at batch 4096 go 5.7-6.4 -> 8.7-9.6 ms and of
the Puma 560 at batch 256 22-25 -> 46-50 ms (fresh processes alternated, 2026-12-24), so it
stays at 256 KiB.  ``robjax-tune``, whose process runs one tuning problem, raises it for its
training batch before JAX starts (:func:`tuning_loop_bytes`, :func:`set_small_loop_bytes`;
``tuning.cli``): there every loop of the loss + gradient is one kernel up to the batch it is
sized for (the default job at 64 samples, 2 cores, one run each: 55.7 -> 42.7 s wall, the
tuned gains equal to 1e-10).

XLA:CPU's multi-output fusion (backend option ``xla_cpu_use_multi_output_fusion``, off by
default) is left off: it fuses each RK4 stage's forward dynamics into one kernel rooted at the
stack of q'' that computes the whole stage once per joint (the default ``robjax-tune`` job's
forward loss 1.56 -> 7.4 ms, its loss + gradient 4.9 -> 48-52 ms, PID, 2 cores, 2026-12-23).

XLA reads ``XLA_FLAGS`` once, when JAX starts its first backend, so the flag is added only
while none has started, and never where ``XLA_FLAGS`` already names it (a user's ``=false``
wins; an ``--xla_backend_extra_options`` of the user's gets the threshold appended to its
list unless it sets the threshold itself).  ``ROBJAX_KEEP_XLA_FLAGS=1`` leaves ``XLA_FLAGS``
untouched.  Both only act on the CPU backend.  XLA aborts the process on a flag it does not
know, so a flag or option is added only where the installed jaxlib's libraries name it (a
jaxlib that dropped it is left alone).
"""
from __future__ import annotations

import glob
import importlib.util
import mmap
import os

CPU_FLAGS = ("--xla_cpu_copy_insertion_use_region_analysis=true",)
"""What :func:`add_cpu_flags` appends to ``XLA_FLAGS``."""

SMALL_LOOP_BYTES = 1 << 18
"""Bytes per iteration below which XLA:CPU compiles a ``while`` loop into one kernel."""

_THRESHOLD = "xla_cpu_small_while_loop_byte_threshold"

BACKEND_OPTIONS = (f"{_THRESHOLD}={SMALL_LOOP_BYTES}",)
"""What :func:`add_cpu_flags` adds to ``--xla_backend_extra_options`` (comma-separated)."""

TUNING_LOOP_BYTES_PER_SAMPLE_DOF2 = 2048
"""Bytes per training sample and squared joint count that a tuning job's small-loop threshold
allows (:func:`tuning_loop_bytes`)."""

MAX_TUNING_LOOP_BYTES = 1 << 23
"""The largest threshold :func:`tuning_loop_bytes` gives (8 MiB)."""

_EXTRA = "--xla_backend_extra_options"


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # jax not importable yet: nothing has started
        return False
    return bool(getattr(xla_bridge, "_backends", None))


def _jaxlib_knows(flag: str) -> bool:
    """Whether one of jaxlib's shared libraries contains ``flag``'s name (XLA registers its
    flags by name; a flag it does not register makes it abort at backend start).  Reads the
    files without importing jaxlib; False where jaxlib or its libraries are not found."""
    spec = importlib.util.find_spec("jaxlib")
    if spec is None or not spec.submodule_search_locations:
        return False
    name = flag.split("=", 1)[0].lstrip("-").encode()
    for folder in spec.submodule_search_locations:
        for path in sorted(glob.glob(os.path.join(folder, "*.so")) + glob.glob(os.path.join(folder, "*.pyd")),
                           key=os.path.getsize, reverse=True):  # the largest holds XLA
            try:
                with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
                    if m.find(name) >= 0:
                        return True
            except (OSError, ValueError):  # unreadable or empty
                continue
    return False


def _backend_option_entries(tokens: list[str]) -> tuple[int | None, list[str]]:
    """(index of the ``--xla_backend_extra_options`` token in ``tokens`` or None, its
    comma-separated entries)."""
    at = next((i for i, t in enumerate(tokens) if t.startswith(_EXTRA + "=")), None)
    return at, ([] if at is None else [e for e in tokens[at].split("=", 1)[1].split(",") if e])


def _with_entries(tokens: list[str], at: int | None, entries: list[str]) -> list[str]:
    """``tokens`` with its ``--xla_backend_extra_options`` (at ``at``; appended where None)
    holding ``entries``."""
    merged = f"{_EXTRA}={','.join(entries)}"
    return tokens + [merged] if at is None else tokens[:at] + [merged] + tokens[at + 1:]


def _with_backend_options(tokens: list[str], known) -> tuple[list[str], list[str]]:
    """``tokens`` (``XLA_FLAGS`` split) with :data:`BACKEND_OPTIONS` merged into its
    ``--xla_backend_extra_options`` (appended where there is none), and the options added:
    none that the user's list already sets or that ``known`` says this jaxlib lacks."""
    at, entries = _backend_option_entries(tokens)
    keys = {e.split("=", 1)[0] for e in entries}
    added = [o for o in BACKEND_OPTIONS if o.split("=", 1)[0] not in keys and known(o) and known(_EXTRA)]
    if not added:
        return tokens, []
    return _with_entries(tokens, at, entries + added), added


def add_cpu_flags(environ=os.environ, known=_jaxlib_knows) -> list[str]:
    """Append :data:`CPU_FLAGS` and :data:`BACKEND_OPTIONS` to ``environ["XLA_FLAGS"]``
    (module docstring); returns those added (none once a backend has started, under
    ``ROBJAX_KEEP_XLA_FLAGS=1``, when ``XLA_FLAGS`` already sets them, or that ``known(name)``
    says this jaxlib lacks)."""
    if environ.get("ROBJAX_KEEP_XLA_FLAGS") == "1" or _backend_started():
        return []
    current = environ.get("XLA_FLAGS", "")
    flags = [f for f in CPU_FLAGS if f.split("=", 1)[0] not in current and known(f)]
    tokens, options = _with_backend_options(current.split() + flags, known)
    if flags or options:
        environ["XLA_FLAGS"] = " ".join(tokens)
    return flags + options


def tuning_loop_bytes(samples_per_device: int, dof: int) -> int:
    """The small-loop threshold for a process that mostly runs one tuning problem's loss and
    gradient: samples x dof^2 x :data:`TUNING_LOOP_BYTES_PER_SAMPLE_DOF2` bytes, at least
    :data:`SMALL_LOOP_BYTES`, at most :data:`MAX_TUNING_LOOP_BYTES`.  A reverse pass's
    backward loop grows with both (the default job's, RX-60 joints 1-3: under 256 KiB at 16
    samples, over it from ~20; the Puma 560's over it at 16), and at a tuning batch its kernels
    are too small for the thread pool to pay back a dispatch each."""
    return int(min(MAX_TUNING_LOOP_BYTES, max(SMALL_LOOP_BYTES, samples_per_device * dof * dof * TUNING_LOOP_BYTES_PER_SAMPLE_DOF2)))


def set_small_loop_bytes(nbytes: int, environ=os.environ) -> bool:
    """Replace the small-loop threshold :func:`add_cpu_flags` put in ``environ["XLA_FLAGS"]``
    by ``nbytes``, before a backend starts.  False (nothing changed) once one has, under
    ``ROBJAX_KEEP_XLA_FLAGS=1``, or where the threshold there is not robjax's (a user's own
    setting wins)."""
    if environ.get("ROBJAX_KEEP_XLA_FLAGS") == "1" or _backend_started():
        return False
    ours = BACKEND_OPTIONS[0]
    tokens = environ.get("XLA_FLAGS", "").split()
    at, entries = _backend_option_entries(tokens)
    if ours not in entries:
        return False
    entries[entries.index(ours)] = f"{_THRESHOLD}={int(nbytes)}"
    environ["XLA_FLAGS"] = " ".join(_with_entries(tokens, at, entries))
    return True
