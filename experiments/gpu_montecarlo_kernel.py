"""The whole-horizon kernel on a Monte Carlo of plants on a GPU (issue 13, session 27): each
environment its own link masses, payload and viscous friction (``bench.monte_carlo_spec``),
PD, PID and computed torque against the nominal model (computed torque also tracking a quintic), float64, batch 16384, 200 steps; each row
against ``simulate`` on the same plants (vmapped, timed in alternation) and, for the Pallas
kernel, the largest relative ISE difference from the same step as a plain XLA loop; then MJX
on the nominal plant (PD) in the same process.  Rows as :func:`robjax.bench.measure_fused`.

Usage: python experiments/gpu_montecarlo_kernel.py OUT_DIR [new]   (writes OUT_DIR/gpu_montecarlo_kernel.json
after each row; ``new``: only the session-28 rows, PID and computed torque tracking a quintic,
and MJX on the Puma 560)
"""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

from robjax import bench  # noqa: E402

CASES = (("puma560", "PD", "setpoint"), ("puma560", "CT", "setpoint"), ("puma560", "PID", "setpoint"),
         ("puma560", "CT", "quintic"), ("planar2", "PD", "setpoint"))
B, STEPS = 16384, 200


NEW = (("puma560", "PID", "setpoint"), ("puma560", "CT", "quintic"))


def main(out, only_new=False):
    jax.config.update("jax_enable_x64", True)
    os.makedirs(out, exist_ok=True)
    res = dict(device=str(jax.devices()[0]), fused=[], mjx=[])

    def save():
        bench._atomic_write(os.path.join(out, "gpu_montecarlo_kernel.json"), json.dumps(res, indent=1))

    for robot, law, reference in NEW if only_new else CASES:
        r = bench.measure_fused(robot, "float64", B, STEPS, 2, "monte_carlo", law, reference)
        res["fused"].append(r)
        print(f"{robot} {law} {reference} Monte Carlo B={B}: kernel {r['env_steps_per_s']:.3g} env-steps/s, simulate "
              f"{r['simulate_env_steps_per_s']:.3g} ({r['env_steps_per_s'] / r['simulate_env_steps_per_s']:.1f}x), "
              f"max rel ISE diff vs loop {r.get('max_rel_diff_vs_loop', float('nan')):.1e}, first {r['first_call_s']:.1f} s",
              flush=True)
        save()
    for robot in ("puma560",) if only_new else ("puma560", "planar2"):
        m = bench.measure_mjx(robot, "float64", B, STEPS, 2)
        res["mjx"].append(m)
        for k in (r for r in res["fused"] if r["robot"] == robot):
            print(f"MJX {robot} nominal PD B={B}: {m['env_steps_per_s']:.3g} env-steps/s; kernel Monte Carlo "
                  f"{k['law']} {k['reference']} / MJX {k['env_steps_per_s'] / m['env_steps_per_s']:.1f}", flush=True)
        save()


if __name__ == "__main__":
    main(sys.argv[1], only_new=sys.argv[2:] == ["new"])
