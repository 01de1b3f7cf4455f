"""GPU A/B of the pins off the CPU (issue 13): ``barrier`` (as shipped since session 24:
:func:`robjax.plants._unrolled.materialize` an optimisation barrier at the joint trig and at
M and n, the forward-dynamics tangent's RNEA pins no-ops), ``barrier, RNEA too`` (the
tangent's pins, :func:`~robjax.plants._unrolled.materialize_on_cpu`, barriers as well) and
``none`` (every pin a no-op, as before).  Rows: the Puma 560 PD rollout (kernels and us per
step, float64 and float32 at batch 1024 and 16384; the variants' compiled rollouts timed in
alternation), the Puma 560 PD rollout's gradient at batch 256, and the default robjax-tune
job's loss + gradient (:func:`robjax.bench.measure_tuning_gradient`, RX-60 joints 1-3, whose
RNEA tangent is pinned on CPU).

Usage: python experiments/gpu_pin_ab.py OUT_DIR [ROBOT [rollouts]]   (writes
OUT_DIR/gpu_pin_ab[_ROBOT].json after each row; ROBOT: the rollouts' robot, default puma560;
``rollouts``: those rows only)
"""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

from robjax import bench  # noqa: E402
from robjax.plants import _unrolled  # noqa: E402

_shipped = (_unrolled.materialize, _unrolled.materialize_on_cpu)
_none = lambda tree, like: tree  # noqa: E731
VARIANTS = {"barrier": _shipped,
            "barrier, RNEA too": (_unrolled.materialize, lambda tree, like: _unrolled.barrier(tree)),
            "none": (_none, _none)}
"""name -> (materialize, materialize_on_cpu)."""


def use(name):
    _unrolled.materialize, _unrolled.materialize_on_cpu = VARIANTS[name]


def main(out, robot="puma560", rows="all"):
    jax.config.update("jax_enable_x64", True)
    os.makedirs(out, exist_ok=True)
    res = dict(device=str(jax.devices()[0]), robot=robot, rollouts=[], gradients=[], tuning=[])
    path = os.path.join(out, "gpu_pin_ab.json" if robot == "puma560" else f"gpu_pin_ab_{robot}.json")

    def save():
        bench._atomic_write(path, json.dumps(res, indent=1))

    pair = ("barrier", "none")
    for dtype, B in (("float64", 1024), ("float32", 1024), ("float64", 16384), ("float32", 16384)):
        cases = []
        for name in pair:
            use(name)
            f, q0 = bench.profile_case(robot, B, 200, dtype=dtype)
            c = f.lower(q0).compile()
            cases.append((c, (q0,), len(bench.loop_body_kernels(c.as_text()))))
        timed = bench._timeit_alternating([(c, a) for c, a, _ in cases], repeats=3)
        for name, (best, _), (_, _, k) in zip(pair, timed, cases):
            res["rollouts"].append(dict(variant=name, dtype=dtype, batch=B, kernels_per_step=k,
                                        us_per_step=1e6 * best / 200))
            print(f"rollout {name:22s} {robot} {dtype} B={B:6d}: {k} kernels/step, {1e6 * best / 200:7.1f} us/step", flush=True)
        save()
    if rows == "rollouts":
        return
    for name in pair:
        use(name)
        g = bench.measure_gradients("puma560", 256, 200, 3)
        res["gradients"].append(dict(variant=name, **g))
        print(f"gradient {name:22s} puma560 B=256: fwd {1e3 * g['forward_s']:.2f} ms, rev/fwd {g['reverse_over_forward']:.2f}, "
              f"fwd-mode/fwd {g['forward_mode_over_forward']:.2f}", flush=True)
        save()
    for controller in ("pid", "computed_torque"):
        for name in VARIANTS:
            use(name)
            g = bench.measure_tuning_gradient(controller, 3, split=False)
            res["tuning"].append(dict(variant=name, **g))
            print(f"tuning {name:22s} {controller}: fwd {1e3 * g['forward_s']:.2f} ms, rev {1e3 * g['reverse_s']:.2f} ms, "
                  f"rev/fwd {g['reverse_over_forward']:.2f}, fwd-mode {1e3 * g['forward_mode_s']:.2f} ms "
                  f"({g['forward_mode_over_forward']:.2f}), first calls {g['reverse_first_call_s']:.1f} s", flush=True)
            save()


if __name__ == "__main__":
    main(*sys.argv[1:4])
