"""The analytic PD rollout on a GPU at batch 1024 against 16384, float64 and float32: kernels
per time step, the largest kernels and the run time, with the pins of
``robjax.plants._unrolled.materialize`` as they are (an optimisation barrier off the CPU,
since session 24), with none (as before: the Puma 560 float64 ran 256 us per step at 1024
against 24 at 16384 on an H100), with the CPU's division by a runtime one, and with 8
periods per loop iteration (``simulate(unroll=8)``: a GPU while loop pays a fixed cost per
iteration).  Results: experiments/results/gpu_pins_s24.md.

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

VARIANTS = (("default", _default, 1), ("default, unroll 8", _default, 8),
            ("no pins", lambda tree, like: tree, 1), ("divide pins", _unrolled.divide_by_one, 1))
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
