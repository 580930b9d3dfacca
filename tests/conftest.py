import os
import sys

# Tests run on the CPU and must be reproducible; keep XLA to the cores CI has.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
