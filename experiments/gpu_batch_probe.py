"""Why the Puma 560 PD rollout in float64 on a GPU runs slower per step at batch 1024 than at
16384 (bench_gpu_h100_s22_fused.md: 250 us against 23 us per step; float32 at batch 1024:
31 us, bench_gpu_h100.md): kernels per time step, the largest kernels and the run time at
both batches in both precisions, with the CPU's value pins
(``robjax.plants._unrolled.materialize``: a division by a runtime one) also applied on the
GPU, with ``jax.lax.optimization_barrier`` in their place, and with 8 periods per loop
iteration (``simulate(unroll=8)``: a GPU while loop pays a fixed cost per iteration).

Usage: python experiments/gpu_batch_probe.py OUT_DIR [ROBOT]   (writes gpu_batch_probe_ROBOT.json and
the default variant's compiled HLO, gzipped, as hlo_ROBOT_DTYPE_BATCH.txt.gz)
"""
import gzip
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

from robjax import bench  # noqa: E402
from robjax.plants import _unrolled  # noqa: E402

_default = _unrolled.materialize


def _barrier(tree, like):
    leaves, td = jax.tree.flatten(tree)
    idx = [i for i, x in enumerate(leaves) if type(x) is not float]
    held = jax.lax.optimization_barrier([leaves[i] for i in idx])
    for i, x in zip(idx, held):
        leaves[i] = x
    return jax.tree.unflatten(td, leaves)


VARIANTS = (("default", _default, 1), ("default, unroll 8", _default, 8),
            ("divide pins", _unrolled.divide_by_one, 1), ("barrier", _barrier, 1))
"""(name, materialize, lax.scan unroll): the default first, so that a run cut short by its
timeout still has it (rows are written as they come)."""


def main(out, robot="puma560"):
    jax.config.update("jax_enable_x64", True)  # the float64 rows (float32 ones ask for it)
    os.makedirs(out, exist_ok=True)
    rows = []
    for name, fn, unroll in VARIANTS:
        _unrolled.materialize = fn
        for dtype, B in (("float64", 1024), ("float64", 16384), ("float32", 1024)):
            t0 = time.perf_counter()
            f, q0 = bench.profile_case(robot, B, 200, unroll=unroll, dtype=dtype)
            text = f.lower(q0).compile().as_text()
            if name == "default":
                with gzip.open(os.path.join(out, f"hlo_{robot}_{dtype}_{B}.txt.gz"), "wt") as fh:
                    fh.write(text)
            ks = bench.loop_body_kernels(text)
            best, _ = bench._timeit(f, q0, repeats=3)
            rows.append(dict(variant=name, robot=robot, dtype=dtype, batch=B, unroll=unroll,
                             kernels_per_step=len(ks) / unroll, us_per_step=1e6 * best / 200,
                             env_steps_per_s=B * 200 / best, compile_and_first_s=time.perf_counter() - t0,
                             kernels=[k[:200] for k in ks]))
            print(f"{name:18s} {robot} {dtype} B={B:6d}: {len(ks) / unroll:5.1f} kernels/step, "
                  f"{1e6 * best / 200:8.1f} us/step, {B * 200 / best:.3g} env-steps/s, "
                  f"compile+first {rows[-1]['compile_and_first_s']:.1f} s", flush=True)
            bench._atomic_write(os.path.join(out, f"gpu_batch_probe_{robot}.json"),
                                json.dumps(dict(device=str(jax.devices()[0]), xla_flags=os.environ.get("XLA_FLAGS", ""),
                                                rows=rows), indent=1))
    _unrolled.materialize = _default


if __name__ == "__main__":
    main(sys.argv[1], *sys.argv[2:])
