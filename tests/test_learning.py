"""Learning through rollouts (issue 11): gain schedules, learned residuals, meta-tuning.

Required properties: training lowers the loss on a small problem, deterministically for a
fixed seed; a learned component with zero output is the classical law exactly; a schedule
with constant output is the constant-gain law.  Plus jit / vmap / grad (central finite
differences, float64) of the new laws, composition with Sum / Saturate, the frozen-time
stability goal against the textbook companion matrix, the tuning.Result round trip, one MJX
rollout and the --quick experiment.  Small 2-link problems; jitted rollouts shared through
module-scoped fixtures."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tuning
from robjax import control
from robjax import dynamics as dyn
from robjax import nn, plants
from robjax import uncertainty as unc
from robjax.control import (ComputedTorque, LearnedResidual, PDGains, PDGravity, Saturate, ScheduleGains,
                            Scheduled, Sum, grid_centers, mlp_schedule, rbf_schedule, residual_network)
from robjax.control.protocol import Measurement, Reference, check_gains
from robjax.simulate import simulate
from robjax.trajectory import quintic
from tuning import goals, meta, risk, schedule_goals

N = 2
STEPS = 25
DT = 0.01


@pytest.fixture(scope="module")
def arm():
    plant = plants.planar(N)
    model = dataclasses.replace(plant, mass=plant.mass * 1.2, inertia=plant.inertia * 1.2)
    ref = quintic(jnp.array([0.1, -0.2]), jnp.array([0.6, 0.4]), 0.2)
    x0 = (jnp.array([0.1, -0.2]), jnp.zeros(N))
    return plant, model, ref, x0


@pytest.fixture(scope="module")
def roll(arm):
    """jit(simulate) over (law, gains): one compile per law structure, shared by the tests."""
    plant, _, ref, x0 = arm

    @jax.jit
    def run(law, gains):  # the law is a pytree: its static fields are part of the treedef
        return simulate(plant, law, gains, ref, x0, dt=DT, steps=STEPS)

    return run


def _pd():
    return PDGains(jnp.array([30.0, 20.0]), jnp.array([8.0, 6.0]))


def _rbf(bias=0.0):
    return rbf_schedule(grid_centers([-0.5, -0.5], [0.8, 0.8], 2), 0.5, 2 * N, bias=bias)


def _random_like(tree, key, scale=0.3):
    leaves, tdef = jax.tree.flatten(tree)
    keys = jax.random.split(key, len(leaves))
    return jax.tree.unflatten(tdef, [scale * jax.random.normal(k, jnp.shape(x)) for k, x in zip(keys, leaves)])


# ----------------------------------------------------------------------------- nn
def test_mlp_init_apply_and_pytree():
    net = nn.mlp(jax.random.key(0), (3, 5, 2))
    assert net.in_dim == 3 and net.out_dim == 2 and nn.n_params(net) == 3 * 5 + 5 + 5 * 2 + 2
    np.testing.assert_array_equal(net(jnp.ones(3)), jnp.zeros(2))  # zero last layer: exactly 0
    live = dataclasses.replace(net, weights=(net.weights[0], jnp.ones((2, 5))))
    x = jnp.array([[0.1, -0.2, 0.3], [1.0, 0.5, -1.0]])
    y = jax.vmap(live)(x)
    want = np.tanh(np.asarray(x) @ np.asarray(net.weights[0]).T) @ np.ones((5, 2))
    np.testing.assert_allclose(y, want, rtol=1e-12)
    assert len(jax.tree.leaves(net)) == 4
    with pytest.raises(ValueError, match="sizes"):
        nn.mlp(jax.random.key(0), (3,))
    with pytest.raises(ValueError, match="activation"):
        nn.mlp(jax.random.key(0), (3, 2), activation="relu6")


# ----------------------------------------------------------------------------- exact reductions
def test_zero_output_components_are_the_classical_law_exactly(arm, roll):
    """A zero RBF / MLP schedule is the design law, a zero residual adds exactly nothing."""
    _, model, _, _ = arm
    ct = ComputedTorque(model)
    want = roll(ct, _pd())
    cases = [
        (Scheduled(ct, variable="q"), ScheduleGains(_pd(), _rbf())),
        (Scheduled(ct, variable="phase", horizon=STEPS * DT),
         ScheduleGains(_pd(), mlp_schedule(jax.random.key(1), 1, 2 * N, (6,)))),
        (Sum((ct, LearnedResidual(input_scale=2.0, output_scale=5.0))),
         (_pd(), residual_network(jax.random.key(2), N, (7,)))),
    ]
    for law, gains in cases:
        got = roll(law, gains)
        np.testing.assert_array_equal(got.q, want.q)
        np.testing.assert_array_equal(got.tau, want.tau)


def test_constant_schedule_equals_constant_gain_law(arm):
    """f ≡ c (RBF weights 0, bias c) gives K₀ ⊙ eᶜ at every z: the constant-gain law.  Each
    rollout is its own jitted function (no executable shared with other tests)."""
    plant, model, ref, x0 = arm

    def roll(law, gains):
        return jax.jit(lambda g: simulate(plant, law, g, ref, x0, dt=DT, steps=STEPS))(gains)

    c = jnp.array([np.log(2.0), 0.3, -0.2, np.log(0.5)])
    for base in (ComputedTorque(model), PDGravity(model)):
        sched = roll(Scheduled(base, variable="q"), ScheduleGains(_pd(), _rbf(bias=c)))
        const = roll(base, PDGains(_pd().kp * jnp.exp(c[:N]), _pd().kd * jnp.exp(c[N:])))
        # equal up to rounding (XLA may fuse exp(c) differently in the two graphs)
        np.testing.assert_allclose(sched.q, const.q, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(sched.tau, const.tau, rtol=1e-12, atol=1e-12)
    # matrix K₀: D K₀ D with D = diag(exp(c/2)) (= K₀ ⊙ eᶜ on the diagonal)
    law = Scheduled(ComputedTorque(model))
    K0 = jnp.array([[30.0, 2.0], [2.0, 20.0]])
    g = law.gains_at(ScheduleGains(PDGains(K0, jnp.diag(jnp.array([8.0, 6.0]))), _rbf(bias=c)), jnp.zeros(N))
    np.testing.assert_allclose(jnp.diag(g.kp), jnp.diag(K0) * jnp.exp(c[:N]), rtol=1e-14)
    np.testing.assert_allclose(g.kp, g.kp.T, rtol=0, atol=0)


def test_schedule_variables_and_bounds(arm):
    _, model, _, _ = arm
    meas = Measurement(t=0.3, q=jnp.array([0.2, -0.1]), qd=jnp.zeros(N))
    ref = Reference(jnp.array([0.5, 0.4]), jnp.zeros(N), jnp.zeros(N))
    ct = ComputedTorque(model)
    assert jnp.allclose(Scheduled(ct, "q", joints=[1]).scheduling_variable(meas, ref, ()), jnp.array([-0.1]))
    assert jnp.allclose(Scheduled(ct, "q_ref").scheduling_variable(meas, ref, ()), ref.q)
    assert jnp.allclose(Scheduled(ct, "phase", horizon=0.6).scheduling_variable(meas, ref, ()), jnp.array([0.5]))
    est = Scheduled(ct, variable=lambda m, r, s: m.t * 2.0)  # e.g. an online estimate
    assert jnp.allclose(est.scheduling_variable(meas, ref, ()), jnp.array([0.6]))
    law = Scheduled(ct, max_log_ratio=0.5)
    g = law.gains_at(ScheduleGains(_pd(), _rbf(bias=100.0)), jnp.zeros(N))
    np.testing.assert_allclose(g.kp, _pd().kp * np.exp(0.5), rtol=1e-12)  # bounded multiplier
    with pytest.raises(ValueError, match="variable"):
        Scheduled(ct, variable="qdd")


def test_check_gains_name_the_problem(arm):
    _, model, _, _ = arm
    law = Scheduled(ComputedTorque(model))
    check_gains(law, ScheduleGains(_pd(), _rbf()), N)
    with pytest.raises(ValueError, match="ScheduleGains"):
        check_gains(law, _pd(), N)
    with pytest.raises(ValueError, match="log-multipliers"):
        check_gains(law, ScheduleGains(_pd(), rbf_schedule(jnp.zeros((1, 2)), 1.0, 3)), N)
    with pytest.raises(ValueError, match="inputs"):
        check_gains(law, ScheduleGains(_pd(), rbf_schedule(jnp.zeros((1, 3)), 1.0, 4)), N)
    with pytest.raises(ValueError, match="finite"):
        check_gains(law, ScheduleGains(_pd(), _rbf(bias=jnp.nan)), N)
    res = LearnedResidual()
    with pytest.raises(ValueError, match="10 inputs"):
        check_gains(res, nn.mlp(jax.random.key(0), (4, N)), N)
    with pytest.raises(ValueError, match="MLP"):
        check_gains(res, _pd(), N)
    with pytest.raises(ValueError, match="features"):
        LearnedResidual(features=("q", "tau"))


# ----------------------------------------------------------------------------- jit / vmap / grad
def _laws(model):
    ct = ComputedTorque(model)
    key = jax.random.key(4)
    sched = ScheduleGains(_pd(), dataclasses.replace(_rbf(), weights=0.3 * jax.random.normal(key, (2 * N, 4))))
    net = residual_network(jax.random.key(5), N, (6,))
    net = dataclasses.replace(net, weights=(net.weights[0], 0.2 * jax.random.normal(key, (N, 6))))
    mlp_s = mlp_schedule(jax.random.key(6), 1, 2 * N, (5,), zero_last=False)
    return [
        ("rbf_q", Scheduled(ct, variable="q"), sched),
        ("mlp_phase", Scheduled(ct, variable="phase", horizon=0.25), ScheduleGains(_pd(), mlp_s)),
        ("residual", Sum((ct, LearnedResidual(input_scale=2.0, output_scale=3.0))), (_pd(), net)),
    ]


@pytest.mark.parametrize("case", ["rbf_q", "mlp_phase", "residual"])
def test_jit_vmap_grad(arm, roll, case):
    plant, model, ref, x0 = arm
    _, law, gains = next(c for c in _laws(model) if c[0] == case)
    eager = simulate(plant, law, gains, ref, x0, dt=DT, steps=STEPS)
    jitted = roll(law, gains)
    np.testing.assert_allclose(jitted.q, eager.q, rtol=0, atol=1e-12)
    # vmap over a batch of gains pytrees equals the loop
    batch = jax.tree.map(lambda a, d: jnp.stack([a, a + d]), gains, _random_like(gains, jax.random.key(7), 0.05))
    many = jax.vmap(lambda g: roll(law, g).q)(batch)
    for k in range(2):
        np.testing.assert_allclose(many[k], roll(law, jax.tree.map(lambda a, k=k: a[k], batch)).q, rtol=0, atol=1e-12)

    # grad of the ISE w.r.t. every gains leaf vs central differences along a random direction
    def ise(g):
        tr = roll(law, g)
        return jnp.sum((tr.q_ref - tr.q) ** 2) * DT

    grad = jax.grad(ise)(gains)
    v = _random_like(gains, jax.random.key(8), 1.0)
    h = 1e-6
    fd = (ise(jax.tree.map(lambda a, d: a + h * d, gains, v)) - ise(jax.tree.map(lambda a, d: a - h * d, gains, v))) / (2 * h)
    ad = sum(jnp.vdot(a, b) for a, b in zip(jax.tree.leaves(grad), jax.tree.leaves(v)))
    assert abs(float(ad) - float(fd)) <= 1e-6 * max(abs(float(fd)), 1e-8), (float(ad), float(fd))


def test_composes_with_sum_and_saturate(arm):
    """Saturate(Sum((Scheduled(PDGravity), LearnedResidual))) = clip(scheduled + residual)."""
    _, model, _, _ = arm
    sched = Scheduled(PDGravity(model), variable="q_ref")
    res = LearnedResidual(output_scale=4.0)
    net = residual_network(jax.random.key(9), N, (5,))
    net = dataclasses.replace(net, weights=(net.weights[0], jnp.ones((N, 5))))
    gains = (ScheduleGains(_pd(), _rbf(bias=0.2)), net)
    law = control.saturate(Sum((sched, res)), 3.0)
    check_gains(law, gains, N)
    meas = Measurement(t=0.1, q=jnp.array([0.3, -0.2]), qd=jnp.array([0.5, 0.1]))
    ref = Reference(jnp.array([0.6, 0.1]), jnp.array([0.2, 0.0]), jnp.array([1.0, -1.0]))
    s = law.init(gains, meas)
    tau, _ = law.step(gains, s, meas, ref)
    a, _ = sched.step(gains[0], s[0], meas, ref)
    b, _ = res.step(gains[1], s[1], meas, ref)
    np.testing.assert_allclose(tau, jnp.clip(a + b, -3.0, 3.0), rtol=1e-14)
    assert isinstance(law, Saturate) and jnp.max(jnp.abs(tau)) <= 3.0
    with pytest.raises(ValueError, match="Sum.laws"):
        check_gains(law, (gains[0], _pd()), N)


# ----------------------------------------------------------------------------- frozen-time stability
def test_frozen_stability_matches_companion_matrix():
    """PD + exact gravity on M(q): frozen poles = eig [[0, I], [−M⁻¹K_P(q), −M⁻¹K_D(q)]]."""
    plant = plants.planar(N)
    law = Scheduled(PDGravity(plant), variable="q")
    sched = dataclasses.replace(_rbf(), weights=0.4 * jax.random.normal(jax.random.key(3), (2 * N, 4)))
    gains = ScheduleGains(_pd(), sched)
    qs = schedule_goals.sample_configurations(jax.random.key(2), 3, -jnp.ones(N), jnp.ones(N))
    got = schedule_goals.frozen_poles(plant, law, gains, qs)
    for q, p in zip(qs, got):
        g = law.gains_at(gains, q)
        Minv = jnp.linalg.inv(dyn.mass_matrix(plant, q))
        A = jnp.block([[jnp.zeros((N, N)), jnp.eye(N)], [-Minv @ jnp.diag(g.kp), -Minv @ jnp.diag(g.kd)]])
        want = np.sort_complex(np.linalg.eigvals(np.asarray(A)))
        np.testing.assert_allclose(np.sort_complex(np.asarray(p)), want, rtol=1e-8, atol=1e-8)
    goal = schedule_goals.frozen_stability(qs, 0.5)
    v = goal.fn(plant, law, gains, qs[0], DT)
    np.testing.assert_allclose(v, 0.5 + np.max(np.real(np.asarray(got))), rtol=1e-10)
    assert float(v) < 0.5  # stable frozen loops
    g = jax.grad(lambda w: goal.fn(plant, law, gains._replace(schedule=dataclasses.replace(sched, weights=w)),
                                   qs[0], DT))(sched.weights)
    assert np.all(np.isfinite(np.asarray(g)))


# ----------------------------------------------------------------------------- training
@pytest.fixture(scope="module")
def small_problems(arm):
    """Schedule (with the frozen-time constraint) and residual problems, 2 plants, 2 tasks."""
    plant, model, _, _ = arm
    tasks, _ = meta.train_test_tasks(0, 2, 1, [-0.5, -0.5], [0.5, 0.5], STEPS * DT)
    spec = unc.Spec(perturbations=(unc.set_uniform("payload_mass", 0.0, 1.0),))
    kw = dict(plant=plant, tasks=tasks, dt=DT, steps=STEPS, uncertainty=spec, n_train=2, n_heldout=2,
              goals=[goals.tracking("rms"), goals.effort(weight=1e-6)], risk=risk.cvar(0.5))
    g_s = ScheduleGains(_pd(), _rbf())
    qs = schedule_goals.sample_configurations(jax.random.key(1), 2, -0.5 * jnp.ones(N), 0.5 * jnp.ones(N))
    p_s = tuning.Problem(law=Scheduled(ComputedTorque(model)), gains=g_s, free=meta.learnable_free(g_s),
                         constraints=[goals.Constraint(schedule_goals.frozen_stability(qs, 0.0), 0.0, risk.worst)],
                         name="schedule", **kw)
    g_r = (_pd(), residual_network(jax.random.key(0), N, (8,)))
    p_r = tuning.Problem(law=Sum((ComputedTorque(model), LearnedResidual(input_scale=2.0, output_scale=5.0))),
                         gains=g_r, free=meta.learnable_free(g_r), name="residual", **kw)
    return p_s, p_r


def test_training_lowers_the_loss_deterministically(small_problems, tmp_path):
    for prob in small_problems:
        a = tuning.tune(prob, iters=5, lr=0.05)
        b = tuning.tune(prob, iters=5, lr=0.05)
        assert a.loss == b.loss  # bitwise, fixed seeds
        assert min(a.loss[1:]) < a.loss[0]
        for x, y in zip(jax.tree.leaves(a.gains), jax.tree.leaves(b.gains)):
            np.testing.assert_array_equal(x, y)
        # classical gains stay fixed under learnable_free, the learned leaves moved
        base = a.gains.base if prob.name == "schedule" else a.gains[0]
        np.testing.assert_array_equal(base.kp, _pd().kp)
        # tuning.Result round trip of the new gains types
        path = tmp_path / f"{prob.name}.json"
        a.save(path)
        back = tuning.load(path)
        assert jax.tree.structure(back.gains) == jax.tree.structure(a.gains)
        for x, y in zip(jax.tree.leaves(a.gains), jax.tree.leaves(back.gains)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert type(back.gains_initial) is type(prob.gains)


def test_result_round_trip_of_every_new_gains_type(tmp_path):
    mlp_s = mlp_schedule(jax.random.key(1), 1, 4, (3,), zero_last=False)
    cases = [ScheduleGains(_pd(), _rbf(bias=0.1)), ScheduleGains(_pd(), mlp_s),
             (_pd(), nn.mlp(jax.random.key(2), (10, 4, 2), activation="softplus", zero_last=False))]
    for k, g in enumerate(cases):
        res = tuning.Result(problem={}, gains_initial=g, gains=g, history=[])
        res.save(tmp_path / f"r{k}.json")
        back = tuning.load(tmp_path / f"r{k}.json").gains
        assert jax.tree.structure(back) == jax.tree.structure(g)
        for x, y in zip(jax.tree.leaves(g), jax.tree.leaves(back)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert back[1].activation == "softplus"


def test_task_distribution_and_masks():
    a, b = meta.train_test_tasks(3, 2, 3, [-1.0, 0.0], [1.0, 0.5], 1.0)
    a2, _ = meta.train_test_tasks(3, 2, 3, [-1.0, 0.0], [1.0, 0.5], 1.0)
    assert len(a) == 2 and len(b) == 3
    np.testing.assert_array_equal(a[0].reference.qf, a2[0].reference.qf)  # deterministic
    assert not np.allclose(a[0].reference.q0, b[0].reference.q0)  # unseen tasks differ
    for t in a + b:
        q0 = np.asarray(t.reference.q0)
        assert np.all(q0 >= [-1.0, 0.0]) and np.all(q0 <= [1.0, 0.5])
        np.testing.assert_array_equal(t.x0[0], t.reference(0.0)[0])
    free = meta.learnable_free(ScheduleGains(_pd(), _rbf()))
    assert free.base.kp.kind == "fixed" and free.schedule.centers.kind == "fixed"
    assert free.schedule.weights.kind == "real" and free.schedule.weights.structure == "full"
    with pytest.raises(ValueError, match="n_tasks"):
        meta.task_distribution(jax.random.key(0), 0, [0.0], [1.0], 1.0)


# ----------------------------------------------------------------------------- MJX backend
def test_scheduled_law_on_mjx_matches_analytic():
    from robjax import mjx as rmjx

    analytic = plants.planar(N)
    plant = rmjx.mjx_plant(analytic)
    law = Scheduled(control.PD(), variable="q")
    sched = dataclasses.replace(_rbf(), weights=0.3 * jnp.ones((2 * N, 4)))
    gains = ScheduleGains(_pd(), sched)
    ref = quintic(jnp.zeros(N), jnp.array([0.3, -0.2]), 0.05)
    x0 = (jnp.zeros(N), jnp.zeros(N))
    kw = dict(dt=1e-3, steps=8, integrator="euler")
    a = simulate(analytic, law, gains, ref, x0, **kw)
    b = rmjx.simulate_mjx(plant, law, gains, ref, x0, **kw)
    np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-10)


# ----------------------------------------------------------------------------- the experiment
def test_quick_experiment_numbers_are_sane(tmp_path):
    import importlib.util
    import os

    path = os.path.join(os.path.dirname(__file__), "..", "experiments", "learning_puma.py")
    spec = importlib.util.spec_from_file_location("learning_puma", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    s = mod.main(["--quick", "--out", str(tmp_path)])
    for f in ("summary.json", "summary.md", "learning.png", "residual_result.json", "schedule_result.json"):
        assert (tmp_path / f).exists(), f
    rows = s["rows"]
    assert len(rows) == 8
    ct, const, res = rows["CT, nominal model"], rows["CT, tuned constant K_P, K_D"], rows["CT + learned residual"]
    # tune keeps its best point: tuned constant <= nominal, residual (started there) <= constant
    assert res["train_objective"] < ct["train_objective"]
    assert const["train_objective"] <= ct["train_objective"]
    for name in ("CT, nominal model", "CT, tuned constant K_P, K_D", "CT, learned gain schedule K(q)",
                 "CT + learned residual", "robust IDC, tuned ρ, ε"):
        r = rows[name]["heldout_unseen_tasks"]
        assert np.isfinite(r["rms_mean"]) and 0 < r["rms_mean"] <= r["rms_cvar90"] + 1e-12 < 5.0
        assert r["diverged"] == 0.0
    assert s["frozen_margin_schedule"] > 0
    assert "| CT + learned residual |" in (tmp_path / "summary.md").read_text()
