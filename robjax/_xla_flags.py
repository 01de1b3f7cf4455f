"""XLA options robjax sets when it is imported.

XLA:CPU's copy insertion by default copies a ``while`` loop's carried state every iteration
when the loop also stores that state (a scan that records the state it is about to
overwrite, the residuals a reverse pass keeps).  Its region analysis
(``--xla_cpu_copy_insertion_use_region_analysis``) proves most of those copies unneeded:
2-link PD rollout at batch 16 on 2 CPU cores 0.40 -> 0.17 ms for 200 steps, numbers unchanged.

XLA reads ``XLA_FLAGS`` once, when JAX starts its first backend, so the flag is added only
while none has started, and never where ``XLA_FLAGS`` already names it (a user's ``=false``
wins).  ``ROBJAX_KEEP_XLA_FLAGS=1`` leaves ``XLA_FLAGS`` untouched.  The flag only acts on
the CPU backend.
"""
from __future__ import annotations

import os

CPU_FLAGS = ("--xla_cpu_copy_insertion_use_region_analysis=true",)
"""What :func:`add_cpu_flags` appends to ``XLA_FLAGS``."""


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # jax not importable yet: nothing has started
        return False
    return bool(getattr(xla_bridge, "_backends", None))


def add_cpu_flags(environ=os.environ) -> list[str]:
    """Append :data:`CPU_FLAGS` to ``environ["XLA_FLAGS"]`` (module docstring); returns the
    flags added (none once a backend has started, under ``ROBJAX_KEEP_XLA_FLAGS=1``, or when
    ``XLA_FLAGS`` already sets them)."""
    if environ.get("ROBJAX_KEEP_XLA_FLAGS") == "1" or _backend_started():
        return []
    current = environ.get("XLA_FLAGS", "")
    added = [f for f in CPU_FLAGS if f.split("=", 1)[0] not in current]
    if added:
        environ["XLA_FLAGS"] = " ".join([current, *added]).strip()
    return added
