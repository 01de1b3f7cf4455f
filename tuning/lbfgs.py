"""L-BFGS whose line search spends no extra evaluations: every trial point is one of
:func:`tuning.tune`'s loss-and-gradient evaluations, and the gradient of an accepted trial is
the next step's gradient.

From the base point x_b (loss L_b, gradient g_b) along the direction d = -H g_b (H the
L-BFGS inverse-Hessian estimate: :func:`optax.scale_by_lbfgs`, memory 10), the trial
x_t = x_b + t d (t = 1 first) is accepted when it meets Armijo's sufficient decrease
(Nocedal & Wright, Numerical Optimization, eq. 3.4, c1 = 1e-4):

    L(x_t) <= L_b + c1 t g_bᵀ d,

and then becomes the base: the memory takes s = x_t - x_b, y = g_t - g_b and the next trial
is x_t - H g_t.  Rejected (a larger loss, a non-finite one, or a step the tuner refused):
t <- t / 2 from the same base.  After ``MAX_BACKTRACKS`` halvings, or when -H g is not a
descent direction, the memory is cleared and the step restarts.  A refused trial within
rounding of the base (``stalled``) means the base is a minimum to working precision:
:func:`tuning.tune` counts it towards ``patience``.

Step sizes, in the tuned parameters' units (log-gains mostly):

* an empty memory (the start, a restart) steps along d = -g_b / ||g_b||_inf: the largest
  coordinate moves by 1 (a factor e on a log-parametrised gain), whatever the loss's scale;
* every d is capped to ||d||_inf <= r, a trust radius: ``MAX_STEP`` at first, doubled (up to
  ``MAX_STEP``) after a full step, the accepted step's size after a backtracked one.  So
  neither a huge quasi-Newton step nor a stability boundary near the optimum costs a string
  of refused trials every iteration.

Compared with a line search inside the optimiser (optax's backtracking ``value_fn``), an
iteration costs one loss-and-gradient instead of a loss-and-gradient plus at least one loss,
and the tuner's safeguards (divergence count, NaN-safe per-sample gradient) see every trial.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

MEMORY = 10
ARMIJO_C1 = 1e-4
MAX_BACKTRACKS = 20
MAX_STEP = 2.0  # largest coordinate move of one trial (t = 1)

_lbfgs = optax.scale_by_lbfgs(memory_size=MEMORY)


class State(NamedTuple):
    memory: Any          # optax.ScaleByLBFGSState at the base point
    x: Any               # base point x_b (the last accepted trial)
    loss: jax.Array      # L_b
    grad: Any            # g_b
    direction: Any       # d
    t: jax.Array         # step length of the pending trial
    backtracks: jax.Array
    started: jax.Array   # False until the first evaluation is taken as the base
    accepted: jax.Array  # whether the last evaluated trial was accepted
    stalled: jax.Array   # it was refused but sat within rounding of the base (converged)
    radius: Any = MAX_STEP  # cap on the next direction's ||d||_inf (trust radius)


def init(x) -> State:
    zeros = jax.tree.map(jnp.zeros_like, x)
    dtype = jnp.result_type(*jax.tree.leaves(x))
    return State(memory=_lbfgs.init(x), x=x, loss=jnp.asarray(jnp.inf, dtype), grad=zeros, direction=zeros,
                 t=jnp.asarray(1.0, dtype), backtracks=jnp.asarray(0), started=jnp.asarray(False),
                 accepted=jnp.asarray(False), stalled=jnp.asarray(False),
                 radius=jnp.asarray(MAX_STEP, dtype))


def _where(c, a, b):
    return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)


def _unit_step(grad):
    """-g / ||g||_inf (zero for g = 0): the first step of an empty memory."""
    norm = optax.tree.norm(grad, ord=jnp.inf)
    scale = 1.0 / jnp.where(norm > 0, norm, 1.0)  # g = 0 stays 0
    return jax.tree.map(lambda g: -scale * g, grad)


def _restart(x, grad):
    """(d, memory) of a cleared memory at (x, g): d = :func:`_unit_step`."""
    _, memory = _lbfgs.update(grad, _lbfgs.init(x), x)
    return _unit_step(grad), memory


def _capped(d, radius):
    """d shrunk to ||d||_inf <= radius."""
    norm = optax.tree.norm(d, ord=jnp.inf)
    return jax.tree.map(lambda v: v * (radius / jnp.maximum(norm, radius)), d)


def _direction(memory, x, grad, radius):
    """(d = -H g, memory updated with (x, g)); the cleared memory's when the memory is empty
    or -H g is not descent; capped to ||d||_inf <= radius."""
    h, new = _lbfgs.update(grad, memory, x)
    d = jax.tree.map(jnp.negative, h)
    d0, fresh = _restart(x, grad)
    use = (memory.count > 0) & (optax.tree.vdot(grad, d) < 0)
    return _capped(_where(use, d, d0), radius), _where(use, new, fresh)


def step(state: State, x, loss, grad):
    """(next trial point, state) after evaluating (``loss``, ``grad``) at the trial ``x``
    (module docstring).  ``loss`` = inf marks a trial the caller refused."""
    slope = optax.tree.vdot(state.grad, state.direction)
    armijo = jnp.isfinite(loss) & (loss <= state.loss + ARMIJO_C1 * state.t * slope)
    take = ~state.started | armijo
    eps = jnp.finfo(state.t.dtype).eps
    size = jnp.maximum(1.0, optax.tree.norm(state.x, ord=jnp.inf))
    moved = state.t * optax.tree.norm(state.direction, ord=jnp.inf)
    stalled = ~take & (moved <= 16 * eps * size)
    # trust radius: doubled (up to MAX_STEP) after a full step, the accepted step's size
    # after a backtracked one, so the next trial starts where the last one succeeded
    radius = jnp.where(~state.started, MAX_STEP,
                       jnp.minimum(MAX_STEP, jnp.where(state.t == 1, 2 * state.radius, moved)))
    radius = jnp.where(take, radius, state.radius)
    d_new, mem_new = _direction(state.memory, x, grad, radius)
    # rejected: halve t; after MAX_BACKTRACKS, clear the memory and restart along -g_b
    give_up = ~take & (state.backtracks + 1 >= MAX_BACKTRACKS)
    d0, fresh = _restart(state.x, state.grad)
    d_back = _where(give_up, d0, state.direction)
    mem_back = _where(give_up, fresh, state.memory)
    one = jnp.ones_like(state.t)
    t_back = jnp.where(give_up, one, state.t / 2)
    new = State(
        memory=_where(take, mem_new, mem_back),
        x=_where(take, x, state.x),
        loss=jnp.where(take, loss, state.loss),
        grad=_where(take, grad, state.grad),
        direction=_where(take, d_new, d_back),
        t=jnp.where(take, one, t_back),
        backtracks=jnp.where(take | give_up, 0, state.backtracks + 1),
        started=jnp.asarray(True),
        accepted=take,
        stalled=stalled,
        radius=radius,
    )
    trial = jax.tree.map(lambda b, v: b + new.t * v, new.x, new.direction)
    return trial, new
