"""experiments/gpu_puma_reverse_ab.py (a GPU probe) on 2 CPU cores, tiny: the forward loss and
the three reverse passes are timed, the variants (the Puma 560 tangent's RNEA pinned, which the
shipped 6-joint tangent is not, and the time loop unrolled twice) give the shipped loss and
gradient, and the pinned one compiles with more pins."""
import json
import os
import subprocess
import sys

from _shared import ROOT


def test_variants_agree_and_are_timed(tmp_path):
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "gpu_puma_reverse_ab.py"), str(tmp_path),
                           "puma560", "2", "5"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads((tmp_path / "gpu_puma_reverse_ab.json").read_text())
    assert (res["robot"], res["batch"], res["steps"]) == ("puma560", 2, 5)
    rows = {r["case"]: r for r in res["rows"]}
    assert list(rows) == ["forward", "reverse", "reverse, tangent barriers", "reverse, unroll 2"]
    assert rows["forward"]["over_forward"] == 1.0 and rows["forward"]["max_rel_diff_to_shipped"] is None
    for name, r in rows.items():
        assert r["run_s"] > 0 and r["compile_s"] > 0
        if name != "forward":
            assert r["max_rel_diff_to_shipped"] < 1e-5, (name, r)  # float32, as the bench's row
    assert rows["reverse"]["max_rel_diff_to_shipped"] == 0.0
    assert rows["reverse, tangent barriers"]["hlo_pins"] > rows["reverse"]["hlo_pins"]
