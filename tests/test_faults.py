"""Faults a run folder meets (run.py end to end, the tests' tiny settings): two processes on one folder, a lock left
by a killed process, a damaged checkpoint, a lost metrics.csv, a full disk."""

import json
import os
import shutil
import signal
import subprocess

import pytest
from helpers import child_env
from test_cli import ROOT, RUN, TINY, _table, run
from test_robust import _start, _wait_for

from spgjax.run.lock import LOCK_FILE, RunLock, read_lock


def _dead_pid() -> int:
    """A pid of this host with no process (one that has exited and been reaped)."""
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_lock_is_exclusive_and_a_dead_holders_lock_is_taken_over(tmp_path):
    first = RunLock(str(tmp_path)).acquire()
    assert read_lock(str(tmp_path))["pid"] == os.getpid()
    try:
        RunLock(str(tmp_path)).acquire()
        raise AssertionError("a second lock was taken")
    except Exception as err:  # ConfigError: one line naming the holder
        assert f"in use by pid {os.getpid()}" in str(err) and "\n" not in str(err)
    first.release()
    assert not (tmp_path / LOCK_FILE).exists()
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": _dead_pid(), "host": os.uname().nodename}))
    taken = RunLock(str(tmp_path)).acquire()
    assert "has exited; taken over" in taken.note and read_lock(str(tmp_path))["pid"] == os.getpid()
    taken.release()


def test_a_second_process_on_a_training_folder_gets_one_line_and_the_first_is_unharmed(tmp_path):
    out = tmp_path / "run"
    # --buffer-size 400 as in test_robust: the chunk program of the 400-step runs, from the compilation cache. The
    # run is far longer than the test lasts, so that it is still training when the signal comes: at 20,000 steps
    # it finished, on a loaded machine, while the second process was still starting.
    args = TINY + ["--algo", "td3", "--steps", "10000000", "--buffer-size", "400", "--checkpoint-every", "0",
                   "--out", str(out)]
    proc = _start(args)
    _wait_for(lambda: (out / "metrics.csv").exists() and len(_table(out / "metrics.csv")) >= 1, proc)
    config_before = (out / "config.json").read_text()
    second = run(["--resume", str(out), "--actor-lr", "1e-4"])
    assert second.returncode == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and f"in use by pid {proc.pid}" in lines[0], second.stderr
    assert (out / "config.json").read_text() == config_before  # its learning-rate change was not recorded
    proc.send_signal(signal.SIGTERM)  # the first stops with a checkpoint and releases the lock on its way out
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert not (out / LOCK_FILE).exists()


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished TD3 run of 400 steps with checkpoints at 200 and 400, for the tests to copy and damage."""
    out = tmp_path_factory.mktemp("faults") / "run"
    result = run(TINY + ["--algo", "td3", "--steps", "400", "--checkpoint-every", "200", "--out", str(out)])
    assert result.returncode == 0, result.stderr
    return out


def _damage(step_dir):
    """Every data file of an orbax checkpoint cut to half its length (a disk that lost the end of its writes)."""
    for folder, _, files in os.walk(step_dir / "default"):
        for name in files:
            path = os.path.join(folder, name)
            if os.sep + "d" + os.sep in path or name.endswith(".ocdbt"):
                with open(path, "r+b") as f:
                    f.truncate(os.path.getsize(path) // 2)


def test_resume_heals_what_a_crash_left_and_says_so(finished_run, tmp_path):
    """A crash that left a damaged newest checkpoint, a lost metrics.csv and its lock: the resume sets the
    checkpoint aside (kept) and continues exactly from the one before, names the lost rows, takes the lock over."""
    first = _table(finished_run / "metrics.csv")
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    _damage(out / "checkpoints" / "400")
    os.remove(out / "metrics.csv")
    (out / LOCK_FILE).write_text(json.dumps({"pid": _dead_pid(), "host": os.uname().nodename}))
    config_before = (out / "config.json").read_text()
    resumed = run(["--resume", str(out), "--steps", "600", "--quiet"])
    assert resumed.returncode == 0, resumed.stderr
    lines = resumed.stderr.strip().splitlines()
    assert len(lines) == 3, resumed.stderr  # --quiet: the three warnings alone
    assert f"{out} had a lock of pid" in lines[0] and "which has exited; taken over" in lines[0]
    assert "checkpoint 400 cannot be restored" in lines[1] and "resuming from step 200" in lines[1]
    assert "metrics.csv is missing" in lines[2] and "from step 200" in lines[2]
    assert (out / "checkpoints" / "400.unreadable").is_dir()  # kept, not deleted
    assert not (out / LOCK_FILE).exists()
    rows = _table(out / "metrics.csv")
    assert [int(r["step"]) for r in rows] == [400, 600]
    assert rows[0]["test_return"] == first[1]["test_return"]  # step 400 trained again, exactly
    assert json.loads((out / "config.json").read_text())["train"]["steps"] == 600 != json.loads(config_before)["train"]["steps"]


def test_nothing_restores_is_one_line_and_renames_nothing(finished_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    for step in ("200", "400"):
        _damage(out / "checkpoints" / step)
    config_before = (out / "config.json").read_text()
    broken = run(["--resume", str(out), "--steps", "600", "--quiet"])
    assert broken.returncode == 2 and len(broken.stderr.strip().splitlines()) == 1, broken.stderr
    assert "no checkpoint" in broken.stderr and "Traceback" not in broken.stderr
    assert sorted(os.listdir(out / "checkpoints")) == ["200", "400"]
    assert (out / "config.json").read_text() == config_before  # the resume's --steps not recorded
    assert not (out / LOCK_FILE).exists()
    # Policy export from the checkpoints (a run of an older spgjax, which wrote no policy.npz): the same healing.
    os.remove(out / "policy.npz")
    shutil.rmtree(out / "checkpoints" / "200")
    shutil.copytree(finished_run / "checkpoints" / "200", out / "checkpoints" / "200")
    export = subprocess.run([RUN[0], os.path.join(ROOT, "experiments", "evaluate.py"), "--export", str(out)],
                            capture_output=True, text=True, cwd=ROOT, env=child_env())
    assert export.returncode == 0, export.stderr
    assert "checkpoint 400 cannot be restored" in export.stderr and "exporting step 200's policy" in export.stderr
    assert "Traceback" not in export.stderr


@pytest.fixture
def small_disk(tmp_path):
    """A folder on a tmpfs of its own (root and a kernel that lets this process mount; else skipped), whose size
    the test sets with ``resize(bytes)``: a disk that fills up."""
    disk = tmp_path / "disk"
    disk.mkdir()

    def mount(options):
        return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(disk)], capture_output=True).returncode == 0

    if os.geteuid() != 0 or not mount("size=16m"):
        pytest.skip("needs root and tmpfs mounts to make a full disk")

    def resize(size):
        subprocess.run(["mount", "-o", f"remount,size={size}", str(disk)], check=True)

    yield disk, resize
    subprocess.run(["umount", "-l", str(disk)])


def test_a_full_disk_is_one_line_and_the_folder_resumes(small_disk):
    disk, resize = small_disk
    out = disk / "run"
    args = TINY + ["--algo", "td3", "--steps", "20000", "--buffer-size", "400", "--checkpoint-every", "200",
                   "--out", str(out)]
    proc = _start(args)
    _wait_for(lambda: len([s for s in os.listdir(out / "checkpoints") if s.isdigit()]) >= 2
              if (out / "checkpoints").exists() else False, proc)
    # Another process fills the disk: the next checkpoint has no room.
    filler = disk / "filler"
    # Unbuffered: a buffered file's close would flush what the failed write left and raise ENOSPC itself.
    with open(filler, "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 65536)
        except OSError:
            pass
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 4, err
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and "free" in lines[0] and str(out) in lines[0] and "--resume" in lines[0], err
    steps = sorted(int(s) for s in os.listdir(out / "checkpoints") if s.isdigit())
    assert steps and not [s for s in os.listdir(out / "checkpoints") if not s.isdigit()]  # no half-written save
    assert not [name for name in os.listdir(out) if name.endswith(".tmp") or name == LOCK_FILE]
    os.remove(filler)
    resumed = run(["--resume", str(out), "--steps", str(steps[-1] + 200), "--quiet"])
    assert resumed.returncode == 0, resumed.stderr
    assert max(int(r["step"]) for r in _table(out / "metrics.csv")) == steps[-1] + 200


def test_a_disk_full_from_the_start_leaves_nothing_that_blocks_the_same_command(small_disk):
    disk, resize = small_disk
    resize(32 * 1024)  # room for config.json, not for a checkpoint
    out = disk / "run"
    args = TINY + ["--algo", "td3", "--steps", "400", "--out", str(out)]
    first = run(args)
    assert first.returncode == 4, first.stderr
    assert len(first.stderr.strip().splitlines()) == 1 and "free" in first.stderr, first.stderr
    assert not [name for name in os.listdir(out) if name.endswith(".tmp") or name == LOCK_FILE] if out.exists() else True
    resize(16 * 2**20)
    again = run(args)
    assert again.returncode == 0, again.stderr
    assert [int(r["step"]) for r in _table(out / "metrics.csv")] == [200, 400]


def test_a_save_that_meets_a_full_disk_raises_one_disk_full_error_and_prints_nothing(small_disk, capfd):
    """Checkpointer.save on a disk with room for part of the checkpoint (no room check before it, as when another
    process fills the disk mid-save): orbax's writer threads fail, each logging a traceback, and it raises a
    ValueError ("RESOURCE_EXHAUSTED ... No space left on device"), not an OSError. The save raises it, it reads
    as a full disk (one line), nothing reaches the terminal, and no partial checkpoint is left."""
    import jax.numpy as jnp

    from spgjax.checkpoint import Checkpointer
    from spgjax.run.folder import disk_full_message

    disk, resize = small_disk
    resize(256 * 1024)
    checkpointer = Checkpointer(str(disk / "checkpoints"))
    checkpointer.save(1, {"a": jnp.zeros(8)})
    capfd.readouterr()
    try:
        checkpointer.save(2, {"a": jnp.arange(2**17, dtype=jnp.float32)})  # 512 KiB, incompressible enough
        raise AssertionError("the save had room")
    except Exception as err:
        message = disk_full_message(err, str(disk))
    assert message is not None and "\n" not in message and "--resume" in message
    printed = capfd.readouterr()
    assert printed.err == "" and printed.out == "", printed.err[:2000]
    assert sorted(os.listdir(disk / "checkpoints")) == ["1"]
    assert checkpointer.all_steps() == [1]
    checkpointer.close()


def test_only_closed_loop_callbacks_are_dropped_from_the_unraisable_hook(tmp_path, monkeypatch):
    """The callbacks of a failed restore's outstanding reads raise "Event loop is closed" through
    sys.unraisablehook, hundreds of times and after the restore returned; a Checkpointer drops those alone."""
    import sys
    import types

    from spgjax.checkpoint import Checkpointer

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: seen.append(str(u.exc_value)))
    Checkpointer(str(tmp_path / "a")).close()
    Checkpointer(str(tmp_path / "b")).close()  # installed once, not stacked
    for err in (RuntimeError("Event loop is closed"), RuntimeError("something else"), ValueError("Event loop is closed")):
        sys.unraisablehook(types.SimpleNamespace(exc_type=type(err), exc_value=err, exc_traceback=None,
                                                 err_msg=None, object=None))
    assert seen == ["something else", "Event loop is closed"]


def test_a_writer_threads_full_disk_log_is_dropped_whenever_it_comes(tmp_path, caplog):
    """orbax's writer threads log a failed save's full disk themselves, and one may do so after the save raised
    (the caller has printed its one line by then): a Checkpointer drops those records at any time, and only those."""
    import logging
    import threading

    from spgjax.checkpoint import Checkpointer

    Checkpointer(str(tmp_path / "a")).close()
    Checkpointer(str(tmp_path / "b")).close()  # installed once, not stacked
    absl = logging.getLogger("absl")
    thread = threading.Thread(target=lambda: absl.error("raised an exception: RESOURCE_EXHAUSTED: Failed to write 199 "
                                                        "bytes to file 17: No space left on device"))
    thread.start()
    thread.join()
    absl.error("another failure")
    assert [r.getMessage() for r in caplog.records if r.name == "absl"] == ["another failure"]


def test_figures_read_by_people_have_five_significant_digits():
    from spgjax.run.summary import csv_value, figure

    assert figure(42.400001525878906) == "42.4" and figure(984.9133) == "984.91" and figure(None) == "nan"
    assert csv_value(42.400001525878906) == "42.400001525878906"  # metrics.csv keeps the full figure


def test_a_folder_a_kill_left_mid_write_is_not_blocked(tmp_path):
    """A kill while config.json was being written leaves config.json.tmp (and perhaps a lock): the same command
    still starts there."""
    from spgjax.run.plan import prepare

    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json.tmp").write_text("")
    (out / LOCK_FILE).write_text(json.dumps({"pid": _dead_pid(), "host": os.uname().nodename}))
    plan = prepare(TINY + ["--algo", "td3", "--steps", "400", "--out", str(out)], {})
    assert plan.out == str(out) and not plan.resuming
