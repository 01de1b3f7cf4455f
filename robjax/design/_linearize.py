"""Linearisation of plants and closed loops about an equilibrium.

Open loop (rx60 seed, eqs. 8-12): about (q_eq, 0) with u_eq = g(q_eq) and
x = [phi; phi'] = [q - q_eq; qd], v = u - u_eq,

    x' = A x + B v,   A = [[0, I], [-M^-1 dn/dq, -M^-1 dn/dqd]],   B = [[0], [M^-1]],

where n(q, qd) = C qd + g + f; without friction dn/dqd = 0 at rest and the seed's
A = [[0, I], [-J^-1 dG/dtheta, 0]], B = [[0], [J^-1]] follow.  Both come from ``jax.jacfwd``
of the exact forward dynamics, so they are exact and differentiable.

Closed loop: the Jacobian of the closed-loop vector field [qd; FD(q, qd, law(q, qd))] at the
equilibrium (stateless laws), or of the sampled-data map over one control period (any law,
its state included), whose eigenvalues z give s = log(z) / T.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from robjax import dynamics as dyn
from robjax import integrators
from robjax._max import max_at_argmax
from robjax.control.protocol import Measurement, Reference


class Linearization(NamedTuple):
    A: jax.Array
    B: jax.Array
    u_eq: jax.Array


def linearize(plant, q_eq, qd_eq=None) -> Linearization:
    """Open-loop (A, B) about (q_eq, qd_eq) with u_eq = inverse_dynamics(q_eq, qd_eq, 0)
    (= g(q_eq) at rest); state [q - q_eq; qd - qd_eq], input u - u_eq."""
    q_eq = jnp.asarray(q_eq)
    qd_eq = jnp.zeros_like(q_eq) if qd_eq is None else jnp.asarray(qd_eq)
    u_eq = dyn.inverse_dynamics(plant, q_eq, qd_eq, jnp.zeros_like(q_eq))
    n = q_eq.shape[0]

    def f(x, u):
        return jnp.concatenate([x[n:], dyn.forward_dynamics(plant, x[:n], x[n:], u)])

    x_eq = jnp.concatenate([q_eq, qd_eq])
    A = jax.jacfwd(f, argnums=0)(x_eq, u_eq)
    B = jax.jacfwd(f, argnums=1)(x_eq, u_eq)
    return Linearization(A, B, u_eq)


def controllability_matrix(A, B):
    """[B, AB, ..., A^(n-1) B]."""
    blocks, AkB = [], B
    for _ in range(A.shape[0]):
        blocks.append(AkB)
        AkB = A @ AkB
    return jnp.concatenate(blocks, axis=1)


def controllability_rank(A, B, rtol: float = 1e-9) -> jax.Array:
    """Numerical rank of the controllability matrix (singular values above rtol * largest)."""
    s = jnp.linalg.svd(controllability_matrix(A, B), compute_uv=False)
    return jnp.sum(s > rtol * s[0])


def _at_rest_reference(q_eq, reference):
    if reference is None:
        z = jnp.zeros_like(q_eq)
        return Reference(q_eq, z, z)
    return Reference(*reference)


def closed_loop_matrix(plant, law, gains, q_eq, reference=None, law_state=None):
    """Continuous-time closed-loop A_cl = d/dx [qd; FD(plant, q, qd, tau(q, qd))] at (q_eq, 0)
    for a law whose state does not evolve (held at ``law_state``, default ``law.init``).
    ``reference`` is a constant (q_d, qd_d, qdd_d), default the equilibrium at rest."""
    q_eq = jnp.asarray(q_eq)
    n = q_eq.shape[0]
    ref = _at_rest_reference(q_eq, reference)
    meas0 = Measurement(t=0.0, q=q_eq, qd=jnp.zeros_like(q_eq))
    state = law.init(gains, meas0) if law_state is None else law_state

    def f(x):
        q, qd = x[:n], x[n:]
        tau, _ = law.step(gains, state, Measurement(t=0.0, q=q, qd=qd), ref)
        return jnp.concatenate([qd, dyn.forward_dynamics(plant, q, qd, tau)])

    return jax.jacfwd(f)(jnp.concatenate([q_eq, jnp.zeros_like(q_eq)]))


def sampled_closed_loop(plant, law, gains, q_eq, *, dt, control_every=1, reference=None, law_state=None):
    """Jacobian Phi of the sampled-data closed loop over one control period T = dt * control_every
    (law state included, RK4 inner steps of :func:`robjax.integrators.step`), and the equivalent continuous poles log(eig Phi) / T
    (dead-beat modes, eig = 0, at the finite log(eps²) / T).  Returns (Phi, poles)."""
    q_eq = jnp.asarray(q_eq)
    n = q_eq.shape[0]
    ref = _at_rest_reference(q_eq, reference)
    meas0 = Measurement(t=0.0, q=q_eq, qd=jnp.zeros_like(q_eq))
    s0 = law.init(gains, meas0) if law_state is None else law_state
    s_flat, unravel = ravel_pytree(s0)

    T = dt * control_every

    def period(z):
        # the law state starts at t = 0 and is sampled at t = T, so integral action integrates
        # over the period (laws keep time only as differences t - t_prev); the stored sample
        # time t' = T does not depend on z, a dead-beat mode of Phi
        q, qd, s = z[:n], z[n:2 * n], unravel(z[2 * n:])
        tau, s = law.step(gains, s, Measurement(t=T, q=q, qd=qd), ref)
        for _ in range(control_every):
            q, qd = integrators.step(lambda q, qd: dyn.forward_dynamics(plant, q, qd, tau), q, qd, dt, "rk4")
        return jnp.concatenate([q, qd, ravel_pytree(s)[0]])

    z0 = jnp.concatenate([q_eq, jnp.zeros_like(q_eq), s_flat])
    Phi = jax.jacfwd(period)(z0)
    lam = jnp.linalg.eigvals(Phi).astype(jnp.result_type(1j * Phi.dtype.type(1)))
    # a dead-beat mode (lambda = 0: e.g. a law state overwritten every period, such as the
    # time of the last sample) decays infinitely fast; report it at log(eps^2)/T (finite)
    floor = jnp.finfo(Phi.dtype).eps ** 2
    lam = jnp.where(jnp.abs(lam) > floor, lam, floor)
    return Phi, jnp.log(lam) / T


class PoleSummary(NamedTuple):
    poles: jax.Array  # complex
    damping: jax.Array  # zeta = -Re / |p|
    natural_frequency: jax.Array  # |p|
    margin: jax.Array  # -max Re(p): distance of the rightmost pole to the imaginary axis
    stable: jax.Array  # margin > 0


def pole_summary(poles) -> PoleSummary:
    """Damping ratios, natural frequencies and stability margin of a set of poles."""
    poles = jnp.asarray(poles)
    wn = jnp.abs(poles)
    zeta = -jnp.real(poles) / jnp.where(wn > 0, wn, 1.0)
    margin = -max_at_argmax(jnp.real(poles))  # its derivative a gather (robjax._max)
    return PoleSummary(poles, zeta, wn, margin, margin > 0)


def closed_loop_poles(plant, law, gains, q_eq, reference=None) -> PoleSummary:
    """Eigenvalues of :func:`closed_loop_matrix` with damping, frequency and margin."""
    return pole_summary(jnp.linalg.eigvals(closed_loop_matrix(plant, law, gains, q_eq, reference)))


def batched_closed_loop_poles(plants, law, gains, q_eq, reference=None):
    """Closed-loop poles over a batch of plants (leading axis): the distribution of poles and
    the stable fraction.  The leaves equal in every plant are folded in as constants
    (:func:`robjax.uncertainty.vmap_samples`)."""
    from robjax.uncertainty import vmap_samples

    summary = vmap_samples(lambda p: closed_loop_poles(p, law, gains, q_eq, reference), plants)
    return summary, jnp.mean(summary.stable.astype(jnp.result_type(float)))


def match_poles(actual, desired):
    """Largest distance between two pole sets after a greedy nearest matching (order-free)."""
    import numpy as np

    a = list(np.asarray(actual).ravel())
    worst = 0.0
    for d in np.asarray(desired).ravel():
        k = int(np.argmin([abs(x - d) for x in a]))
        worst = max(worst, abs(a[k] - d))
        a.pop(k)
    return worst
