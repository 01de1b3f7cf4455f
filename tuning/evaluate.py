"""Held-out verification: tuned gains side by side with the analytic design.

On the n_heldout samples drawn with ``key_heldout`` (never seen in training) each goal's
per-sample values and their risk aggregates (mean, CVaR_0.9, worst, the goal's own risk),
the fraction of samples that stay stable (finite, peak error below ``divergence_bound``)
and, for every sample, whether the loop linearised at q_eq is Hurwitz; at the nominal
plant the closed-loop poles with ζ = −Re p/|p| and ω_n = |p|, and a Routh verdict on the
characteristic polynomial det(sI − A_cl) (rx60 seed eqs. 8-12 linearisation).
"""
from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import numpy as np

from robjax.design import routh
from tuning import params as _params
from tuning import risk as _risk
from tuning.goals import closed_loop_poles
from tuning.objective import batched_values, control_period, fold_nominal, sanitize


def _poles(problem, plant, gains):
    return closed_loop_poles(plant, problem.law, gains, problem.equilibrium, control_period(problem))


_METRICS: dict = {}


def gains_metrics(problem, gains, plants=None, axes=None, n=None, devices=None):
    """Held-out metrics of one gains pytree (a dict of plain floats and lists); ``plants`` may
    carry padding after the first ``n`` samples (:meth:`Problem.placed_samples`).  Without
    ``plants`` (the problem's own held-out set) the result is remembered per problem, gains
    and devices: a job that precompiles by evaluating the design does not evaluate it twice."""
    if plants is not None:
        return _gains_metrics(problem, gains, plants, axes, n)
    key = (id(problem), jax.tree.structure(gains),
           tuple((np.shape(g), np.asarray(g).tobytes()) for g in jax.tree.leaves(gains)), repr(devices))
    hit = _METRICS.get(key)
    if hit is None or hit[0] is not problem:
        plants, axes, _, n = problem.placed_samples("heldout", devices)
        hit = _METRICS[key] = (problem, _gains_metrics(problem, gains, plants, axes, n))
    return copy.deepcopy(hit[1])


def _gains_metrics(problem, gains, plants, axes, n):
    prob, fn = _values_fn(problem, gains, axes)
    x = _params.init_params(prob.free, gains)
    vals, peak = fn(x, plants)
    vals, peak = vals[:n], peak[:n]
    clean, bad = sanitize(prob, vals, peak)
    out = {"stable_fraction": float(1.0 - jnp.mean(bad)), "n": int(vals.shape[0]), "goals": {}}
    c90 = _risk.cvar(0.9)
    for k, g in enumerate(prob.all_goals):
        v = clean[:, k]
        out["goals"][g.name] = dict(
            mean=float(jnp.mean(v)), cvar90=float(c90(v)), worst=float(jnp.max(v)),
            risk=float(prob.risk_of(g)(v)), samples=np.asarray(v).tolist())
    for c in prob.constraints:
        k = list(prob.all_goals).index(c.goal)
        val = float(prob.risk_of(c)(clean[:, k]) - c.upper)
        out.setdefault("constraints", {})[c.name] = dict(value=val, met=bool(val <= 1e-9))
    # linearised stability of every held-out sample and nominal poles (analytic backend:
    # MJX has no cheap closed-loop Jacobian here, and compiling one on CPU costs minutes)
    if prob.backend == "mjx":
        out["linear_stable_fraction"] = None
        out["nominal_poles"] = None
        out["linear_error"] = "skipped for backend='mjx' (evaluate the analytic twin for poles)"
        return out
    poles_batched, poles_nominal = _poles_fns(problem, gains, axes)
    nominal_batch = None if axes is None else _nominal_batch(prob.plant, plants)
    try:
        lin = poles_nominal(gains, plants)[None] if axes is None else poles_batched(gains, plants)
        margin = -np.max(np.real(np.asarray(lin)), axis=-1)[:n]
        out["linear_stable_fraction"] = float(np.mean(margin > 0))
        out["linear_margin_min"] = float(np.min(margin))
    except Exception as e:  # noqa: BLE001 - e.g. a backend without Jacobians
        out["linear_stable_fraction"] = None
        out["linear_error"] = repr(e)
    try:  # the nominal plant through the batched executable when there is one (one compile less)
        p = np.asarray(poles_nominal(gains, prob.plant) if nominal_batch is None
                       else poles_batched(gains, nominal_batch)[0])
        wn = np.abs(p)
        out["nominal_poles"] = dict(real=p.real.tolist(), imag=p.imag.tolist(),
                                    damping=(-p.real / np.where(wn > 0, wn, 1.0)).tolist(),
                                    natural_frequency=wn.tolist(), margin=float(-np.max(p.real)))
        coeffs = np.real(np.poly(p))
        r = routh(jnp.asarray(coeffs))
        out["routh"] = dict(coefficients=coeffs.tolist(), first_column=np.asarray(r.first_column).tolist(),
                            stable=bool(r.stable))
    except Exception as e:  # noqa: BLE001
        out["nominal_poles"] = None
        out["poles_error"] = repr(e)
    return out


_CACHE: dict = {}


def _values_fn(problem, gains, axes):
    """(problem with every leaf free, jitted values) - cached per problem and gains structure,
    so evaluating many gains of one problem compiles once."""
    key = (id(problem), jax.tree.structure(gains), tuple(np.shape(g) for g in jax.tree.leaves(gains)), repr(axes))
    if key not in _CACHE:
        prob = problem.replace(gains=gains, free=_free_all_real(gains))
        _CACHE[key] = (prob, jax.jit(lambda x, p: batched_values(prob, x, p, axes)), problem)
    prob, fn, _ = _CACHE[key]
    return prob, fn


def _poles_fns(problem, gains, axes):
    """(jit of the linearised poles over the samples, jit of the poles at one plant), gains an
    argument: the baseline and the tuned gains share the executables (and the persistent
    compilation cache keeps them across runs)."""
    key = ("poles", id(problem), jax.tree.structure(gains), tuple(np.shape(g) for g in jax.tree.leaves(gains)),
           repr(axes))
    if key not in _CACHE:
        prob, _ = _values_fn(problem, gains, axes)
        one = lambda g, p: _poles(prob, p, g)  # noqa: E731
        def batched(g, ps):
            ps, in_axes = fold_nominal(prob, ps, axes)  # as the rollouts: kinematics closed over
            return jax.vmap(lambda p: one(g, p), in_axes=(in_axes,))(ps)
        batched = jax.jit(batched) if axes is not None else None
        _CACHE[key] = (batched, jax.jit(one), problem)
    batched, nominal, _ = _CACHE[key]
    return batched, nominal


def _nominal_batch(nominal, plants):
    """``plants`` (a batch along axis 0) with every sample replaced by the ``nominal`` plant:
    the same shapes, dtypes and placement, so the batched poles executable serves the nominal
    plant too.  None when the batch is not a batch of the nominal's pytree type."""
    try:  # .at[].set keeps each leaf's dtype, weak type and sharding (a jit cache hit)
        return jax.tree.map(lambda b, x: b.at[...].set(jnp.broadcast_to(jnp.asarray(x, b.dtype), b.shape)),
                            plants, nominal)
    except (ValueError, TypeError):
        return None


def _free_all_real(gains):
    from tuning.params import Param
    return jax.tree.map(lambda _: Param("real", "full"), gains)


def evaluate(problem, gains, *, baseline=None, devices=None) -> dict:
    """Held-out report of ``gains`` and (side by side) of ``baseline`` (e.g. the analytic
    design); ``margin`` = baseline − tuned for each goal's CVaR_0.9 and risk aggregate.
    ``devices``: the held-out rollouts split over them (as :func:`tuning.tune`)."""
    out = {"tuned": gains_metrics(problem, gains, devices=devices)}
    if baseline is not None:
        out["baseline"] = gains_metrics(problem, baseline, devices=devices)
        out["margin"] = {name: dict(cvar90=out["baseline"]["goals"][name]["cvar90"] - d["cvar90"],
                                    risk=out["baseline"]["goals"][name]["risk"] - d["risk"])
                         for name, d in out["tuned"]["goals"].items()}
    return out
