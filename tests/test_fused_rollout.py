"""The whole-horizon kernel (robjax.fused_rollout) against simulate: same closed loop (PD to
a set point, the chain's friction, semi-implicit Euler), same final state and ISE to
rounding in float64, the Pallas kernel run in interpret mode on CPU; its gradient; its
lowering for a GPU (Triton, checked by exporting for CUDA without one); bad input."""
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robjax import fused_rollout as fr
from robjax import plants, trajectory, uncertainty
from robjax.control import (PD, PI, PID, ComputedTorque, P, PDFeedforward, PDGains, PDGravity, PGains, PIDGains, PIGains,
                            pid)
from robjax.simulate import simulate

DT, T, B = 1e-3, 30, 8
ARMS = {"planar2": plants.planar(2), "puma560": plants.puma560()}


def _case(name):
    plant = ARMS[name]
    n = plant.dof
    qr = np.linspace(0.3, -0.4, n)
    kp, kd = np.full(n, 100.0), np.linspace(15.0, 25.0, n)
    q0 = 0.1 * jax.random.normal(jax.random.key(0), (B, n))
    qd0 = 0.2 * jax.random.normal(jax.random.key(1), (B, n))
    return plant, kp, kd, qr, q0, qd0


def _simulated(plant, law, gains, reference, q, qd):
    """What the kernel returns, by simulate over T + 1 periods (its last recorded state is the
    state after T steps): q_T, qd_T, ISE = h sum_k |e_k|^2, peak |e_k| and peak |tau_k|, k < T;
    ``reference`` an array is a set point."""
    if not callable(reference):
        reference = trajectory.setpoint(jnp.asarray(reference))
    tr = simulate(plant, law, jax.tree.map(jnp.asarray, gains), reference, (q, qd), dt=DT, steps=T + 1,
                  integrator="euler")
    e = tr.q_ref[:-1] - tr.q[:-1]
    return tr.q[-1], tr.qd[-1], jnp.sum(e ** 2) * DT, jnp.max(jnp.abs(e)), jnp.max(jnp.abs(tr.tau[:-1]))


def _reference(plant, kp, kd, qr, q0, qd0):
    """:func:`_simulated` PD to the set point ``qr`` per initial state."""
    assert plant.dof == q0.shape[1]
    return jax.jit(jax.vmap(lambda q, qd: _simulated(plant, PD(), PDGains(kp, kd), qr, q, qd)))(q0, qd0)


@pytest.mark.parametrize("name", list(ARMS))
def test_kernel_and_loop_equal_simulate(name):
    plant, kp, kd, qr, q0, qd0 = _case(name)
    ref = _reference(plant, kp, kd, qr, q0, qd0)
    for kernel in ("loop", "pallas"):
        got = fr.pd_setpoint_rollout(plant, kp, kd, qr, q0, qd0, dt=DT, steps=T, kernel=kernel, block=4,
                                     interpret=True)
        for a, b, what in zip(got, ref, ("q_T", "qd_T", "ISE")):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=f"{name} {kernel} {what}")
    # a batch that is not a multiple of the block is padded and cut back
    got = fr.pd_setpoint_rollout(plant, kp, kd, qr, q0[:5], qd0[:5], dt=DT, steps=T, kernel="pallas", block=4,
                                 interpret=True)
    np.testing.assert_allclose(got[2], ref[2][:5], rtol=1e-10)


def test_gradient_jit_and_vmap():
    plant, kp, kd, qr, q0, qd0 = _case("planar2")

    def ise(kernel, q):
        return jnp.sum(fr.pd_setpoint_rollout(plant, kp, kd, qr, q, qd0, dt=DT, steps=T, kernel=kernel, block=4,
                                              interpret=True)[2])

    g_ref = jax.grad(lambda q: jnp.sum(_reference(plant, kp, kd, qr, q, qd0)[2]))(q0)
    for kernel in ("loop", "pallas"):
        np.testing.assert_allclose(jax.jit(jax.grad(lambda q: ise(kernel, q)))(q0), g_ref, rtol=1e-9, atol=1e-14)
    # central differences on one entry
    e = jnp.zeros_like(q0).at[2, 1].set(1e-6)
    fd = (ise("loop", q0 + e) - ise("loop", q0 - e)) / 2e-6
    np.testing.assert_allclose(g_ref[2, 1], fd, rtol=1e-6)
    batched = jax.vmap(lambda q: fr.pd_setpoint_rollout(plant, kp, kd, qr, q, dt=DT, steps=T, kernel="loop")[2])(
        jnp.stack([q0, 2 * q0]))
    np.testing.assert_allclose(batched[1], fr.pd_setpoint_rollout(plant, kp, kd, qr, 2 * q0, dt=DT, steps=T)[2],
                               rtol=1e-12)


MONTE_CARLO = uncertainty.Spec((uncertainty.scale("mass", 0.7, 1.3), uncertainty.set_uniform("payload_mass", 0.0, 2.0),
                                 uncertainty.add("viscous", 0.0, 0.5), uncertainty.scale("coulomb", 0.5, 1.5)))


def _monte_carlo_case():
    """A batch of B planar 2-links (with Coulomb friction) drawn from MONTE_CARLO."""
    plant, kp, kd, qr, q0, qd0 = _case("planar2")
    plant = dataclasses.replace(plant, coulomb=jnp.array([[0.2, -0.1], [0.1, -0.2]]))
    return uncertainty.sample(plant, MONTE_CARLO, jax.random.key(2), B), kp, kd, qr, q0, qd0


def test_batched_plant_equals_simulate_per_sample():
    """A Monte Carlo over link masses, payload and friction (uncertainty.sample): each
    environment of the kernel and of its loop runs its own plant, as simulate does per
    sample; the leaves equal over the batch stay constants, the varying ones become
    per-environment inputs."""
    batch, kp, kd, qr, q0, qd0 = _monte_carlo_case()
    fixed, varying, cols = fr._split_plant(batch, B)
    assert [name for name, _ in varying] == ["mass", "viscous", "coulomb", "payload_mass"]
    assert cols.shape == (B, 2 + 2 + 4 + 1) and np.ndim(fixed.mass) == 1
    ref = jax.jit(jax.vmap(lambda p, q, qd: _simulated(p, PD(), PDGains(kp, kd), qr, q, qd)))(batch, q0, qd0)
    nominal = _reference(jax.tree.map(lambda x: x[0], batch), kp, kd, qr, q0, qd0)
    assert np.max(np.abs(np.asarray(ref[2]) - np.asarray(nominal[2]))) > 1e-3 * np.max(np.asarray(nominal[2]))
    for kernel in ("loop", "pallas"):  # the loop under jit (the plant's constants must stay folded)
        run = functools.partial(fr.pd_setpoint_rollout, batch, kp, kd, qr, dt=DT, steps=T, kernel=kernel, block=4,
                                interpret=True)
        got = (jax.jit(run) if kernel == "loop" else run)(q0, qd0)
        for a, b, what in zip(got, ref, ("q_T", "qd_T", "ISE")):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=f"{kernel} {what}")
    with pytest.raises(ValueError, match="leading axis of length batch = 5"):
        fr.pd_setpoint_rollout(batch, kp, kd, qr, q0[:5], dt=DT, steps=T)


@pytest.mark.parametrize("law_name", ["PDGravity", "ComputedTorque"])
def test_model_based_laws_against_a_fixed_model_equal_simulate(law_name):
    """PD + gravity and computed torque (full-matrix K_P) with the nominal model, on the
    Monte Carlo batch of true plants: each environment equals simulate with the same law."""
    batch, kp, kd, qr, q0, qd0 = _monte_carlo_case()
    model = jax.tree.map(lambda x: x[0], batch)  # one draw as the controller's model
    law = {"PDGravity": PDGravity, "ComputedTorque": ComputedTorque}[law_name](model)
    gains = PDGains(np.diag(kp) + 5.0 * np.eye(2)[::-1], kd) if law_name == "ComputedTorque" else PDGains(kp, kd)
    ref = jax.jit(jax.vmap(lambda p, q, qd: _simulated(p, law, gains, qr, q, qd)))(batch, q0, qd0)
    for kernel in ("loop", "pallas"):
        got = fr.setpoint_rollout(batch, law, gains, qr, q0, qd0, dt=DT, steps=T, kernel=kernel, block=4,
                                  interpret=True)
        for a, b, what in zip(got, ref, ("q_T", "qd_T", "ISE")):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=f"{law_name} {kernel} {what}")


PID_LAWS = {  # (law, gains) of the decentralized family; the torque limit binds from t = 0 (K_P e ~ 30 N m)
    "PID": (PID(), PIDGains(np.full(2, 100.0), np.array([200.0, 100.0]), np.array([15.0, 25.0]))),
    "PID clamping": (pid(limit=8.0, anti_windup="clamping"), PIDGains(100.0, np.array([200.0, 100.0]), 20.0)),
    "PID back-calculation": (pid(limit=np.array([8.0, 3.0]), anti_windup="back_calculation"),
                             PIDGains(np.array([[100.0, 5.0], [0.0, 80.0]]), 150.0, 20.0, np.array([5.0, 2.0]))),
    "PI": (PI(), PIGains(100.0, 50.0)),
    "P saturated": (P(limit=5.0), PGains(np.full(2, 100.0))),
}


@pytest.mark.parametrize("name", list(PID_LAWS))
def test_pid_family_equals_simulate(name):
    """P, PI and PID (lee-meen408 lecture 10) with saturation and both anti-windup schemes, on
    the Monte Carlo batch: the integral action carried in the kernel (I_{k+1} = I_k + h r_k,
    zero at t = 0) and the saturation equal simulate's PID core per sample, kernel and loop."""
    batch, *_, qr, q0, qd0 = _monte_carlo_case()
    law, gains = PID_LAWS[name]
    def one(l, plant, q, qd):
        return _simulated(plant, l, gains, qr, q, qd)

    ref = jax.jit(jax.vmap(functools.partial(one, law)))(batch, q0, qd0)
    if law.limit is not None:  # the limit changes the response: the saturated branch is exercised
        free = jax.jit(jax.vmap(functools.partial(one, type(law)())))(batch, q0, qd0)
        assert np.max(np.abs(np.asarray(free[2]) - np.asarray(ref[2]))) > 1e-3 * np.max(np.asarray(ref[2]))
    for kernel in ("loop", "pallas"):
        got = fr.setpoint_rollout(batch, law, gains, qr, q0, qd0, dt=DT, steps=T, kernel=kernel, block=4,
                                  interpret=True)
        for a, b, what in zip(got, ref, ("q_T", "qd_T", "ISE")):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=f"{name} {kernel} {what}")
        if law.limit is not None:  # saturated from t = 0: the peak torque is the largest limit
            np.testing.assert_allclose(got.max_torque, np.max(law.limit), rtol=1e-15)


def test_gains_per_environment_and_traced_gains():
    """One gain set per environment (batched_gains: a grid, a population) equals simulate
    with each environment's gains; traced gains (jit) equal folded ones; the gradient w.r.t.
    the gains, through the kernel's custom VJP, equals simulate's and central differences."""
    plant, _, _, qr, q0, qd0 = _case("planar2")
    law = pid(limit=8.0, anti_windup="back_calculation")
    grid = PIDGains(np.linspace(50.0, 150.0, B)[:, None] * np.ones(2), np.linspace(10.0, 200.0, B),
                    np.tile(np.array([[15.0, 1.0], [0.0, 25.0]]), (B, 1, 1)), 2.0)  # kb shared
    def one(g, q, qd):
        return _simulated(plant, law, g, qr, q, qd)

    ref = jax.jit(jax.vmap(one, in_axes=(PIDGains(0, 0, 0, None), 0, 0)))(jax.tree.map(jnp.asarray, grid), q0, qd0)
    for kernel in ("loop", "pallas"):
        got = fr.setpoint_rollout(plant, law, grid, qr, q0, qd0, dt=DT, steps=T, batched_gains=True, kernel=kernel,
                                  block=4, interpret=True)
        for a, b, what in zip(got, ref, ("q_T", "qd_T", "ISE")):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=f"{kernel} {what}")

    # under jit every gain is traced, the shared 0-d kb too: it is broadcast, not asked for a batch axis
    jitted = jax.jit(lambda g: fr.setpoint_rollout(plant, law, g, qr, q0, qd0, dt=DT, steps=T, batched_gains=True,
                                                   kernel="loop"))(grid)
    np.testing.assert_allclose(jitted.ise, ref[2], rtol=1e-10)

    g0 = PIDGains(jnp.array([100.0, 80.0]), jnp.array(50.0), jnp.array([15.0, 25.0]), jnp.array(2.0))

    def loss(g, kernel="pallas"):
        return jnp.sum(fr.setpoint_rollout(plant, law, g, qr, q0, qd0, dt=DT, steps=T, kernel=kernel, block=4,
                                           interpret=True)[2])

    folded = loss(jax.tree.map(np.asarray, g0), "loop")
    np.testing.assert_allclose(jax.jit(loss)(g0), folded, rtol=1e-13)
    grad = jax.grad(loss)(g0)
    want = jax.grad(lambda g: jnp.sum(jax.vmap(lambda q, qd: one(g, q, qd)[2])(q0, qd0)))(g0)
    for a, b in zip(grad, want):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
    h = 1e-3
    fd = (loss(g0._replace(kd=g0.kd.at[1].add(h)), "loop") - loss(g0._replace(kd=g0.kd.at[1].add(-h)), "loop")) / (2 * h)
    np.testing.assert_allclose(grad.kd[1], fd, rtol=1e-6)
    assert abs(float(grad.kd[1])) > 1e-7
    vm = jax.vmap(lambda s: loss(g0._replace(kp=s * g0.kp), "loop"))(jnp.array([1.0, 1.5]))
    np.testing.assert_allclose(vm[1], loss(g0._replace(kp=1.5 * g0.kp), "loop"), rtol=1e-12)


REFERENCE = trajectory.quintic(jnp.array([0.0, 0.1]), jnp.array([0.5, -0.4]), 0.02)  # moves over the horizon


def _tracking_laws(model):
    kp, kd = np.full(2, 100.0), np.array([15.0, 25.0])
    return {"PD": (PD(), PDGains(kp, kd)), "PDFeedforward": (PDFeedforward(model), PDGains(kp, kd)),
            "ComputedTorque": (ComputedTorque(model), PDGains(np.array([[100.0, 5.0], [0.0, 90.0]]), kd)),
            "PID measurement": (pid(derivative="measurement"), PIDGains(kp, 50.0, kd))}


@pytest.mark.parametrize("name", ["PD", "PDFeedforward", "ComputedTorque", "PID measurement"])
def test_trajectory_tracking_equals_simulate(name):
    """A reference t -> (q_d, qd_d, qdd_d) (robjax.trajectory): its values at t_k = k h are
    tables the kernel reads per step (PD + feedforward's tau_ff along it too); each Monte
    Carlo sample equals simulate tracking the same reference, kernel and loop."""
    batch, *_, q0, qd0 = _monte_carlo_case()
    law, gains = _tracking_laws(jax.tree.map(lambda x: x[0], batch))[name]

    def one(reference, plant, q, qd):
        return _simulated(plant, law, gains, reference, q, qd)

    for reference in (REFERENCE, None):  # None: PD + feedforward's constant tau_ff at a set point
        if reference is None and name != "PDFeedforward":
            continue
        r = reference or trajectory.setpoint(jnp.array([0.3, -0.4]))
        want = jax.jit(jax.vmap(functools.partial(one, r)))(batch, q0, qd0)
        for kernel in ("loop", "pallas"):
            got = fr.setpoint_rollout(batch, law, gains, reference or np.array([0.3, -0.4]), q0, qd0, dt=DT,
                                      steps=T, kernel=kernel, block=4, interpret=True)
            assert got._fields == ("q", "qd", "ise", "max_error", "max_torque")
            for a, b, what in zip(got, want, got._fields):
                np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=f"{name} {kernel} {what}")


def test_trajectory_gradient_through_the_kernel():
    """The gradient w.r.t. the initial states and the reference's parameters (its tables are
    differentiable kernel inputs) equals simulate's, and central differences."""
    plant, kp, kd, _, q0, qd0 = _case("planar2")

    def loss(qf, q, kernel="pallas"):
        ref = trajectory.quintic(jnp.array([0.0, 0.1]), qf, 0.02)
        return jnp.sum(fr.setpoint_rollout(plant, PD(), PDGains(kp, kd), ref, q, qd0, dt=DT, steps=T, kernel=kernel,
                                           block=4, interpret=True)[2])

    def ref_loss(qf, q):
        ref = trajectory.quintic(jnp.array([0.0, 0.1]), qf, 0.02)

        return jnp.sum(jax.vmap(lambda a, b: _simulated(plant, PD(), PDGains(kp, kd), ref, a, b)[2])(q, qd0))

    qf = jnp.array([0.5, -0.4])
    got, want = jax.grad(loss, (0, 1))(qf, q0), jax.grad(ref_loss, (0, 1))(qf, q0)
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
    h = 1e-6
    fd = (loss(qf.at[0].add(h), q0, "loop") - loss(qf.at[0].add(-h), q0, "loop")) / (2 * h)
    np.testing.assert_allclose(got[0][0], fd, rtol=1e-6)


def test_computed_torque_with_the_exact_model_is_the_linear_error_recursion():
    """Computed torque whose model is the plant makes q'' = K_P e - K_D q' exactly, so the
    semi-implicit Euler rollout is the linear recursion qd+ = qd + h (K_P e - K_D qd),
    q+ = q + h qd+ (rx60 paper eq. 21, taghirad's IDC), here computed in NumPy."""
    plant, kp, kd, qr, q0, qd0 = _case("puma560")
    got = fr.setpoint_rollout(plant, ComputedTorque(plant), PDGains(kp, kd), qr, q0, qd0, dt=DT, steps=T,
                              kernel="loop")
    q, qd, J = np.asarray(q0, np.float64), np.asarray(qd0, np.float64), 0.0
    for _ in range(T):
        e = qr - q
        J = J + DT * np.sum(e ** 2, axis=1)
        qd = qd + DT * (kp * e - kd * qd)
        q = q + DT * qd
    for a, b in zip(got, (q, qd, J)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-11)


def test_lowers_for_gpu_with_triton():
    """The kernel's Triton lowering, without a GPU: exporting for CUDA lowers the pallas_call."""
    pytest.importorskip("jax.experimental.pallas.triton")
    plant, kp, kd, qr, _, _ = _case("planar2")
    f = jax.jit(lambda q: fr.pd_setpoint_rollout(plant, kp, kd, qr, q, dt=DT, steps=1000, kernel="pallas"))
    exp = jax.export.export(f, platforms=["cuda"], disabled_checks=[
        jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")])(jnp.zeros((1024, 2), jnp.float32))
    assert "__gpu$xla.gpu.triton" in exp.mlir_module()
    batch, kp, kd, qr, _, _ = _monte_carlo_case()  # with per-environment plant inputs, under saturated PID
    law, gains = PID_LAWS["PID clamping"]
    f = jax.jit(lambda q: fr.setpoint_rollout(batch, law, gains, qr, q, dt=DT, steps=1000, kernel="pallas"))
    exp = jax.export.export(f, platforms=["cuda"], disabled_checks=[
        jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")])(jnp.zeros((B, 2), jnp.float32))
    assert "__gpu$xla.gpu.triton" in exp.mlir_module()
    law, gains = _tracking_laws(jax.tree.map(lambda x: x[0], batch))["ComputedTorque"]  # reference tables read per step
    ref = trajectory.quintic(jnp.array([0.0, 0.1], jnp.float32), jnp.array([0.5, -0.4], jnp.float32), 1.0)
    f = jax.jit(lambda q: fr.setpoint_rollout(batch, law, gains, ref, q, dt=DT, steps=1000, kernel="pallas"))
    exp = jax.export.export(f, platforms=["cuda"], disabled_checks=[
        jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")])(jnp.zeros((B, 2), jnp.float32))
    assert "__gpu$xla.gpu.triton" in exp.mlir_module()


def test_puma_kernel_lowers_for_gpu_without_the_barriers(monkeypatch):
    """On a GPU the joint trig's pins are optimisation barriers (_unrolled.materialize), which
    Pallas's Triton lowering does not implement: the kernel's step leaves them out
    (``_step_fn(pin_trig=False)``), and the Puma 560's kernel exports for CUDA with the
    backend reporting a GPU (under computed torque); the plain loop keeps them."""
    pytest.importorskip("jax.experimental.pallas.triton")
    plant, kp, kd, qr, q0, _ = _case("puma560")
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    law = ComputedTorque(plant)  # its model's kinematics unpinned in the kernel too
    f = jax.jit(lambda q: fr.setpoint_rollout(plant, law, PDGains(kp, kd), qr, q, dt=DT, steps=10, kernel="pallas"))
    exp = jax.export.export(f, platforms=["cuda"], disabled_checks=[
        jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")])(jnp.zeros((256, plant.dof), jnp.float32))
    assert "__gpu$xla.gpu.triton" in exp.mlir_module()
    loop = jax.make_jaxpr(lambda q: fr.pd_setpoint_rollout(plant, kp, kd, qr, q, dt=DT, steps=10, kernel="loop"))(q0)
    assert "optimization_barrier" in str(loop)


def test_bad_input_names_the_argument():
    plant, kp, kd, qr, q0, _ = _case("planar2")
    kw = dict(dt=DT, steps=T)
    with pytest.raises(ValueError, match="q0"):
        fr.pd_setpoint_rollout(plant, kp, kd, qr, q0[:, :1], **kw)
    with pytest.raises(ValueError, match="kernel"):
        fr.pd_setpoint_rollout(plant, kp, kd, qr, q0, kernel="cuda", **kw)
    with pytest.raises(ValueError, match="block"):
        fr.pd_setpoint_rollout(plant, kp, kd, qr, q0, block=100, **kw)
    with pytest.raises(ValueError, match="steps"):
        fr.pd_setpoint_rollout(plant, kp, kd, qr, q0, dt=DT, steps=0)
    with pytest.raises(ValueError, match="kp"):
        fr.pd_setpoint_rollout(plant, np.array([np.nan, 1.0]), kd, qr, q0, **kw)
    with pytest.raises(ValueError, match="plant"):
        jax.jit(lambda m: fr.pd_setpoint_rollout(dataclasses.replace(plant, mass=m), kp, kd, qr, q0, **kw))(plant.mass)
    with pytest.raises(ValueError, match="plant"):
        fr.pd_setpoint_rollout(plants.single_joint(), kp[:1], kd[:1], qr[:1], q0[:, :1], **kw)
    with pytest.raises(ValueError, match=r"kp must be a scalar, \(2,\) or \(2, 2\)"):
        fr.pd_setpoint_rollout(plant, np.ones(3), kd, qr, q0, **kw)
    with pytest.raises(ValueError, match="q_ref"):
        fr.pd_setpoint_rollout(plant, kp, kd, np.ones(3), q0, **kw)
    with pytest.raises(ValueError, match="reference output q_d must have shape"):
        fr.pd_setpoint_rollout(plant, kp, kd, trajectory.setpoint(jnp.ones(3)), q0, **kw)
    with pytest.raises(ValueError, match="law must be"):
        fr.setpoint_rollout(plant, PDGains(kp, kd), PDGains(kp, kd), qr, q0, **kw)
    with pytest.raises(ValueError, match="law.model"):
        fr.setpoint_rollout(plant, ComputedTorque(plants.puma560()), PDGains(kp, kd), qr, q0, **kw)
    with pytest.raises(ValueError, match="gains"):
        fr.setpoint_rollout(plant, PD(), (kp, kd), qr, q0, **kw)
    with pytest.raises(ValueError, match="gains must be a robjax.control.PIDGains for PID"):
        fr.setpoint_rollout(plant, PID(), PDGains(kp, kd), qr, q0, **kw)
    with pytest.raises(ValueError, match="ki must be finite"):
        fr.setpoint_rollout(plant, PID(), PIDGains(kp, np.array([1.0, np.inf]), kd), qr, q0, **kw)
    with pytest.raises(ValueError, match="gains.kd: batched_gains=True needs a leading axis of length batch = 8"):
        fr.setpoint_rollout(plant, PD(), PDGains(np.ones((B, 2)), kd), qr, q0, batched_gains=True, **kw)
    with pytest.raises(ValueError, match="batched_gains must be a bool"):
        fr.setpoint_rollout(plant, PD(), PDGains(kp, kd), qr, q0, batched_gains="yes", **kw)
    with pytest.raises(ValueError, match="law.limit must be concrete"):
        jax.jit(lambda lim: fr.setpoint_rollout(plant, PID(limit=lim), PIDGains(kp, 1.0, kd), qr, q0, **kw))(5.0)
