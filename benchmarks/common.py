"""What every benchmark script records: the device, jax version, date and command, and the JSON it writes."""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import sys

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def command_line(argv: list[str]) -> str:
    """The command as a shell would take it again (each argument quoted where it needs to be, e.g. a
    ``--variant 'name={"key": 1}'``), with paths inside the repository made relative to its root (run_all.sh
    calls the scripts by absolute path; the recorded command should not name this machine's folders)."""
    out_dir = os.environ.get("OUT")  # the device machine's output folder: recorded as $OUT, left to expand

    def shell_word(arg: str) -> str:
        if os.path.isabs(arg) and os.path.commonpath([arg, REPO_ROOT]) == REPO_ROOT:
            return shlex.quote(os.path.relpath(arg, REPO_ROOT))
        if out_dir and os.path.isabs(arg) and os.path.commonpath([arg, os.path.abspath(out_dir)]) == os.path.abspath(out_dir):
            return "$OUT/" + shlex.quote(os.path.relpath(arg, out_dir))
        return shlex.quote(arg)

    return "python " + " ".join(shell_word(a) for a in argv)


def run_meta(**extra) -> dict:
    import jax  # here, not above: command_line serves the scripts that run without jax too

    device = jax.devices()[0]
    return dict(device=device.device_kind, platform=device.platform, jax=jax.__version__,
                date=datetime.date.today().isoformat(), host=platform.processor() or platform.machine(),
                cpu_count=os.cpu_count(), command=command_line(sys.argv), **extra)


def write_results(path: str | None, meta: dict, results: list[dict]) -> None:
    if path:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            json.dump(dict(meta=meta, results=results), f, indent=2)
