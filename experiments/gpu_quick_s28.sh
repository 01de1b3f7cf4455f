#!/usr/bin/env bash
# Session 28's short device call: the PID Routh map (PID + batched gains in the Pallas kernel,
# against simulate), then computed torque tracking a quintic on 16384 Monte Carlo plants (the
# reference tables read in the kernel) against the plain loop and simulate.  ~150 s.
set -u
OUT=${1:?usage: gpu_quick_s28.sh OUT_DIR}
bash experiments/gpu_session.sh "$OUT" install > /dev/null
export PYTHONPATH=/tmp/site:$PWD
timeout 120 python3 experiments/pid_stability_map.py --out "$OUT/pid_stability_map" 2>&1 | grep -v -i warn | tee "$OUT/pid_stability_map.txt"
timeout 90 python3 -c "
import jax, json; jax.config.update('jax_enable_x64', True)
from robjax import bench
r = bench.measure_fused('puma560', 'float64', 16384, 200, 2, 'monte_carlo', 'CT', 'quintic')
print(json.dumps(r)); open('$OUT/ct_quintic.json', 'w').write(json.dumps(r))
" 2>&1 | grep -v -i warn | tail -2
