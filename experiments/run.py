#!/usr/bin/env python3
"""Train an spgjax agent. `python experiments/run.py --help` lists every flag; no flags runs the default."""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from presets import PRESETS  # noqa: E402

from spgjax.runner import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main(presets=PRESETS))
