#!/usr/bin/env python3
"""Evaluate (and watch) a trained policy: `python experiments/evaluate.py --run RUN_DIR`; --help lists the flags."""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from spgjax.evaluate import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
