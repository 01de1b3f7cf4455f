"""Whole-horizon rollout kernel: set-point regulation or trajectory tracking of a serial
chain, every time step of every environment inside one GPU kernel (Pallas), the state kept
on chip.

``simulate`` compiles one control period to a few fused kernels and launches them once per
time step; at small batches a GPU then waits on launches (bench: ~5 us per step at batch
1024 on an H100), and at large ones each kernel round-trips the state through memory.  Here
the loop over time runs *inside* the kernel: one launch for the horizon, each thread block
holding ``block`` environments' joint positions and velocities in registers, written back
once at the end.

The closed loop is the bench's (``robjax.bench``): PD on the true state to a constant
reference, tau = K_P (q_r - q) - K_D qd (or PD + gravity, PD + feedforward, computed torque,
P, PI, PID with saturation and anti-windup: :func:`_controller`; or a reference trajectory,
whose values at the control instants are tables every environment reads per step), the
chain's friction, forward dynamics by the unrolled CRBA + RNEA + LDL^T
(:mod:`robjax.plants._unrolled`, :mod:`robjax._ldlt`, the same scalar code as the fast
path) and semi-implicit Euler,

    qd_{k+1} = qd_k + h M^-1 (tau_k - n(q_k, qd_k)),   q_{k+1} = q_k + h qd_{k+1},

with the integrated squared error ISE = h sum_k |q_r - q_k|^2 (k = 0 .. T-1).  The reference
and concrete gains are constants folded into the kernel (as the fast path closes over them);
the initial states are the batch, and so may the plant and the gains be: a batched plant
(:func:`robjax.uncertainty.sample`) gives each environment its own masses, payload or
friction, read per environment beside its state, while the leaves equal over the batch stay
constants (zeros pruned); batched gains give each its own gain set (a gain grid, a
population of candidates), and traced gains are read the same way.  No trajectory is
recorded and no divergence guard is applied: it is the Monte Carlo throughput path, checked against
``simulate`` in the tests (tests/test_fused_rollout.py).

:func:`pd_setpoint_rollout` runs the Pallas kernel on a GPU and the same step function as a
plain ``fori_loop`` over the batch elsewhere (``kernel="auto"``); its gradient (``jax.grad``
w.r.t. the initial states, traced gains and reference tables) is taken through the plain
loop (``custom_vjp``).
"""
from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robjax import _ldlt
from robjax import _scalar as s
from robjax._checks import first_if_same_in_every_sample, is_concrete
from robjax.control import (P, PD, PI, PID, ComputedTorque, PDFeedforward, PDGains, PDGravity, PGains, PIDGains,
                            PIGains)
from robjax.plants import _unrolled
from robjax.plants.chain import SerialChain

KERNELS = ("auto", "pallas", "loop")


class KernelRollout(NamedTuple):
    """What :func:`setpoint_rollout` returns per environment: the final state, ISE =
    h sum_k |q_d(t_k) - q_k|^2, the peak error max_k |q_d - q|_inf and the peak torque
    max_k |tau_k|_inf (the law's, after its saturation), k = 0 .. T-1."""

    q: jax.Array
    qd: jax.Array
    ise: jax.Array
    max_error: jax.Array
    max_torque: jax.Array


def _gain_rows(name, v, n):
    """A scalar, per-joint (n,) or full (n, n) gain as n rows of n Python floats (ValueError
    naming a traced, misshapen or non-finite one)."""
    if not is_concrete(v):
        raise ValueError(f"{name} must be concrete (folded into the kernel), got a tracer")
    a = np.asarray(v, np.float64)
    if a.ndim == 2 and a.shape != (n, n) or a.ndim > 2 or a.ndim == 1 and a.shape != (n,):
        raise ValueError(f"{name} must be a scalar, ({n},) or ({n}, {n}), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    K = a if a.ndim == 2 else np.diag(np.broadcast_to(a, (n,)))
    return [[float(x) for x in row] for row in K]


def _reference_constants(q_ref, n):
    if not is_concrete(q_ref):
        raise ValueError("q_ref must be concrete (folded into the kernel), got a tracer")
    a = np.asarray(q_ref, np.float64)
    if a.ndim > 1 or a.ndim == 1 and a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"q_ref must be a finite scalar or ({n},) set point, or a reference t -> (q, qd, qdd), "
                         f"got {a}")
    return [float(x) for x in np.broadcast_to(a, (n,))]


def _reference_tables(reference, law, n, steps, dt, dtype):
    """The reference's (q_d, qd_d, qdd_d) at the control instants t_k = k h (k < steps, as
    ``simulate`` evaluates it), and for PD + feedforward the model's inverse dynamics along
    it: a list of (steps,) arrays, 3n (4n), read per time step inside the kernel."""
    from robjax import dynamics
    from robjax.simulate import check_reference, period_times, reference_at

    check_reference(reference, n, dtype)
    r = jax.vmap(lambda t: reference_at(reference, t, n, dtype))(period_times(steps, dt, 1))
    cols = [r.q, r.qd, r.qdd]
    if isinstance(law, PDFeedforward):
        cols.append(jax.vmap(lambda a, b, c: dynamics.inverse_dynamics(law.model, a, b, c))(r.q, r.qd, r.qdd)
                    .astype(dtype))
    return [c[:, i] for c in cols for i in range(n)]


def _set_point_feedforward(law, qr, n):
    """PD + feedforward's tau_ff at a set point, the model's inverse dynamics at (q_r, 0, 0)
    (gravity; Coulomb friction at rest is zero), as Python floats."""
    from robjax import dynamics

    z = np.zeros(n)
    return [float(x) for x in np.asarray(dynamics.inverse_dynamics(law.model, np.asarray(qr), z, z), np.float64)]


PD_FAMILY = (PD, PDGravity, PDFeedforward, ComputedTorque)
PID_FAMILY = (P, PI, PID)


class _GainSlots(NamedTuple):
    """A gain read per environment: its entries are the gain columns start, start + 1, ...
    (a scalar, a per-joint (n,) or a full (n, n) gain, row-major)."""

    start: int
    shape: tuple


def _gain_fn(name, v, n):
    """(x (n scalars), g (the gain columns)) -> K x, for a gain given as :func:`_gain_rows`
    accepts (folded in) or as :class:`_GainSlots` (read from g; off-diagonal zeros pruned)."""
    slot = isinstance(v, _GainSlots)
    if not slot:
        K = _gain_rows(name, v, n)
    elif v.shape == ():
        K = [[v.start if i == j else 0.0 for j in range(n)] for i in range(n)]
    elif v.shape == (n,):
        K = [[v.start + i if i == j else 0.0 for j in range(n)] for i in range(n)]
    else:
        K = [[v.start + n * i + j for j in range(n)] for i in range(n)]

    def apply(x, g):
        rows = [[g[k] if slot and type(k) is int else k for k in row] for row in K]
        return [s.add(*(s.mul(k, xj) for k, xj in zip(row, x))) for row in rows]

    return apply


def _gain_columns(gains, n, B, batched, dtype):
    """(gains with each leaf read per environment replaced by :class:`_GainSlots`, their
    columns (B, k)): a traced leaf (a gain under ``jit`` or being differentiated) is broadcast
    to every environment, and with ``batched`` every leaf but a 0-d one (shared, traced or
    not) has a leading axis of length B (one gain per environment); concrete shared leaves
    stay as they are (folded in)."""
    if not (isinstance(gains, tuple) and hasattr(gains, "_fields")):
        return gains, jnp.zeros((B, 0), dtype)  # _controller names the wrong type
    slots, cols, k = {}, [], 0
    for name in gains._fields:
        v = getattr(gains, name)
        shared = not batched or np.ndim(v) == 0  # a 0-d gain cannot carry a batch axis
        if v is None or shared and is_concrete(v):
            continue  # shared and concrete: folded in
        a = jnp.asarray(v, dtype)
        if not shared and a.shape[0] != B:
            raise ValueError(f"gains.{name}: batched_gains=True needs a leading axis of length batch = {B}, "
                             f"got shape {a.shape}")
        shape = a.shape if shared else a.shape[1:]
        if shape not in ((), (n,), (n, n)):
            raise ValueError(f"{name} must be a scalar, ({n},) or ({n}, {n}) per environment, got shape {shape}")
        if is_concrete(a) and not np.all(np.isfinite(np.asarray(a))):
            raise ValueError(f"{name} must be finite, got non-finite entries")
        a = jnp.broadcast_to(a, (B,) + shape).reshape(B, -1)
        slots[name] = _GainSlots(k, shape)
        cols.append(a)
        k += a.shape[1]
    return gains._replace(**slots), (jnp.concatenate(cols, 1) if cols else jnp.zeros((B, 0), dtype))


def _limit_constants(limit, n):
    if limit is None:
        return None
    if not is_concrete(limit):
        raise ValueError("law.limit must be concrete (folded into the kernel), got a tracer")
    a = np.asarray(limit, np.float64)
    if a.ndim > 1 or a.ndim == 1 and a.shape != (n,) or not np.all(np.isfinite(a) & (a > 0)):
        raise ValueError(f"law.limit must be a positive finite scalar or ({n},) torque limit, got {a}")
    return [float(x) for x in np.broadcast_to(a, (n,))]


def _controller(law, gains, n, dt, pin_trig):
    """(m, law_step) with ``law_step(q, qd, z, r, e, g) -> (tau, z_next)`` on scalars, ``z``
    the law's m state scalars (zeros at t = 0), ``r`` the reference now (q_d, qd_d, qdd_d and
    PD + feedforward's tau_ff, lists of n scalars), e = q_d - q and ``g`` the gain columns
    (:func:`_gain_columns`); e' = qd_d - qd:

    * PD: tau = K_P e + K_D e'; PD + gravity adds the model's g^(q); PD + feedforward the
      model's inverse dynamics along the reference; computed torque
      tau = M^(q) (qdd_d + K_P e + K_D e') + n^(q, qd) (the model's inverse dynamics,
      friction included), as :mod:`robjax.control.centralized`;
    * P, PI, PID (:mod:`robjax.control._pid`, lee-meen408 lecture 10): v = K_P e + I + K_D e_D
      (e_D = e', or -qd with ``derivative="measurement"``),
      tau = sat(v), and the integral action I_{k+1} = I_k + h r_k with r_k = K_I e_k,
      0 while clamped (``anti_windup="clamping"``: |v| > limit and e v > 0), or
      K_I e_k + K_b (tau_k - v_k) (``"back_calculation"``); m = n (I), 0 for P."""
    if isinstance(law, PID_FAMILY):
        return _pid_controller(law, gains, n, dt)
    if not isinstance(law, PD_FAMILY):
        raise ValueError("law must be PD(), PDGravity(model), PDFeedforward(model), ComputedTorque(model), P(), "
                         f"PI() or PID() of robjax.control, got {type(law).__name__}")
    if not isinstance(gains, PDGains):
        raise ValueError(f"gains must be a robjax.control.PDGains for {type(law).__name__}, got {type(gains).__name__}")
    KP, KD = _gain_fn("kp", gains.kp, n), _gain_fn("kd", gains.kd, n)
    model_tau = _model_torque(law, n, pin_trig)

    def law_step(q, qd, z, r, e, g):
        _, qdr, qddr, ff = r
        ed = [s.sub(a, b) for a, b in zip(qdr, qd)]
        v = [s.add(a, b) for a, b in zip(KP(e, g), KD(ed, g))]
        if isinstance(law, ComputedTorque):
            v = [s.add(a, b) for a, b in zip(qddr, v)]
        if isinstance(law, PDFeedforward):
            v = [s.add(a, b) for a, b in zip(ff, v)]
        return model_tau(q, qd, v), z

    return 0, law_step


def _model_torque(law, n, pin_trig):
    """(q, qd, v) -> tau as scalars, the PD family's model-based part (:func:`_controller`): PD
    and PD + feedforward (whose tau_ff is a reference table) add nothing; PD + gravity
    tau = g^(q) + v; computed torque tau = M^(q) v + n^(q, qd)."""
    if type(law) is PD:
        return lambda q, qd, v: v
    _check_model(law, n)
    if isinstance(law, PDFeedforward):
        return lambda q, qd, v: v
    model = law.model
    links, a0 = _unrolled.link_data(model)
    zero = [0.0] * n

    def tau(q, qd, v):
        kin = _unrolled.kinematics(links, q, pin=pin_trig)
        if isinstance(law, PDGravity):
            return [s.add(g, x) for g, x in zip(_unrolled.rnea(links, a0, kin, zero, zero), v)]
        f = _unrolled.friction(model, qd)
        return [s.add(t, x) for t, x in zip(_unrolled.rnea(links, a0, kin, qd, v), f)]

    return tau


def _check_model(law, n):
    model = law.model
    if not isinstance(model, SerialChain) or model.dof != n or np.ndim(model.mass) != 1:
        raise ValueError(f"law.model must be one robjax.plants.SerialChain of {n} joints (the controller's "
                         f"nominal model), got {type(model).__name__}")
    if not all(is_concrete(x) for x in jax.tree.leaves(model)):
        raise ValueError("law.model: every leaf must be concrete (folded into the kernel)")


def _pid_controller(law, gains, n, dt):
    kind = type(law)
    want = {P: PGains, PI: PIGains, PID: PIDGains}[kind]
    if not isinstance(gains, want):
        raise ValueError(f"gains must be a robjax.control.{want.__name__} for {kind.__name__}, got "
                         f"{type(gains).__name__}")
    KP = _gain_fn("kp", gains.kp, n)
    KI = None if kind is P else _gain_fn("ki", gains.ki, n)
    KD = _gain_fn("kd", gains.kd, n) if kind is PID else None
    lim = _limit_constants(law.limit, n)
    wind = "none" if kind is P else law.anti_windup
    KB = _gain_fn("kb", gains.kb, n) if wind == "back_calculation" else None

    measured = kind is PID and law.derivative == "measurement"

    def law_step(q, qd, z, r, e, g):
        qdr = r[1]
        v = [s.add(a, b) for a, b in zip(KP(e, g), z)] if z else KP(e, g)
        if KD is not None:
            ed = [s.neg(b) for b in qd] if measured else [s.sub(a, b) for a, b in zip(qdr, qd)]
            v = [s.add(a, b) for a, b in zip(v, KD(ed, g))]
        u = v if lim is None else [jnp.clip(x, -L, L) for x, L in zip(v, lim)]
        if KI is None:
            return u, z
        r = KI(e, g)
        if wind == "clamping":
            r = [jnp.where((jnp.abs(x) > L) & (ei * x > 0), 0.0, ri) for x, L, ei, ri in zip(v, lim, e, r)]
        elif wind == "back_calculation":
            r = [s.add(ri, c) for ri, c in zip(r, KB([s.sub(a, b) for a, b in zip(u, v)], g))]
        return u, [s.add(zi, s.mul(dt, ri)) for zi, ri in zip(z, r)]

    return (0 if KI is None else n), law_step


def _split_plant(plant, B):
    """(one plant with every leaf that is equal over the batch, [(field, shape)] of the
    leaves that vary, their elements as columns (B, k) float64 NumPy) of a batched plant
    (every leaf with a leading axis of length B, as :func:`robjax.uncertainty.sample`
    returns); an unbatched plant as it is, with no columns."""
    if np.ndim(plant.mass) == 1:
        return plant, [], np.zeros((B, 0))
    constant, varying, cols = {}, [], []
    for f in dataclasses.fields(plant):
        if f.metadata.get("static", False):
            continue
        leaf = getattr(plant, f.name)
        if np.ndim(leaf) == 0 or np.shape(leaf)[0] != B:
            raise ValueError(f"plant: a batched plant needs a leading axis of length batch = {B} on every leaf "
                             f"(uncertainty.sample(plant, spec, key, {B})), got {f.name} with shape {np.shape(leaf)}")
        # NumPy, not jnp: under jit a jnp constant would be a tracer, not folded
        first = first_if_same_in_every_sample(leaf)
        x = np.asarray(leaf, np.float64)
        constant[f.name] = x[0].astype(leaf.dtype) if first is None else first  # varying: its shape and dtype
        if first is None:
            varying.append((f.name, x.shape[1:]))
            cols.append(x.reshape(B, -1))
    cols = np.concatenate(cols, 1) if cols else np.zeros((B, 0))
    return dataclasses.replace(plant, **constant), varying, cols


def _with_columns(plant, varying, cols):
    """``plant`` with each varying leaf a :class:`~robjax.plants._unrolled.PerEnvLeaf` over
    the arrays ``cols`` (one per element, in :func:`_split_plant`'s order)."""
    if not varying:
        return plant
    leaves, k = {}, 0
    for name, shape in varying:
        idx = list(np.ndindex(*shape))
        leaves[name] = _unrolled.PerEnvLeaf(dict(zip(idx, cols[k:k + len(idx)])), shape, getattr(plant, name).dtype)
        k += len(idx)
    return dataclasses.replace(plant, **leaves)


def _step_fn(plant, varying, n_plant_cols, law, gains, q_ref, dt, pin_trig=True):
    """(m, step) with ``step(k, q, qd, z, cols, tabs) -> (q, qd, z, e, tau)``: period k on
    scalars (arrays of any one shape: a kernel block or the whole batch), ``z`` the law's m
    state scalars (:func:`_controller`); ``q_ref`` a set point (constants) or None: the
    reference is read from ``tabs`` at k (:func:`_reference_tables`); the plant's varying
    leaves (``varying``, :func:`_split_plant`) are read from the first ``n_plant_cols`` columns, the gains' (their
    :class:`_GainSlots`) from the rest, the others are constants; ``pin_trig``: the
    joint trig's pins (:func:`robjax.plants._unrolled.joint_trig`; off for a Pallas kernel:
    on a GPU they are optimisation barriers, which a kernel cannot lower)."""
    n = plant.dof
    m, law_step = _controller(law, gains, n, dt, pin_trig)
    fixed = None if varying else _unrolled.link_data(plant)
    if q_ref is not None:
        qr = _reference_constants(q_ref, n)
        at_rest = [0.0] * n
        ff = _set_point_feedforward(law, qr, n) if isinstance(law, PDFeedforward) else at_rest
        constant = (qr, at_rest, at_rest, ff)

    def reference(k, tabs):
        if q_ref is not None:
            return constant
        r = [tab[k] for tab in tabs]
        q_d, qd_d, qdd_d = (r[j * n:(j + 1) * n] for j in range(3))
        return q_d, qd_d, qdd_d, r[3 * n:] or [0.0] * n  # tau_ff: PD + feedforward's

    def step(k, q, qd, z, cols, tabs):
        p = _with_columns(plant, varying, cols[:n_plant_cols])
        links, a0 = fixed or _unrolled.link_data(p)
        r = reference(k, tabs)
        err = [s.sub(r[0][i], q[i]) for i in range(n)]
        tau, z = law_step(q, qd, z, r, err, cols[n_plant_cols:])
        kin = _unrolled.kinematics(links, q, pin=pin_trig)
        M = _unrolled.crba(links, kin)
        nb = _unrolled.rnea(links, a0, kin, qd, [0.0] * n)
        f = _unrolled.friction(p, qd)  # the chain's friction, zero terms pruned
        qdd = _ldlt.ldlt_solve_scalars(M, [s.sub(s.sub(tau[i], f[i]), nb[i]) for i in range(n)])
        qd = [s.add(qd[i], s.mul(dt, qdd[i])) for i in range(n)]
        q = [s.add(q[i], s.mul(dt, qd[i])) for i in range(n)]
        return q, qd, z, err, tau

    return m, step


def _horizon(period, q, qd, cols, tabs, steps, dt):
    """fori_loop over the horizon: (q, qd, ISE, max |e|, max |tau|) after ``steps`` periods
    from lists q, qd
    (``period``: :func:`_step_fn`'s (m, step); the law's state starts at zero; ``cols``: the
    per-environment columns, constant over time; ``tabs``: the reference tables, indexed by
    the period)."""
    m, step = period
    like = q[0]

    def arr(x):
        return x if not isinstance(x, float) else jnp.full(like.shape, x, like.dtype)

    def peak(xs):
        return functools.reduce(jnp.maximum, [jnp.abs(arr(x)) for x in xs])

    def body(k, c):
        q, qd, z, J, E, U = c
        q, qd, z, err, tau = step(k, list(q), list(qd), list(z), cols, tabs)
        e2 = s.add(*(s.mul(e, e) for e in err))
        return (tuple(map(arr, q)), tuple(map(arr, qd)), tuple(map(arr, z)), J + dt * arr(e2),
                jnp.maximum(E, peak(err)), jnp.maximum(U, peak(tau)))

    zero = like - like
    q, qd, _, J, E, U = jax.lax.fori_loop(0, steps, body, (tuple(q), tuple(qd), (zero,) * m, zero, zero, zero))
    return list(q), list(qd), J, E, U


def _triton_params(block):
    """Triton (not Mosaic GPU) compiler parameters: a block's environments one per lane."""
    from jax.experimental.pallas import triton as plt

    params = getattr(plt, "CompilerParams", None) or getattr(plt, "TritonCompilerParams")
    return params(num_warps=max(1, block // 32), num_stages=1)


def _pallas(step, q0, qd0, cols, tabs, steps, dt, block, interpret):
    """The kernel: each block's states, columns in registers; the reference tables (shared by
    every environment) left in global memory and read one entry per time step."""
    from jax.experimental import pallas as pl

    B, n = q0.shape
    k, nt = cols.shape[1], len(tabs)
    spec = pl.BlockSpec((block,), lambda i: (i,))

    def kernel(*refs):
        q = [r[...] for r in refs[:n]]
        qd = [r[...] for r in refs[n:2 * n]]
        c = [r[...] for r in refs[2 * n:2 * n + k]]
        q, qd, *metrics = _horizon(step, q, qd, c, list(refs[2 * n + k:2 * n + k + nt]), steps, dt)
        for r, v in zip(refs[2 * n + k + nt:], q + qd + metrics):
            r[...] = v

    outs = pl.pallas_call(
        kernel, grid=(B // block,), in_specs=[spec] * (2 * n + k) + [pl.BlockSpec(memory_space=pl.ANY)] * nt,
        out_specs=[spec] * (2 * n + 3), out_shape=[jax.ShapeDtypeStruct((B,), q0.dtype)] * (2 * n + 3),
        interpret=interpret, compiler_params=_triton_params(block),
    )(*[q0[:, i] for i in range(n)], *[qd0[:, i] for i in range(n)], *[cols[:, j] for j in range(k)], *tabs)
    return KernelRollout(jnp.stack(outs[:n], 1), jnp.stack(outs[n:2 * n], 1), *outs[2 * n:])


def _loop(step, q0, qd0, cols, tabs, steps, dt):
    n = q0.shape[1]
    q, qd, *metrics = _horizon(step, [q0[:, i] for i in range(n)], [qd0[:, i] for i in range(n)],
                               [cols[:, j] for j in range(cols.shape[1])], list(tabs), steps, dt)
    return KernelRollout(jnp.stack(q, 1), jnp.stack(qd, 1), *metrics)


def setpoint_rollout(plant, law, gains, q_ref, q0, qd0=None, *, dt: float, steps: int,
                     batched_gains: bool = False, kernel: str = "auto", block: int = 128,
                     interpret: bool = False):
    """:class:`KernelRollout` (q_T (B, n), qd_T (B, n), ISE, peak error, peak torque (B,)) of
    set-point regulation to ``q_ref`` (a scalar or
    (n,) set point) or of tracking it (a reference ``t -> (q_d, qd_d, qdd_d)``, e.g. a
    :mod:`robjax.trajectory`; ISE of q_d(t_k) - q_k) from a batch of initial states under
    ``law`` (:func:`_controller`): ``PD()``, ``PDGravity(model)``, ``PDFeedforward(model)`` or
    ``ComputedTorque(model)`` of :mod:`robjax.control` with ``gains`` a ``PDGains``, and
    ``model`` the controller's nominal chain; or ``P()``, ``PI()``, ``PID()`` (torque
    ``limit``, ``anti_windup``) with ``PGains``, ``PIGains``, ``PIDGains``; every gain a
    scalar, per-joint or full matrix.  The law behaves as in ``simulate`` from rest at t = 0
    (PID's integral action starts at zero).  Concrete gains are folded into the kernel;
    traced ones (under ``jit``, or differentiated: the gradient w.r.t. the gains goes through
    the plain loop) and, with ``batched_gains=True``, one set per environment (every gain
    with a leading axis of length B: a gain grid, a population of candidates) are read per
    environment, as the plant's varying leaves are.

    ``plant``: one chain for every environment, or a batched one (every leaf with a leading
    axis of length B, as :func:`robjax.uncertainty.sample` returns), a Monte Carlo over
    payloads, masses or friction against the law's fixed model: its leaves equal over the
    batch are folded in as constants, each element of the others is read per environment
    (one more kernel input).  ``kernel``: "pallas" (one GPU kernel for the whole horizon;
    ``interpret=True`` runs it on any backend, slowly, to check it), "loop" (the same step
    as a plain ``fori_loop`` over the batch) or "auto" (pallas on a GPU, else loop).  The batch
    is padded to a multiple of ``block`` for the kernel."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
    if not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"steps must be a positive int, got {steps!r}")
    if not (isinstance(dt, (int, float)) and dt > 0):
        raise ValueError(f"dt must be a positive number, got {dt!r}")
    if not (isinstance(block, int) and block >= 1 and block & (block - 1) == 0):
        raise ValueError(f"block must be a positive power of two, got {block!r}")
    if not isinstance(plant, SerialChain):
        raise ValueError(f"plant must be a robjax.plants.SerialChain, got {type(plant).__name__}")
    q0 = jnp.asarray(q0)
    if q0.ndim != 2 or q0.shape[1] != plant.dof:
        raise ValueError(f"q0 must have shape (batch, {plant.dof}), got {q0.shape}")
    qd0 = jnp.zeros_like(q0) if qd0 is None else jnp.asarray(qd0, q0.dtype)
    if qd0.shape != q0.shape:
        raise ValueError(f"qd0 must have the shape of q0 {q0.shape}, got {qd0.shape}")
    if not all(is_concrete(x) for x in jax.tree.leaves(plant)):
        raise ValueError("plant: every leaf must be concrete (the kernel folds the plant in as constants)")
    if not isinstance(batched_gains, bool):
        raise ValueError(f"batched_gains must be a bool, got {batched_gains!r}")
    B = q0.shape[0]
    plant, varying, plant_cols = _split_plant(plant, B)
    gains, gain_cols = _gain_columns(gains, plant.dof, B, batched_gains, q0.dtype)
    use_pallas = kernel == "pallas" or (kernel == "auto" and jax.default_backend() == "gpu")
    tracking = callable(q_ref)
    tabs = tuple(_reference_tables(q_ref, law, plant.dof, steps, float(dt), q0.dtype)) if tracking else ()
    step = _step_fn(plant, varying, plant_cols.shape[1], law, gains, None if tracking else q_ref, float(dt),
                    pin_trig=not use_pallas)
    cols = jnp.concatenate([jnp.asarray(plant_cols, q0.dtype), gain_cols], 1)
    return _rollout(step, float(dt), steps, block, interpret, use_pallas, q0, qd0, cols, tabs)


def pd_setpoint_rollout(plant, kp, kd, q_ref, q0, qd0=None, *, dt: float, steps: int,
                        batched_gains: bool = False, kernel: str = "auto", block: int = 128,
                        interpret: bool = False):
    """:func:`setpoint_rollout` under independent-joint PD, tau = K_P (q_r - q) - K_D qd."""
    return setpoint_rollout(plant, PD(), PDGains(kp, kd), q_ref, q0, qd0, dt=dt, steps=steps,
                            batched_gains=batched_gains, kernel=kernel, block=block, interpret=interpret)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1, 2, 3, 4, 5))
def _rollout(step, dt, steps, block, interpret, use_pallas, q0, qd0, cols, tabs):
    if not use_pallas:
        return _loop(step, q0, qd0, cols, tabs, steps, dt)
    B = q0.shape[0]
    pad = (-B) % block
    if pad:
        q0, qd0, cols = (jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]) for x in (q0, qd0, cols))
    return jax.tree.map(lambda x: x[:B], _pallas(step, q0, qd0, cols, tabs, steps, dt, block, interpret))


def _rollout_fwd(step, dt, steps, block, interpret, use_pallas, q0, qd0, cols, tabs):
    return _rollout(step, dt, steps, block, interpret, use_pallas, q0, qd0, cols, tabs), (q0, qd0, cols, tabs)


def _rollout_bwd(step, dt, steps, block, interpret, use_pallas, res, cot):
    _, vjp = jax.vjp(lambda a, b, c, d: _loop(step, a, b, c, d, steps, dt), *res)
    return vjp(cot)


_rollout.defvjp(_rollout_fwd, _rollout_bwd)
