import atexit
import os
import shutil
import sys
import tempfile

# Tests run on the CPU and must be reproducible; keep XLA to the cores CI has.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The tests' own (in-process) programs keep XLA's default optimisation; the run.py processes they start turn
# LLVM's off (helpers.child_env). Off here too, it took a quarter off these compiles (2-core CPU, jax 0.10.2) but
# changed the rounding of test_pointgoal::test_sleeping_vases_follow_the_full_model's two models enough to part
# them by 1.7e-4 m after a vase contact (held to 1e-6): not adopted until that difference is understood.
# One persistent compilation cache for the session, shared with the run.py processes the tests start (they
# inherit the environment): a kill-and-resume or an extension test compiles the same chunk in three processes,
# and most of a small run's time is its compilation. A loaded executable is the compiled one, so results do not
# change. The folder is the session's own and is removed at exit.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="spgjax-test-jit-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


# The test files whose tests take longest, longest first (pytest --durations, 2-core CPU, 2026-12-17). The suite
# runs on two workers a file at a time (--dist loadfile in pyproject.toml, so a module's fixtures are built once);
# the longest files go first so that neither worker is left with a long file at the end.
LONGEST_FIRST = ("test_pointgoal.py", "test_train.py", "test_cli.py", "test_probes.py", "test_sharding.py",
                 "test_pointgoal_fixtures.py", "test_policy.py", "test_robust.py", "test_transfer.py", "test_gym.py",
                 "test_ppo_cli.py", "test_lagrangian.py", "test_suite.py", "test_safe_spg.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: order kept within
