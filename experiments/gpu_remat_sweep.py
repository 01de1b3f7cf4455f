"""Which choice of ``simulate.REMAT_LAW`` (recompute the control law in the backward pass, or
store its intermediates) gives the faster reverse pass on a GPU, against the training batch.

Session 29's probe (``gpu_reverse_batch_probe.py``, H200) measured the default job's computed
torque at two batches only: recomputing wins at 16 samples (25.3 against 31.2 ms), storing at
64 (34.5 against 88.0 ms).  This sweep fills in the batches between and beside them, and asks
whether the GPU barriers from 3 joints (``_unrolled.GPU_PIN_MIN_DOF = 3``, the RX-60 pinned as
on the CPU), or the recomputed law's alone (``simulate.LAW_GPU_PIN_MIN_DOF = 3``, shipped since),
remove the recomputed law's slowdown at 64 (session 30, two H100s: results/gpu_s30/README.md),
and whether unrolling the time loop or rematerialising whole periods brings the 16-sample
reverse pass under 3x its loss (session 31).  For each variant, in a fresh process
(the flags are read at trace time): the default job's loss and its reverse-mode loss + gradient
(:mod:`tuning.objective`), and its forward-mode gradient, timed in alternation by
:func:`robjax.bench.measure_tuning_gradient`; the compiled reverse pass's
kernel count.

Usage: python experiments/gpu_remat_sweep.py OUT_DIR [smoke] [VARIANT ...]   (writes
OUT_DIR/gpu_remat_sweep.json after every variant, atomically; ``smoke``: 4 and 8 samples, to check
the script on a CPU; ``confirm``: computed torque and PID at 16 and 64 samples; the variants
named, or all)
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

from _common import write_json  # puts the repo root on sys.path

UNPINNED_LAW = "from robjax import simulate; simulate.LAW_GPU_PIN_MIN_DOF = None\n"
VARIANTS = {
    "recompute": UNPINNED_LAW + "simulate.REMAT_LAW = True",
    "store": UNPINNED_LAW + "simulate.REMAT_LAW = False",
    "recompute_pins_from_3": UNPINNED_LAW + "simulate.REMAT_LAW = True\n"
                             "from robjax.plants import _unrolled; _unrolled.GPU_PIN_MIN_DOF = 3",
    "store_pins_from_3": UNPINNED_LAW + "simulate.REMAT_LAW = False\n"
                         "from robjax.plants import _unrolled; _unrolled.GPU_PIN_MIN_DOF = 3",
    # shipped since session 30: the recomputed law alone pinned from 3 joints, the plant from 4
    "recompute_law_pins_from_3": "from robjax import simulate; simulate.REMAT_LAW = True; "
                                 "simulate.LAW_GPU_PIN_MIN_DOF = 3",
    "shipped": "",  # the defaults as committed
}


def _sim_options(**options) -> str:
    """Setup code giving every tuning problem of the child these simulator options
    (``simulate``'s ``unroll``, ``checkpoint_every``), through ``Problem.replace``."""
    return ("from tuning import cli as _cli\n_build = _cli.build_problem\n"
            "def _with_options(*a, **k):\n    p = _build(*a, **k)\n"
            f"    return p.replace(sim={{**p.sim, **{options!r}}})\n"
            "_cli.build_problem = _with_options")


# session 31: the shipped defaults with the time loop unrolled (fewer launches per step in the
# forward and the transposed loop) or every period rematerialised (a forward sweep storing only
# the carry)
VARIANTS.update(unroll_2=_sim_options(unroll=2), unroll_4=_sim_options(unroll=4),
                remat_periods=_sim_options(checkpoint_every=1),
                remat_periods_unroll_2=_sim_options(checkpoint_every=1, unroll=2))

CHILD = r"""
import json
import jax
jax.config.update("jax_enable_x64", True)
{setup}
from robjax import bench
out = []
for controller, samples in {cases!r}:
    g = bench.measure_tuning_gradient(controller, 3, split=False, samples=samples)
    out.append(dict(controller=controller, samples=samples, forward_s=g["forward_s"], reverse_s=g["reverse_s"],
                    reverse_over_forward=g["reverse_over_forward"], forward_mode_s=g["forward_mode_s"],
                    first_call_s=[g["forward_first_call_s"], g["reverse_first_call_s"], g["forward_mode_first_call_s"]],
                    reverse_launches=g["launches"]["reverse"]))
    print("ROW" + json.dumps(out[-1]), flush=True)
print("JSON" + json.dumps(out))
"""


def main(out_dir, smoke=False, only=None, confirm=False):
    cases = ([("computed_torque", 4), ("computed_torque", 8)] if smoke else
             [(c, b) for c in ("computed_torque", "pid") for b in (16, 64)] if confirm else
             [("computed_torque", b) for b in (16, 32, 64)])
    res = {"device": None, "variants": {}}
    try:
        import jax
        res["device"] = str(jax.devices()[0].device_kind)
    except Exception as e:  # noqa: BLE001 - the sweep still runs in its children
        res["device"] = f"unknown ({e})"
    for name in only or VARIANTS:
        setup = VARIANTS[name]
        run = subprocess.run([sys.executable, "-c", CHILD.format(setup=setup, cases=cases)],
                             capture_output=True, text=True)
        line = [x for x in run.stdout.splitlines() if x.startswith("JSON")]
        rows = [json.loads(x[3:]) for x in run.stdout.splitlines() if x.startswith("ROW")]
        res["variants"][name] = json.loads(line[-1][4:]) if line else {"rows": rows, "error": run.stderr[-2000:]}
        for r in rows:
            print(f"{name:22s} {r['controller']} {r['samples']:4d}: loss {r['forward_s'] * 1e3:7.2f} ms, "
                  f"loss + gradient {r['reverse_s'] * 1e3:7.2f} ms ({r['reverse_over_forward']:.2f}x), "
                  f"forward mode {r['forward_mode_s'] * 1e3:7.2f} ms, "
                  f"reverse launches {r['reverse_launches']}, first calls {sum(r['first_call_s']):.1f} s", flush=True)
        if not line:
            print(name, "failed:", run.stderr[-500:], flush=True)
        os.makedirs(out_dir, exist_ok=True)
        write_json(os.path.join(out_dir, "gpu_remat_sweep.json"), res)


if __name__ == "__main__":
    rest = sys.argv[2:]
    main(sys.argv[1], smoke="smoke" in rest, only=[a for a in rest if a not in ("smoke", "confirm")],
         confirm="confirm" in rest)
