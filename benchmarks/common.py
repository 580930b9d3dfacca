"""What every benchmark script records: the device, jax version, date and command, and the JSON it writes."""

from __future__ import annotations

import datetime
import json
import os
import platform
import sys

import jax


def run_meta(**extra) -> dict:
    device = jax.devices()[0]
    return dict(device=device.device_kind, platform=device.platform, jax=jax.__version__,
                date=datetime.date.today().isoformat(), host=platform.processor() or platform.machine(),
                cpu_count=os.cpu_count(), command="python " + " ".join(sys.argv), **extra)


def write_results(path: str | None, meta: dict, results: list[dict]) -> None:
    if path:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            json.dump(dict(meta=meta, results=results), f, indent=2)
