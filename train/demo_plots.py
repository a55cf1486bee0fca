"""Figures of the demo: the world seen from above, and what the cameras saw."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap

from coopmcl_env.world.simulator import World
from filters.maps import OccupancyGrid
from filters.messages import LaserScan

CAMERA_COLOURS = ("tab:orange", "tab:purple", "tab:green", "tab:brown", "tab:pink", "tab:olive")


def draw_map(ax: plt.Axes, grid: OccupancyGrid) -> None:
    """Free white, unknown light grey, occupied black; world coordinates on the axes."""
    shade = np.where(grid.free, 0, np.where(grid.occupied, 2, 1))
    x0, y0 = grid.origin
    extent = (x0, x0 + grid.width_m, y0, y0 + grid.height_m)
    ax.imshow(
        shade,
        origin="lower",
        extent=extent,
        cmap=ListedColormap(["white", "#c8c8c8", "#202020"]),
        vmin=0,
        vmax=2,
        interpolation="nearest",
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_overview(
    path: Path,
    world: World,
    true_path: np.ndarray,
    odom_path: np.ndarray,
    people_tracks: np.ndarray,
    scans: list[tuple[np.ndarray, LaserScan]],
) -> None:
    grid = world.grid
    fig, ax = plt.subplots(figsize=(14, 14 * grid.height_m / grid.width_m + 1.2), dpi=110)
    draw_map(ax, grid)
    x0, y0 = grid.origin
    extent = (x0, x0 + grid.width_m, y0, y0 + grid.height_m)
    for i, (cid, camera) in enumerate(world.cameras.items()):
        colour = CAMERA_COLOURS[i % len(CAMERA_COLOURS)]
        region = np.ma.masked_where(~camera.visible_floor_region, np.ones(grid.shape))
        ax.imshow(
            region, origin="lower", extent=extent, cmap=ListedColormap([colour]), alpha=0.35, interpolation="nearest"
        )
        cx, cy, _ = camera.spec.position
        ax.plot(cx, cy, marker="s", color=colour, markersize=9, markeredgecolor="black")
        ax.annotate(
            f"{cid} (view)",
            (cx, cy),
            textcoords="offset points",
            xytext=(6, 6),
            color=colour,
            fontsize=10,
            fontweight="bold",
        )
    if len(people_tracks) and len(people_tracks[0]):
        tracks = np.stack([np.asarray(p, dtype=float) for p in people_tracks])
        for k in range(tracks.shape[1]):
            ax.plot(
                tracks[:, k, 0],
                tracks[:, k, 1],
                color="tab:green",
                lw=0.8,
                alpha=0.6,
                label="people" if k == 0 else None,
            )
    for j, (pose, scan) in enumerate(scans):
        angles = pose[2] + scan.angles
        hit = scan.ranges < scan.range_max
        ends = pose[:2] + scan.ranges[hit, None] * np.stack([np.cos(angles[hit]), np.sin(angles[hit])], -1)
        ax.scatter(
            ends[:, 0],
            ends[:, 1],
            s=3,
            color="tab:red",
            alpha=0.8,
            label="laser scans (from the true pose)" if j == 0 else None,
        )
        ax.plot(pose[0], pose[1], "o", color="tab:red", markersize=4)
    ax.plot(true_path[:, 0], true_path[:, 1], color="tab:blue", lw=2.2, label="true path")
    ax.plot(odom_path[:, 0], odom_path[:, 1], "--", color="black", lw=1.4, label="odometry (dead reckoning)")
    for name, (px, py, _) in world.scenario.places.items():
        ax.plot(px, py, "*", color="gold", markersize=16, markeredgecolor="black")
        ax.annotate(name, (px, py), textcoords="offset points", xytext=(7, -14), fontsize=13, fontweight="bold")
    ax.set_title(
        f"coopmcl demo — {world.scenario.name}: path {', '.join(world.scenario.places)}, {world.time:.1f} s simulated"
    )
    ax.legend(loc="upper left", fontsize=9, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def draw_camera_frames(path: Path, camera_id: str, frames: list[tuple[float, np.ndarray]]) -> None:
    """Up to three frames of one camera, side by side (BGR images shown as RGB)."""
    n = max(1, len(frames))
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), dpi=110, squeeze=False)
    for ax, (stamp, image) in zip(axes[0], frames, strict=False):
        ax.imshow(image[:, :, ::-1])
        ax.set_title(f"{camera_id} at t = {stamp:.1f} s")
        ax.axis("off")
    if not frames:
        axes[0, 0].text(0.5, 0.5, f"{camera_id}: the robot never came into view", ha="center", va="center")
        axes[0, 0].axis("off")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
