#!/usr/bin/env python
"""Thin wrapper: `python scripts/robjax_montecarlo.py ...` = `robjax-montecarlo ...` (tuning.cli.montecarlo_main)."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from tuning.cli import montecarlo_main  # noqa: E402

if __name__ == "__main__":
    sys.exit(montecarlo_main())
