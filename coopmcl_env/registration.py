"""The registered environment ids, as keyword data (Minigrid's pattern): a variant is a config,
not a class. Every ``kwargs`` is plain JSON, so ``env.spec.to_json()`` round-trips.

Registration runs on ``import coopmcl_env`` and is idempotent; users write
``gym.make("coopmcl_env:CoopMCL-Localize-v0")``, which imports the package first — also in a
fresh ``spawn``/``forkserver`` child (SB3's ``SubprocVecEnv``, Gymnasium's ``AsyncVectorEnv``).
Each variant's config is registered as ``kwargs={"variant": {...}}``, not as ``config``: Gymnasium
merges ``gym.make(id, **kwargs)`` into the spec's kwargs *shallowly*, so a user's
``config={...}`` would silently replace the variant's own config (``-LaserOnly-v0`` would get its
cameras back). The env merges ``default_config()`` ← ``variant`` ← ``config`` instead.

Every id also has a ``vector_entry_point``, the native vector env
(:class:`coopmcl_env.envs.vector.CoopMCLVectorEnv`), which gets the same ``variant``:
``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point", config=...)``. As
Gymnasium does for any id with one, ``gym.make_vec`` without a ``vectorization_mode`` now picks
it too; ``vectorization_mode="sync"`` or ``"async"`` still wrap N single envs.

The time limit is part of the config (``time_limit``, seconds) and enforced by the env itself, so
no ``max_episode_steps`` (a second, step-counted limit) is registered.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

LOCALIZE = "coopmcl_env.envs.localize:LocalizeEnv"
CALIBRATE = "coopmcl_env.envs.calibrate:CalibrateEnv"
#: entry point → the vector entry point that builds N of that env (same variant handling).
VECTOR_ENTRY_POINTS: dict[str, str] = {
    LOCALIZE: "coopmcl_env.envs.vector:make_localize_vector_env",
    CALIBRATE: "coopmcl_env.envs.vector:make_calibrate_vector_env",
}

#: id → (entry point, config). The paper's Section 4 experiments are the Localize variants.
ENV_SPECS: dict[str, tuple[str, dict[str, Any]]] = {
    "CoopMCL-Localize-v0": (LOCALIZE, {}),
    "CoopMCL-Localize-LaserOnly-v0": (LOCALIZE, {"cameras": {"enabled": False}}),
    "CoopMCL-Localize-Positive-v0": (LOCALIZE, {"cameras": {"enabled": True, "positive": True, "negative": False}}),
    "CoopMCL-Localize-PositiveNegative-v0": (
        LOCALIZE,
        {"cameras": {"enabled": True, "positive": True, "negative": True}, "world": {"occluders": False}},
    ),
    "CoopMCL-Localize-Occluded-v0": (
        LOCALIZE,
        {
            "cameras": {"enabled": True, "positive": True, "negative": True, "occlusion": True},
            "world": {"occluders": True},
        },
    ),
    # Goal-level actions: one decision drives a metre (coopmcl_env.envs.actions.RelativeGoalAction),
    # seen through the compact robot-centred observation a small network learns from.
    "CoopMCL-Localize-Goal-v0": (LOCALIZE, {"action": {"type": "goal"}, "observation": {"type": "hypotheses"}}),
    # A depth camera's range sensor instead of the 180° laser: a Kinect-class camera's image rows
    # read as one scan (as ROS's depthimage_to_laserscan does): 60° wide, 5 m deep, 64 rays, of
    # which the filter weighs 32. Narrow and short, so that the first scans settle the pose less
    # often and where the robot drives and looks counts for more. Cameras as in the default.
    "CoopMCL-Localize-Depth-v0": (
        LOCALIZE,
        {"range_sensor": {"fov_deg": 60.0, "range_m": 5.0, "rays": 64}, "laser_beams": 32},
    ),
    # A camera network (or a laser) that can be wrong: each episode draws one fault from its seed
    # (coopmcl_env.world.faults: a camera moved, false detections, dropped frames, latency jitter,
    # a camera clock offset or a laser blackout), its onset in the first 20 s, reported in
    # info["fault"]. Cameras and filter as in the default.
    "CoopMCL-Localize-Faulty-v0": (LOCALIZE, {"world": {"faults": {"draw_one_per_episode": True}}}),
    "CoopMCL-Calibrate-v0": (CALIBRATE, {}),
}


def register_envs() -> None:
    """Register every id of :data:`ENV_SPECS` that is not registered yet."""
    for env_id, (entry_point, config) in ENV_SPECS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=entry_point,
            vector_entry_point=VECTOR_ENTRY_POINTS[entry_point],
            kwargs={"variant": config},
        )


def check_config(env_id: str, config: dict[str, Any] | None) -> dict[str, Any]:
    """The full config ``env_id`` would run with ``config``, without building the env; a
    ``ValueError`` naming the bad key (with the closest valid one) otherwise — so that a job can
    refuse a bad config before it starts any worker."""
    import importlib

    entry_point, variant = ENV_SPECS[env_id]
    module, name = entry_point.split(":")
    return getattr(importlib.import_module(module), name).configure(config, variant)
