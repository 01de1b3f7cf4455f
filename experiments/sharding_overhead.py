"""Cost of the sharded code path on one device, and a scaling estimate for more devices.

Times, in one run on whatever device JAX sees first, the batched Monte Carlo of a PD loop on
the Puma 560 (ISE per sample) and the gradient of its CVaR with respect to the gains:
(a) plain ``jit(vmap(...))``, (b) the same through :mod:`robjax.sharding` on a one-device
mesh.  The overhead is (b)/(a) − 1.  The scaling estimate for D devices takes the
single-device time per sample t_s, the per-reduction communication (n floats gathered for
CVaR, 2 floats per device for mean/max, the gradient all-reduce of the gains) and a link
bandwidth B and latency λ:  T_D ≈ n t_s / D + λ log2 D + bytes / B.

    python experiments/sharding_overhead.py --samples 16384 --steps 200 --out experiments/results
"""
from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from robjax import control, metrics, plants, sharding, trajectory, uncertainty
from robjax.simulate import simulate


def _time(fn, *args, repeats=5):
    jax.block_until_ready(fn(*args))  # compile
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--out", default="experiments/results")
    ap.add_argument("--bandwidth-gbs", type=float, default=300.0, help="link bandwidth for the estimate (NVLink ~300-450 GB/s)")
    ap.add_argument("--latency-us", type=float, default=10.0, help="per-collective latency for the estimate")
    args = ap.parse_args(argv)

    spec = uncertainty.Spec(perturbations=(uncertainty.scale("mass", 0.8, 1.2),
                                           uncertainty.set_uniform("payload_mass", 0.0, 5.0)))
    nominal = plants.puma560()
    batch = uncertainty.sample(nominal, spec, jax.random.key(0), args.samples)
    ref = trajectory.quintic(jnp.zeros(6), jnp.full(6, 0.5), args.steps * 1e-3)
    x0 = (jnp.zeros(6), jnp.zeros(6))
    gains = control.PDGains(jnp.full(6, 200.0), jnp.full(6, 20.0))

    def ise(g, p):
        tr = simulate(p, control.PD(), g, ref, x0, dt=1e-3, steps=args.steps, integrator="euler")
        return metrics.ise(tr.t, tr.q_ref - tr.q)

    plain_mc = jax.jit(lambda g, b: jnp.mean(jax.vmap(lambda p: ise(g, p))(b)))
    plain_grad = jax.jit(jax.grad(lambda g, b: metrics.cvar(jax.vmap(lambda p: ise(g, p))(b), 0.9)))
    mesh = sharding.sample_mesh(1)
    sb = sharding.shard_samples(sharding.pad_samples(batch, 1)[0], mesh)
    mask = np.ones(args.samples, bool)
    sharded_mc = jax.jit(lambda g, b: sharding.masked_mean(jax.vmap(lambda p: ise(g, p))(b), mask))
    sharded_grad = jax.jit(jax.grad(lambda g, b: sharding.masked_cvar(jax.vmap(lambda p: ise(g, p))(b), mask, 0.9)))
    g_rep = sharding.replicate(gains, mesh)

    t = dict(
        plain_mc=_time(plain_mc, gains, batch), sharded_mc=_time(sharded_mc, g_rep, sb),
        plain_grad=_time(plain_grad, gains, batch), sharded_grad=_time(sharded_grad, g_rep, sb),
    )
    overhead = dict(mc=t["sharded_mc"] / t["plain_mc"] - 1.0, grad=t["sharded_grad"] / t["plain_grad"] - 1.0)
    per_sample = t["plain_grad"] / args.samples
    estimate = {}
    for d in (1, 2, 4, 8):
        comm_bytes = 8 * args.samples + 8 * 12 * 2  # CVaR gathers n values; gains all-reduce
        comm = (args.latency_us * 1e-6 * math.log2(d) + comm_bytes / (args.bandwidth_gbs * 1e9)) if d > 1 else 0.0
        t_d = per_sample * args.samples / d + comm
        estimate[d] = dict(seconds=t_d, speedup=t["plain_grad"] / t_d, efficiency=t["plain_grad"] / t_d / d)
    out = dict(device=str(jax.devices()[0]), device_kind=jax.devices()[0].device_kind, jax=jax.__version__,
               samples=args.samples, steps=args.steps, seconds=t, overhead=overhead,
               scaling_estimate=estimate, assumptions=dict(bandwidth_gbs=args.bandwidth_gbs,
                                                           latency_us=args.latency_us))
    os.makedirs(args.out, exist_ok=True)
    kind = jax.devices()[0].platform
    path = os.path.join(args.out, f"sharding_overhead_{kind}.json")
    fd, tmp = tempfile.mkstemp(dir=args.out, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(out, f, indent=2)
    os.replace(tmp, path)
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
