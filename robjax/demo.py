"""The main job on its embedded default: a short tour of robjax on the Puma 560.

1. Gravity torques at the toolbox's named poses, checked against dV/dq of the potential.
2. A computed-torque move (quintic, 1.5 s) with the exact model: the tracking error follows
   e'' + K_D e' + K_P e = 0.
3. The same law on 64 Monte Carlo plants (link masses x U(0.7, 1.3), payload U(0, 2) kg),
   batched with vmap: mean, worst and CVaR of the tracking error.
4. d(ISE)/d(K_P) by reverse mode through the batched rollout.
5. The whole-horizon kernel (``robjax.fused_rollout``: one GPU kernel, a plain loop on CPU) on
   more Monte Carlo plants, semi-implicit Euler: ISE CVaR, peak torque and throughput, its
   first plants checked against ``simulate`` with the same integrator.

Run ``python -m robjax.demo`` (or ``robjax-demo``); ``--json PATH`` also writes the numbers.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np


def _atomic_write(path, payload):
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(payload, f, indent=2)
    os.replace(tmp, path)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=64, help="Monte Carlo plants")
    parser.add_argument("--kernel-samples", type=int, default=4096, help="Monte Carlo plants of step 5")
    parser.add_argument("--json", default=None, help="write the results here (atomically)")
    args = parser.parse_args(argv)
    if args.samples < 1 or args.kernel_samples < 1:
        parser.error("--samples and --kernel-samples must be positive")
    jax.config.update("jax_enable_x64", True)

    from robjax import dynamics as dyn
    from robjax import fused_rollout, metrics, trajectory, uncertainty
    from robjax.control import ComputedTorque, PDGains
    from robjax.design import computed_torque_gains
    from robjax.plants import puma560
    from robjax.simulate import simulate

    out = {}
    puma = puma560()
    poses = {"qz": [0, 0, 0, 0, 0, 0], "qr": [0, np.pi / 2, -np.pi / 2, 0, 0, 0],
             "qn": [0, np.pi / 4, -np.pi, 0, np.pi / 4, 0]}
    print("1. Puma 560 gravity torques g(q) [N m]  (|g - dV/dq| in brackets)")
    for name, q in poses.items():
        q = jnp.asarray(q, dtype=float)
        g = dyn.gravity(puma, q)
        dv = jax.grad(lambda x: dyn.potential_energy(puma, x))(q)
        print(f"   {name}: {np.array2string(np.asarray(g), precision=4, suppress_small=True)}"
              f"  [{float(jnp.max(jnp.abs(g - dv))):.1e}]")
        out[f"gravity_{name}"] = np.asarray(g).tolist()
        out[f"gravity_{name}_minus_dV_dq"] = float(jnp.max(jnp.abs(g - dv)))

    KP, KD = computed_torque_gains(1.0, 8.0, 6)  # zeta = 1, omega_n = 8 rad/s
    gains = PDGains(jnp.diag(KP), jnp.diag(KD))
    q0 = jnp.zeros(6)
    qf = jnp.asarray(poses["qr"], dtype=float)
    ref = trajectory.quintic(q0, qf, 1.5)
    x0 = (q0 + 0.05, jnp.zeros(6))  # start 0.05 rad off the reference
    dt, steps = 2e-3, 1000

    def run(plant, law_gains):
        return simulate(plant, ComputedTorque(puma), law_gains, ref, x0, dt=dt, steps=steps)

    t0 = time.perf_counter()
    tr = jax.jit(run)(puma, gains)
    e = np.asarray(tr.q_ref - tr.q)
    t = np.asarray(tr.t)
    e_pred = 0.05 * (1 + 8.0 * t) * np.exp(-8.0 * t)  # critically damped, e(0) = -0.05, e'(0) = 0
    dev = float(np.max(np.abs(-e - e_pred[:, None])))
    print(f"\n2. Computed torque, exact model: max |e| = {np.abs(e).max():.4f} rad, "
          f"max deviation from e'' + 16 e' + 64 e = 0: {dev:.2e} rad (zero-order hold at {dt * 1e3:.0f} ms) "
          f"({time.perf_counter() - t0:.1f} s incl. compile)")
    out["computed_torque_exact_deviation"] = dev

    spec = uncertainty.Spec(perturbations=(
        uncertainty.scale("mass", 0.7, 1.3, also=("inertia",)),
        uncertainty.set_uniform("payload_mass", 0.0, 2.0),
    ))
    batch = uncertainty.sample(puma, spec, jax.random.key(0), args.samples)

    def ise_of(plant, law_gains):
        tr = run(plant, law_gains)
        return metrics.ise(tr.t, tr.q_ref - tr.q)

    t0 = time.perf_counter()
    ises = jax.jit(lambda g: uncertainty.vmap_samples(lambda p: ise_of(p, g), batch))(gains)  # unperturbed leaves folded
    cvar = float(metrics.cvar(ises, 0.9))  # mean of the worst 10 %
    ises = np.asarray(ises)
    print(f"\n3. {args.samples} Monte Carlo plants (mass x U(0.7,1.3), payload U(0,2) kg): "
          f"ISE mean {ises.mean():.3e}, worst {ises.max():.3e}, CVaR0.9 (worst 10 %) {cvar:.3e} "
          f"(nominal {float(ise_of(puma, gains)):.3e}; {time.perf_counter() - t0:.1f} s)")
    out.update(ise_mean=float(ises.mean()), ise_worst=float(ises.max()), ise_cvar10=cvar)

    t0 = time.perf_counter()
    grad = jax.jit(jax.grad(lambda kp: jnp.mean(
        uncertainty.vmap_samples(lambda p: ise_of(p, PDGains(kp, gains.kd)), batch))))(gains.kp)
    print(f"\n4. d mean-ISE / d K_P = {np.array2string(np.asarray(grad), precision=3)} "
          f"({time.perf_counter() - t0:.1f} s incl. compile)")
    out["dISE_dKP"] = np.asarray(grad).tolist()

    big = uncertainty.sample(puma, spec, jax.random.key(1), args.kernel_samples)
    q0s = jnp.broadcast_to(x0[0], (args.kernel_samples, 6))
    kernel = jax.jit(lambda q: fused_rollout.setpoint_rollout(big, ComputedTorque(puma), gains, ref, q, dt=dt,
                                                              steps=steps))
    t0 = time.perf_counter()
    res = jax.block_until_ready(kernel(q0s))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = jax.block_until_ready(kernel(q0s))
    run_s = time.perf_counter() - t0
    k = min(4, args.kernel_samples)

    def euler_ise(plant):
        tr = simulate(plant, ComputedTorque(puma), gains, ref, x0, dt=dt, steps=steps + 1, integrator="euler")
        return jnp.sum((tr.q_ref[:-1] - tr.q[:-1]) ** 2) * dt

    check = np.asarray(jax.jit(lambda b: uncertainty.vmap_samples(euler_ise, b))(jax.tree.map(lambda x: x[:k], big)))
    rel = float(np.max(np.abs(np.asarray(res.ise[:k]) - check) / check))
    cvar_k = float(metrics.cvar(res.ise, 0.9))
    where = "one GPU kernel" if jax.default_backend() == "gpu" else "a plain loop on CPU"
    print(f"\n5. Whole-horizon kernel ({where}), {args.kernel_samples} plants, semi-implicit Euler: ISE CVaR0.9 "
          f"{cvar_k:.3e}, peak torque {float(jnp.max(res.max_torque)):.1f} N m, "
          f"{args.kernel_samples * steps / run_s:.3g} env-steps/s ({first:.1f} s first call); "
          f"first {k} plants against simulate: max rel ISE difference {rel:.1e}")
    out.update(kernel_ise_cvar10=cvar_k, kernel_peak_torque=float(jnp.max(res.max_torque)),
               kernel_env_steps_per_s=args.kernel_samples * steps / run_s, kernel_vs_simulate_rel=rel)
    if args.json:
        _atomic_write(args.json, out)
        print(f"\nwrote {args.json}")
    return out


if __name__ == "__main__":
    main()
