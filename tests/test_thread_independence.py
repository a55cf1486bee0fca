"""Seeded rollouts do not depend on how many threads the machine gives BLAS or numba: the same
seed gives the same particles on a 1-core laptop and a 64-core server. (A BLAS dot product over
the global start's 20,000 candidates once split its sum over the threads, so the episode's
start differed between a pinned and an unpinned process.)"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import hashlib, numpy as np, gymnasium as gym
import coopmcl_env
from filters.mcl.estimates import sample_error
from filters.mcl.particles import adaptive_tempering
h = hashlib.sha256()
rng = np.random.default_rng(0)
for _ in range(20):  # the global start's tempering, on 20,000 candidates
    h.update(np.float64(adaptive_tempering(np.zeros(20_000), rng.normal(0.0, 80.0, 20_000), 400.0)).tobytes())
for _ in range(5):  # the paper's error that info reports, of a 100,000-particle belief
    big = rng.normal(0.0, 5.0, (100_000, 3))
    h.update(np.float64(sample_error(big, rng.random(100_000), (1.0, 2.0))).tobytes())
for env_id, config, seed in (("CoopMCL-Localize-v0", {"cameras": {"mode": "geometric"}}, 0),
                             ("CoopMCL-Localize-LaserOnly-v0", {"map": "willow-garage-office"}, 39)):
    env = gym.make("coopmcl_env:" + env_id, config=config)
    obs, info = env.reset(seed=seed)
    for t in range(30):
        obs, r, te, tr, info = env.step(t % 5)
        h.update(env.unwrapped.filter.poses.tobytes() + env.unwrapped.filter.log_weights.tobytes())
print(h.hexdigest())
"""


def _rollout_hash(threads: int) -> str:
    env = dict(os.environ, OPENBLAS_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads),
               MKL_NUM_THREADS=str(threads), NUMBA_NUM_THREADS=str(threads), PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip().splitlines()[-1]


def test_rollouts_are_the_same_with_one_thread_and_with_several():
    assert _rollout_hash(1) == _rollout_hash(4)
