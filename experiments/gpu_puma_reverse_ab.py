"""The bench's Puma 560 gradient row (PD, float32, batch 256, 200 steps; issue 13: reverse-mode
gradient <= 3x the forward rollout) on a GPU, in one process, timed in alternation: the forward
loss, the reverse pass as shipped, with the forward-dynamics tangent's RNEA branch points behind
optimisation barriers (``_unrolled.PIN_RNEA_DOF`` widened to chains of up to 7 joints, the pins
as ``_unrolled.materialize``: on a GPU a barrier, where the shipped tangent has none; on a CPU a
division, as the 3-4 joint chains' shipped pins), and with the
time loop unrolled twice (``simulate(unroll=2)``); each variant's loss and gradient against the
shipped one's (largest relative difference: the same numbers, rounding aside), and the pins in
each compiled program (divisions and optimisation barriers in its HLO).  Writes
OUT/gpu_puma_reverse_ab.json.

    python experiments/gpu_puma_reverse_ab.py OUT [robot] [batch] [steps] [variants]

``variants``: a comma list from ``barriers,unroll2`` (default both; the forward loss and the
shipped reverse pass are always timed).
"""
from __future__ import annotations

import contextlib
import os
import re
import sys
import time

from _common import write_json  # puts the repo root on sys.path


VARIANTS = ("barriers", "unroll2")


@contextlib.contextmanager
def tangent_barriers():
    from robjax.plants import _unrolled

    saved = _unrolled.PIN_RNEA_DOF, _unrolled.materialize_on_cpu
    _unrolled.PIN_RNEA_DOF, _unrolled.materialize_on_cpu = (3, 7), _unrolled.materialize
    try:
        yield
    finally:
        _unrolled.PIN_RNEA_DOF, _unrolled.materialize_on_cpu = saved


def pins(hlo: str) -> int:
    """Divisions and optimisation barriers in a compiled program's HLO text."""
    return sum(len(re.findall(rf"\b{op}\(", hlo)) for op in ("divide", "opt-barrier"))


def main(argv):
    import jax
    import numpy as np

    from robjax import bench

    out = argv[0]
    robot = argv[1] if len(argv) > 1 else "puma560"
    B = int(argv[2]) if len(argv) > 2 else 256
    steps = int(argv[3]) if len(argv) > 3 else 200
    variants = (argv[4] if len(argv) > 4 else ",".join(VARIANTS)).split(",")
    if set(variants) - set(VARIANTS):
        raise SystemExit(f"variants: unknown {sorted(set(variants) - set(VARIANTS))}; choose from {VARIANTS}")
    loss, s0 = bench._tuning(robot, B, steps)
    cases = {"forward": (loss, contextlib.nullcontext), "reverse": (jax.value_and_grad(loss), contextlib.nullcontext)}
    if "barriers" in variants:
        cases["reverse, tangent barriers"] = (jax.value_and_grad(loss), tangent_barriers)
    if "unroll2" in variants:
        cases["reverse, unroll 2"] = (jax.value_and_grad(bench._tuning(robot, B, steps, unroll=2)[0]), contextlib.nullcontext)
    compiled, compile_s = {}, {}
    for name, (fn, ctx) in cases.items():
        t0 = time.perf_counter()
        with ctx():
            compiled[name] = jax.jit(fn).lower(s0).compile()
        compile_s[name] = time.perf_counter() - t0
        print(f"{name}: compiled in {compile_s[name]:.1f} s", flush=True)
    shipped = compiled["reverse"](s0)

    def rel_diff(name):
        if not name.startswith("reverse"):
            return None
        got = compiled[name](s0)
        return max(float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-30)))
                   for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(shipped)))

    timed = bench._timeit_alternating([(c, (s0,)) for c in compiled.values()], repeats=3)
    fwd = timed[0][0]
    rows = [dict(case=name, run_s=best, over_forward=best / fwd, compile_s=compile_s[name],
                 max_rel_diff_to_shipped=rel_diff(name), hlo_pins=pins(compiled[name].as_text()))
            for name, (best, _) in zip(compiled, timed)]
    for r in rows:
        print(f"{r['case']}: {r['run_s'] * 1e3:.2f} ms ({r['over_forward']:.2f}x the forward)", flush=True)
    write_json(os.path.join(out, "gpu_puma_reverse_ab.json"),
               bench._jsonable(dict(env=bench.environment(), robot=robot, batch=B, steps=steps, rows=rows)))


if __name__ == "__main__":
    main(sys.argv[1:])
