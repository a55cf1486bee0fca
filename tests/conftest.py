"""Test-session settings.

One OpenMP thread per process: the suite runs as two pytest-xdist workers on two cores, and
torch's default of one intra-op thread per core makes each worker's PPO runs fight the other
worker for both cores (measured: the two short PPO runs of tests/test_envs.py took 85 s with the
default, 28 s with one thread, beside another job). Set before any test module imports torch.
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
