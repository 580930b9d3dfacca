"""Seeds sharded across devices (spgjax/sharding.py): the device count rule, and, on 4 forced host CPU devices,
a sharded sweep equal to the single-device one, a clear error for counts that do not divide, and kill and
resume on another device count."""

import json
import math
import subprocess

import numpy as np
import pytest

from helpers import child_env
from spgjax.config import ConfigError
from spgjax.sharding import seed_device_count
from test_cli import RUN, ROOT, TINY, _table, kill_at_checkpoint

FOUR_DEVICES = child_env("--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
ARGS = TINY + ["--algo", "td3", "--steps", "600"]


# Rounding differences grow as training goes on. Measured between --devices 1 and 2 (TD3, 4 seeds, ARGS with
# --steps 3000, 2-core CPU, jax 0.10.2, 2026-12-16), the largest relative difference of any logged float was
# 3e-7 up to step 1200, 5e-6 at 1600-2000, 3.6e-5 at 2400 and 1.5e-4 at 3000 (the critic loss; the test
# returns stayed equal): about tenfold every 600 steps. A wrong restore or a seed mixed up shows at once and far
# above rounding, so rows up to step 1200 are held to 1e-5 and later ones to the growth measured.
TIGHT_UNTIL, TIGHT_RTOL, LATE_RTOL = 1200, 1e-5, 1e-3


def assert_same_results(a, b):
    """Two run folders hold the same results: equal steps, seeds and episode counts, and floats equal up to
    float32 rounding. Sharding changes how many seeds each device's vmap batches together, so XLA may pick other
    matrix kernels (last-bit differences in losses), which training then amplifies (TIGHT_UNTIL's comment);
    nothing else may differ."""
    rows_a, rows_b = _table(a / "metrics.csv"), _table(b / "metrics.csv")
    assert len(rows_a) == len(rows_b) > 0
    for ra, rb in zip(rows_a, rows_b):
        assert ra.keys() == rb.keys()
        for k in ra:
            if k in ("step", "seed", "episodes"):
                assert ra[k] == rb[k], (k, ra, rb)
            elif not (math.isnan(float(ra[k])) and math.isnan(float(rb[k]))):
                rtol = TIGHT_RTOL if int(ra["step"]) <= TIGHT_UNTIL else LATE_RTOL
                np.testing.assert_allclose(float(ra[k]), float(rb[k]), rtol=rtol, atol=1e-5, err_msg=f"{k} {ra['step']}")
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for pa, pb in zip(sa["final_eval"]["per_seed"], sb["final_eval"]["per_seed"], strict=True):
        assert pa["seed"] == pb["seed"]
        np.testing.assert_allclose(pa["returns"], pb["returns"], rtol=1e-4, atol=1e-4)


def run4(args):
    return subprocess.run(RUN + args, capture_output=True, text=True, cwd=ROOT, env=FOUR_DEVICES)


def test_device_count_rule():
    assert seed_device_count(8, None, 4) == 4
    assert seed_device_count(6, None, 4) == 3  # largest divisor of the seeds that the machine has
    assert seed_device_count(5, None, 4) == 1
    assert seed_device_count(2, None, 8) == 2
    assert seed_device_count(6, 2, 4) == 2
    with pytest.raises(ConfigError, match="multiple of --devices 4"):
        seed_device_count(6, 4, 4)
    with pytest.raises(ConfigError, match="only 4 device"):
        seed_device_count(8, 8, 4)
    with pytest.raises(ConfigError, match="at least 1"):
        seed_device_count(8, 0, 4)


@pytest.fixture(scope="module")
def one_device(tmp_path_factory):
    """ARGS with 4 seeds on one device: the results the sharded runs below are held to."""
    out = tmp_path_factory.mktemp("sharding") / "one"
    result = run4(ARGS + ["--seeds", "4", "--devices", "1", "--out", str(out)])
    assert result.returncode == 0, result.stderr
    return out


def test_devices_that_do_not_divide_the_seeds_fail_cleanly(tmp_path):
    out = tmp_path / "run"
    result = run4(ARGS + ["--seeds", "6", "--devices", "4", "--out", str(out)])
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--seeds 6 must be a multiple of --devices 4" in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert not out.exists()  # nothing written


def test_kill_sharded_and_resume_on_other_devices(one_device, tmp_path):
    """A sweep sharded over 2 devices, killed after its first checkpoint and resumed with the default device count
    (the largest that divides the seeds: all 4), equals the same sweep on one device: sharding, restoring onto
    another mesh and resuming change nothing beyond rounding."""
    args = ARGS + ["--seeds", "4", "--checkpoint-every", "200"]
    out = tmp_path / "killed"
    kill_at_checkpoint(args + ["--devices", "2", "--out", str(out)], out, 200, env=FOUR_DEVICES)
    resumed = run4(["--resume", str(out), "--quiet"])
    assert resumed.returncode == 0, resumed.stderr
    assert_same_results(out, one_device)
    assert '"devices": 4' in (out / "timing.json").read_text()


def test_two_processes_equal_one_device(one_device, tmp_path):
    """jax.distributed on one machine: 2 processes x 2 CPU devices (gloo between them) give the single-device
    sweep's results; only process 0 writes the files."""
    env = child_env("--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu",
                    JAX_CPU_COLLECTIVES_IMPLEMENTATION="gloo")
    import socket

    with socket.socket() as s:  # a free port for the coordinator
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    args = ARGS + ["--seeds", "4", "--out", str(tmp_path / "multi"), "--coordinator", f"localhost:{port}",
                   "--num-processes", "2"]
    procs = [subprocess.Popen(RUN + args + ["--process-id", str(i)], cwd=ROOT, env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for i in (1, 0)]
    outputs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), outputs
    assert_same_results(tmp_path / "multi", one_device)
    timing = (tmp_path / "multi" / "timing.json").read_text()
    assert '"devices": 4' in timing and '"processes": 2' in timing
