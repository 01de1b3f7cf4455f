"""Free-parameter masks and transforms over a gains pytree.

Every leaf of a law's gains pytree (K_P, K_D, K_I, ρ, ε, Γ, ...) gets a :class:`Param`
that says whether it is tuned and how: the optimiser works on an unconstrained vector x and
the gains are g = T(x), with

    fixed      g = g0                      (not tuned)
    real       g = x
    positive   g = exp(x)  ("log")  or  g = softplus(x) = log(1 + e^x)  ("softplus")
    box        g = lo + (hi - lo) sigmoid(x)

and a structure that says how many numbers the leaf has: ``"shared"`` (one number broadcast
to every joint), ``"per_joint"`` (a vector; a square leaf is rebuilt as diag(x)) or
``"full"`` (every entry of the leaf).  Pure functions: :func:`to_gains` works under jit,
vmap and grad.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

_KINDS = ("fixed", "real", "positive", "box")
_STRUCTURES = ("shared", "per_joint", "full")
_TRANSFORMS = ("log", "softplus")


@dataclasses.dataclass(frozen=True)
class Param:
    """How one gains leaf is tuned (see the module docstring)."""

    kind: str = "positive"
    structure: str = "per_joint"
    transform: str = "log"
    lo: float | None = None
    hi: float | None = None

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"free: kind must be one of {_KINDS}, got {self.kind!r}")
        if self.structure not in _STRUCTURES:
            raise ValueError(f"free: structure must be one of {_STRUCTURES}, got {self.structure!r}")
        if self.transform not in _TRANSFORMS:
            raise ValueError(f"free: transform must be one of {_TRANSFORMS}, got {self.transform!r}")
        if self.kind == "box":
            if self.lo is None or self.hi is None or not float(self.lo) < float(self.hi):
                raise ValueError(f"free: box needs lo < hi, got lo={self.lo}, hi={self.hi}")

    def to_dict(self):
        return dataclasses.asdict(self)


def fixed() -> Param:
    return Param("fixed")


def real(structure: str = "per_joint") -> Param:
    return Param("real", structure)


def positive(structure: str = "per_joint", transform: str = "log") -> Param:
    return Param("positive", structure, transform)


def box(lo, hi, structure: str = "per_joint") -> Param:
    return Param("box", structure, lo=float(lo), hi=float(hi))


def _is_param(x):
    return isinstance(x, Param)


def _all_zero(g):
    try:
        return bool(np.all(np.asarray(g) == 0))
    except Exception:  # noqa: BLE001 - a tracer: not a concrete zero
        return False


def resolve(free, gains):
    """A list of Params, one per gains leaf (``free`` None = every leaf positive per joint,
    except a leaf that is identically zero - e.g. PID's anti-windup K_b = 0 - which stays fixed;
    one Param = that Param for every leaf; else a pytree of Params shaped like ``gains``).
    Raises ValueError naming ``free`` when the structures differ."""
    leaves, treedef = jax.tree.flatten(gains)
    if free is None:
        return [Param("fixed") if _all_zero(g) else Param() for g in leaves]
    if _is_param(free):
        return [free for _ in leaves]
    p_leaves, p_def = jax.tree.flatten(free, is_leaf=_is_param)
    if p_def != treedef:
        raise ValueError(f"free: mask structure {p_def} does not match the gains tree {treedef}")
    for p in p_leaves:
        if not _is_param(p):
            raise ValueError(f"free: every leaf must be a tuning.Param, got {p!r}")
    return p_leaves


def _diag_like(g):
    return g.ndim == 2 and g.shape[0] == g.shape[1]


def _inverse(p: Param, g):
    if p.kind == "real":
        return g
    if p.kind == "positive":
        if np.any(np.asarray(g) <= 0):
            raise ValueError(f"free: a positive leaf has a non-positive initial value {np.asarray(g)}")
        return jnp.log(g) if p.transform == "log" else g + jnp.log(-jnp.expm1(-g))
    u = (g - p.lo) / (p.hi - p.lo)
    if np.any(np.asarray(u) <= 0) or np.any(np.asarray(u) >= 1):
        raise ValueError(f"free: a box leaf's initial value {np.asarray(g)} is outside ({p.lo}, {p.hi})")
    return jnp.log(u) - jnp.log1p(-u)


def _forward(p: Param, x):
    if p.kind == "real":
        return x
    if p.kind == "positive":
        return jnp.exp(x) if p.transform == "log" else jax.nn.softplus(x)
    return p.lo + (p.hi - p.lo) * jax.nn.sigmoid(x)


def _reduce(p: Param, g):
    """The numbers of leaf ``g`` that structure ``p.structure`` tunes."""
    if p.structure == "full":
        return g
    v = jnp.diag(g) if _diag_like(g) else g
    return jnp.mean(v) if p.structure == "shared" else v


def _expand(p: Param, v, g0):
    if p.structure == "full":
        return v
    if _diag_like(g0):
        return jnp.diag(jnp.broadcast_to(v, g0.shape[:1]))
    return jnp.broadcast_to(v, g0.shape)


def init_params(free, gains):
    """The unconstrained x (a list, one array per free leaf) that reproduces ``gains``."""
    params = resolve(free, gains)
    leaves = jax.tree.leaves(gains)
    x = []
    for p, g in zip(params, leaves):
        if p.kind == "fixed":
            continue
        g = jnp.asarray(g, dtype=jnp.result_type(float))
        x.append(_inverse(p, _reduce(p, g)))
    return x


def to_gains(free, gains0, x):
    """Gains pytree g = T(x): free leaves from x, fixed leaves from ``gains0``."""
    params = resolve(free, gains0)
    leaves, treedef = jax.tree.flatten(gains0)
    out, i = [], 0
    for p, g in zip(params, leaves):
        if p.kind == "fixed":
            out.append(g)
            continue
        g = jnp.asarray(g, dtype=jnp.result_type(float))
        out.append(_expand(p, _forward(p, x[i]), g))
        i += 1
    return jax.tree.unflatten(treedef, out)


def count(free, gains) -> int:
    """Number of tuned scalars."""
    return int(sum(np.size(v) for v in init_params(free, gains)))
