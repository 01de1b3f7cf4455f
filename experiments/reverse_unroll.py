"""Reverse-mode cost against ``lax.scan`` unrolling: the bench's PD tuning loss (mean ISE over
a batch of set-point rollouts, gains kp = 100 s0, kd = 20 s1; ``robjax.bench._tuning``)
forward and with its gradient, for ``simulate(..., unroll=U)``.

On a GPU a small-batch rollout is launch bound; unrolling lets XLA fuse the elementwise
work of U periods into fewer kernels, in the reverse pass as in the forward one.  Prints and
writes OUT/reverse_unroll.json: per robot and U the forward and gradient seconds (best of
several calls after the first), their ratio and the ratio to the U = 1 forward.

    python experiments/reverse_unroll.py --out DIR [--batch 256] [--steps 200]
"""
from __future__ import annotations

import argparse
import json
import os


def measure(robot, B, steps, unroll, repeats=5):
    import jax

    from robjax import bench

    loss, s0 = bench._tuning(robot, B, steps, unroll=unroll)
    out = dict(robot=robot, batch=B, steps=steps, unroll=unroll)
    for key, fn in (("forward", jax.jit(loss)), ("reverse", jax.jit(jax.value_and_grad(loss)))):
        best, first = bench._timeit(fn, s0, repeats=repeats)
        out[f"{key}_s"], out[f"{key}_first_call_s"] = best, first
    out["reverse_over_forward"] = out["reverse_s"] / out["forward_s"]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=".")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--cases", default="planar2:1,4,10;puma560:1,4", help="robot:unrolls;...")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    rows = []
    for case in a.cases.split(";"):
        robot, unrolls = case.split(":")
        for U in (int(u) for u in unrolls.split(",")):
            r = measure(robot, a.batch, a.steps, U)
            base = next((x for x in rows if x["robot"] == robot and x["unroll"] == 1), r)
            r["reverse_over_forward_unroll1"] = r["reverse_s"] / base["forward_s"]
            rows.append(r)
            print(f"{robot} B={a.batch} T={a.steps} unroll={U}: forward {r['forward_s'] * 1e3:.3f} ms, "
                  f"reverse {r['reverse_s'] * 1e3:.3f} ms, rev/fwd {r['reverse_over_forward']:.2f} "
                  f"(over the unroll=1 forward {r['reverse_over_forward_unroll1']:.2f}), first calls "
                  f"{r['forward_first_call_s']:.1f} / {r['reverse_first_call_s']:.1f} s", flush=True)
            os.makedirs(a.out, exist_ok=True)
            tmp = os.path.join(a.out, "reverse_unroll.json.tmp")
            with open(tmp, "w") as f:
                json.dump(dict(device=str(jax.devices()[0].device_kind), rows=rows), f, indent=1)
            os.replace(tmp, os.path.join(a.out, "reverse_unroll.json"))
    return rows


if __name__ == "__main__":
    main()
