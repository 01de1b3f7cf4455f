"""The sample axis sharded over devices equals the single-device run (issue: beyond one device).

The multi-device cases run in a subprocess with ``--xla_force_host_platform_device_count=4``
(XLA reads the flag once, at start-up), on a sample count (10) that 4 does not divide.
"""
import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

from robjax import sharding

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from robjax import control, metrics, plants, sharding, trajectory, uncertainty
    from robjax.simulate import simulate

    assert jax.device_count() == 4, jax.devices()
    spec = uncertainty.Spec(perturbations=(uncertainty.scale("mass", 0.7, 1.3),
                                           uncertainty.set_uniform("payload_mass", 0.0, 0.5)))
    batch = uncertainty.sample(plants.planar(2), spec, jax.random.key(3), 10)
    ref = trajectory.quintic(jnp.zeros(2), jnp.array([0.5, -0.3]), 0.2)
    x0 = (jnp.zeros(2), jnp.zeros(2))

    def ise(gains, plant):
        tr = simulate(plant, control.PD(), gains, ref, x0, dt=2e-3, steps=100)
        return metrics.ise(tr.t, tr.q_ref - tr.q)

    gains = control.PDGains(jnp.array([80.0, 60.0]), jnp.array([12.0, 9.0]))
    out = {}
    for k in (1, 4):
        mesh = sharding.sample_mesh(k)
        per = sharding.map_samples(lambda p: ise(gains, p), batch, mesh=mesh)
        summ = sharding.monte_carlo_summary(lambda p: ise(gains, p), batch, mesh=mesh)
        val, grad = sharding.value_and_grad_over_samples(ise, gains, batch, reduce="cvar", alpha=0.7, mesh=mesh)
        out[k] = dict(per=[float(v) for v in per], summary=summ, cvar=float(val),
                      grad=[float(v) for v in jnp.concatenate([grad.kp, grad.kd])],
                      devices=len(per.sharding.device_set))

    # tuning.tune / tuning.evaluate with devices=k: 10 training and 6 held-out samples, so
    # the 4-device run pads both (and the padding must not enter the risk or the gradient)
    import tuning
    from tuning import goals, risk
    prob = tuning.Problem(plant=plants.planar(2), law=control.PD(), gains=gains,
                          tasks=tuning.Task(ref, x0), dt=4e-3, steps=40, uncertainty=spec,
                          n_train=10, n_heldout=6, goals=[goals.tracking("ise"), goals.effort(weight=1e-6)],
                          risk=risk.cvar(0.7), name="sharded")
    for k in (1, 4):
        res = tuning.tune(prob, iters=3, lr=0.05, devices=k)
        ev = tuning.evaluate(prob, res.gains, devices=k)
        out[k]["tune"] = dict(loss=[h["loss"] for h in res.history], rollouts=res.solver["rollouts"],
                              devices=res.solver["devices"],
                              gains=[float(v) for v in jnp.concatenate([res.gains.kp, res.gains.kd])],
                              heldout=ev["tuned"]["goals"]["ise"]["samples"], n=ev["tuned"]["n"])
    print(json.dumps(out))
""")


@pytest.fixture(scope="module")
def four_devices():
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4".strip()
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")  # the tests' flags (conftest) too
    res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    return out["1"], out["4"]


def test_sharded_monte_carlo_equals_single_device(four_devices):
    one, four = four_devices
    assert four["devices"] == 4 and one["devices"] == 1
    assert len(four["per"]) == 10  # padding removed
    np.testing.assert_allclose(four["per"], one["per"], rtol=1e-12)
    for key in ("mean", "cvar", "max"):
        np.testing.assert_allclose(four["summary"][key], one["summary"][key], rtol=1e-12)
    assert four["summary"]["nonfinite"] == 0
    # the summary is the plain reduction of the per-sample values (no sample counted twice)
    per = np.asarray(one["per"])
    np.testing.assert_allclose(one["summary"]["mean"], per.mean(), rtol=1e-12)
    np.testing.assert_allclose(one["summary"]["max"], per.max(), rtol=1e-12)
    np.testing.assert_allclose(one["summary"]["cvar"], np.sort(per)[::-1][:1].mean(), rtol=1e-12)


def test_sharded_tuning_gradient_equals_single_device(four_devices):
    one, four = four_devices
    per = np.sort(np.asarray(one["per"]))[::-1]
    np.testing.assert_allclose(one["cvar"], per[:3].mean(), rtol=1e-12)  # CVaR_0.7 of 10: worst 3
    np.testing.assert_allclose(four["cvar"], one["cvar"], rtol=1e-12)
    np.testing.assert_allclose(four["grad"], one["grad"], rtol=1e-10)
    assert np.all(np.isfinite(four["grad"])) and np.any(np.asarray(four["grad"]) != 0)


def test_sharded_tune_and_evaluate_equal_single_device(four_devices):
    """tuning.tune(devices=4) on 10 samples (padded to 12): the same losses, rollout count and
    final gains as devices=1; tuning.evaluate(devices=4) the same 6 held-out values."""
    one, four = (d["tune"] for d in four_devices)
    assert four["devices"] == 4 and one["devices"] == 1
    assert four["rollouts"] == one["rollouts"] == 30  # 3 iterations x 10 real samples, no padding counted
    np.testing.assert_allclose(four["loss"], one["loss"], rtol=1e-10)
    np.testing.assert_allclose(four["gains"], one["gains"], rtol=1e-10)
    assert four["n"] == one["n"] == 6
    np.testing.assert_allclose(four["heldout"], one["heldout"], rtol=1e-12)
    assert one["loss"][-1] < one["loss"][0]


def test_padding_and_masked_reductions():
    tree = dict(a=jnp.arange(5.0), b=jnp.ones((5, 2)))
    padded, mask = sharding.pad_samples(tree, 4)
    assert padded["a"].shape == (8,) and padded["b"].shape == (8, 2)
    np.testing.assert_array_equal(mask, [True] * 5 + [False] * 3)
    np.testing.assert_allclose(padded["a"][5:], 4.0)  # the last sample repeated
    x = padded["a"]
    assert float(sharding.masked_mean(x, mask)) == 2.0
    assert float(sharding.masked_max(x, mask)) == 4.0
    assert float(sharding.masked_cvar(x, mask, alpha=0.6)) == 3.5  # worst 2 of 5


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="devices"):
        sharding.sample_mesh(0)
    with pytest.raises(ValueError, match="multiple"):
        sharding.pad_samples(dict(a=jnp.ones(3)), 0)
    with pytest.raises(ValueError, match="leading"):
        sharding.pad_samples(dict(a=jnp.ones(3), b=jnp.ones(4)), 2)
    with pytest.raises(ValueError, match="reduce"):
        sharding.value_and_grad_over_samples(lambda t, s: t * s, jnp.ones(()), jnp.ones(4), reduce="median")


def test_leaves_equal_in_every_sample_are_folded_in_as_constants():
    """uncertainty.sample broadcasts the whole nominal plant; fold_constant_leaves batches only
    the perturbed leaves (mass, payload) and closes over the rest as NumPy constants, so the
    dynamics fold them (no cos/sin of a DH twist at run time), with the same per-sample
    values as vmap over the whole batch.  Under jit (tracer leaves) nothing is folded, and a
    batch of identical samples keeps one leaf batched."""
    import jax

    from robjax import dynamics, plants, uncertainty

    spec = uncertainty.Spec((uncertainty.scale("mass", 0.7, 1.3), uncertainty.set_uniform("payload_mass", 0.0, 2.0)))
    batch = uncertainty.sample(plants.rx60(), spec, jax.random.key(0), 6)
    q = jnp.linspace(-1.0, 1.0, 3)

    def qdd(p):
        return dynamics.forward_dynamics(p, q, 0.5 * q, jnp.ones(3))

    folded, varying = uncertainty.fold_constant_leaves(qdd, batch)
    assert len(varying) == 2 and {v.shape for v in varying} == {(6, 3), (6,)}
    np.testing.assert_allclose(jax.vmap(folded)(varying), jax.vmap(qdd)(batch), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sharding.map_samples(qdd, batch, devices=1), jax.vmap(qdd)(batch), rtol=1e-12)
    np.testing.assert_allclose(uncertainty.vmap_samples(qdd, batch), jax.vmap(qdd)(batch), rtol=1e-12)
    count = lambda f, b: sum(str(jax.make_jaxpr(jax.vmap(f))(b)).count(op) for op in (" cos ", " sin "))  # noqa: E731
    assert count(folded, varying) < count(qdd, batch)
    seen = []

    def inside(b):
        seen.append(len(uncertainty.fold_constant_leaves(qdd, b)[1]))
        return 0.0

    jax.jit(inside)(batch)
    assert seen == [len(jax.tree.leaves(batch))]
    same = jax.tree.map(lambda x: jnp.broadcast_to(x[:1], x.shape), batch)
    assert len(uncertainty.fold_constant_leaves(qdd, same)[1]) == 1
