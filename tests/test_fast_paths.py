"""Every fast path against the plain reference implementation (issue 13): unrolled RNEA /
CRBA for serial chains and the unrolled LDL^T solve, values and gradients, to 1e-10 in
float64, for every plant, with the plant constant (pruned at trace time) and traced."""
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import _ldlt
from robjax import dynamics as dyn
from robjax import plants
from _shared import scara_modified


def tilted_standard():
    """Standard DH, prismatic middle joint, theta/offset set and a rotated base."""
    c, s = np.cos(0.3), np.sin(0.3)
    base = np.array([[c, 0, s, 0.1], [0, 1, 0, 0.0], [-s, 0, c, 0.2], [0, 0, 0, 1]])
    return plants.serial_chain(
        a=[0.1, 0.0, 0.3], d=[0.2, 0.1, 0.05], alpha=[0.4, -np.pi / 2, 0.2], joint_types="RPR",
        offset=[0.1, 0.05, -0.2], theta=[0.0, 0.3, 0.0], mass=[1.0, 2.0, 0.5],
        com=[[0.05, 0.0, 0.01], [0.0, 0.1, 0.0], [0.1, 0.02, 0.0]],
        inertia=[[0.01, 0.02, 0.02, 0.001, 0.0, 0.0], [0.02, 0.02, 0.01, 0.0, 0.002, 0.0],
                 [0.003, 0.004, 0.005, 0.0, 0.0, 0.001]],
        motor_inertia=[1e-3, 1e-3, 1e-3], payload_mass=0.2, base=base, name="tilted",
    )


PLANTS = {
    "single_joint": plants.single_joint(),
    "scalar_nonlinear": plants.scalar_nonlinear(),
    "planar2": plants.planar(2),
    "planar3": plants.planar(3, lengths=[0.5, 0.4, 0.3], masses=[2.0, 1.5, 1.0], payload_mass=0.3),
    "puma560": plants.puma560(),
    "rx60": plants.rx60(),
    "scara_modified": scara_modified(),
    "tilted_standard": tilted_standard(),
}
FUNCS = ("mass_matrix", "gravity", "bias", "inverse_dynamics", "forward_dynamics")


def _args(fn, q, qd, qdd):
    return {"mass_matrix": (q,), "gravity": (q,), "bias": (q, qd)}.get(fn, (q, qd, qdd))


def _states(n):
    rng = np.random.default_rng(n)
    return tuple(jnp.asarray(rng.uniform(-1.5, 1.5, (2, n))) for _ in range(3))


def _all(plant, q, qd, qdd):
    """Every fast-path function on a batch of two states (one compilation per path)."""
    return {fn: jax.vmap(lambda *a, fn=fn: getattr(dyn, fn)(plant, *a))(*_args(fn, q, qd, qdd))
            for fn in FUNCS}


def _close(fast, ref, what):
    for k in ref:
        a, b = np.asarray(fast[k]), np.asarray(ref[k])
        assert a.shape == b.shape and a.dtype == b.dtype, (what, k)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * (1 + np.abs(b).max()), err_msg=f"{what} {k}")


def _on_paths(mode, f, *args):
    """``f(*args)`` jitted under ``fast_path(mode)`` and under the reference path (a fresh
    function each time: jit's cache does not see the switch)."""
    with dyn.fast_path(mode):
        fast = jax.jit(lambda *a: f(*a))(*args)
    with dyn.fast_path(False):
        ref = jax.jit(lambda *a: f(*a))(*args)
    return fast, ref


@pytest.mark.parametrize("name", list(PLANTS))
def test_values_match_reference(name):
    """Constant plant (closed over: constants folded, zeros pruned) and traced plant."""
    plant = PLANTS[name]
    x = _states(plant.dof)
    constant = jax.jit(lambda *a: _all(plant, *a))
    fast_c = constant(*x)
    # by default a traced plant takes the reference path
    fast_t, ref = _on_paths("always", _all, plant, *x)
    _close(fast_c, ref, "constant plant")
    _close(fast_t, ref, "traced plant")


GRAD_FUNCS = ("mass_matrix", "inverse_dynamics", "forward_dynamics")  # CRBA, RNEA, both + LDL^T


def _grads(plant, q, qd, qdd):
    """Reverse-mode gradients of a scalar of each function w.r.t. plant, q, qd, qdd
    (gravity and bias are inverse_dynamics with zero arguments: same code)."""
    def loss(fn):
        return lambda p, *x: jnp.sum(jnp.sin(getattr(dyn, fn)(p, *_args(fn, *x))))

    out = {}
    for fn in GRAD_FUNCS:
        gp, *gx = jax.grad(loss(fn), argnums=(0, 1, 2, 3))(plant, q, qd, qdd)
        if hasattr(gp, "base"):  # see test_base_rotation_tangent
            # inertias are symmetric: only the symmetric part of their gradient is defined
            sym = lambda G: 0.5 * (G + jnp.swapaxes(G, -1, -2))  # noqa: E731
            gp = dataclasses.replace(gp, base=jnp.zeros_like(gp.base), inertia=sym(gp.inertia),
                                     payload_inertia=sym(gp.payload_inertia))
        out[fn] = (gp, *gx)
    return out


def _state_grads(plant, q, qd, qdd):
    """Reverse-mode gradients of a scalar of each function w.r.t. q, qd, qdd, the plant
    closed over (constants folded: the path a tuning loss on one robot takes)."""
    def loss(fn):
        return lambda *x: jnp.sum(jnp.sin(getattr(dyn, fn)(plant, *_args(fn, *x))))

    return {fn: jax.grad(loss(fn), argnums=(0, 1, 2))(q, qd, qdd) for fn in GRAD_FUNCS}


TRACED_GEOMETRY_GRADS = [n for n, p in PLANTS.items() if p.dof <= 4]
"""Plants whose unrolled gradient with a traced geometry is checked: a 6-joint chain with a
traced geometry takes the reference path unless fast_path("always") (dynamics._chain), and its
unrolled gradient w.r.t. every leaf compiles in ~100 s on 2 CPU cores; the code is the one
the smaller chains run, and the 6-joint chains' default paths are checked below and in
test_traced_inertia_with_concrete_geometry."""


@pytest.mark.parametrize("name", list(PLANTS))
def test_gradients_match_reference(name):
    """Reverse mode w.r.t. the state of a constant plant (every plant), and w.r.t. the state and
    every plant parameter of a traced plant (fast_path("always"), TRACED_GEOMETRY_GRADS)."""
    plant = PLANTS[name]
    q, qd, qdd = (x[0] for x in _states(plant.dof))
    cases = [("constant plant", functools.partial(_state_grads, plant), (q, qd, qdd), True)]
    if name in TRACED_GEOMETRY_GRADS:  # the unrolled derivatives, also for a traced plant
        cases.append(("traced plant", _grads, (plant, q, qd, qdd), "always"))
    for what, grads, args, mode in cases:
        fast, ref = _on_paths(mode, grads, *args)
        for fn in GRAD_FUNCS:
            leaves_f, leaves_r = jax.tree.leaves(fast[fn]), jax.tree.leaves(ref[fn])
            _close(dict(enumerate(leaves_f)), dict(enumerate(leaves_r)), f"{fn}, {what}")


def test_base_rotation_tangent():
    """The fast path uses the base pose only through R_base^T g (joint-space dynamics do not
    depend on where the base is), so its gradient in ``base`` differs from the reference's
    off SO(3) (directions that are not rotations); along a rotation they agree."""
    plant = PLANTS["tilted_standard"]
    q, qd, qdd = (x[0] for x in _states(plant.dof))
    W = jnp.zeros((4, 4)).at[:3, :3].set(jnp.array([[0.0, -0.3, 0.2], [0.3, 0.0, -0.1], [-0.2, 0.1, 0.0]]))
    tangent = jax.tree.map(jnp.zeros_like, plant)
    tangent = dataclasses.replace(tangent, base=plant.base @ W)

    def tangents(p, t):  # every function's directional derivative, one jitted program per path
        return {fn: jax.jvp(lambda p, fn=fn: getattr(dyn, fn)(p, *_args(fn, q, qd, qdd)), (p,), (t,))[1]
                for fn in FUNCS}

    # off SO(3) (a symmetric, stretching direction) the two differ (measured: 0.26 in gravity)
    S = jnp.zeros((4, 4)).at[:3, :3].set(jnp.array([[0.2, 0.1, 0.0], [0.1, -0.3, 0.05], [0.0, 0.05, 0.1]]))
    stretch = dataclasses.replace(tangent, base=plant.base @ S)
    both = lambda p, t, s: (tangents(p, t), tangents(p, s))  # noqa: E731
    # the plant is a jit argument (traced): "always" takes the unrolled path (under a plain
    # jax.jvp its leaves are tracers too, and the default would compare the reference to itself)
    (fast, fast_s), (ref, ref_s) = _on_paths("always", both, plant, tangent, stretch)
    for fn in FUNCS:
        np.testing.assert_allclose(fast[fn], ref[fn], atol=1e-10 * (1 + np.abs(ref[fn]).max()), err_msg=fn)
    assert np.abs(np.asarray(fast["gravity"])).max() > 0.1  # a rotation of the base moves gravity
    assert np.abs(np.asarray(fast_s["gravity"]) - np.asarray(ref_s["gravity"])).max() > 0.01


def test_vmap_over_plants_and_float32():
    """Batched plants (traced path) under vmap; float32 in, float32 out."""
    plant = PLANTS["puma560"]
    masses = plant.mass[None] * jnp.linspace(0.8, 1.2, 4)[:, None]
    batch = jax.vmap(lambda m: dataclasses.replace(plant, mass=m))(masses)
    q = jnp.linspace(-1.0, 1.0, 6)
    # jitted: eager, the unrolled path dispatches op by op
    fast, ref = _on_paths("always", jax.vmap(lambda p: dyn.forward_dynamics(p, q, q, q)), batch)
    np.testing.assert_allclose(fast, ref, atol=1e-10 * (1 + np.abs(ref).max()))
    p32 = jax.tree.map(lambda x: x.astype(jnp.float32), plant)
    q32 = q.astype(jnp.float32)
    out = jax.jit(dyn.forward_dynamics)(p32, q32, q32, q32)
    assert out.dtype == jnp.float32
    with dyn.fast_path(False):
        nominal = jax.jit(lambda q: dyn.forward_dynamics(plant, q, q, q))(q)
    np.testing.assert_allclose(out, nominal, rtol=2e-3, atol=2e-3 * np.abs(nominal).max())


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7, 8])
def test_ldlt_solve(n):
    rng = np.random.default_rng(n)
    A = rng.standard_normal((n, n))
    M = jnp.asarray(A @ A.T + n * np.eye(n))
    b = jnp.asarray(rng.standard_normal(n))
    x = jax.jit(_ldlt.solve_spd)(M, b)
    np.testing.assert_allclose(x, np.linalg.solve(np.asarray(M), np.asarray(b)), atol=1e-12)
    gM, gb = jax.grad(lambda M, b: jnp.sum(jnp.sin(_ldlt.solve_spd(M, b))), argnums=(0, 1))(M, b)
    rM, rb = jax.grad(lambda M, b: jnp.sum(jnp.sin(jnp.linalg.solve(M, b))), argnums=(0, 1))(M, b)
    np.testing.assert_allclose(gb, rb, atol=1e-10)
    # the unrolled solve reads the lower triangle only: compare the symmetrised gradient
    np.testing.assert_allclose(np.tril(gM + gM.T - np.diag(np.diag(gM))),
                               np.tril(rM + rM.T - np.diag(np.diag(rM))), atol=1e-10)


MIXED = ("planar2", "planar3", "rx60", "puma560", "scara_modified", "tilted_standard")
INERTIAL = ("mass", "inertia", "payload_mass", "viscous")  # what tuning's Monte Carlo samples vary


@pytest.mark.parametrize("name", MIXED)
def test_traced_inertia_with_concrete_geometry(name):
    """A batch of sampled masses, inertias and friction on a constant geometry (tuning's
    Monte Carlo plants, tuning.objective.fold_nominal): chains of up to
    dyn.TRACED_INERTIA_MAX_DOF joints take the unrolled path by default; values and
    gradients (w.r.t. the state and the sampled leaves) equal the reference."""
    plant = PLANTS[name]
    q, qd, qdd = _states(plant.dof)
    leaves = {f: jnp.stack([getattr(plant, f) * s for s in (0.8, 1.3)]) for f in INERTIAL}
    took = []

    def build(lv):
        p = dataclasses.replace(plant, **lv)
        took.append(dyn._chain(p))
        return p

    def values(lv, q, qd, qdd):  # sample i: plant i at state i
        return {fn: jax.vmap(lambda l, *a, fn=fn: getattr(dyn, fn)(build(l), *a))(lv, *_args(fn, q, qd, qdd))
                for fn in FUNCS}

    def grads(lv, q, qd, qdd):
        def loss(l, a, b, c):
            p = build(l)
            return sum(jnp.sum(jnp.sin(getattr(dyn, fn)(p, *_args(fn, a, b, c)))) for fn in GRAD_FUNCS)
        g, *gx = jax.vmap(jax.grad(loss, argnums=(0, 1, 2, 3)))(lv, q, qd, qdd)
        g["inertia"] = 0.5 * (g["inertia"] + jnp.swapaxes(g["inertia"], -1, -2))  # only its symmetric part is defined
        return g, *gx

    fast_v, fast_g = jax.jit(values)(leaves, q, qd, qdd), jax.jit(grads)(leaves, q, qd, qdd)
    assert took and all(took)
    with dyn.fast_path(False):
        ref_v = jax.jit(lambda *a: values(*a))(leaves, q, qd, qdd)
        ref_g = jax.jit(lambda *a: grads(*a))(leaves, q, qd, qdd)
    _close(fast_v, ref_v, "values")
    _close(dict(enumerate(jax.tree.leaves(fast_g))), dict(enumerate(jax.tree.leaves(ref_g))), "gradients")


def test_traced_inertia_gate():
    """Above TRACED_INERTIA_MAX_DOF joints, or with traced geometry, the reference path."""
    seen = {}

    def probe(name, field):
        plant = PLANTS[name]

        def f(x):
            seen[(name, field)] = dyn._chain(dataclasses.replace(plant, **{field: x}))
            return x
        jax.jit(f)(getattr(plant, field))

    PLANTS["planar8"] = plants.planar(dyn.TRACED_INERTIA_MAX_DOF + 1)
    try:
        for name, field in (("rx60", "mass"), ("puma560", "mass"), ("planar8", "mass"), ("rx60", "a"),
                            ("planar2", "alpha")):
            probe(name, field)
    finally:
        del PLANTS["planar8"]
    assert seen == {("rx60", "mass"): True, ("puma560", "mass"): True, ("planar8", "mass"): False,
                    ("rx60", "a"): False, ("planar2", "alpha"): False}


def test_matrix_gain_is_elementwise_and_compiles_without_a_dot():
    """apply_gain(K, x) = K x for a scalar, diagonal or full K (rows of a batch of x), and a
    computed-torque rollout with per-sample matrix gains (vmapped, as the tuner's per-sample
    gradient has them) compiles to loops without a dot call: a batched 3 x 3 product per
    sample was one dot per step forward and two backward (40 % of the default job's CT
    gradient on a CPU)."""
    from robjax.control import ComputedTorque, PDGains
    from robjax.control.protocol import apply_gain
    from robjax.simulate import simulate

    K = jnp.array([[2.0, 0.5, 0.0], [0.1, 3.0, -0.2], [0.0, 0.3, 1.0]])
    x = jnp.array([0.3, -1.0, 2.0])
    np.testing.assert_allclose(apply_gain(K, x), K @ x, rtol=1e-14)
    np.testing.assert_allclose(apply_gain(jnp.diag(K), x), jnp.diag(K) * x, rtol=1e-14)
    np.testing.assert_allclose(apply_gain(2.0, x), 2.0 * x, rtol=1e-14)
    X = jnp.stack([x, 2 * x + 1])
    np.testing.assert_allclose(apply_gain(K, X), X @ K.T, rtol=1e-14)
    np.testing.assert_allclose(apply_gain(K[:2], x), K[:2] @ x, rtol=1e-14)  # rectangular

    arm = plants.planar(2)
    law = ComputedTorque(model=arm)
    q0, z = jnp.array([0.1, -0.2]), np.zeros(2)
    reference = lambda t: (z, z, z)  # noqa: E731

    def loss(kp_diag):
        gains = PDGains(kp=jnp.diag(kp_diag), kd=jnp.diag(2 * jnp.sqrt(kp_diag)))
        tr = simulate(arm, law, gains, reference, (q0, jnp.zeros(2)), dt=0.01, steps=8)
        return jnp.sum(tr.q ** 2)

    kps = jnp.array([[25.0, 16.0], [36.0, 9.0]])
    text = jax.jit(jax.vmap(jax.value_and_grad(loss))).lower(kps).compile().as_text()
    assert " dot(" not in text


def test_zero_friction_pruned_under_jit():
    """A constant plant's zero friction terms are pruned when the dynamics are traced under
    jit too (the joint-side coefficients G^2 f_v, |G| f_c were staged as traced values there,
    so a frictionless arm paid tanh(qd / w) * 0 per joint and step); a Coulomb term keeps
    its tanh and its value."""
    q, qd, tau = jnp.array([0.3, -0.2]), jnp.array([0.5, -1.0]), jnp.array([1.0, 2.0])
    rough = plants.planar(2, viscous=[0.1, 0.0], coulomb=[[0.5, -0.4], [0.0, 0.0]])
    for arm, tanhs in ((plants.planar(2), 0), (rough, 1)):
        fd = jax.jit(lambda q, qd, tau, arm=arm: dyn.forward_dynamics(arm, q, qd, tau))
        text = fd.lower(q, qd, tau).compile().as_text()
        assert text.count(" tanh(") == tanhs, arm.coulomb
        with dyn.fast_path(False):
            want = dyn.forward_dynamics(arm, q, qd, tau)
        np.testing.assert_allclose(fd(q, qd, tau), want, rtol=1e-12, atol=1e-12)


def _batch(name):
    """(plant, q, qd, tau): a batch of 4 states and torques for the pin tests below."""
    arm = PLANTS[name]
    q = jnp.linspace(-1.0, 1.0, 4 * arm.dof).reshape(4, arm.dof)
    return arm, q, jnp.cos(q), jnp.sin(2 * q)


def _batch_on_cpu(name="puma560"):
    """:func:`_batch` for the op counts below (CPU only: the counts hold where
    _unrolled.materialize pins values by division)."""
    if jax.default_backend() != "cpu":
        pytest.skip("the pinning is XLA:CPU's")
    return _batch(name)


def test_joint_trig_computed_once_per_joint_on_cpu():
    """The Puma 560's batched forward dynamics evaluates each joint's cos and sin once
    (_unrolled.joint_trig pins them on CPU; XLA's fusion had recomputed them in every
    fusion reading them: 67 sines, 63 cosines per PD step), values unchanged."""
    arm, q, qd, tau = _batch_on_cpu()
    fd = jax.jit(jax.vmap(lambda q, qd, tau: dyn.forward_dynamics(arm, q, qd, tau)))
    text = fd.lower(q, qd, tau).compile().as_text()
    assert text.count(" sine(") <= arm.dof and text.count(" cosine(") <= arm.dof
    with dyn.fast_path(False):
        want = jax.vmap(lambda q, qd, tau: dyn.forward_dynamics(arm, q, qd, tau))(q, qd, tau)
    np.testing.assert_allclose(fd(q, qd, tau), want, rtol=1e-10, atol=1e-10)


def test_two_link_mass_matrix_and_bias_are_not_pinned_on_cpu():
    """Below _unrolled.PIN_MODEL_MIN_DOF joints M and n reach the LDL^T solve unpinned (a
    2-link's few re-derived entries cost less than the divisions: PD rollout 13.3 -> 10.9 us
    per step at batch 1024 on 2 CPU cores): the batched 2-link forward dynamics divides only
    by its n pivots, a 3-link's also pins M and n; values equal the reference path's."""
    from robjax.plants import _unrolled

    assert _unrolled.PIN_MODEL_MIN_DOF == 3
    for name, divides in (("planar2", lambda d: d == 2), ("planar3", lambda d: d > 3 + 9)):
        arm, q, qd, tau = _batch_on_cpu(name)
        fd = jax.jit(jax.vmap(lambda q, qd, tau, arm=arm: dyn.forward_dynamics(arm, q, qd, tau)))
        count = fd.lower(q, qd, tau).compile().as_text().count(" divide(")
        assert divides(count), (name, count)
        with dyn.fast_path(False):
            want = jax.vmap(lambda q, qd, tau: dyn.forward_dynamics(arm, q, qd, tau))(q, qd, tau)
        np.testing.assert_allclose(fd(q, qd, tau), want, rtol=1e-10, atol=1e-10)


def test_forward_dynamics_gradient_reads_the_primal_joint_trig():
    """Reverse mode through the Puma 560's forward dynamics evaluates each joint's cos and
    sin once, in the primal: the tangent reads them (_unrolled.REUSE_TRIG) instead of
    recomputing them in the backward pass; the gradient equals the reference path's."""
    arm, q, qd, tau = _batch_on_cpu()

    def loss(q):
        return jnp.sum(jax.vmap(lambda q, qd, tau: dyn.forward_dynamics(arm, q, qd, tau))(q, qd, tau) ** 2)

    grad = jax.jit(jax.grad(loss))
    text = grad.lower(q).compile().as_text()
    assert text.count(" sine(") <= arm.dof and text.count(" cosine(") <= arm.dof
    with dyn.fast_path(False):
        want = jax.grad(loss)(q)
    np.testing.assert_allclose(grad(q), want, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("name", ["planar3", "tilted_standard"])
def test_forward_dynamics_second_derivatives_match_reference(name):
    """Second order through the fast path's custom derivatives (the implicit-function JVP,
    its rematerialised RNEA tangent, the primal's joint trig read by the tangent): the
    Hessian w.r.t. q and the mixed q-qd block of a scalar of q'' equal the reference
    path's (revolute and prismatic joints, offsets)."""
    plant = PLANTS[name]
    q, qd, tau = (x[0] for x in _states(plant.dof))

    def scalar(q, qd):
        return jnp.sum(jnp.sin(dyn.forward_dynamics(plant, q, qd, tau)))

    def second(q, qd):
        return jax.hessian(scalar)(q, qd), jax.jacfwd(jax.grad(scalar, argnums=1))(q, qd)

    fast, ref = _on_paths(True, second, q, qd)
    _close(dict(enumerate(fast)), dict(enumerate(ref)), f"{name} second derivatives")


def test_rnea_pins_cut_the_reverse_pass_duplication_on_cpu():
    """The forward-dynamics tangent's RNEA pins its branch points (_unrolled.rnea's ``pin``,
    PIN_RNEA_DOF): in the default robjax-tune problem (RX-60 joints 1-3, PID, RK4), here at
    2 samples and 20 steps, XLA's CPU fusion then re-derives less of the transposed RNEA in
    the backward RK4 stage (multiplies per sample 852 -> 720), and loss and gradient are
    unchanged."""
    if jax.default_backend() != "cpu":
        pytest.skip("the pinning is XLA:CPU's")
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "experiments"))
    from reverse_profile import hlo_loops

    from robjax.bench import tuning_job_case
    from robjax.plants import _unrolled
    from tuning.objective import make_loss_and_grad

    _, prob, axes, n, n_real, args = tuning_job_case("pid", {"samples": 2, "trajectory": {"steps": 20}})
    assert _unrolled.PIN_RNEA_DOF[0] <= prob.plant.dof <= _unrolled.PIN_RNEA_DOF[1]
    stage, value = {}, {}
    for label, dofs in (("pinned", _unrolled.PIN_RNEA_DOF), ("unpinned", (0, 0))):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(_unrolled, "PIN_RNEA_DOF", dofs)
            compiled = jax.jit(make_loss_and_grad(prob, axes, n, n_real)).lower(*args).compile()
            value[label] = compiled(*args)
        # the RK4 stage loops: the forward pass's and the backward pass's (the largest)
        stage[label] = max(r["multiply"] for r in hlo_loops(compiled.as_text(), n) if r["trip"] == 4)
    assert stage["pinned"] < 0.9 * stage["unpinned"], stage
    for a, b in zip(jax.tree.leaves(value["pinned"]), jax.tree.leaves(value["unpinned"])):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6 * (1 + np.abs(np.asarray(b)).max()))


def test_pins_off_the_cpu_are_optimization_barriers_and_keep_values_and_gradients(monkeypatch):
    """Off the CPU, _unrolled.materialize holds the joint trig and M, n behind an
    optimisation barrier from _unrolled.GPU_PIN_MIN_DOF joints on (Puma 560 float64 PD
    rollout at batch 1024 on an H100: 256 -> 34 us per step; a 3-joint chain runs faster
    without), while the forward-dynamics tangent's RNEA pins (materialize_on_cpu) stay no-ops
    there; a 4-link's batched forward dynamics and its gradients through those barriers equal
    the reference path's, and a 3-link's have none (checked here on CPU by selecting the GPU
    branch)."""
    from robjax.plants import _unrolled

    arm = plants.planar(4, lengths=[0.5, 0.4, 0.3, 0.2], masses=[2.0, 1.5, 1.0, 0.5])
    q = jnp.linspace(-1.0, 1.0, 4 * arm.dof).reshape(4, arm.dof)
    qd, tau = jnp.cos(q), jnp.sin(2 * q)
    assert arm.dof >= _unrolled.GPU_PIN_MIN_DOF >= max(_unrolled.PIN_TRIG_MIN_DOF, _unrolled.PIN_MODEL_MIN_DOF)
    arm3, q3, qd3, tau3 = _batch("planar3")

    def loss(arm, q, qd, tau):
        return jnp.sum(jax.vmap(lambda q, qd, tau: dyn.forward_dynamics(arm, q, qd, tau))(q, qd, tau) ** 2)

    def grad():  # a new function each time: traced afresh under the branch selected
        return jax.jit(jax.value_and_grad(functools.partial(loss, arm), argnums=(0, 1, 2)))

    with dyn.fast_path(False):
        want, want_grad = grad()(q, qd, tau)
    with monkeypatch.context() as mp:
        mp.setattr(jax, "default_backend", lambda: "gpu")
        assert _unrolled.pin_min_dof(3) == _unrolled.GPU_PIN_MIN_DOF
        x = jnp.ones(3)
        assert "optimization_barrier" in str(jax.make_jaxpr(lambda x: _unrolled.materialize((x, 2.0), x[0]))(x))
        assert str(jax.make_jaxpr(lambda x: _unrolled.materialize_on_cpu(x, x[0]))(x)).count("div") == 0
        assert str(jax.make_jaxpr(functools.partial(loss, arm))(q, qd, tau)).count("optimization_barrier") >= 2
        assert "optimization_barrier" not in str(jax.make_jaxpr(functools.partial(loss, arm3))(q3, qd3, tau3))
        got, got_grad = grad()(q, qd, tau)
    assert _unrolled.pin_min_dof(3) == (3 if jax.default_backend() == "cpu" else _unrolled.GPU_PIN_MIN_DOF)
    np.testing.assert_allclose(got, want, rtol=1e-10)
    for g, w in zip(got_grad, want_grad):
        np.testing.assert_allclose(g, w, rtol=1e-9, atol=1e-10)


