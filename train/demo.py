"""``coopmcl demo``: the simulated world at a glance.

Drives the robot along the scenario's path (A → B → C on the built-in office) with people
walking, steering on the *true* pose (this job shows the world, not the estimator), and writes:

* ``overview.png``: the map, each camera's visible floor, the people's tracks, the true path
  and the odometry path (dead reckoning anchored at the start pose: it drifts), and a few laser
  scans drawn from the true pose;
* ``camera_<id>.png``: for each camera, three frames of the robot's pass through its view;
* ``demo.json``: the figures (duration, distance, collisions, odometry drift, frames with the
  robot in view per camera).

With ``--video [DIR]`` and/or ``--mcap [DIR]`` (default DIR: ``--out``) it also records an episode
of the env ``--env`` (image-mode cameras) in which the ``path-follower`` policy drives the same
path from its belief, localizing on the way: ``demo.mp4`` (the env's rendered frames) and
``demo.mcap`` (Foxglove: map, poses, particles, scans, camera images and detections, rewards).
That episode runs to the time limit or the path's end, not only until the robot is localized.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from coopmcl_env.assets import map_path
from coopmcl_env.world.scenario import scenario_for_map
from coopmcl_env.world.simulator import World, WorldConfig
from filters.geometry import compose
from filters.messages import CameraFrame, LaserScan
from filters.navigation.pursuit import PurePursuit


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="drive the scenario's path and draw the simulated world")
    parser.add_argument("--map", default="office", help="built-in map name or map_server YAML (default: office)")
    parser.add_argument("--path", default="paper", help="the scenario path to drive (default: paper, A→B→C)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    parser.add_argument("--time-limit", type=float, default=120.0, help="seconds of simulated time at most")
    parser.add_argument(
        "--video", nargs="?", const="", default=None, metavar="DIR",
        help="also record an env episode of the drive as demo.mp4 into DIR (default: --out)",
    )
    parser.add_argument(
        "--mcap", nargs="?", const="", default=None, metavar="DIR",
        help="also record that episode as a Foxglove MCAP, demo.mcap, into DIR (default: --out)",
    )
    parser.add_argument(
        "--env", default="CoopMCL-Localize-v0", help="the env of the recorded episode (default: CoopMCL-Localize-v0)"
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise SystemExit(f"--time-limit must be > 0 seconds, got {args.time_limit}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".write-test").write_text("")
        (out / ".write-test").unlink()
    except OSError as exc:
        raise SystemExit(f"--out {out}: cannot write there ({exc.strerror})") from exc
    summary = run_demo(map_path(args.map), args.path, args.seed, out, args.time_limit)
    if args.video is not None or args.mcap is not None:
        from train.jobs import writable_dir

        video = None if args.video is None else writable_dir(args.video or out, "--video")
        mcap = None if args.mcap is None else writable_dir(args.mcap or out, "--mcap")
        summary["recorded_episode"] = record_episode(
            args.env, args.map, args.path, args.seed, args.time_limit, video, mcap
        )
        (out / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0


class _WholeDrive(gym.Wrapper):
    """The episode goes on after the robot is localized, to the time limit (a demo drive)."""

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        at_limit = float(info["time_s"]) >= float(self.env.unwrapped.config["time_limit"]) - 1e-9
        return obs, reward, False, truncated or (terminated and at_limit), info


def record_episode(
    env_id: str, map_name: str, path_name: str, seed: int, time_limit: float, video: Path | None, mcap: Path | None
) -> dict[str, Any]:
    """One env episode of ``path-follower`` driving ``path_name``, recorded; its figures."""
    from agents.base import make_policy
    from coopmcl_env.recording import RecordEpisodes

    config = {"map": map_name, "time_limit": time_limit, "cameras": {"mode": "image"}}
    try:
        env: gym.Env = gym.make(f"coopmcl_env:{env_id}", config=config, render_mode="rgb_array")
    except (ValueError, gym.error.Error) as exc:
        raise SystemExit(f"--env {env_id}: {exc}") from exc
    recorder = RecordEpisodes(_WholeDrive(env), video, mcap, name="demo")
    started = time.perf_counter()
    localized_at = None
    try:
        policy = make_policy("path-follower", recorder, path=path_name)
        obs, info = recorder.reset(seed=seed)
        policy.reset(seed)
        base = recorder.unwrapped
        done = False
        while not done:
            obs, _, terminated, truncated, info = recorder.step(policy.act(obs, base.robot_state()))
            if localized_at is None and info["is_success"]:
                localized_at = float(info["time_s"])
            done = terminated or truncated
    finally:
        recorder.close()
    cost = recorder.costs[-1]
    return {
        "env": env_id,
        "policy": "path-follower",
        "duration_s": round(float(info["time_s"]), 3),
        "localized_at_s": localized_at,
        "final_pose_error_m": round(float(info["pose_error_m"]), 3),
        "wall_s": round(time.perf_counter() - started, 2),
        **cost.as_dict(),
    }


def run_demo(map_yaml: Path, path_name: str, seed: int, out: Path, time_limit: float) -> dict:
    scenario = scenario_for_map(map_yaml, seed=seed)
    if path_name not in scenario.paths:
        raise SystemExit(f"--path {path_name!r}: scenario {scenario.name!r} has paths {sorted(scenario.paths)}")
    world = World(scenario, WorldConfig(camera_mode="image"))
    rng = np.random.default_rng(seed)
    waypoints = scenario.path_points(path_name)
    start = _start_pose(scenario, path_name, waypoints)
    world.reset(rng, start)
    steer = PurePursuit(waypoints, speed=world.config.robot.default_speed)

    true_path, odom_path, people_tracks = [world.true_pose], [start.copy()], []
    scans: list[tuple[np.ndarray, LaserScan]] = []
    camera_frames: dict[str, list[tuple[float, np.ndarray]]] = {cid: [] for cid in world.cameras}
    frames_in_view = dict.fromkeys(world.cameras, 0)
    collisions = 0
    next_scan_plot = 0.0
    while world.time < time_limit and not steer.done(world.true_pose):
        v, w = steer.command(world.true_pose)
        step = world.step(v, w)
        collisions += int(step.collided)
        true_path.append(world.true_pose)
        odom_path.append(compose(start, world.odometry_pose))
        people_tracks.append(world.people_state()[0])
        for message in step.messages:
            if isinstance(message, LaserScan) and message.stamp >= next_scan_plot:
                scans.append((world.true_pose, message))
                next_scan_plot = message.stamp + 12.0
            elif isinstance(message, CameraFrame) and _robot_was_in_view(world, message):
                frames_in_view[message.camera_id] += 1
                camera_frames[message.camera_id].append((message.stamp, message.image))

    true_path, odom_path = np.array(true_path), np.array(odom_path)
    distance = float(np.sum(np.hypot(*np.diff(true_path[:, :2], axis=0).T)))
    drift = float(np.hypot(*(true_path[-1, :2] - odom_path[-1, :2])))
    summary = {
        "map": str(map_yaml),
        "scenario": scenario.name,
        "path": path_name,
        "seed": seed,
        "duration_s": round(world.time, 3),
        "distance_m": round(distance, 3),
        "reached_goal": bool(steer.done(world.true_pose)),
        "collisions": collisions,
        "odometry_drift_m": round(drift, 3),
        "frames_with_robot_in_view": frames_in_view,
        "files": ["overview.png"] + [f"camera_{cid}.png" for cid in world.cameras],
    }
    from train.demo_plots import draw_camera_frames, draw_overview

    draw_overview(out / "overview.png", world, true_path, odom_path, np.array(people_tracks, dtype=object), scans)
    for cid, frames in camera_frames.items():
        # three frames spread over the pass through the view: entering, crossing, leaving
        picks = sorted({round(k) for k in np.linspace(0, len(frames) - 1, 3)}) if frames else []
        draw_camera_frames(out / f"camera_{cid}.png", cid, [frames[k] for k in picks])
    (out / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _start_pose(scenario, path_name: str, waypoints: np.ndarray) -> np.ndarray:
    first = scenario.paths[path_name][0]
    if isinstance(first, str):
        return np.asarray(scenario.places[first], dtype=np.float64)
    heading = math.atan2(*(waypoints[1] - waypoints[0])[::-1]) if len(waypoints) > 1 else 0.0
    return np.array([waypoints[0][0], waypoints[0][1], heading])


def _robot_was_in_view(world: World, frame: CameraFrame) -> bool:
    """Scoring helper: was the marker visible when the frame was taken? The world keeps only the
    current pose, so this asks about the current one, one latency later (good enough to pick
    frames for a picture)."""
    return world.marker_in_view(frame.camera_id)
