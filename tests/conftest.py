"""Tests compare numbers in float64."""
import os
import tempfile

import jax

# the command-line jobs keep XLA's persistent compilation cache (tuning.cli); in the tests it
# lives in a temporary directory shared by the workers, never in the user's ~/.cache
os.environ.setdefault("ROBJAX_CACHE_DIR", os.path.join(tempfile.gettempdir(), f"robjax-test-cache-{os.getuid()}"))

jax.config.update("jax_enable_x64", True)
