"""One-row GPU check of the shipped pins (session 24): the Puma 560 float64 PD rollout at
batch 1024 (``bench.profile_case``), kernels and us per step, and whether its jaxpr holds
optimisation barriers.  Usage: python experiments/gpu_smoke_pins.py"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

from robjax import bench  # noqa: E402

jax.config.update("jax_enable_x64", True)
f, q0 = bench.profile_case("puma560", 1024, 200, dtype="float64")
c = f.lower(q0).compile()
best, first = bench._timeit(c, q0, repeats=3)
print(jax.devices()[0], "barriers in jaxpr:", str(jax.make_jaxpr(f)(q0)).count("optimization_barrier"),
      f"kernels/step {len(bench.loop_body_kernels(c.as_text()))}, {1e6 * best / 200:.1f} us/step")
