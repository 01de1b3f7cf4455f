"""Test fixtures shared by several test modules: an RRP arm in modified DH and a PID law with
explicit integral state."""
import jax.numpy as jnp
import numpy as np

from robjax import plants
from robjax.control.protocol import ControlLaw, control_law


def scara_modified():
    """An RRP arm in modified DH (Craig), to exercise prismatic joints and that convention."""
    return plants.serial_chain(
        a=[0.0, 0.4, 0.35], d=[0.3, 0.0, 0.0], alpha=[0.0, 0.0, np.pi], joint_types="RRP",
        convention="modified", mass=[3.0, 2.0, 1.0],
        com=[[0.2, 0.01, 0.0], [0.15, 0.0, 0.02], [0.0, 0.0, -0.1]],
        inertia=[[0.02, 0.03, 0.04, 0.001, 0.0, 0.002], [0.01, 0.02, 0.02, 0.0, 0.001, 0.0],
                 [0.005, 0.005, 0.001, 0.0, 0.0, 0.0]],
        motor_inertia=[1e-4, 1e-4, 1e-4], gear_ratio=[50.0, -40.0, 20.0],
        viscous=[1e-3, 1e-3, 1e-3], coulomb=[[0.1, -0.1], [0.05, -0.08], [0.2, -0.2]],
        payload_mass=0.5, payload_com=[0.0, 0.0, 0.05], name="scara",
    )


@control_law
class _PID(ControlLaw):
    """PID with the integral as explicit state, Euler-integrated every control period dt=1e-3."""

    def init(self, gains, m):
        return jnp.zeros_like(m.q)

    def step(self, gains, s, m, r):
        kp, kd, ki = gains
        e = r.q - m.q
        return kp * e - kd * m.qd + ki * s, s + 1e-3 * e


# ----------------------------------------------------------------------------- experiment scripts
import fcntl  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_experiment(script, out, *args, timeout=300):
    """Run ``python experiments/SCRIPT --out OUT ARGS...`` from the repository root; it must
    exit 0.  Returns (stdout, the summary.json it wrote)."""
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", script), "--out", str(out), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-4000:]
    with open(os.path.join(out, "summary.json")) as f:
        return proc.stdout, json.load(f)


def run_experiment_once(tmp_path_factory, worker_id, script, *args, timeout=300):
    """``run_experiment`` once per test session, for a module-scoped fixture: under
    pytest-xdist every worker that gets a test of the module would run the script, so it runs
    in a folder all workers share, under a file lock (the pytest-xdist recipe), and the others
    read what it wrote.  Returns (out folder, stdout, summary)."""
    base = tmp_path_factory.getbasetemp()
    shared = base if worker_id == "master" else base.parent
    name = "experiment_" + os.path.splitext(os.path.basename(script))[0]
    out = shared / name
    with open(shared / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / "stdout.txt").is_file():
            out.mkdir(exist_ok=True)
            stdout, _ = run_experiment(script, out, *args, timeout=timeout)
            (out / "stdout.txt").write_text(stdout)
    with open(out / "summary.json") as f:
        summary = json.load(f)
    return out, (out / "stdout.txt").read_text(), summary
