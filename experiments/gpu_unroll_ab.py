"""The default robjax-tune job's reverse pass with the time loop unrolled, against its loss,
in one process (session 31).

``gpu_remat_sweep.py`` (one process per variant) found on an H200 that ``unroll=2`` in the
rollouts' ``lax.scan`` makes the reverse pass 13-23 % faster but the 64-sample loss 27-29 %
slower, and doubles compile times.  Here, per controller and training batch, one process
compiles the loss (``unroll=1``), the reverse-mode loss + gradient at ``unroll=1`` and at
``unroll=2``, and the forward-mode gradient (what ``robjax-tune`` uses on a GPU for few
gains), times them in alternation (:func:`robjax.bench._timeit_alternating`, which also
records each first call, compile included).

Usage: python experiments/gpu_unroll_ab.py OUT_DIR [smoke]   (writes OUT_DIR/gpu_unroll_ab.json
after every case, atomically; ``smoke``: 4 samples, to check the script on a CPU)
"""
from __future__ import annotations

import os
import sys

from _common import write_json  # puts the repo root on sys.path


def case(controller, samples, repeats=5):
    import jax

    from robjax import bench
    from tuning.objective import make_loss, make_loss_and_grad

    cfg, prob, axes, n, n_real, args = bench.tuning_job_case(controller, {"samples": samples})
    unrolled = prob.replace(sim={**prob.sim, "unroll": 2})
    fns = dict(loss=make_loss(prob, axes, n_real), forward_mode=make_loss_and_grad(prob, axes, n, n_real, mode="forward"),
               reverse_unroll_1=make_loss_and_grad(prob, axes, n, n_real),
               reverse_unroll_2=make_loss_and_grad(unrolled, axes, n, n_real))
    labels = list(fns)
    timed = bench._timeit_alternating([(jax.jit(fn), args) for fn in fns.values()], repeats=repeats)
    row = dict(controller=controller, samples=samples, device=str(jax.devices()[0].device_kind),
               first_call_s={k: first for k, (_, first) in zip(labels, timed)},
               **{f"{k}_s": best for k, (best, _) in zip(labels, timed)})
    for k in labels[1:]:
        row[f"{k}_over_loss"] = row[f"{k}_s"] / row["loss_s"]
    return row


def main(out_dir, smoke=False):
    import jax
    jax.config.update("jax_enable_x64", True)  # as robjax-tune runs
    cases = [("computed_torque", 4)] if smoke else [("computed_torque", 16), ("computed_torque", 64), ("pid", 16)]
    rows = []
    for controller, samples in cases:
        r = case(controller, samples)
        rows.append(r)
        print(f"{controller} {samples:3d}: loss {r['loss_s'] * 1e3:6.2f} ms; loss + gradient, reverse "
              f"unroll 1 {r['reverse_unroll_1_s'] * 1e3:6.2f} ({r['reverse_unroll_1_over_loss']:.2f}x), unroll 2 "
              f"{r['reverse_unroll_2_s'] * 1e3:6.2f} ({r['reverse_unroll_2_over_loss']:.2f}x); forward mode "
              f"{r['forward_mode_s'] * 1e3:6.2f} ({r['forward_mode_over_loss']:.2f}x); first calls "
              + ", ".join(f"{k} {v:.1f} s" for k, v in r["first_call_s"].items()), flush=True)
        os.makedirs(out_dir, exist_ok=True)
        write_json(os.path.join(out_dir, "gpu_unroll_ab.json"), rows)


if __name__ == "__main__":
    main(sys.argv[1], smoke="smoke" in sys.argv[2:])
