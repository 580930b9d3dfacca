#!/usr/bin/env python3
"""Train an spgjax agent. `python experiments/run.py --help` lists every flag; no flags runs the default."""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from spgjax.runner import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
