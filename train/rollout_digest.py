"""A fingerprint of fixed-seed rollouts: proof that a refactoring changed no behaviour.

``python -m train.rollout_digest`` steps every registered id (and each in image mode with
``--image``) through fixed-seed episodes with a fixed, seeded action sequence, and scripted
policies through whole episodes, and hashes every observation, reward, termination flag and
info. Two commits that print the same digests produce the same rollouts bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from typing import Any

import numpy as np

#: (policy, env id, seed): whole episodes of the scripted agents, which exercise the planners.
POLICY_EPISODES: tuple[tuple[str, str, int], ...] = (
    ("lookahead", "CoopMCL-Localize-v0", 1),
    ("path-follower", "CoopMCL-Localize-v0", 2),
    ("zigzag", "CoopMCL-Calibrate-v0", 0),
)


def _feed(h: Any, value: Any) -> None:
    """Hash ``value`` exactly: arrays by dtype, shape and bytes; floats by their bits."""
    if isinstance(value, dict):
        for key in sorted(value):
            h.update(str(key).encode())
            _feed(h, value[key])
    elif isinstance(value, (list, tuple)):
        h.update(b"[%d" % len(value))
        for item in value:
            _feed(h, item)
    elif isinstance(value, np.ndarray):
        h.update(f"{value.dtype}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, (float, np.floating)):
        h.update(np.float64(value).tobytes())
    else:
        h.update(repr(value).encode())


def env_digest(env_id: str, config: dict[str, Any] | None, seeds: tuple[int, ...], steps: int) -> str:
    """Digest of ``steps`` seeded random actions from each reset of ``seeds`` (resets on an
    episode's end, as a training loop does)."""
    import gymnasium as gym

    env = gym.make(f"coopmcl_env:{env_id}", config=config)
    h = hashlib.sha256()
    try:
        for seed in seeds:
            env.action_space.seed(seed)
            obs, info = env.reset(seed=seed)
            _feed(h, (obs, info))
            for _ in range(steps):
                out = env.step(env.action_space.sample())
                _feed(h, out)
                if out[2] or out[3]:
                    _feed(h, env.reset())
    finally:
        env.close()
    return h.hexdigest()[:16]


def policy_digest(policy: str, env_id: str, seed: int) -> str:
    """Digest of one whole evaluation episode's record (``train.evaluate.run_episode``)."""
    from train.evaluate import run_episode

    record = run_episode(policy, env_id, seed)
    record.pop("wall_s")
    h = hashlib.sha256()
    _feed(h, record)
    return h.hexdigest()[:16]


def digests(image: bool = False, steps: int = 80) -> dict[str, str]:
    import gymnasium as gym

    import coopmcl_env  # noqa: F401  (registers the ids)

    ids = sorted(e for e in gym.registry if e.startswith("CoopMCL-"))
    out = {env_id: env_digest(env_id, None, (0, 1, 2), steps) for env_id in ids}
    for policy, env_id, seed in POLICY_EPISODES:
        out[f"{policy}@{env_id}#{seed}"] = policy_digest(policy, env_id, seed)
    if image:
        for env_id in ids:
            out[f"{env_id}[image]"] = env_digest(env_id, {"cameras": {"mode": "image"}}, (0,), steps // 2)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m train.rollout_digest", description=__doc__)
    parser.add_argument("--image", action="store_true", help="also digest image-mode rollouts")
    parser.add_argument("--steps", type=int, default=80, help="random actions per seed (default 80)")
    parser.add_argument("--json", help="write the digests to this file")
    args = parser.parse_args(argv)
    if args.steps < 1 or not math.isfinite(args.steps):
        parser.error(f"--steps must be >= 1, got {args.steps}")
    out = digests(args.image, args.steps)
    width = max(map(len, out))
    for name, digest in out.items():
        print(f"{name:<{width}}  {digest}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
