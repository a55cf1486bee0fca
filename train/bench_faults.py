"""``coopmcl bench faults``: how the robot's localization survives each fault of the world, with
the camera defence (``filter.camera_defence``) on and off, on paired seeds.

Two experiments per fault kind (``coopmcl_env.world.faults``), ``runs`` seeds each:

* tracking: the robot starts at the office's place A knowing its pose (position tracking) and
  the path-follower drives the named path; the fault strikes :data:`FAULT_AT_S` seconds in, at
  camera 1 (the camera the path passes), with parameters drawn from the seed in the Faulty
  variant's ranges. A run *stays localized* when its estimate (weighted mean) is never more than
  :data:`LOCALIZED_M` from the truth for longer than :data:`RECOVERY_S` and is within it at the
  end; its recovery time is its longest stretch beyond :data:`LOCALIZED_M`. With a moved camera
  and the defence on, the time from the robot first entering the moved camera's true view to its
  quarantine is measured, and — after the drive, if the camera is quarantined — the robot
  zig-zags through the camera's view until the online re-calibration re-admits it; the new
  model's floor RMS against the moved camera is scored;
* global localization: ``coopmcl evaluate``'s episode of the path-follower from an unknown pose
  under the same fault (onset at :data:`FAULT_AT_S`), success as the env scores it.

The truth is read here only to score.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from typing import Any

import numpy as np

from train.reporting import format_table, machine_info

#: When (s) the fault strikes, from the start of a run.
FAULT_AT_S = 5.0
#: The tracking runs' length (s): from A past camera 1's view, well into the corridor.
TRACKING_S = 60.0
#: A run is localized while its estimate is within this (m) of the truth …
LOCALIZED_M = 0.5
#: … or back within it in this many seconds.
RECOVERY_S = 10.0
#: The camera every camera fault strikes: the one the office's path passes.
FAULTED_CAMERA = "cam1"
#: The longest (s) the zig-zag after a tracking run drives for the online re-calibration.
RECALIBRATION_LIMIT_S = 300.0
#: The share of runs that must stay localized, per fault kind.
TARGET_STAYED = 0.95
#: Initial belief of the tracking runs (the start pose known to a few centimetres).
START_STD = (0.05, 0.05, math.radians(2.0))


def fault_parameters(kind: str, seed: int) -> dict[str, Any]:
    """The ``world.faults`` entry of one run: a fault of ``kind`` at :data:`FAULTED_CAMERA` from
    :data:`FAULT_AT_S`, its parameters drawn from ``seed`` as the Faulty variant draws them."""
    from coopmcl_env.world.faults import draw_fault_of_kind

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x6661]))
    camera = None if kind == "laser_blackout" else FAULTED_CAMERA
    fault = draw_fault_of_kind(kind, rng, camera, FAULT_AT_S)
    return {name: value for name, value in dataclasses.asdict(fault).items() if name != "camera" or camera}


def parse_kinds(text: str) -> tuple[str, ...]:
    """The fault kinds of a comma-separated list (``"laser_blackout,clock_offset"``), in the
    order given, each once; ``ValueError`` naming an unknown one and the valid kinds."""
    from coopmcl_env.world.faults import FAULT_KINDS

    kinds = tuple(dict.fromkeys(part.strip() for part in text.split(",") if part.strip()))
    if not kinds:
        raise ValueError(f"no fault kind given in {text!r}; the kinds are {', '.join(FAULT_KINDS)}")
    unknown = [kind for kind in kinds if kind not in FAULT_KINDS]
    if unknown:
        raise ValueError(f"unknown fault kind {unknown[0]!r}; the kinds are {', '.join(FAULT_KINDS)}")
    return kinds


def _config(kind: str, seed: int, defence: bool, time_limit: float) -> dict[str, Any]:
    return {"time_limit": time_limit, "world": {"faults": {kind: fault_parameters(kind, seed)}},
            "filter": {"camera_defence": defence}}


# ---------------------------------------------------------------------- tracking
def tracking_run(kind: str, seed: int, defence: bool, duration: float = TRACKING_S) -> dict[str, Any]:
    """One tracking run (see the module docstring): whether it stayed localized, its recovery
    time, and for a moved camera with the defence on the quarantine delay and the re-calibration."""
    import gymnasium as gym

    import coopmcl_env  # noqa: F401  (registers the ids)
    from agents.base import make_policy

    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config=_config(kind, seed, defence, duration + 1.0)).unwrapped
    try:
        start = env.scenario.places["A"]
        obs, _ = env.reset(seed=seed, options={"pose": list(start)})
        env.filter.reset_tracking(env.world.true_pose, np.square(START_STD), env.filter_rng)
        env.robot.clear()
        policy = make_policy("path-follower", env)
        policy.reset(seed)
        view = _moved_view(env, kind)
        entered = quarantined = None
        times, errors = [], []
        while env.world.time < duration - 1e-9:
            obs, _, _, _, info = env.step(policy.act(obs, env.robot_state()))
            t = float(info["time_s"])
            times.append(t)
            errors.append(float(info["pose_error_m"]))
            if (view is not None and entered is None and t >= FAULT_AT_S
                    and _inside(view, env.scenario.grid, env.world.true_pose)):
                entered = t
            if quarantined is None and FAULTED_CAMERA in info.get("quarantined_cameras", ()):
                quarantined = t
        record = {"kind": kind, "seed": seed, "defence": defence, **_localized(np.array(times), np.array(errors))}
        if kind == "camera_moved" and defence:
            record["entered_view_s"] = entered
            record["quarantine_s"] = (quarantined - entered if quarantined is not None and entered is not None
                                      and quarantined >= entered else None)
            record["quarantined_before_view"] = quarantined is not None and (entered is None or quarantined < entered)
            record.update(_recalibrate(env, seed))
        return record
    finally:
        env.close()


def _localized(times: np.ndarray, errors: np.ndarray) -> dict[str, Any]:
    """Whether the run stayed localized after the fault, and its longest excursion (s)."""
    after = times >= FAULT_AT_S - 1e-9
    t, bad = times[after], errors[after] > LOCALIZED_M
    longest, began = 0.0, None
    for ti, b in zip(t, bad, strict=True):
        if b and began is None:
            began = ti
        elif not b and began is not None:
            longest, began = max(longest, ti - began), None
    if began is not None:
        longest = max(longest, float(t[-1]) - began + 1e-9)
    ended_ok = bool(t.size) and not bool(bad[-1])
    return {"stayed_localized": ended_ok and longest <= RECOVERY_S, "excursion_s": float(longest),
            "max_error_m": float(errors[after].max()) if after.any() else 0.0}


def _moved_camera(env: Any) -> Any:
    """Truth: the faulted camera as it hangs after the move (a :class:`TsaiCamera`), or None."""
    faults = env.world.faults
    moved = None if faults is None else faults.faults.get("camera_moved")
    if moved is None:
        return None
    spec = env.world.cameras[moved.camera].spec
    x, y, z = spec.position
    dx, dy = moved.offset_m
    turned = spec.yaw + math.radians(moved.rotation_deg)
    moved_spec = dataclasses.replace(spec, position=(x + dx, y + dy, z), yaw=turned)
    return moved_spec.camera()


def _moved_view(env: Any, kind: str) -> np.ndarray | None:
    """Truth: the floor the moved camera sees the marker on, or None for other faults."""
    if kind != "camera_moved":
        return None
    from coopmcl_env.world.visibility import visible_floor_mask

    camera = _moved_camera(env)
    return visible_floor_mask(camera, env.scenario.grid, env.robot.cameras[FAULTED_CAMERA].marker_height)


def _inside(mask: np.ndarray, grid: Any, pose: np.ndarray) -> bool:
    """Truth: whether the robot's true position is on the floor ``mask`` (of ``grid``'s shape)."""
    row, col = (int(v) for v in grid.world_to_cell(np.asarray(pose[:2], dtype=np.float64)))
    return 0 <= row < mask.shape[0] and 0 <= col < mask.shape[1] and bool(mask[row, col])


def _recalibrate(env: Any, seed: int) -> dict[str, Any]:
    """After the drive: if the moved camera is quarantined, zig-zag through its calibrated view
    (laser shield on) until the online re-calibration re-admits it; the new model's floor RMS
    against the moved camera (truth)."""
    from coopmcl_env.calibration_runs import score_camera
    from filters.navigation.shield import LaserShield
    from filters.navigation.zigzag import ZigZagCalibrator

    robot = env.robot
    health = robot.health
    record = health.records[FAULTED_CAMERA]
    out: dict[str, Any] = {"recalibrated": record.recalibrations > 0, "recalibration_s": None, "floor_rms_m": None}
    if record.quarantined and record.collector is not None:
        grid = env.scenario.grid
        path = np.asarray(env.scenario.path_points(next(iter(env.scenario.paths))), dtype=np.float64)
        zigzag = ZigZagCalibrator(grid, approach_path=path, collector=record.collector)
        shield = LaserShield(radius=env.world.config.robot.radius)
        slot = robot.camera_ids.index(FAULTED_CAMERA)
        began = env.world.time
        detected = False
        while record.quarantined and env.world.time - began < RECALIBRATION_LIMIT_S:
            if zigzag.collector is not record.collector:  # refused pairs: a fresh collector
                zigzag = ZigZagCalibrator(grid, approach_path=path, collector=record.collector)
            v, w = zigzag.command(env.filter.estimate().mean, detected)
            scans = robot.recent_scans
            if scans and not bool(shield.safe([[v, w]], list(scans))[0]):
                v, w = 0.0, math.copysign(0.6, shield.open_side(scans[-1]))
            robot.new_step()
            robot.receive(env.world.step(v, w).messages)
            detected = bool(robot.frame_now[slot] and robot.detected[slot])
        if not record.quarantined:
            out["recalibrated"] = True
            out["recalibration_s"] = env.world.time - began
    if out["recalibrated"]:
        model = robot.cameras[FAULTED_CAMERA]
        score = score_camera(model, _moved_camera(env), env.scenario.grid, model.marker_height)
        out["floor_rms_m"] = score["floor_rms_m"]
    return out


# ---------------------------------------------------------------------- global localization
def global_run(kind: str, seed: int, defence: bool, policy: str = "path-follower") -> dict[str, Any]:
    """One global-localization episode under the fault: whether it localized, and when."""
    from train.evaluate import run_episode

    record = run_episode(policy, "CoopMCL-Localize-v0", seed, _config(kind, seed, defence, 60.0))
    return {"kind": kind, "seed": seed, "defence": defence, "success": record["success"],
            "time_s": record["time_to_success_s"]}


# ---------------------------------------------------------------------- the report
def _median(values: list[float]) -> float | None:
    return float(statistics.median(values)) if values else None


def bench_faults_report(runs: int = 50, kinds: tuple[str, ...] | None = None, seed: int = 0,
                        global_runs: bool = True) -> dict[str, Any]:
    """Every fault kind's tracking and global-localization runs, defence on and off (paired seeds)."""
    from coopmcl_env.world.faults import FAULT_KINDS

    started = time.perf_counter()
    faults: dict[str, Any] = {}
    targets: dict[str, Any] = {}
    for kind in kinds or FAULT_KINDS:
        seeds = range(seed, seed + runs)
        track = {d: [tracking_run(kind, s, d) for s in seeds] for d in (True, False)}
        entry: dict[str, Any] = {
            "runs": runs,
            "stayed_localized": {("on" if d else "off"): sum(r["stayed_localized"] for r in rs) / runs
                                 for d, rs in track.items()},
            "recovery_s": _median([r["excursion_s"] for r in track[True] if r["excursion_s"] > 0]),
            "recovery_s_off": _median([r["excursion_s"] for r in track[False] if r["excursion_s"] > 0]),
            "max_error_m": {("on" if d else "off"): _median([r["max_error_m"] for r in rs]) for d, rs in track.items()},
        }
        if kind == "camera_moved":
            delays = [r["quarantine_s"] for r in track[True] if r["quarantine_s"] is not None]
            rms = [r["floor_rms_m"] for r in track[True] if r["floor_rms_m"] is not None]
            entry["quarantine_s"] = _median(delays)
            entry["quarantined"] = len(delays)
            entry["entered_view"] = sum(r["entered_view_s"] is not None for r in track[True])
            entry["recalibrated"] = sum(bool(r["recalibrated"]) for r in track[True])
            entry["recalibration_floor_rms_m"] = _median(rms)
            entry["recalibration_s"] = _median([r["recalibration_s"] for r in track[True]
                                                if r["recalibration_s"] is not None])
        if global_runs:
            found = {d: [global_run(kind, s, d) for s in seeds] for d in (True, False)}
            entry["global_success"] = {("on" if d else "off"): sum(r["success"] for r in rs) / runs
                                       for d, rs in found.items()}
        faults[kind] = entry
        measured = entry["stayed_localized"]["on"]
        targets[f"{kind}_stayed_localized"] = {"measured": measured, "target": TARGET_STAYED,
                                               "met": measured >= TARGET_STAYED}
    return {"suite": "faults", "machine": machine_info(), "affinity": "all cores", "runs": runs,
            "faults": faults, "targets": targets, "wall_s": round(time.perf_counter() - started, 1)}


def format_report(report: dict[str, Any]) -> str:
    """The report as a table, one row per fault kind, and the targets."""

    def share(x: float | None) -> str:
        return "" if x is None else f"{100 * x:.0f} %"

    def seconds(x: float | None) -> str:
        return "" if x is None else f"{x:.1f}"

    rows = []
    for kind, e in report["faults"].items():
        glob = e.get("global_success", {})
        rows.append({
            "fault": kind,
            "runs": e["runs"],
            "stayed on": share(e["stayed_localized"]["on"]),
            "stayed off": share(e["stayed_localized"]["off"]),
            "recovery s on/off": f"{seconds(e['recovery_s']) or '-'} / {seconds(e['recovery_s_off']) or '-'}",
            "global on": share(glob.get("on")),
            "global off": share(glob.get("off")),
            "quarantine s": seconds(e.get("quarantine_s")),
            "recal. RMS cm": "" if e.get("recalibration_floor_rms_m") is None
            else f"{100 * e['recalibration_floor_rms_m']:.1f}",
        })
    table = format_table(rows, ("fault", "runs", "stayed on", "stayed off", "recovery s on/off", "global on",
                                "global off", "quarantine s", "recal. RMS cm"))
    lines = [f"{name}: {100 * t['measured']:.0f} % (target >= {100 * t['target']:.0f} %) "
             f"{'met' if t['met'] else 'NOT met'}" for name, t in report["targets"].items()]
    moved = report["faults"].get("camera_moved")
    if moved is not None:
        lines.append(f"camera_moved: quarantined in {moved['quarantined']} of {moved['entered_view']} runs that "
                     f"entered the moved view; re-calibrated in {moved['recalibrated']}")
    return table + "\n" + "\n".join(lines)
