"""Verification of gains, tuned or designed, against an analytic design.

``verify`` reports side by side: the closed-loop poles of every plant in a batch and their
margin to the imaginary axis, the distance to the design's poles, the Routh verdict of the
design's characteristic polynomial where one applies, the stable fraction over the batch,
and robustness metrics (ISE, IAE, peak error; mean, worst and CVaR over the batch) of
closed-loop rollouts.  It is the form in which every tuned result is published.

Equilibrium.  The set-point ``q_eq`` is an equilibrium of the closed loop only when the law
cancels gravity there (gravity compensation, computed torque, integral action); a PD loop
under gravity settles at an offset, k_P e = g(q) (lecture 10: k_P e = m g r cos theta).
Linearising at q_eq would then describe a point the loop never rests at.  So ``verify``
first finds, per plant sample, the closed-loop equilibrium q* at rest (qd = 0, reference
held at (q_eq, 0, 0)) by Newton's method on the torque balance

    R(q) = tau_law(q, qd = 0) - inverse_dynamics(q, 0, 0) = 0     (= tau - g(q) at rest)

starting from q_eq (for ``sampled_dt``, the law state s joins the unknowns and its update
must be stationary: R(q, s) = [tau_law(q, 0, s) - n(q, 0); s_next - s]), and linearises
there.  Newton converges to the equilibrium nearest q_eq in its basin, which need not be
stable (from a q_eq where gravity out-stiffens k_P it moves up to the unstable one): the
result says where it linearised.  Samples where Newton fails are linearised at q_eq, as
before, with a ``UserWarning``.
"""
from __future__ import annotations

import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from robjax import dynamics as dyn
from robjax import metrics
from robjax.control.protocol import Measurement, Reference
from robjax.design._linearize import (
    closed_loop_matrix,
    match_poles,
    pole_summary,
    sampled_closed_loop,
)
from robjax.design._routh import routh


class Verification(NamedTuple):
    poles: Any  # (batch, 2n) complex closed-loop poles
    margin: Any  # (batch,) -max Re(p)
    stable_fraction: float
    design_poles: Any
    pole_error: Any  # (batch,) largest distance to the design poles (nan without design)
    routh_first_column: Any
    routh_stable: Any
    rollout_metrics: dict  # name -> dict(mean, worst, cvar)
    equilibrium: Any = None  # (batch, n) where the loop was linearised (q* or q_eq)
    equilibrium_shift: Any = None  # (batch, n) equilibrium - q_eq (0 if q_eq is one)
    equilibrium_found: Any = None  # (batch,) bool: Newton converged (False: linearised at q_eq)
    cvar_level: float = 0.9  # CVaR_level of the rollout metrics (0.9: worst 10 %)


_NEWTON_ITERATIONS = 50


def _float(q):
    q = jnp.asarray(q)
    return q if jnp.issubdtype(q.dtype, jnp.floating) else q.astype(jnp.result_type(float))


def _newton(residual, z0, scale):
    """Newton's method for residual(z) = 0 from z0, a fixed number of iterations (jit/vmap
    friendly); a step is taken only while not converged and only if it is finite.
    Returns (z, converged) with converged = max |R| <= 1e3 eps * scale (and finite)."""
    tol = 1e3 * jnp.finfo(z0.dtype).eps * scale

    def body(_, z):
        r = residual(z)
        J = jax.jacfwd(residual)(z)
        dz = jnp.linalg.solve(J, r)
        ok = jnp.all(jnp.isfinite(dz)) & (jnp.max(jnp.abs(r)) > tol)
        return jnp.where(ok, z - dz, z)

    z = jax.lax.fori_loop(0, _NEWTON_ITERATIONS, body, z0)
    r = residual(z)
    return z, jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(z)) & (jnp.max(jnp.abs(r)) <= tol)


def closed_loop_equilibrium(plant, law, gains, q_eq, *, law_state=None, with_state=False):
    """Closed-loop equilibrium at rest by Newton from q_eq (see the module docstring).

    The reference is held at (q_eq, 0, 0).  Without ``with_state`` the law state is held at
    ``law_state`` (default ``law.init``) and the unknown is q; with it (sampled-data loops,
    e.g. integral action) the state is an unknown too and must be stationary under the
    law's update.  Returns ``(q_star, law_state_star, converged)``.
    """
    q_eq = _float(q_eq)
    n = q_eq.shape[0]
    zero = jnp.zeros_like(q_eq)
    ref = Reference(q_eq, zero, zero)
    s0 = law.init(gains, Measurement(t=0.0, q=q_eq, qd=zero)) if law_state is None else law_state
    s_flat, unravel = ravel_pytree(s0)

    def torque_balance(q, s):
        tau, s_next = law.step(gains, s, Measurement(t=0.0, q=q, qd=zero), ref)
        return tau - dyn.inverse_dynamics(plant, q, zero, zero), s_next

    scale = 1.0 + jnp.max(jnp.abs(dyn.inverse_dynamics(plant, q_eq, zero, zero)))
    if with_state and s_flat.shape[0] > 0:
        def residual(z):
            r, s_next = torque_balance(z[:n], unravel(z[n:]))
            return jnp.concatenate([r, ravel_pytree(s_next)[0] - z[n:]])

        z0 = jnp.concatenate([q_eq, s_flat.astype(q_eq.dtype)])
        z, ok = _newton(residual, z0, scale)
        return z[:n], unravel(z[n:]), ok
    q, ok = _newton(lambda q: torque_balance(q, s0)[0], q_eq, scale)
    return q, s0, ok
def verify(
    plants,
    law,
    gains,
    q_eq,
    *,
    batched: bool = False,
    design_poles=None,
    characteristic_polynomial=None,
    sampled_dt: float | None = None,
    rollout=None,
    cvar_level: float = 0.9,
    find_equilibrium: bool = True,
) -> Verification:
    """Verify ``gains`` of ``law`` on ``plants`` (a batch with a leading axis if ``batched``).

    Args:
      q_eq: the set-point; the reference is held at (q_eq, 0, 0).
      design_poles: the analytic design's closed-loop poles, to compare with.
      characteristic_polynomial: coefficients (highest power first) for a Routh verdict.
      sampled_dt: linearise the sampled-data loop over one period of this length (laws with
        state, e.g. integral action) instead of the continuous vector field.
      rollout: optional function ``plant -> Trajectory`` (e.g. a ``functools.partial`` of
        ``robjax.simulate.simulate``); its tracking error is summarised over the batch.
      cvar_level: the rollout metrics' CVaR is ``metrics.cvar(v, cvar_level)``, the mean of
        the worst ``1 - cvar_level`` fraction of the batch (0.9: worst 10 %).
      find_equilibrium: linearise at the closed-loop equilibrium found by Newton from q_eq
        (module docstring) rather than at q_eq itself.  ``equilibrium``,
        ``equilibrium_shift`` and ``equilibrium_found`` of the result say where it was done;
        a sample whose Newton solve fails is linearised at q_eq with a ``UserWarning``.
    """
    one = (lambda f: jax.vmap(f)) if batched else (lambda f: lambda p: jax.tree.map(lambda x: x[None], f(p)))
    q_eq = _float(q_eq)
    zero = jnp.zeros_like(q_eq)
    ref = Reference(q_eq, zero, zero)

    def poles_of(p):
        s0 = law.init(gains, Measurement(t=0.0, q=q_eq, qd=zero))
        if find_equilibrium:
            q_star, s_star, found = closed_loop_equilibrium(
                p, law, gains, q_eq, law_state=s0, with_state=sampled_dt is not None)
            q_lin = jnp.where(found, q_star, q_eq)
            s_lin = jax.tree.map(lambda a, b: jnp.where(found, a, b), s_star, s0)
        else:
            q_lin, s_lin, found = q_eq, s0, jnp.asarray(False)
        if sampled_dt is None:
            A = closed_loop_matrix(p, law, gains, q_lin, reference=ref, law_state=s_lin)
            poles = pole_summary(jnp.linalg.eigvals(A)).poles
        else:
            poles = sampled_closed_loop(p, law, gains, q_lin, dt=sampled_dt, reference=ref,
                                        law_state=s_lin)[1]
        return poles, q_lin, found

    poles, q_lin, found = one(poles_of)(plants)
    found = np.asarray(found, dtype=bool)
    if find_equilibrium and not found.all():
        bad = np.flatnonzero(~found).tolist()
        warnings.warn(
            f"verify: Newton found no closed-loop equilibrium near q_eq for sample(s) "
            f"{bad[:10]}{' ...' if len(bad) > 10 else ''}; they are linearised at q_eq, which "
            f"may not be an equilibrium of the loop (see Verification.equilibrium_found)",
            UserWarning, stacklevel=2)
    margin = -jnp.max(jnp.real(poles), axis=-1)
    stable_fraction = float(jnp.mean(margin > 0))
    if design_poles is not None:
        pole_error = np.array([match_poles(p, design_poles) for p in np.asarray(poles)])
    else:
        pole_error = np.full(poles.shape[0], np.nan)
    rc = rs = None
    if characteristic_polynomial is not None:
        r = routh(jnp.asarray(characteristic_polynomial))
        rc, rs = r.first_column, bool(r.stable)
    summary = {}
    if rollout is not None:
        def errors(p):
            tr = rollout(p)
            e = tr.q_ref - tr.q
            return dict(ise=metrics.ise(tr.t, e), iae=metrics.iae(tr.t, e), peak_error=metrics.peak_error(tr.t, e))

        vals = one(errors)(plants)
        summary = {k: dict(mean=float(jnp.mean(v)), worst=float(jnp.max(v)),
                           cvar=float(metrics.cvar(v, cvar_level)))
                   for k, v in vals.items()}
    q_lin = np.asarray(q_lin)
    return Verification(poles, margin, stable_fraction, design_poles, pole_error, rc, rs, summary,
                        equilibrium=q_lin, equilibrium_shift=q_lin - np.asarray(q_eq)[None],
                        equilibrium_found=found, cvar_level=float(cvar_level))


def format_report(v: Verification, title: str = "verification") -> str:
    """A plain-text table of a :class:`Verification` (for logs and experiment outputs)."""
    lines = [f"## {title}", ""]
    lines.append(f"stable fraction: {v.stable_fraction:.3f}   "
                 f"margin min/median: {float(np.min(v.margin)):.4g} / {float(np.median(v.margin)):.4g}")
    if v.design_poles is not None:
        dp = ", ".join(f"{complex(p):.4g}" for p in np.ravel(v.design_poles))
        lines.append(f"design poles: {dp}")
        lines.append(f"pole error to design (max over batch): {float(np.nanmax(v.pole_error)):.3e}")
    if v.equilibrium_found is not None:
        found = np.asarray(v.equilibrium_found)
        shift = float(np.max(np.abs(v.equilibrium_shift))) if np.size(v.equilibrium_shift) else 0.0
        lines.append(f"linearised at the closed-loop equilibrium (Newton) for {int(found.sum())}/"
                     f"{found.size} samples, at q_eq for the rest; max |q* - q_eq|: {shift:.4g}")
    ap = ", ".join(f"{complex(p):.4g}" for p in np.asarray(v.poles)[0])
    lines.append(f"closed-loop poles (first sample): {ap}")
    if v.routh_stable is not None:
        col = ", ".join(f"{float(c):.4g}" for c in np.asarray(v.routh_first_column))
        lines.append(f"Routh first column: [{col}] -> {'stable' if v.routh_stable else 'UNSTABLE'}")
    if v.rollout_metrics:
        lines += ["", f"| metric | mean | worst | CVaR{v.cvar_level:g} |", "|---|---|---|---|"]
        for k, d in v.rollout_metrics.items():
            lines.append(f"| {k} | {d['mean']:.4g} | {d['worst']:.4g} | {d['cvar']:.4g} |")
    return "\n".join(lines)
