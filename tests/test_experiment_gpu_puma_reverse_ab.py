"""experiments/gpu_puma_reverse_ab.py (a GPU probe) on 2 CPU cores, tiny: the forward loss and
the reverse passes are timed, each variant gives the shipped loss and gradient, and the Puma 560
tangent's RNEA behind pins (which the shipped 6-joint tangent lacks) compiles with more pins.
The 2-link runs the unrolled variant (the Puma 560's unrolled reverse pass compiles in ~20 s)."""
import json
import os
import subprocess
import sys

import pytest

from _shared import ROOT


def _run(out, robot, variants):
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "gpu_puma_reverse_ab.py"), str(out),
                           robot, "2", "5", variants], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads((out / "gpu_puma_reverse_ab.json").read_text())
    assert (res["robot"], res["batch"], res["steps"]) == (robot, 2, 5)
    return {r["case"]: r for r in res["rows"]}


@pytest.mark.parametrize("robot, variants, case", [("puma560", "barriers", "reverse, tangent barriers"),
                                                   ("planar2", "unroll2", "reverse, unroll 2")])
def test_variants_agree_and_are_timed(tmp_path, robot, variants, case):
    rows = _run(tmp_path, robot, variants)
    assert list(rows) == ["forward", "reverse", case]
    assert rows["forward"]["over_forward"] == 1.0 and rows["forward"]["max_rel_diff_to_shipped"] is None
    for name, r in rows.items():
        assert r["run_s"] > 0 and r["compile_s"] > 0
        if name != "forward":
            assert r["max_rel_diff_to_shipped"] < 1e-5, (name, r)  # float32, as the bench's row
    assert rows["reverse"]["max_rel_diff_to_shipped"] == 0.0
    if robot == "puma560":
        assert rows[case]["hlo_pins"] > rows["reverse"]["hlo_pins"]
