"""Figures of ``coopmcl reproduce``: the paper's Figure 10 and belief snapshots (Figures 5, 6, 8, 9)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from train.demo_plots import CAMERA_COLOURS, draw_map
from train.experiments import CONFIGURATIONS, robot_cameras, scenario_named
from train.statistics import mean_ci

COLOURS = {"laser-only": "tab:gray", "positive": "tab:blue", "positive-negative": "tab:red", "occluded": "tab:orange"}


def draw_figure10(path: Path, results: list[dict[str, Any]], report: dict[str, Any]) -> None:
    """Sample error against time per configuration: mean over runs and its 95 % t band."""
    fig, ax = plt.subplots(figsize=(9, 5.2), dpi=120)
    for name in report["configurations"]:
        runs = [r for r in results if r["configuration"] == name]
        detections = draw_sample_error_band(ax, runs, mean_ci, COLOURS.get(name), CONFIGURATIONS[name].label)
        if detections and name == "positive":
            ax.axvspan(min(detections), max(detections), color="tab:blue", alpha=0.07)
    finish_sample_error_figure(
        fig, ax, path, "Localization error on the built-in office (cf. the paper's Figure 10); bands: 95 % CI"
    )


def draw_sample_error_band(
    ax: plt.Axes, runs: list[dict[str, Any]], interval: Callable[[np.ndarray], Any], colour: str | None, label: str
) -> list[float]:
    """The runs' sample error against time (over their common length): the ``interval``'s
    estimate as a line and its bounds as a band; returns the runs' first detection times."""
    length = min(len(r["sample_error"]) for r in runs)
    times = np.asarray(runs[0]["times"][:length])
    errors = np.array([r["sample_error"][:length] for r in runs])
    bands = [interval(errors[:, k]) for k in range(length)]
    mean = np.array([b.estimate for b in bands])
    ax.plot(times, mean, color=colour, lw=2, label=f"{label} (n={len(runs)})")
    ax.fill_between(times, [b.low for b in bands], [b.high for b in bands], color=colour, alpha=0.2)
    return [r["first_detection_s"] for r in runs if r["first_detection_s"] is not None]


def finish_sample_error_figure(fig: plt.Figure, ax: plt.Axes, path: Path, title: str) -> None:
    """Label a sample-error-against-time figure, title it, save it to ``path`` and close it."""
    ax.set_xlabel("time [s]")
    ax.set_ylabel("sample error: mean distance of the samples from the true position [m]")
    ax.set_title(title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


PANELS = (
    ("laser-only", "start", "(a) belief at A from scratch (Fig. 5b)"),
    ("positive", "before_detection", "(b) positive only: before the detection at B (Fig. 6a)"),
    ("positive", "after_detection", "(c) positive only: after camera 1's detection (Fig. 6b)"),
    ("positive-negative", "after_negative", "(d) positive + negative: first negative update (Fig. 8a)"),
    ("positive-negative", "t20", "(e) positive + negative at 20 s (Fig. 8b)"),
    ("occluded", "t20", "(f) camera 1 occluded, at 20 s (Fig. 9b)"),
)


def draw_beliefs(path: Path, results: list[dict[str, Any]]) -> None:
    """Particle snapshots of the seed-0 runs, on the map with the cameras' views as the robot
    calibrated them."""
    scenario = scenario_named("office")
    models = robot_cameras("office")
    grid = scenario.grid
    fig, axes = plt.subplots(3, 2, figsize=(15, 3 * 15 / 2 * grid.height_m / grid.width_m + 1.5), dpi=100)
    x0, y0 = grid.origin
    extent = (x0, x0 + grid.width_m, y0, y0 + grid.height_m)
    from matplotlib.colors import ListedColormap

    for ax, (name, key, title) in zip(axes.flat, PANELS, strict=True):
        draw_map(ax, grid)
        for i, model in enumerate(models.values()):
            region = np.ma.masked_where(~model.visible_region, np.ones(grid.shape))
            ax.imshow(
                region,
                origin="lower",
                extent=extent,
                cmap=ListedColormap([CAMERA_COLOURS[i]]),
                alpha=0.3,
                interpolation="nearest",
            )
        run = next((r for r in results if r["configuration"] == name and key in r.get("snapshots", {})), None)
        ax.set_title(title, fontsize=10)
        if run is None:
            ax.text(0.5, 0.5, "not run", transform=ax.transAxes, ha="center")
            continue
        snap = run["snapshots"][key]
        poses = np.asarray(snap["poses"])
        weights = np.asarray(snap["weights"])
        size = 6 + 60 * weights / max(weights.max(), 1e-12)
        ax.scatter(poses[:, 0], poses[:, 1], s=size, color="tab:red", alpha=0.6, linewidths=0)
        tx, ty, tt = snap["truth"]
        ax.plot(tx, ty, marker=(3, 0, np.degrees(tt) - 90), color="tab:blue", markersize=12)
        ax.text(0.01, 0.02, f"t = {snap['t']:.1f} s", transform=ax.transAxes, fontsize=9)
        ax.set_xlabel("")
        ax.set_ylabel("")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
