"""Dump the loop body of the compiled closed-loop rollout (PD, float32) for the 2-link,
the Puma 560 and the hand-written 2-link loop: one line per kernel (fusion, custom call)
with its kind and shape, so a profile shows what a time step launches.

Usage: python experiments/gpu_hlo_dump.py OUT_DIR [BATCH]
"""
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax.numpy as jnp  # noqa: E402

from robjax import bench  # noqa: E402


def body_kernels(text: str) -> list[str]:
    comps = re.split(r"\n(?=\S)", text)
    best = max((c for c in comps if "ENTRY" not in c.split("\n", 1)[0]),
               key=lambda c: len(re.findall(r" fusion\(|custom-call\(", c)))
    return [ln.strip()[:260] for ln in best.split("\n") if " fusion(" in ln or "custom-call(" in ln]


def main(out: str, B: int = 1024) -> None:
    os.makedirs(out, exist_ok=True)
    lines = []
    for robot in ("hand", "planar2", "puma560"):
        for unroll in (1, 10):
            if robot == "hand":
                f, n = bench.hand_two_link(B, 200, unroll=unroll), 2
            else:
                import functools

                from robjax.simulate import simulate
                plant = bench._robot(robot, jnp.float32)
                n = plant.dof
                law, gains = bench._law("PD", plant, n, jnp.float32)
                _, ref = bench._setpoint(n, jnp.float32)
                f = bench.rollout_fn(plant, law, gains, ref, n, jnp.float32, 200,
                                     sim=functools.partial(simulate, unroll=unroll))
            ks = body_kernels(f.lower(bench._q0(B, n, jnp.float32)).compile().as_text())
            lines.append(f"## {robot} B={B} unroll={unroll}: {len(ks)} kernels per loop iteration")
            lines += ks
    with open(os.path.join(out, "hlo_kernels.txt"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(x for x in lines if x.startswith("##")))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1024)
