"""Verification of gains, tuned or designed, against an analytic design.

``verify`` reports side by side: the closed-loop poles of every plant in a batch and their
margin to the imaginary axis, the distance to the design's poles, the Routh verdict of the
design's characteristic polynomial where one applies, the stable fraction over the batch,
and robustness metrics (ISE, IAE, peak error; mean, worst and CVaR over the batch) of
closed-loop rollouts.  It is the form in which every tuned result is published.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robjax import metrics
from robjax.design._linearize import closed_loop_poles, match_poles, sampled_closed_loop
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


def cvar(x, alpha: float = 0.1):
    """Conditional value at risk: mean of the worst ``alpha`` fraction of the samples."""
    x = jnp.sort(jnp.ravel(x))[::-1]
    k = max(1, int(np.ceil(alpha * x.shape[0])))
    return jnp.mean(x[:k])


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
    cvar_alpha: float = 0.1,
) -> Verification:
    """Verify ``gains`` of ``law`` on ``plants`` (a batch with a leading axis if ``batched``).

    Args:
      q_eq: equilibrium (setpoint) about which the closed loop is linearised.
      design_poles: the analytic design's closed-loop poles, to compare with.
      characteristic_polynomial: coefficients (highest power first) for a Routh verdict.
      sampled_dt: linearise the sampled-data loop over one period of this length (laws with
        state, e.g. integral action) instead of the continuous vector field.
      rollout: optional function ``plant -> Trajectory`` (e.g. a ``functools.partial`` of
        ``robjax.simulate.simulate``); its tracking error is summarised over the batch.
    """
    one = (lambda f: jax.vmap(f)) if batched else (lambda f: lambda p: jax.tree.map(lambda x: x[None], f(p)))

    def poles_of(p):
        if sampled_dt is None:
            return closed_loop_poles(p, law, gains, q_eq).poles
        return sampled_closed_loop(p, law, gains, q_eq, dt=sampled_dt)[1]

    poles = one(poles_of)(plants)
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
        summary = {k: dict(mean=float(jnp.mean(v)), worst=float(jnp.max(v)), cvar=float(cvar(v, cvar_alpha)))
                   for k, v in vals.items()}
    return Verification(poles, margin, stable_fraction, design_poles, pole_error, rc, rs, summary)


def format_report(v: Verification, title: str = "verification") -> str:
    """A plain-text table of a :class:`Verification` (for logs and experiment outputs)."""
    lines = [f"## {title}", ""]
    lines.append(f"stable fraction: {v.stable_fraction:.3f}   "
                 f"margin min/median: {float(np.min(v.margin)):.4g} / {float(np.median(v.margin)):.4g}")
    if v.design_poles is not None:
        dp = ", ".join(f"{complex(p):.4g}" for p in np.ravel(v.design_poles))
        lines.append(f"design poles: {dp}")
        lines.append(f"pole error to design (max over batch): {float(np.nanmax(v.pole_error)):.3e}")
    ap = ", ".join(f"{complex(p):.4g}" for p in np.asarray(v.poles)[0])
    lines.append(f"closed-loop poles (first sample): {ap}")
    if v.routh_stable is not None:
        col = ", ".join(f"{float(c):.4g}" for c in np.asarray(v.routh_first_column))
        lines.append(f"Routh first column: [{col}] -> {'stable' if v.routh_stable else 'UNSTABLE'}")
    if v.rollout_metrics:
        lines += ["", "| metric | mean | worst | CVaR |", "|---|---|---|---|"]
        for k, d in v.rollout_metrics.items():
            lines.append(f"| {k} | {d['mean']:.4g} | {d['worst']:.4g} | {d['cvar']:.4g} |")
    return "\n".join(lines)
