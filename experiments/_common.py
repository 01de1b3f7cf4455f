"""What every experiment script shares: the repository root on ``sys.path``, atomic file
writes (temporary file in the same folder, then ``os.replace``), PNG figures, JSON-ready
summaries and a few number helpers.

The scripts run as ``python experiments/NAME.py``, so this folder is on ``sys.path`` and they
``from _common import ...``; importing this module first puts the repository root there too,
so ``robjax`` and ``tuning`` import from the checkout.  Nothing heavy is imported here (JAX
and matplotlib only inside the functions that need them), so a script can still set
``jax_enable_x64`` and the matplotlib backend after this import.
"""
from __future__ import annotations

import io
import json
import math
import os
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


# ----------------------------------------------------------------------------- files


def atomic_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file beside it (mode 0644, synced),
    then ``os.replace``; on any error the temporary file is removed."""
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text(path: str, text: str) -> None:
    """``text`` to ``path`` (UTF-8), atomically."""
    atomic_bytes(path, text.encode())


def write_json(path: str, obj) -> None:
    """``obj`` to ``path`` as JSON (indent 1, final newline), atomically."""
    atomic_bytes(path, (json.dumps(obj, indent=1) + "\n").encode())


def save_fig(fig, path: str, dpi: int = 120) -> None:
    """``fig`` to ``path`` as PNG (tight bounding box), atomically, and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    atomic_bytes(path, buf.getvalue())


def write_summary(out: str, md: str, summary: dict) -> dict:
    """Print the markdown table ``md`` and write it to OUT/summary.md, and ``jsonable(summary)``
    to OUT/summary.json; return the latter."""
    print(md)
    write_text(os.path.join(out, "summary.md"), md)
    summary = jsonable(summary)
    write_json(os.path.join(out, "summary.json"), summary)
    return summary


# ----------------------------------------------------------------------------- numbers


def jsonable(x):
    """``x`` with what ``json`` cannot write replaced: tuples as lists, complex z as
    [re, im], NumPy scalars as Python ones, non-finite floats as strings ("nan", "inf")."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, complex):
        return [x.real, x.imag]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return x


def to_float(x) -> float:
    """A scalar (Python, NumPy or JAX) as a Python float."""
    return float(np.asarray(x))


def to_array(x) -> np.ndarray:
    """An array (NumPy or JAX) as a NumPy float array."""
    return np.asarray(x, dtype=float)


def poles_of(den) -> list[complex]:
    """The roots of the polynomial ``den`` (highest power first), sorted by (real, imag)."""
    import jax.numpy as jnp

    from robjax import design

    p = np.asarray(design.roots(jnp.asarray(den)))
    return sorted((complex(z) for z in p), key=lambda z: (z.real, z.imag))


def fmt_poles(ps) -> str:
    """Poles as text, one of each conjugate pair as "a ± b j"."""
    out, seen = [], []
    for z in ps:
        if any(abs(z - np.conj(s)) < 1e-9 * max(1.0, abs(z)) for s in seen) and abs(z.imag) > 0:
            continue
        seen.append(z)
        out.append(f"{z.real:.4g} ± {abs(z.imag):.4g}j" if abs(z.imag) > 1e-9 * max(1.0, abs(z)) else f"{z.real:.4g}")
    return ", ".join(out)


def timed(timings: dict, fn, *args):
    """``fn(*args)``, its wall time stored as ``timings[fn.__name__]`` (s)."""
    t0 = time.perf_counter()
    result = fn(*args)
    timings[fn.__name__] = time.perf_counter() - t0
    return result


# ----------------------------------------------------------------------------- references


def _sines(t, amp, freq, offset):
    import jax.numpy as jnp

    w = 2 * jnp.pi * freq
    return (offset + jnp.sum(amp * jnp.sin(w * t), -1), jnp.sum(amp * w * jnp.cos(w * t), -1),
            jnp.sum(-amp * w**2 * jnp.sin(w * t), -1))


def sines(amp, freq):
    """Sum-of-sines reference per joint (amp, freq of shape (n, k)) returning (q, q', q''),
    a traced pytree (``jax.tree_util.Partial``)."""
    import jax.numpy as jnp
    from jax.tree_util import Partial

    amp, freq = jnp.asarray(amp, float), jnp.asarray(freq, float)
    return Partial(_sines, amp=amp, freq=freq, offset=jnp.zeros(amp.shape[0]))
