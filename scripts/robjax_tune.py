#!/usr/bin/env python
"""Thin wrapper: `python scripts/robjax_tune.py ...` = `robjax-tune ...` (tuning.cli.tune_main)."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from tuning.cli import tune_main  # noqa: E402

if __name__ == "__main__":
    sys.exit(tune_main())
