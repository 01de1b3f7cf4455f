"""tuning: default (analytic) gains, LQ check against design.lqr, return to a known optimum,
bitwise resume, safe steps, ValueErrors, baselines under a budget and the held-out
comparison, robust MJX vs analytic, Result round trip, FD grads.

Speed: the module-scoped ``small`` problem is shared, and tune() / the baselines cache their
compiled functions per problem object, so its many tune calls compile the gradient once."""
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tuning
from robjax import uncertainty as unc
from robjax.control import PD, PDGains
from robjax.design import computed_torque_gains, linearize, lqr, pd_gains, pid_gains
from robjax.plants import single_joint
from robjax.simulate import simulate
from robjax.trajectory import quintic, setpoint
from tuning import goals, params, risk
from tuning.objective import make_loss
from tuning.solver import _compiled_loss_and_grad


def _design_pd(M, b, zeta, wn):
    d = pd_gains(M, b, zeta, wn)
    return PDGains(jnp.atleast_1d(d.kp), jnp.atleast_1d(d.kd))


@pytest.fixture(scope="module")
def small():
    """A 1-DOF PD tracking problem with mass/friction uncertainty (100 steps, 6 samples)."""
    plant = single_joint()
    task = tuning.Task(quintic(jnp.zeros(1), jnp.ones(1), 0.6), (jnp.zeros(1), jnp.zeros(1)))
    spec = unc.Spec(perturbations=(unc.scale("M", 0.7, 1.3), unc.scale("b", 0.5, 2.0)))
    return tuning.Problem(plant=plant, law=PD(), gains=PDGains(jnp.array([20.0]), jnp.array([4.0])),
                          tasks=task, dt=0.01, steps=100, uncertainty=spec, n_train=6, n_heldout=8,
                          goals=[goals.tracking("rms"), goals.effort(weight=1e-5)],
                          risk=risk.cvar(0.5), name="small")


# ----------------------------------------------------------------------------- default gains
def test_default_gains_are_the_analytic_design():
    """Problem(gains=None): the rule of tuning.defaults (ζ = 1, ω_n = 5 on the nominal model's
    diagonal inertia at the first task's start; ch. 6 textbook values for robust / adaptive IDC)."""
    from robjax import dynamics as dyn
    from robjax.control import PID, ComputedTorque, PDFeedforward, PDGravity, PIDGains
    from robjax.control.adaptive import AdaptiveGains, adaptive_inverse_dynamics
    from robjax.control.robust import RobustGains, robust_inverse_dynamics
    from robjax.plants import planar

    plant, model = planar(2), planar(2, masses=[1.3, 1.3])
    q0 = jnp.array([0.2, -0.4])
    task = tuning.Task(setpoint(q0), (q0, jnp.zeros(2)))
    mk = lambda law: tuning.Problem(plant=plant, law=law, tasks=task, dt=0.01, steps=5,  # noqa: E731
                                    goals=[goals.tracking("rms")]).gains
    Mii = jnp.diag(dyn.mass_matrix(model, q0))
    ct = computed_torque_gains(1.0, 5.0, 2)
    g = mk(ComputedTorque(model))
    np.testing.assert_allclose(g.kp, ct.kp) and np.testing.assert_allclose(g.kd, ct.kd)
    for law in (PDGravity(model), PDFeedforward(model)):
        g = mk(law)
        np.testing.assert_allclose(g.kp, Mii * 25.0, rtol=1e-12)
        np.testing.assert_allclose(g.kd, Mii * 10.0, rtol=1e-12)
    g = mk(PD())  # no model: the plant itself is the nominal model
    np.testing.assert_allclose(g.kp, jnp.diag(dyn.mass_matrix(plant, q0)) * 25.0, rtol=1e-12)
    g = mk(PID())
    ref = pid_gains(jnp.diag(dyn.mass_matrix(plant, q0)), 0.0, jnp.array([-5.0, -5.0, -5.0]))
    assert type(g) is PIDGains
    for a, b in ((g.kp, ref.kp), (g.ki, ref.ki), (g.kd, ref.kd)):
        np.testing.assert_allclose(a, b, rtol=1e-12)
    g = mk(robust_inverse_dynamics(model))
    assert type(g) is RobustGains and float(g.rho) == 10.0 and float(g.epsilon) == 0.002
    np.testing.assert_allclose(g.kp, [25.0, 25.0]) and np.testing.assert_allclose(g.kd, [10.0, 10.0])
    g = mk(adaptive_inverse_dynamics(model, 0.01))
    assert type(g) is AdaptiveGains
    np.testing.assert_allclose(g.gamma, np.full(dyn.inertial_parameters(model).shape, 0.05))
    with pytest.raises(ValueError, match="gains"):
        mk(tuning.goals)  # not a control law


# ----------------------------------------------------------------------------- LQ check
def test_lq_matches_design_lqr():
    """PD on M qdd = tau (exact linearisation), J = ∫ xᵀQx + uᵀRu over random x0:
    the tuned (kp, kd) equal lqr's K within 1 % (dt = 1 ms: sampled-data bias ~0.2 %)."""
    plant = single_joint(M=1.0, b=0.0, g=0.0)
    Q, R = np.diag([100.0, 1.0]), np.array([[1.0]])
    K = np.asarray(lqr(*linearize(plant, jnp.zeros(1))[:2], Q, R).K).ravel()
    x0s = np.random.default_rng(0).standard_normal((8, 2))
    tasks = [tuning.Task(setpoint(jnp.zeros(1)), (jnp.array([a]), jnp.array([b]))) for a, b in x0s]
    prob = tuning.Problem(plant=plant, law=PD(), gains=PDGains(jnp.array([3.0]), jnp.array([2.0])),
                          tasks=tasks, dt=0.001, steps=5000, goals=[goals.lq(Q, R)],
                          sim=dict(integrator="euler"))
    res = tuning.tune(prob, optimizer="lbfgs", iters=25, patience=3, tol=1e-10)
    got = np.array([float(res.gains.kp[0]), float(res.gains.kd[0])])
    assert np.all(np.abs(got / K - 1) < 0.01), (got, K)


# ----------------------------------------------------------------------------- nominal check
def test_nominal_returns_to_known_design():
    """No uncertainty; the cost is the squared distance to the design's own closed-loop
    response (optimum: the design, ζ = 1, ω_n = 6); from 0.4x / 2x it comes back."""
    plant = single_joint()
    design = _design_pd(0.5, 0.1, 1.0, 6.0)
    task = tuning.Task(quintic(jnp.zeros(1), jnp.ones(1), 0.5), (jnp.zeros(1), jnp.zeros(1)))
    star = simulate(plant, PD(), design, task.reference, task.x0, dt=0.01, steps=100)

    def match(tr, g):
        return jnp.sum((tr.q - star.q) ** 2 + 0.1 * (tr.qd - star.qd) ** 2)

    start = PDGains(design.kp * 0.4, design.kd * 2.0)
    prob = tuning.Problem(plant=plant, law=PD(), gains=start, tasks=task, dt=0.01, steps=100,
                          goals=[goals.custom("match", match)])
    res = tuning.tune(prob, optimizer="lbfgs", iters=40, patience=3, tol=1e-12)
    np.testing.assert_allclose(res.gains.kp, design.kp, rtol=1e-4)
    np.testing.assert_allclose(res.gains.kd, design.kd, rtol=1e-4)
    # every line-search trial is an iteration (one loss and gradient, one rollout here): no
    # hidden evaluations; the trials the Armijo test refused are in the history too
    roll = [h["rollouts"] for h in res.history]
    assert roll == list(range(1, len(roll) + 1)) and res.solver["rollouts"] == res.solver["iterations_run"]
    assert res.solver["iterations_run"] < 40  # stopped on the plateau, not the budget


# ----------------------------------------------------------------------------- gradients
def test_gradient_matches_finite_differences(small):
    plants, axes, n = small.samples("train")
    lg = _compiled_loss_and_grad(small, axes, n)
    lo = jax.jit(make_loss(small, axes))
    x = params.init_params(small.free, small.gains)
    lam = jnp.zeros(0)
    _, _, g, nbad = lg(x, plants, lam, 10.0)
    assert int(nbad) == 0
    h = 1e-6
    for i in range(len(x)):
        e = [jnp.zeros_like(v) for v in x]
        e[i] = e[i] + h
        up = lo([a + b for a, b in zip(x, e)], plants, lam, 10.0)[0]
        dn = lo([a - b for a, b in zip(x, e)], plants, lam, 10.0)[0]
        np.testing.assert_allclose(g[i], (up - dn) / (2 * h), rtol=1e-5)


def test_forward_mode_gradient_equals_reverse_mode(small):
    """make_loss_and_grad(mode="forward"): the per-sample Jacobian by p tangents through one
    forward pass, contracted with the risk's cotangent, gives reverse mode's loss, parts,
    gradient and count to 1e-12 (also with padding samples masked out); tune(gradient=
    "forward") then returns the same gains.  gradient_mode: reverse on a CPU, forward on an
    accelerator for at most FORWARD_MODE_MAX_PARAMS gains, a ValueError naming the argument."""
    from tuning.objective import make_loss_and_grad
    from tuning.solver import FORWARD_MODE_MAX_PARAMS, gradient_mode

    plants, axes, n = small.samples("train")
    x = params.init_params(small.free, small.gains)
    lam = jnp.zeros(0)
    for n_real in (n, n - 2):
        rev = jax.jit(make_loss_and_grad(small, axes, n, n_real))(x, plants, lam, 10.0)
        fwd = jax.jit(make_loss_and_grad(small, axes, n, n_real, mode="forward"))(x, plants, lam, 10.0)
        for u, v in zip(jax.tree.leaves(rev), jax.tree.leaves(fwd)):
            np.testing.assert_allclose(u, v, rtol=1e-12, atol=1e-15)
    a = tuning.tune(small, iters=4, lr=0.05, gradient="reverse")
    b = tuning.tune(small, iters=4, lr=0.05, gradient="forward")
    assert (a.solver["gradient"], b.solver["gradient"]) == ("reverse", "forward")
    for u, v in zip(jax.tree.leaves(a.gains), jax.tree.leaves(b.gains)):
        np.testing.assert_allclose(u, v, rtol=1e-10)
    assert gradient_mode("auto", 2, "cpu") == "reverse"
    assert gradient_mode("auto", FORWARD_MODE_MAX_PARAMS, "gpu") == "forward"
    assert gradient_mode("auto", FORWARD_MODE_MAX_PARAMS + 1, "gpu") == "reverse"
    assert gradient_mode("forward", 100, "cpu") == "forward"
    with pytest.raises(ValueError, match="gradient"):
        tuning.tune(small, iters=1, gradient="backward")
    with pytest.raises(ValueError, match="mode"):
        make_loss_and_grad(small, axes, n, mode="adjoint")


def test_unrolled_rollouts_give_the_same_loss_and_gradient(small):
    """sim={"unroll": 2} (two control periods per loop iteration: on a GPU the reverse pass
    2.72x instead of 3.15x the loss, experiments/results/gpu_s31) changes the schedule, not
    the numbers: reverse-mode loss, parts, gradient and count equal unroll 1's to 1e-10; a bad
    unroll is a ValueError naming it."""
    from tuning.objective import make_loss_and_grad

    plants, axes, n = small.samples("train")
    x = params.init_params(small.free, small.gains)
    lam = jnp.zeros(0)
    base = jax.jit(make_loss_and_grad(small, axes, n))(x, plants, lam, 10.0)
    unrolled = small.replace(sim={"unroll": 2})
    got = jax.jit(make_loss_and_grad(unrolled, axes, n))(x, plants, lam, 10.0)
    for u, v in zip(jax.tree.leaves(base), jax.tree.leaves(got)):
        np.testing.assert_allclose(u, v, rtol=1e-10, atol=1e-14)
    with pytest.raises(ValueError, match="unroll"):
        small.replace(sim={"unroll": 0})


def test_nominal_fields_folded_into_the_rollout_give_the_same_loss_and_gradient():
    """tuning.objective.fold_nominal: the fields a Spec leaves alone come from the nominal
    plant (concrete), the sampled ones from the batch; a callable uncertainty drawing the same
    samples is not folded.  Same loss and gradient to 1e-10, on the unrolled path of the
    planar(2) chain with traced masses."""
    from robjax.control import ComputedTorque
    from robjax.plants import planar
    from tuning.objective import fold_nominal, make_loss_and_grad

    arm = planar(2)
    spec = unc.Spec(perturbations=(unc.scale("mass", 0.7, 1.3, also=("inertia",)),
                                   unc.set_uniform("payload_mass", 0.0, 1.0)))
    task = tuning.Task(quintic(jnp.zeros(2), jnp.full(2, 0.5), 0.3), (jnp.full(2, 0.02), jnp.zeros(2)))
    kw = dict(plant=arm, law=ComputedTorque(planar(2, masses=[1.3, 1.3])), tasks=task, dt=0.01, steps=30,
              n_train=3, n_heldout=2, goals=[goals.tracking("rms"), goals.effort(weight=1e-4)])
    folded = tuning.Problem(uncertainty=spec, **kw)
    plain = tuning.Problem(uncertainty=lambda p, k, n: (unc.sample(p, spec, k, n), 0), **kw)
    plants, axes, n = folded.samples("train")
    f_plants, f_axes = fold_nominal(folded, plants, axes)
    assert f_axes.mass == 0 and f_axes.payload_mass == 0 and f_axes.a is None and f_axes.viscous is None
    assert fold_nominal(plain, plants, axes) == (plants, axes)
    x = params.init_params(folded.free, folded.gains)
    lam = jnp.zeros(0)
    a = jax.jit(make_loss_and_grad(folded, axes, n))(x, plants, lam, 10.0)
    b = jax.jit(make_loss_and_grad(plain, axes, n))(x, plain.samples("train")[0], lam, 10.0)
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(u, v, rtol=1e-10, atol=1e-14)


def test_each_sample_and_task_draws_its_own_noise(small):
    """With sim noise, a rollout's key is sample_key(key, sample, task): a different key per
    Monte Carlo sample and per task (not one noise sequence for all), the same at every call
    and on the folded and the plain path (same values, same key)."""
    from robjax.simulate import noise
    from tuning.objective import rollout, sample_key

    key = jax.random.key(3)
    prob = small.replace(sim=dict(noise=noise(q_std=1e-3, torque_std=0.05), key=key))
    plants, axes, n = prob.samples("train")
    task = prob.tasks[0]
    other = task._replace(x0=(jnp.full(1, 0.01), jnp.zeros(1)))
    data = jax.random.key_data
    keys = jax.jit(jax.vmap(lambda p: data(sample_key(key, p, task)), in_axes=(axes,)))(plants)
    assert len({tuple(np.asarray(k).tolist()) for k in keys}) == n  # one key per sample
    p0 = jax.tree.map(lambda a: a[0], plants)
    np.testing.assert_array_equal(data(sample_key(key, p0, task)), keys[0])  # deterministic, jit or not
    assert not np.array_equal(data(sample_key(key, p0, other)), keys[0])  # and per task
    assert not np.array_equal(data(sample_key(jax.random.key(4), p0, task)), keys[0])
    tr = jax.jit(lambda p: rollout(prob, p, prob.gains, task))(p0)
    own = simulate(p0, prob.law, prob.gains, task.reference, task.x0, dt=prob.dt, steps=prob.steps,
                   noise=prob.sim["noise"], key=sample_key(key, p0, task))
    shared = simulate(p0, prob.law, prob.gains, task.reference, task.x0, dt=prob.dt, steps=prob.steps,
                      noise=prob.sim["noise"], key=key)
    np.testing.assert_allclose(tr.q, own.q, rtol=0, atol=1e-12)
    assert np.max(np.abs(np.asarray(tr.q) - np.asarray(shared.q))) > 1e-5


def test_params_transforms_roundtrip_and_grad():
    g = (jnp.diag(jnp.array([4.0, 9.0])), jnp.array([0.3, 0.7]), 2.0)
    free = (params.positive("per_joint"), params.box(0.0, 1.0), params.fixed())
    x = params.init_params(free, g)
    back = params.to_gains(free, g, x)
    np.testing.assert_allclose(back[0], g[0])
    np.testing.assert_allclose(back[1], g[1])
    assert back[2] == 2.0
    shared = params.to_gains(params.positive("shared"), (jnp.array([2.0, 8.0]),),
                             params.init_params(params.positive("shared"), (jnp.array([2.0, 8.0]),)))
    np.testing.assert_allclose(shared[0], [5.0, 5.0])
    dg = jax.grad(lambda x: jnp.sum(jax.jit(lambda x: params.to_gains(free, g, x)[0])(x)))(x)
    np.testing.assert_allclose(dg[0], [4.0, 9.0])


def test_risk_aggregates():
    x = jnp.arange(10.0)
    assert float(risk.cvar(0.9)(x)) == 9.0
    assert float(risk.cvar(0.8)(x)) == 8.5
    assert float(risk.mean(x)) == 4.5
    assert float(risk.mean(x)) < float(risk.smooth_max(0.5)(x)) < 9.0 + 1e-9
    assert abs(float(risk.chance(4.5, 1e-3)(x)) - 0.5) < 1e-6
    assert risk.from_dict(risk.cvar(0.9).to_dict()) == risk.cvar(0.9)
    assert np.all(np.isfinite(jax.grad(risk.cvar(0.9))(x)))


# ----------------------------------------------------------------------------- solver safety
def test_resume_is_bitwise_identical(small, tmp_path):
    kw = dict(iters=10, lr=0.05)
    full = tuning.tune(small, **kw)
    part = tuning.tune(small, iters=6, lr=0.05, checkpoint_dir=tmp_path, checkpoint_every=3)
    assert part.solver["iterations_run"] == 6
    resumed = tuning.tune(small, checkpoint_dir=tmp_path, checkpoint_every=3, resume=True, **kw)
    assert resumed.solver["iterations_run"] == 10
    for a, b in zip(jax.tree.leaves(full.gains), jax.tree.leaves(resumed.gains)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert [h["loss"] for h in full.history] == [h["loss"] for h in resumed.history]
    assert not list(tmp_path.glob("*.tmp"))


def test_lbfgs_backtracks_from_refused_trials_and_resumes_bitwise(small, tmp_path):
    """L-BFGS's full steps diverge some training plants here: the tuner refuses those trials
    (messages, accepted False) and the next trial halves the step from the same base, with no
    learning-rate stop; the returned gains are the best evaluated point; a run interrupted and
    resumed from its checkpoint (the L-BFGS memory included) gives bitwise the same history."""
    res = tuning.tune(small, optimizer="lbfgs", iters=15)
    refused = [h for h in res.history if not h["accepted"]]
    assert refused and any("trial refused" in m for m in res.messages)
    assert not any("learning rate below" in m for m in res.messages)
    assert res.solver["iterations_run"] == 15
    best = min(h["loss"] for h in res.history if h["accepted"])
    assert best < 0.5 * res.history[0]["loss"]
    assert res.history[res.solver["selected_iteration"]]["loss"] == best
    tuning.tune(small, optimizer="lbfgs", iters=7, checkpoint_dir=tmp_path, checkpoint_every=7)
    resumed = tuning.tune(small, optimizer="lbfgs", iters=15, checkpoint_dir=tmp_path, checkpoint_every=7)
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in res.history]


def test_destabilising_lr_ends_finite_with_message(small):
    res = tuning.tune(small, iters=12, lr=1e3, clip=None)
    assert all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree.leaves(res.gains))
    assert res.messages and "rejected" in res.messages[0]
    assert any(not h["accepted"] for h in res.history)
    assert res.history[-1]["lr"] < 1e3


def test_constraint_met_by_augmented_lagrangian(small):
    """min CVaR rms s.t. worst-case peak torque <= 12 N m (unconstrained tuning exceeds it)."""
    prob = small.replace(goals=[goals.tracking("rms")],
                         constraints=[goals.Constraint(goals.peak_torque(), 12.0, risk.worst)])
    res = tuning.tune(prob, iters=80, lr=0.05, al_every=10, mu=1.0)
    ver = tuning.evaluate(prob, res.gains, baseline=prob.gains)
    # the returned gains are the best feasible accepted iterate: its training constraint is met
    k = res.solver["selected_iteration"]
    row = next(h for h in res.history if h["iteration"] == k)
    assert row["accepted"] and res.constraints == row["constraints"]
    assert res.constraints["peak_torque"] <= 0.0
    feasible = [h["objective"] for h in res.history if h["accepted"] and h["constraints"]["peak_torque"] <= 0]
    assert row["objective"] == min(feasible)
    np.testing.assert_allclose(np.concatenate([np.ravel(g) for g in jax.tree.leaves(res.gains)]),
                               np.concatenate([np.ravel(g) for g in row["gains"]]), rtol=1e-12)
    assert ver["tuned"]["constraints"]["peak_torque"]["value"] <= 0.1
    # a backoff b: the multipliers aim at C <= -b, feasibility is still judged at C <= 0
    with pytest.raises(ValueError, match="backoff"):
        goals.Constraint(goals.peak_torque(), 12.0, risk.worst, backoff=-0.1)
    # an unreachable bound: the least violating iterate, and a message saying so
    bad = prob.replace(constraints=[goals.Constraint(goals.peak_torque(), 1e-3, risk.worst)])
    res = tuning.tune(bad, iters=6, lr=0.05)
    k = res.solver["selected_iteration"]
    least = min((h for h in res.history if h["accepted"]), key=lambda h: h["constraints"]["peak_torque"])
    assert k == least["iteration"] and res.constraints["peak_torque"] > 0
    assert any("least violating" in m for m in res.messages)


# ----------------------------------------------------------------------------- validation
def test_bad_problems_raise_value_error_naming_the_argument(small):
    base = dict(plant=small.plant, law=small.law, gains=small.gains, tasks=small.tasks, dt=0.01,
                steps=50, goals=small.goals)
    with pytest.raises(ValueError, match="colour"):
        tuning.Problem(**base, colour="red")
    with pytest.raises(ValueError, match="free"):
        tuning.Problem(**{**base, "free": (params.positive(),)})
    with pytest.raises(ValueError, match="steps"):
        tuning.Problem(**{**base, "steps": 0})
    with pytest.raises(ValueError, match="n_heldout"):
        tuning.Problem(**base, n_heldout=0)
    with pytest.raises(ValueError, match="goals"):
        tuning.Problem(**{**base, "goals": [goals.custom("vector", lambda tr, g: tr.q[:, 0])]})
    with pytest.raises(ValueError, match="sim"):
        tuning.Problem(**base, sim=dict(integrater="rk4"))
    with pytest.raises(ValueError, match="uncertainty"):
        tuning.Problem(**base, uncertainty=unc.Spec(perturbations=(unc.scale("nope", 0.5, 1.5),)))
    with pytest.raises(ValueError, match="key_heldout"):
        tuning.Problem(**base, key_train=3, key_heldout=3)
    with pytest.raises(ValueError, match="dt"):
        tuning.Problem(**{**base, "dt": -1.0})


# ----------------------------------------------------------------------------- baselines
@pytest.mark.parametrize("name", ["cma_es", "random_search", "optuna_search"])
def test_baselines_run_under_budget(small, name):
    budget = 6 * 16 * 3
    res = getattr(tuning.baselines, name)(small, budget, popsize=16) if name != "cma_es" else \
        tuning.baselines.cma_es(small, budget, popsize=16)
    assert res.solver["rollouts"] <= budget
    assert res.history[-1]["loss"] <= res.history[0]["loss"] + 1e-12
    assert all(np.all(np.asarray(v) > 0) for v in jax.tree.leaves(res.gains))
    assert res.solver["compile_s"] >= 0 and "x" in res.history[-1]
    # the fair comparison: every incumbent scored on the held-out soft objective
    curve = tuning.baselines.heldout_curve(small, res)
    assert len(curve["objective"]) == len(res.history) and np.all(np.isfinite(curve["objective"]))
    assert tuning.baselines.reach(curve, np.inf) == (curve["rollouts"][0], curve["wall"][0])
    assert tuning.baselines.reach(curve, -1.0) == (None, None)


# ----------------------------------------------------------------------------- verification + IO
def test_evaluate_and_result_roundtrip(small, tmp_path):
    res = tuning.tune(small, iters=15, lr=0.05, evaluate=True)
    assert res.solver["compile_s"] >= 0.0  # reported apart from the iterations' wall time
    curve = tuning.baselines.heldout_curve(small, res)  # a gradient run's iterates, rebuilt from gains
    np.testing.assert_allclose(curve["objective"][0],
                               tuning.evaluate(small, small.gains)["tuned"]["goals"]["rms"]["risk"]
                               + 1e-5 * tuning.evaluate(small, small.gains)["tuned"]["goals"]["effort"]["risk"],
                               rtol=1e-9)
    v = res.verification
    assert v["tuned"]["stable_fraction"] == 1.0 and v["tuned"]["linear_stable_fraction"] == 1.0
    assert v["tuned"]["goals"]["rms"]["cvar90"] < v["baseline"]["goals"]["rms"]["cvar90"]
    assert v["tuned"]["routh"]["stable"]
    assert len(v["tuned"]["nominal_poles"]["damping"]) == 2
    path = tmp_path / "r.json"
    res.save(path)
    json.loads(path.read_text())
    back = tuning.load(path)
    assert type(back.gains) is PDGains
    for a, b in zip(jax.tree.leaves(res.gains), jax.tree.leaves(back.gains)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert back.history[-1]["loss"] == res.history[-1]["loss"]
    assert back.verification["tuned"]["goals"]["rms"] == v["tuned"]["goals"]["rms"]
    assert back.seeds == res.seeds and back.problem == json.loads(json.dumps(res.problem))
    for f in (tuning.plots.loss_history(back, tmp_path / "l.png"),
              tuning.plots.goals_before_after(back, tmp_path / "g.png"),
              tuning.plots.sample_histograms(back, tmp_path / "h.png", "rms")):
        assert (tmp_path / f.split("/")[-1]).stat().st_size > 0


# ----------------------------------------------------------------------------- MJX backend
def test_mjx_robust_backend_reaches_analytic_gains_and_metrics():
    """The same robust problem (CVaR of ISE + effort over lognormal mass/inertia samples,
    robjax.mjx.scale_masses + batch_plant; the analytic twin scales M and m by the same
    factors) tuned through simulate_mjx and through simulate: the same gains and held-out
    metrics to optimiser tolerance.  (One MJX compile for the gradient, one for held-out.)"""
    import dataclasses

    from robjax import mjx as rmjx

    analytic = single_joint(M=0.5, b=0.1, g=0.0)
    mplant = rmjx.mjx_plant(analytic)
    nbody, link = int(mplant.model.nbody), rmjx.body_id(mplant, "link1")

    def unc_mjx(plant, key, n):
        return rmjx.batch_plant(plant, rmjx.scale_masses(plant, key, n, 0.1))

    def unc_analytic(plant, key, n):
        s = jnp.exp(0.1 * jax.random.normal(key, (n, nbody), jnp.asarray(plant.M).dtype))[:, link]
        return jax.vmap(lambda si: dataclasses.replace(plant, M=plant.M * si, m=plant.m * si))(s), 0

    task = tuning.Task(quintic(jnp.zeros(1), jnp.ones(1), 0.4), (jnp.zeros(1), jnp.zeros(1)))
    common = dict(law=PD(), gains=PDGains(jnp.array([10.0]), jnp.array([2.0])), tasks=task, dt=0.01,
                  steps=60, sim=dict(integrator="euler"), n_train=4, n_heldout=6, risk=risk.cvar(0.5),
                  goals=[goals.tracking("ise"), goals.effort(weight=1e-4)])
    pa = tuning.Problem(plant=analytic, uncertainty=unc_analytic, **common)
    pm = tuning.Problem(plant=mplant, backend="mjx", uncertainty=unc_mjx, **common)
    ra = tuning.tune(pa, optimizer="lbfgs", iters=20, patience=3, tol=1e-12)
    rm = tuning.tune(pm, optimizer="lbfgs", iters=20, patience=3, tol=1e-12)
    assert ra.history[-1]["loss"] < 0.9 * ra.history[0]["loss"]
    for a, b in zip(jax.tree.leaves(ra.gains), jax.tree.leaves(rm.gains)):
        np.testing.assert_allclose(a, b, rtol=1e-3)
    from tuning.evaluate import gains_metrics
    ha = gains_metrics(pa, ra.gains)
    hm = gains_metrics(pm, rm.gains)
    assert ha["stable_fraction"] == hm["stable_fraction"] == 1.0
    for name in ("ise", "effort"):
        for k in ("mean", "cvar90", "worst"):
            np.testing.assert_allclose(hm["goals"][name][k], ha["goals"][name][k], rtol=2e-3)
