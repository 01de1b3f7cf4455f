"""``Result``: everything a tuning run produced, with a JSON round trip.

``Result.save(path)`` writes JSON (gains pytrees are encoded with their NamedTuple /
dataclass class names, arrays with dtype and shape, so ``tuning.load(path)`` rebuilds the
same pytrees); the file holds the problem description, the initial (baseline) and tuned
gains, the history, messages, multipliers, solver settings, held-out verification,
package versions and seeds.
"""
from __future__ import annotations

import dataclasses
import importlib
import json
import os
import platform
from typing import Any

import jax
import numpy as np


def versions() -> dict:
    out = {"python": platform.python_version()}
    for m in ("jax", "jaxlib", "numpy", "optax", "mujoco"):
        try:
            out[m] = importlib.import_module(m).__version__
        except Exception:  # pragma: no cover - optional
            pass
    return out


def _is_namedtuple(x):
    return isinstance(x, tuple) and hasattr(x, "_fields")


def encode(x):
    """A JSON-able encoding of pytrees of arrays, NamedTuples, dataclasses, dicts, scalars."""
    if _is_namedtuple(x):
        c = type(x)
        return {"__namedtuple__": f"{c.__module__}:{c.__qualname__}",
                "fields": {f: encode(getattr(x, f)) for f in x._fields}}
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        c = type(x)
        return {"__dataclass__": f"{c.__module__}:{c.__qualname__}",
                "fields": {f.name: encode(getattr(x, f.name)) for f in dataclasses.fields(x)}}
    if isinstance(x, tuple):
        return {"__tuple__": [encode(v) for v in x]}
    if isinstance(x, list):
        return [encode(v) for v in x]
    if isinstance(x, dict):
        return {"__dict__": {str(k): encode(v) for k, v in x.items()}}
    if isinstance(x, (jax.Array, np.ndarray, np.generic)):
        a = np.asarray(x)
        if np.iscomplexobj(a):
            return {"__complex__": encode(a.real), "imag": encode(a.imag)}
        return {"__array__": a.tolist(), "dtype": str(a.dtype), "shape": list(a.shape)}
    if isinstance(x, (bool, int, float, str)) or x is None:
        return x
    return repr(x)


def _cls(path):
    mod, qual = path.split(":")
    obj = importlib.import_module(mod)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def decode(x):
    if isinstance(x, list):
        return [decode(v) for v in x]
    if not isinstance(x, dict):
        return x
    if "__namedtuple__" in x:
        return _cls(x["__namedtuple__"])(**{k: decode(v) for k, v in x["fields"].items()})
    if "__dataclass__" in x:
        return _cls(x["__dataclass__"])(**{k: decode(v) for k, v in x["fields"].items()})
    if "__tuple__" in x:
        return tuple(decode(v) for v in x["__tuple__"])
    if "__dict__" in x:
        return {k: decode(v) for k, v in x["__dict__"].items()}
    if "__array__" in x:
        return np.asarray(x["__array__"], dtype=x["dtype"]).reshape(x["shape"])
    if "__complex__" in x:
        return decode(x["__complex__"]) + 1j * decode(x["imag"])
    return {k: decode(v) for k, v in x.items()}


@dataclasses.dataclass(frozen=True)
class Result:
    """A tuning run: ``gains`` (tuned), ``gains_initial`` (the baseline design), ``history``
    (one dict per iteration: loss, objective, goals, constraints, grad_norm, lr, accepted,
    n_diverged, gains, wall), ``messages`` (rejections, stops), ``multipliers`` (λ),
    ``solver`` (settings, rollouts, wall time), ``verification`` (tuning.evaluate's dict),
    ``problem`` (Problem.describe()), ``versions``, ``seeds``."""

    problem: dict
    gains_initial: Any
    gains: Any
    history: list
    messages: list = dataclasses.field(default_factory=list)
    multipliers: list = dataclasses.field(default_factory=list)
    solver: dict = dataclasses.field(default_factory=dict)
    verification: Any = None
    versions: dict = dataclasses.field(default_factory=versions)
    seeds: dict = dataclasses.field(default_factory=dict)
    extra: dict = dataclasses.field(default_factory=dict)

    def replace(self, **kw) -> "Result":
        return dataclasses.replace(self, **kw)

    @property
    def constraints(self) -> dict:
        """Each constraint's value C_c (<= 0 when met) on the training samples at the returned
        gains (``solver["selected_iteration"]``; the last evaluated iteration if unknown)."""
        k = self.solver.get("selected_iteration") if isinstance(self.solver, dict) else None
        rows = [h for h in self.history if h["iteration"] == k] if k is not None else []
        row = rows[-1] if rows else (self.history[-1] if self.history else None)
        return dict(row["constraints"]) if row else {}

    @property
    def loss(self):
        return [h["loss"] for h in self.history]

    def to_dict(self) -> dict:
        return {f.name: encode(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def save(self, path) -> None:
        """Write JSON atomically (temporary file, then os.replace)."""
        path = os.fspath(path)
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(self.to_dict(), f, indent=1)
        os.replace(tmp, path)


def load(path) -> Result:
    """Read a :meth:`Result.save` file back into a Result (gains as the same pytrees)."""
    with open(path) as f:
        d = json.load(f)
    return Result(**{k: decode(v) for k, v in d.items()})
