"""Why the default job's computed-torque reverse pass costs 9.2x its forward pass at 64 samples
on a GPU, but 3.2x at 16 (and PID 3.0x at 64): ``bench_gpu_h100_s29_gradients.md``.

For each variant, in a fresh process (the flags are read at trace time; XLA's at start-up):
the loss, its reverse-mode gradient and its forward-mode gradient
(:func:`robjax.bench.measure_tuning_gradient`) at 16 and 64 samples, and the compiled reverse
pass's kernels (count, the largest fusions by instruction count).  Variants: the law
recomputed in the backward pass (``simulate.REMAT_LAW = True``, shipped until session 29, when
this probe ran as ``shipped``; the law unpinned, ``LAW_GPU_PIN_MIN_DOF = None``, as then); stored
(``False``, the GPU default in session 29; session 30 pins the recomputed law instead:
``gpu_remat_sweep.py``); the GPU barriers from 3
joints (``GPU_PIN_MIN_DOF = 3``, the RX-60 pinned as on the CPU).  Session 29 (H200,
``results/gpu_reverse_batch_probe_h200_s29.json``): computed torque at 64 samples, reverse 88.0 ms
recomputed against 34.5 ms stored (9.3x / 3.6x the loss); at 16, 25.3 against 31.2 ms.

Usage: python experiments/gpu_reverse_batch_probe.py OUT_DIR [smoke]   (writes
OUT_DIR/gpu_reverse_batch_probe.json; ``smoke``: 4 samples, to check the script on a CPU)
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

VARIANTS = {
    "remat_law_on": "from robjax import simulate; simulate.REMAT_LAW = True; simulate.LAW_GPU_PIN_MIN_DOF = None",
    "remat_law_off": "from robjax import simulate; simulate.REMAT_LAW = False",
    "gpu_pins_from_3": "from robjax.plants import _unrolled; _unrolled.GPU_PIN_MIN_DOF = 3",
}

CHILD = r"""
import json, re, sys, collections
import jax
jax.config.update("jax_enable_x64", True)
{setup}
from robjax import bench
from tuning.objective import make_loss_and_grad
out = []
for controller, samples in {cases!r}:
    g = bench.measure_tuning_gradient(controller, 3, split=False, samples=samples)
    cfg, prob, axes, n, n_real, args = bench.tuning_job_case(controller, {{"samples": samples}})
    txt = jax.jit(make_loss_and_grad(prob, axes, n, n_real)).lower(*args).compile().as_text()
    sizes = collections.Counter()
    cur = None
    for line in txt.splitlines():
        m = re.match(r"^%?([\w.\-]+) .*\{{$", line)
        if m:
            cur = m.group(1)
        elif cur and line.strip() and not line.startswith("}}"):
            sizes[cur] += 1
    fused = sorted(((c, k) for k, c in sizes.items() if "fused" in k or "fusion" in k), reverse=True)
    out.append(dict(controller=controller, samples=samples, forward_s=g["forward_s"], reverse_s=g["reverse_s"],
                    forward_mode_s=g["forward_mode_s"], reverse_over_forward=g["reverse_over_forward"],
                    launches=g["launches"], fusions=len(fused), largest_fusions=fused[:8]))
print("JSON" + json.dumps(out))
"""


def main(out_dir):
    cases = [("computed_torque", 16), ("computed_torque", 64), ("pid", 64)] if len(sys.argv) < 3 else [("computed_torque", 4)] * 2 + [("pid", 4)]
    res = {}
    for name, setup in VARIANTS.items():
        run = subprocess.run([sys.executable, "-c", CHILD.format(setup=setup, cases=cases if name == "remat_law_on" else cases[:2])],
                             capture_output=True, text=True)
        line = [x for x in run.stdout.splitlines() if x.startswith("JSON")]
        res[name] = json.loads(line[-1][4:]) if line else {"error": run.stderr[-2000:]}
        for r in res[name] if isinstance(res[name], list) else []:
            print(f"{name:16s} {r['controller']:16s} {r['samples']:3d}: forward {r['forward_s'] * 1e3:.2f} ms, reverse "
                  f"{r['reverse_s'] * 1e3:.2f} ms ({r['reverse_over_forward']:.2f}x), forward mode "
                  f"{r['forward_mode_s'] * 1e3:.2f} ms; launches {r['launches']}; fusions {r['fusions']}, largest "
                  f"{[c for c, _ in r['largest_fusions'][:4]]}", flush=True)
        if not isinstance(res[name], list):
            print(name, "failed:", res[name]["error"][-500:], flush=True)
        os.makedirs(out_dir, exist_ok=True)
        with open(os.path.join(out_dir, "gpu_reverse_batch_probe.json.tmp"), "w") as f:
            json.dump(res, f, indent=1)
        os.replace(os.path.join(out_dir, "gpu_reverse_batch_probe.json.tmp"),
                   os.path.join(out_dir, "gpu_reverse_batch_probe.json"))


if __name__ == "__main__":
    main(sys.argv[1])
