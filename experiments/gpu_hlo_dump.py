"""Dump the loop body of the compiled closed-loop rollout (PD, float32) for the 2-link,
the Puma 560 and the hand-written 2-link loop: one line per kernel (fusion, custom call)
with its kind and shape, so a profile shows what a time step launches.

Usage: python experiments/gpu_hlo_dump.py OUT_DIR [BATCH]
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from robjax import bench  # noqa: E402


def main(out: str, B: int = 1024) -> None:
    os.makedirs(out, exist_ok=True)
    lines = []
    for robot in ("hand", "planar2", "puma560"):
        for unroll in (1, 10):
            f, q0 = bench.profile_case(robot, B, 200, unroll)
            ks = [k[:260] for k in bench.loop_body_kernels(f.lower(q0).compile().as_text())]
            lines.append(f"## {robot} B={B} unroll={unroll}: {len(ks)} kernels per loop iteration")
            lines += ks
    with open(os.path.join(out, "hlo_kernels.txt"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(x for x in lines if x.startswith("##")))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1024)
