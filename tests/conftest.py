import atexit
import os
import shutil
import sys
import tempfile

# Tests run on the CPU and must be reproducible; keep XLA to the cores CI has.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One persistent compilation cache for the session, shared with the run.py processes the tests start (they
# inherit the environment): a kill-and-resume or an extension test compiles the same chunk in three processes,
# and most of a small run's time is its compilation. A loaded executable is the compiled one, so results do not
# change. The folder is the session's own and is removed at exit.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="spgjax-test-jit-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
