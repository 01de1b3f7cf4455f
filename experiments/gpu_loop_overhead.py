"""What a GPU time step of plain ``simulate`` costs at the issue's MJX batch (issue 13): the
analytic PD rollout (float64, batch 1024 and 16384, horizon 200) with one and 8 control periods
per loop iteration (``simulate(unroll=...)``), MJX on the same robot and controller, and the
2-link's gradient at the tuning batch (absolute times), all under this process's XLA_FLAGS.

``gpu_session.sh loops`` runs it twice: as shipped, and with XLA's command buffers for while
loops (``--xla_gpu_enable_command_buffer=...,WHILE,CONDITIONAL``: the loop runs as one CUDA graph
with conditional nodes, no host round trip for the loop predicate per iteration), to see whether
the ~10 us per step at batch 16384 is the while loop's fixed cost.  Session 22 measured these
flags on gradients only, as ratios (bench_gpu_h100_s22: the 2-link's reverse over forward
2.78 -> 6.28, which a faster forward alone would also give).

Usage: python experiments/gpu_loop_overhead.py OUT_DIR TAG [fused]   (writes
OUT_DIR/gpu_loop_overhead_TAG.json after each row; ``fused``: also the whole-horizon kernel's
Puma 560 float64 row at batch 16384, which session 26's bench did not reach)
"""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

from robjax import bench  # noqa: E402

STEPS = 200
BATCHES = (1024, 16384)
"""The rollouts' batches; the last is MJX's, the fused row's and the ratio's."""


def main(out, tag, *extra):
    jax.config.update("jax_enable_x64", True)
    os.makedirs(out, exist_ok=True)
    res = dict(device=str(jax.devices()[0]), xla_flags=os.environ.get("XLA_FLAGS", ""), tag=tag,
               rollouts=[], mjx=[], gradients=[], fused=[])
    path = os.path.join(out, f"gpu_loop_overhead_{tag}.json")

    def save():
        bench._atomic_write(path, json.dumps(res, indent=1))

    for robot in ("planar2", "puma560"):
        for B in BATCHES:
            cases = []
            for unroll in (1, 8):
                f, q0 = bench.profile_case(robot, B, STEPS, unroll=unroll, dtype="float64")
                c = f.lower(q0).compile()
                cases.append((c, (q0,)))
            timed = bench._timeit_alternating(cases, repeats=3)
            for unroll, (best, _) in zip((1, 8), timed):
                res["rollouts"].append(dict(robot=robot, dtype="float64", batch=B, steps=STEPS, unroll=unroll,
                                            us_per_step=1e6 * best / STEPS, env_steps_per_s=B * STEPS / best))
                print(f"[{tag}] simulate {robot} f64 B={B:6d} unroll={unroll}: {1e6 * best / STEPS:7.2f} us/step, "
                      f"{B * STEPS / best:.3g} env-steps/s", flush=True)
            save()
    f, q0 = bench.profile_case("planar2", 1024, 1000, dtype="float32")
    best, _ = bench._timeit(f, q0, repeats=3)
    res["rollouts"].append(dict(robot="planar2", dtype="float32", batch=1024, steps=1000, unroll=1,
                                us_per_step=1e6 * best / 1000, env_steps_per_s=1024 * 1000 / best))
    print(f"[{tag}] simulate planar2 f32 B=1024 T=1000: {1e6 * best / 1000:7.2f} us/step, {1024e3 / best:.3g} env-steps/s", flush=True)
    save()
    for robot in ("planar2", "puma560"):
        row = bench.measure_mjx(robot, "float64", BATCHES[-1], STEPS, repeats=2)
        res["mjx"].append(row)
        mine = bench._find(res["rollouts"], robot=robot, batch=BATCHES[-1], unroll=1)
        print(f"[{tag}] MJX {robot} f64 B={BATCHES[-1]}: {row['env_steps_per_s']:.3g} env-steps/s; simulate/MJX "
              f"{mine['env_steps_per_s'] / row['env_steps_per_s']:.1f}", flush=True)
        save()
    g = bench.measure_gradients("planar2", 256, STEPS, repeats=3)
    res["gradients"].append(g)
    print(f"[{tag}] gradient planar2 B=256: forward {1e3 * g['forward_s']:.2f} ms, reverse {1e3 * g['reverse_s']:.2f} ms, "
          f"forward mode {1e3 * g['forward_mode_s']:.2f} ms", flush=True)
    save()
    if "fused" in extra:
        row = bench.measure_fused("puma560", "float64", BATCHES[-1], STEPS, repeats=3)
        res["fused"].append(row)
        print(f"[{tag}] whole-horizon kernel puma560 f64 B={BATCHES[-1]}: {row['env_steps_per_s']:.3g} env-steps/s", flush=True)
        save()


if __name__ == "__main__":
    main(*sys.argv[1:])
