#!/usr/bin/env python3
"""Wall time of run.py's first answers: --help and rejected bad input import no JAX, brax or MuJoCo.

    python benchmarks/cli_latency.py [--repeats 5] [--out FILE.json]

Each case runs run.py as a fresh process (so the interpreter's start is included) and reports the median wall
time; it also records which heavy modules the parser and config import (none is the goal).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time

from common import command_line  # benchmarks/, this script's folder; imports no jax

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN = [sys.executable, os.path.join(ROOT, "experiments", "run.py")]
CASES = {
    "--help": ["--help"],
    "unknown env": ["--env", "cartpole"],
    "bad int": ["--steps", "abc"],
    "warm-up leaves no update": ["--steps", "500", "--warmup-steps", "600"],
    "unknown flag": ["--no-such-flag"],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    probe = ("import sys; sys.path.insert(0, %r); import spgjax.cli, spgjax.config; "
             "print([m for m in ('jax', 'brax', 'mujoco', 'flax', 'optax') if m in sys.modules])" % ROOT)
    heavy = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True).stdout.strip()
    rows = {}
    for name, argv in CASES.items():
        times, codes = [], set()
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            result = subprocess.run(RUN + argv, capture_output=True, text=True, cwd=ROOT)
            times.append(time.perf_counter() - t0)
            codes.add(result.returncode)
        rows[name] = {"median_s": statistics.median(times), "max_s": max(times), "exit": sorted(codes)}
    record = {"date": datetime.date.today().isoformat(), "machine": platform.processor() or platform.machine(),
              "cpus": os.cpu_count(), "python": platform.python_version(), "heavy_modules_imported": heavy,
              "command": command_line(sys.argv), "cases": rows}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(record, f, indent=2)
    print(f"heavy modules imported by spgjax.cli + spgjax.config: {heavy}")
    for name, row in rows.items():
        print(f"{name:28s} median {row['median_s'] * 1000:7.1f} ms  max {row['max_s'] * 1000:7.1f} ms  exit {row['exit']}")


if __name__ == "__main__":
    main()
