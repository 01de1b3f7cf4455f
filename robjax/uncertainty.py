"""Parametric uncertainty: the one place where batches of plant samples are made.

A :class:`Spec` lists :class:`Perturbation` s of named plant leaves (the field names of the
plant dataclass: ``"mass"``, ``"payload_mass"``, ``"viscous"``, ``"coulomb"`` of a
:class:`~robjax.plants.SerialChain`, ``"M"``, ``"b"`` of a single joint, ...) and, optionally,
ranges of noise levels.  :func:`sample` turns a nominal plant into a batched plant whose every
leaf has a leading sample axis of length ``n`` (so ``jax.vmap(f)(batch)`` runs a Monte Carlo
study, as brax's ``DomainRandomizationVmapWrapper`` does), deterministically for a given key::

    spec = Spec(perturbations=(
        scale("mass", 0.7, 1.3),              # link masses x U(0.7, 1.3), one factor per link
        set_uniform("payload_mass", 0.0, 2.0),  # payload ~ U(0, 2) kg
        scale("viscous", 0.5, 2.0, distribution="log_uniform"),
        scale("coulomb", 0.5, 2.0),
    ), noise=NoiseRange(q_std=(0.0, 1e-3)))
    plants = sample(puma560(), spec, key, 256)
    noises = sample_noise(spec, key, 256)      # a batched robjax.simulate.Noise

Three operations (``value`` is the nominal leaf, ``x`` a draw):

* ``scale``: value * x (multiplicative);
* ``add``: value + x (additive);
* ``set``: x (replace the nominal value; ``set_uniform`` is the common case).

Three distributions, each with two numbers (a, b): ``"uniform"`` U(a, b), ``"normal"`` with
mean a and standard deviation b, ``"log_uniform"`` exp(U(log a, log b)) (0 < a <= b), the
natural choice for a factor spanning a ratio (x0.5 .. x2 is symmetric in log).  By default
every element of the leaf gets its own draw (e.g. each link mass); ``shared=True`` draws one
number per sample for the whole leaf.  ``also=("inertia",)`` applies the same factor to other
leaves with the same leading shape (a link heavier by x is x heavier in inertia too).

Physical validity: every sample is physical by construction, or the spec is refused.

* Domains.  Masses, inertias' scale, friction, motor inertia, resistance, ... are
  non-negative; the single joint's ``M`` and ``r`` and ``coulomb_width`` strictly positive;
  Coulomb pairs keep Tc+ >= 0 >= Tc-.  A scale factor must be non-negative, and strictly
  positive for masses and inertias (``mass``, ``payload_mass``, ``m``, ``M``, ``inertia``,
  ``payload_inertia``, ``motor_inertia``, ``I``, ``Ic``) and the strictly positive leaves, so a
  mass is never 0 unless it is nominally 0 (a zero link mass can make M(q) singular).
* Refusal.  A ``set``/``scale`` whose range can leave the domain (e.g.
  ``set_uniform("mass", -1, 2)``, ``scale("mass", 0.0, 2.0)``) raises ``ValueError`` naming
  the field and the distribution when it is built; an ``add`` is checked against the nominal
  value in :func:`sample` (values concrete).  Additive perturbations of inertia tensors
  (which could break positive semi-definiteness) are refused.
* Normal draws are N(a, b^2) *conditioned on x >= lower* (``jax.random.truncated_normal``,
  exact), with ``lower = a - 4 b`` by default, which changes the distribution by a
  probability of 3.2e-5, so that no rare tail sample can reach 0 or flip a sign.  If
  ``a - 4 b`` is outside the domain the spec is refused: use ``log_uniform`` (or a narrower
  normal), or opt into a visibly truncated normal with ``truncate_below=`` a floor inside
  the domain (e.g. ``scale("M", 1.0, 0.5, "normal", truncate_below=0.2)``: factors >= 0.2).
* Backstop.  Under a trace (nominal or distribution parameters traced) the value checks
  cannot run; the result is then clipped to the domain with ``jnp.maximum`` (non-negative
  at 0, strictly positive at 1e-3 of the nominal magnitude), which a checked spec never
  reaches.  The gradient of a Monte Carlo loss with respect to the nominal plant exists.

Everything is a pytree (strings are metadata, numbers are leaves), so :func:`sample` works
under ``jit`` (with ``n`` static) and may be differentiated with respect to the nominal
plant and the distribution parameters.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robjax._checks import first_if_same_in_every_sample, is_concrete
from robjax._pytree import pytree_dataclass, static_field

__all__ = [
    "Perturbation", "NoiseRange", "Spec", "scale", "add", "set_value", "set_uniform",
    "sample", "sample_noise", "sample_with_noise", "valid_fields", "fold_constant_leaves", "vmap_samples",
]

_DISTRIBUTIONS = ("uniform", "normal", "log_uniform")
# leaves that must stay >= 0 (over all plants and the DC motor)
_NONNEGATIVE = {
    "mass", "payload_mass", "viscous", "motor_inertia", "m", "b",
    "RA", "LA", "kt", "kv", "I", "Gv", "Gi", "Kr", "Ic", "bc",
}
# leaves that must stay > 0: floored at 1e-3 of the nominal magnitude
_POSITIVE = {"M", "r", "coulomb_width"}
# leaves that only a positive scale keeps valid (positive semi-definite tensors)
_SCALE_ONLY = {"inertia", "payload_inertia"}
# leaves a scale factor must keep strictly positive (never 0 unless nominally 0)
_POSITIVE_FACTOR = _POSITIVE | {"mass", "payload_mass", "m", "M", "inertia", "payload_inertia",
                                "motor_inertia", "I", "Ic"}
# probability mass below a - 4 b of a normal, the default truncation
_NORMAL_SIGMAS = 4.0


@pytree_dataclass
class Perturbation:
    """Perturb leaf ``field`` by ``op`` ("scale", "add", "set") with a draw from
    ``distribution`` ("uniform" U(a, b), "normal" N(a, b^2), "log_uniform" exp U(log a, log b)).
    Build with :func:`scale`, :func:`add`, :func:`set_value` or :func:`set_uniform`."""

    field: str = static_field()
    op: str = static_field()
    distribution: str = static_field()
    a: Any
    b: Any
    shared: bool = static_field(default=False)
    also: tuple = static_field(default=())
    lower: Any = None  # "normal": draws are conditioned on x >= lower (default a - 4 b)


def _check_dist(field, distribution, a, b):
    if distribution not in _DISTRIBUTIONS:
        raise ValueError(f"{field}: distribution must be one of {_DISTRIBUTIONS}, got {distribution!r}")
    a_, b_ = jnp.asarray(a, dtype=jnp.result_type(float)), jnp.asarray(b, dtype=jnp.result_type(float))
    if is_concrete(a_) and is_concrete(b_):
        an, bn = np.asarray(a_), np.asarray(b_)
        if not (np.all(np.isfinite(an)) and np.all(np.isfinite(bn))):
            raise ValueError(f"{field}: distribution parameters must be finite, got {a}, {b}")
        if distribution == "normal":
            if np.any(bn < 0):
                raise ValueError(f"{field}: normal std must be non-negative, got {b}")
        else:
            if np.any(an > bn):
                raise ValueError(f"{field}: low must be <= high, got low={a}, high={b}")
            if distribution == "log_uniform" and np.any(an <= 0):
                raise ValueError(f"{field}: log_uniform needs 0 < low, got low={a}")
    return a_, b_


def _draw_range(p: Perturbation):
    """(lowest, highest) value a draw of ``p`` can take (numpy, concrete parameters)."""
    a, b = np.asarray(p.a, dtype=float), np.asarray(p.b, dtype=float)
    if p.distribution == "normal":
        lo = a - _NORMAL_SIGMAS * b if p.lower is None else np.asarray(p.lower, dtype=float)
        return np.broadcast_arrays(lo, np.full(np.broadcast(a, b).shape, np.inf))
    return np.broadcast_arrays(a, b)


def _describe(p: Perturbation) -> str:
    d = f"{p.op}({p.field!r}, {np.asarray(p.a)}, {np.asarray(p.b)}, {p.distribution!r})"
    if p.distribution == "normal":
        lo = "a - 4 b" if p.lower is None else f"truncate_below={np.asarray(p.lower)}"
        d += f" (normal draws are conditioned on x >= {lo})"
    return d


def _refuse(p: Perturbation, why: str, hint: str = ""):
    raise ValueError(f"{p.field}: {_describe(p)} {why}{hint}")


_NORMAL_HINT = ("; use distribution='log_uniform', a narrower normal, or opt into truncation "
                "with truncate_below=<a floor inside the domain>")


def _check_value_range(p: Perturbation, lo, hi, what: str):
    """Refuse if the leaf values [lo, hi] a draw can produce leave the field's domain."""
    hint = _NORMAL_HINT if p.distribution == "normal" else ""
    if p.field in _POSITIVE and np.any(lo <= 0):
        _refuse(p, f"can make {what} <= 0 (lowest {np.min(lo):g}); {p.field} must be positive", hint)
    if p.field in _NONNEGATIVE and np.any(lo < 0):
        _refuse(p, f"can make {what} negative (lowest {np.min(lo):g}); {p.field} must be "
                   "non-negative", hint)
    if p.field == "coulomb":
        lo, hi = np.asarray(lo), np.asarray(hi)
        if lo.shape[-1:] != (2,):
            if np.any(lo != 0) or np.any(hi != 0):
                _refuse(p, "gives Tc+ and Tc- the same value; coulomb needs (Tc+ >= 0, "
                           "Tc- <= 0) per joint: give the range per column, shape (..., 2)")
        elif np.any(lo[..., 0] < 0) or np.any(hi[..., 1] > 0):
            _refuse(p, f"can break Tc+ >= 0 >= Tc- of {what}", hint)


def _check_construction(p: Perturbation):
    """Domain checks that need no nominal value: the factor of a scale, the value of a set."""
    if not (is_concrete(p.a) and is_concrete(p.b) and is_concrete(p.lower)):
        return
    lo, hi = _draw_range(p)
    if p.op == "scale":
        hint = _NORMAL_HINT if p.distribution == "normal" else ""
        if p.field in _POSITIVE_FACTOR and np.any(lo <= 0):
            _refuse(p, f"can draw a factor <= 0 (lowest {np.min(lo):g}), which makes "
                       f"{p.field} 0 or negative; its factor must be positive", hint)
        if np.any(lo < 0):
            _refuse(p, f"can draw a negative factor (lowest {np.min(lo):g}), which flips the "
                       "sign of the leaf; use add or set_value", hint)
    elif p.op == "set" and p.field != "coulomb":
        _check_value_range(p, lo, hi, "the value")


def _make(field, op, a, b, distribution, shared, also, truncate_below=None):
    if not isinstance(field, str):
        raise ValueError(f"field must be a plant field name (str), got {field!r}")
    also = tuple(also)
    if also and op != "scale":
        raise ValueError(f"{field}: also= applies a shared factor and needs op='scale'")
    if op == "add" and field in _SCALE_ONLY:
        raise ValueError(f"{field}: an additive perturbation may break positive "
                         f"semi-definiteness; use scale({field!r}, ...)")
    a_, b_ = _check_dist(field, distribution, a, b)
    lower = None
    if truncate_below is not None:
        if distribution != "normal":
            raise ValueError(f"{field}: truncate_below applies to distribution='normal' only, "
                             f"got {distribution!r}")
        lower = jnp.asarray(truncate_below, a_.dtype)
        if is_concrete(lower) and not np.all(np.isfinite(np.asarray(lower))):
            raise ValueError(f"{field}: truncate_below must be finite, got {truncate_below}")
    p = Perturbation(field, op, distribution, a_, b_, bool(shared), also, lower)
    _check_construction(p)
    return p


def scale(field: str, low, high, distribution: str = "uniform", *, shared: bool = False,
          also=(), truncate_below=None) -> Perturbation:
    """value -> value * x, x ~ distribution(low, high) (for "normal": mean, std).

    The factor must stay >= 0, and > 0 for masses, inertias and strictly positive leaves
    (module docstring); ``truncate_below`` (normal only) conditions x >= it instead of
    x >= mean - 4 std."""
    return _make(field, "scale", low, high, distribution, shared, also, truncate_below)


def add(field: str, low, high, distribution: str = "uniform", *, shared: bool = False,
        truncate_below=None) -> Perturbation:
    """value -> value + x, x ~ distribution(low, high) (for "normal": mean, std); checked
    against the nominal value in :func:`sample`."""
    return _make(field, "add", low, high, distribution, shared, (), truncate_below)


def set_value(field: str, low, high, distribution: str = "uniform", *, shared: bool = False,
              truncate_below=None) -> Perturbation:
    """value -> x, x ~ distribution(low, high) (for "normal": mean, std), inside the field's
    domain (module docstring)."""
    return _make(field, "set", low, high, distribution, shared, (), truncate_below)


def set_uniform(field: str, low, high, *, shared: bool = False) -> Perturbation:
    """value -> x ~ U(low, high), e.g. ``set_uniform("payload_mass", 0.0, 2.0)``; a range
    outside the field's domain (a negative mass) is refused."""
    return set_value(field, low, high, "uniform", shared=shared)


class NoiseRange(NamedTuple):
    """Per-sample noise levels for :func:`sample_noise`: each of q_std, qd_std, torque_std is a
    number (fixed) or a pair (low, high), drawn U(low, high) per sample; ``bandwidth_hz`` is
    fixed (None: white torque noise)."""

    q_std: Any = 0.0
    qd_std: Any = 0.0
    torque_std: Any = 0.0
    bandwidth_hz: Any = None


class Spec(NamedTuple):
    """An uncertainty specification: perturbations applied in order, optional noise ranges."""

    perturbations: tuple = ()
    noise: NoiseRange | None = None


def perturbed_fields(spec: Spec) -> set[str]:
    """The plant fields ``spec`` changes: every perturbation's field and its ``also`` leaves
    (a sample equals the nominal plant in every other field)."""
    return {name for p in spec.perturbations for name in (p.field, *p.also)}


def valid_fields(plant) -> list[str]:
    """Names of the plant's array leaves that a :class:`Perturbation` may name."""
    return [f.name for f in dataclasses.fields(plant)
            if isinstance(getattr(plant, f.name), (jax.Array, np.ndarray, float, int))
            and not isinstance(getattr(plant, f.name), bool)]


def _draw(key, p: Perturbation, shape, dtype):
    if p.distribution == "uniform":
        u = jax.random.uniform(key, shape, dtype)
        return p.a + (p.b - p.a) * u
    if p.distribution == "normal":  # N(a, b^2) conditioned on x >= lower
        a, b = jnp.asarray(p.a, dtype), jnp.asarray(p.b, dtype)
        lower = a - _NORMAL_SIGMAS * b if p.lower is None else jnp.asarray(p.lower, dtype)
        spread = b > 0
        b_safe = jnp.where(spread, b, 1.0)
        z_lo = jnp.where(spread, (lower - a) / b_safe, -jnp.inf) if p.lower is not None else \
            jnp.asarray(-_NORMAL_SIGMAS, dtype)
        z = jax.random.truncated_normal(key, z_lo, jnp.inf, shape, dtype)
        return a + b * z
    u = jax.random.uniform(key, shape, dtype)
    la, lb = jnp.log(p.a), jnp.log(p.b)
    return jnp.exp(la + (lb - la) * u)


def _valid(field, value, nominal):
    if field in _NONNEGATIVE:
        return jnp.maximum(value, 0.0)
    if field in _POSITIVE:
        return jnp.maximum(value, 1e-3 * jnp.abs(jax.lax.stop_gradient(nominal)))
    if field == "coulomb":  # (Tc+ >= 0, Tc- <= 0)
        return jnp.stack([jnp.maximum(value[..., 0], 0.0), jnp.minimum(value[..., 1], 0.0)], -1)
    return value


def _check_field(plant, name, valid):
    if name not in valid:
        raise ValueError(f"unknown field {name!r} for {type(plant).__name__}; "
                         f"valid fields: {', '.join(valid)}")


def _check_against_nominal(p: Perturbation, nominal):
    """Domain check of an add (nominal + draw) or a coulomb set, values concrete."""
    if p.op not in ("add", "set") or (p.op == "set" and p.field != "coulomb"):
        return
    if not all(is_concrete(x) for x in (p.a, p.b, p.lower, nominal)):
        return
    lo, hi = _draw_range(p)
    v = np.asarray(nominal, dtype=float)
    try:
        lo, hi = (np.broadcast_to(x, v.shape) for x in (lo, hi))
    except ValueError:
        return  # the shape error is raised by the draw itself
    if p.op == "add":
        _check_value_range(p, v + lo, v + hi, "the perturbed value")
    else:
        _check_value_range(p, lo, hi, "the value")


def sample(plant, spec: Spec, key, n: int):
    """``n`` perturbed copies of ``plant`` as one batched plant (every leaf gets a leading
    axis of length n), deterministic for a given ``key``.

    Raises ``ValueError`` for a field the plant does not have (naming it and listing the
    valid ones), an ``add`` (or a Coulomb ``set``) that can leave the field's physical
    domain (module docstring), a perturbation whose ``also`` leaf has an incompatible
    shape, or a bad n.
    """
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not isinstance(spec, Spec):
        raise ValueError(f"spec must be an uncertainty.Spec, got {type(spec).__name__}")
    valid = valid_fields(plant)
    for p in spec.perturbations:
        if not isinstance(p, Perturbation):
            raise ValueError(f"spec.perturbations must hold Perturbation objects, got {p!r}")
        _check_field(plant, p.field, valid)
        for other in p.also:
            _check_field(plant, other, valid)
        _check_against_nominal(p, getattr(plant, p.field))
    values = {name: jnp.asarray(getattr(plant, name)) for name in valid}
    nominal = dict(values)
    batch = {k: jnp.broadcast_to(v, (n,) + v.shape) for k, v in values.items()}
    keys = jax.random.split(key, max(len(spec.perturbations), 1))
    for k, p in zip(keys, spec.perturbations):
        v = batch[p.field]
        dtype = v.dtype if jnp.issubdtype(v.dtype, jnp.floating) else jnp.result_type(float)
        shape = (n,) + (1,) * (v.ndim - 1) if p.shared else v.shape
        x = _draw(k, p, shape, dtype)
        if p.op == "scale":
            x = jnp.maximum(x, 0.0)
            new = v * x
        elif p.op == "add":
            new = v + x
        else:
            new = jnp.broadcast_to(x, v.shape).astype(dtype)
        batch[p.field] = _valid(p.field, new, nominal[p.field]).astype(dtype)  # a float32 plant stays float32
        for other in p.also:
            w = batch[other]
            xs = x.reshape(n) if p.shared else x
            if w.shape[:xs.ndim] != xs.shape:
                raise ValueError(f"{p.field}: also={other!r} needs a leaf whose leading shape is "
                                 f"{v.shape[1:]}, got {w.shape[1:]}")
            xs = xs.reshape(xs.shape + (1,) * (w.ndim - xs.ndim))
            batch[other] = _valid(other, w * xs, nominal[other]).astype(w.dtype)
    return dataclasses.replace(plant, **batch)


FOLD_MAX_ELEMENTS = 4096
"""Per-sample size up to which a leaf equal in every sample is folded in as a constant
(:func:`fold_constant_leaves`); larger ones stay batched (a constant of that size would
bloat the compiled program)."""


def fold_constant_leaves(fn, batch):
    """(fn', varying): ``fn'(varying_sample) == fn(sample)``, with every concrete leaf of
    ``batch`` that is equal in all samples closed over as a constant (its first sample, as
    NumPy) instead of batched.  ``uncertainty.sample`` broadcasts every leaf of the nominal
    plant; vmapped as they are, the dynamics see all of them traced and lose the constant
    folding and zero pruning of the unrolled fast path (``vmap(simulate)`` over a Monte
    Carlo of masses and payload, float64, 256 samples, 2 CPU cores: RX-60 123 -> 15 ms,
    Puma 560 219 -> 46 ms, results equal to 1e-16).  At least one leaf stays batched."""
    leaves, treedef = jax.tree.flatten(batch)
    firsts = [first_if_same_in_every_sample(x, FOLD_MAX_ELEMENTS) for x in leaves]
    constant = {i: h for i, h in enumerate(firsts) if h is not None}
    if len(constant) == len(leaves) and leaves:  # keep one batched: the sample axis must exist
        constant.pop(max(constant))
    at = [i for i in range(len(leaves)) if i not in constant]

    def folded(varying):
        full = [constant.get(i) for i in range(len(leaves))]
        for i, x in zip(at, varying):
            full[i] = x
        return fn(jax.tree.unflatten(treedef, full))

    return folded, [leaves[i] for i in at]


def vmap_samples(fn, batch):
    """``jax.vmap(fn)(batch)`` over the leading (sample) axis, with the leaves equal in every
    sample folded in as constants (:func:`fold_constant_leaves`): the way to roll out a
    Monte Carlo batch from :func:`sample` (``robjax.sharding.map_samples`` does the same over
    several devices)."""
    folded, varying = fold_constant_leaves(fn, batch)
    return jax.vmap(folded)(varying)


def sample_noise(spec: Spec, key, n: int, dtype=None):
    """``n`` noise levels as a batched :class:`robjax.simulate.Noise` (leading axis n) from
    ``spec.noise`` (a :class:`NoiseRange`); fixed levels are broadcast.  Uses a key derived
    from ``key`` independently of :func:`sample`'s draws."""
    from robjax.simulate import Noise

    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    rng = spec.noise if spec.noise is not None else NoiseRange()
    dtype = jnp.result_type(float) if dtype is None else dtype
    keys = jax.random.split(jax.random.fold_in(key, 0x5EED), 3)
    out = {}
    for k, name in zip(keys, ("q_std", "qd_std", "torque_std")):
        v = getattr(rng, name)
        if isinstance(v, (tuple, list)):
            if len(v) != 2:
                raise ValueError(f"noise.{name} must be a number or a pair (low, high), got {v!r}")
            lo, hi = _check_dist(f"noise.{name}", "uniform", v[0], v[1])
            if is_concrete(lo) and float(lo) < 0:
                raise ValueError(f"noise.{name}: low must be non-negative, got {v[0]}")
            out[name] = lo + (hi - lo) * jax.random.uniform(k, (n,), dtype)
        else:
            v = jnp.asarray(v, dtype)
            if is_concrete(v) and bool(jnp.any(v < 0)):
                raise ValueError(f"noise.{name} must be non-negative, got {v}")
            out[name] = jnp.broadcast_to(v, (n,) + v.shape)
    bw = rng.bandwidth_hz
    if bw is not None:
        bw = jnp.asarray(bw, dtype)
        if is_concrete(bw) and not bool(jnp.all(bw > 0)):
            raise ValueError(f"noise.bandwidth_hz must be positive, got {rng.bandwidth_hz}")
        bw = jnp.broadcast_to(bw, (n,) + bw.shape)
    return Noise(out["q_std"], out["qd_std"], out["torque_std"], bw)


def sample_with_noise(plant, spec: Spec, key, n: int):
    """``(sample(plant, spec, key, n), sample_noise(spec, key, n))``."""
    return sample(plant, spec, key, n), sample_noise(spec, key, n)

