"""The README's example runs as printed (a new user's first contact with the library)."""
import pathlib
import re

import numpy as np

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(capsys):
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "README has no python example"
    namespace = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)  # noqa: S102
    out = capsys.readouterr().out
    first, rest = out.split("\n", 1)
    cvar = float(first)
    assert np.isfinite(cvar) and cvar > 0
    grad = [float(v) for v in re.findall(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?", rest)]
    assert len(grad) == 9 and np.all(np.isfinite(grad)) and "nan" not in rest
