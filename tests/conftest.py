"""Tests compare numbers in float64."""
import os
import tempfile

import jax

# the command-line jobs keep XLA's persistent compilation cache (tuning.cli); in the tests it
# lives in a temporary directory shared by the workers, never in the user's ~/.cache
os.environ.setdefault("ROBJAX_CACHE_DIR", os.path.join(tempfile.gettempdir(), f"robjax-test-cache-{os.getuid()}"))

# XLA:CPU's LLVM backend at its lowest optimisation level: the tests compile far more than they
# run (the rx60_paper --quick experiment 115-133 -> 66-84 s on 2 cores); the HLO, its fusion and
# every pass above LLVM are the ones users get, only the machine code is less optimised (last-bit
# differences: within every tolerance here, and they exposed a derivative that relied on two
# computations agreeing to the bit, robjax._max). ROBJAX_TEST_XLA_OPT=default tests the users'
# codegen. Set before any backend starts; subprocesses (the experiments, the CLI) inherit it.
if os.environ.get("ROBJAX_TEST_XLA_OPT") != "default" and "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_backend_optimization_level=0".strip()

jax.config.update("jax_enable_x64", True)
