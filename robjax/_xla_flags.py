"""XLA options robjax sets when it is imported.

XLA:CPU's copy insertion by default copies a ``while`` loop's carried state every iteration
when the loop also stores that state (a scan that records the state it is about to
overwrite, the residuals a reverse pass keeps).  Its region analysis
(``--xla_cpu_copy_insertion_use_region_analysis``) proves most of those copies unneeded:
2-link PD rollout at batch 16 on 2 CPU cores 0.40 -> 0.17 ms for 200 steps, numbers unchanged.

XLA reads ``XLA_FLAGS`` once, when JAX starts its first backend, so the flag is added only
while none has started, and never where ``XLA_FLAGS`` already names it (a user's ``=false``
wins).  ``ROBJAX_KEEP_XLA_FLAGS=1`` leaves ``XLA_FLAGS`` untouched.  The flag only acts on
the CPU backend.  XLA aborts the process on a flag it does not know, so a flag is added only
where the installed jaxlib's libraries name it (a jaxlib that dropped it is left alone).
"""
from __future__ import annotations

import glob
import importlib.util
import mmap
import os

CPU_FLAGS = ("--xla_cpu_copy_insertion_use_region_analysis=true",)
"""What :func:`add_cpu_flags` appends to ``XLA_FLAGS``."""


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


def add_cpu_flags(environ=os.environ, known=_jaxlib_knows) -> list[str]:
    """Append :data:`CPU_FLAGS` to ``environ["XLA_FLAGS"]`` (module docstring); returns the
    flags added (none once a backend has started, under ``ROBJAX_KEEP_XLA_FLAGS=1``, when
    ``XLA_FLAGS`` already sets them, or that ``known(flag)`` says this jaxlib lacks)."""
    if environ.get("ROBJAX_KEEP_XLA_FLAGS") == "1" or _backend_started():
        return []
    current = environ.get("XLA_FLAGS", "")
    added = [f for f in CPU_FLAGS if f.split("=", 1)[0] not in current and known(f)]
    if added:
        environ["XLA_FLAGS"] = " ".join([current, *added]).strip()
    return added
