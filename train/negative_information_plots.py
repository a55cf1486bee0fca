"""Figures of ``coopmcl study negative-information``: the gain per cell, the Figure 10 curves of
the cell closest to the paper's conditions, and the floors with their camera layouts."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap, TwoSlopeNorm

from coopmcl_env.world.scenario import load_scenario
from coopmcl_env.world.visibility import visible_floor_mask
from train.demo_plots import draw_map
from train.reproduce_plots import draw_sample_error_band, finish_sample_error_figure
from train.statistics import median_ci

MODE_STYLE = {
    "positive": ("tab:blue", "+ positive information (4.1)"),
    "positive-negative": ("tab:red", "+ positive and negative (4.2)"),
}
#: The gain's colour scale: log2 of the ratio, clipped to ±this (a halving is full red or blue).
GAIN_LOG2_RANGE = 1.0


def draw_gain(path: Path, document: dict[str, Any]) -> None:
    """Small multiples, one panel per floor: particle counts down, camera layouts across, each
    cell coloured by its gain (blue: positive + negative faster) and labelled with the gain, its
    interval and the lost-pose share."""
    cells = document["cells"]
    floors = list(dict.fromkeys(c["floor"] for c in cells))
    fig, axes = plt.subplots(1, len(floors), figsize=(4.8 * len(floors) + 1.0, 4.6), dpi=110, squeeze=False,
                             layout="constrained")
    norm = TwoSlopeNorm(vmin=-GAIN_LOG2_RANGE, vcenter=0.0, vmax=GAIN_LOG2_RANGE)
    image = None
    for ax, floor in zip(axes[0], floors, strict=True):
        mine = [c for c in cells if c["floor"] == floor]
        particles = sorted({c["particles"] for c in mine})
        cameras = sorted({c["cameras"] for c in mine})
        values = np.full((len(particles), len(cameras)), np.nan)
        for c in mine:
            gain = c["gain"]["estimate"]
            if gain is not None and gain > 0:
                values[particles.index(c["particles"]), cameras.index(c["cameras"])] = math.log2(gain)
        image = ax.imshow(np.clip(values, -GAIN_LOG2_RANGE, GAIN_LOG2_RANGE), cmap="RdBu_r", norm=norm,
                          origin="lower", aspect="auto")
        for c in mine:
            g = c["gain"]
            lost = c["true_pose_lost_share"]
            low = "?" if g["low"] is None else f"{g['low']:.2f}"
            high = "∞" if g["high"] is None else f"{g['high']:.2f}"
            estimate = "—" if g["estimate"] is None else f"{g['estimate']:.2f}"
            apart = g["high"] is not None and g["high"] < 1.0
            text = f"{estimate}{' *' if apart else ''}\n[{low}, {high}]\nlost {'—' if lost is None else f'{lost:.0%}'}"
            strong = g["estimate"] is not None and g["estimate"] > 0 and abs(math.log2(g["estimate"])) > 0.6
            ax.text(cameras.index(c["cameras"]), particles.index(c["particles"]), text, ha="center", va="center",
                    fontsize=8, color="white" if strong else "black")
        coverage = {c["cameras"]: c["coverage"] for c in mine}
        ax.set_xticks(range(len(cameras)), [f"{k} cameras\n{coverage[k]:.0%} seen" for k in cameras])
        ax.set_yticks(range(len(particles)), [str(n) for n in particles])
        ax.set_ylabel("particles")
        ax.set_title(floor, fontsize=11)
    if image is not None:
        bar = fig.colorbar(image, ax=axes[0].tolist(), shrink=0.85)
        ticks = np.linspace(-GAIN_LOG2_RANGE, GAIN_LOG2_RANGE, 5)
        bar.set_ticks(ticks, labels=[f"{2**t:.2g}" for t in ticks])
        bar.set_label("gain: restricted mean, + negative over positive")
    fig.suptitle("Negative information: gain in time to stay below 0.5 m (* interval below 1); "
                 "lost: no particle within 0.5 m at the first negative update", fontsize=10)
    fig.savefig(path)
    plt.close(fig)


def draw_figure10(path: Path, results: list[dict[str, Any]], document: dict[str, Any]) -> None:
    """The sample error against time in the cell closest to the paper's conditions, per mode:
    the median over the runs and its distribution-free 95 % interval."""
    from train.negative_information import paper_cell

    cell = paper_cell(document["cells"])
    if cell is None:
        return
    fig, ax = plt.subplots(figsize=(9, 5.2), dpi=120)
    for mode, (colour, label) in MODE_STYLE.items():
        runs = [r for r in results if r["floor"] == cell["floor"] and r["cameras"] == cell["cameras"]
                and r["particles"] == cell["particles"] and r["mode"] == mode]
        if not runs:
            continue
        detections = draw_sample_error_band(ax, runs, median_ci, colour, label)
        if detections and mode == "positive":
            ax.axvspan(min(detections), max(detections), color=colour, alpha=0.07, label="first detections")
    title = (f"{cell['floor']}, {cell['particles']} particles, {cell['cameras']} cameras "
             "(cf. the paper's Figure 10); median and 95 % interval")
    finish_sample_error_figure(fig, ax, path, title)


CAMERA_COLOURS = ("tab:orange", "tab:purple", "tab:green", "tab:brown", "tab:pink", "tab:olive", "tab:cyan",
                  "tab:gray")


def draw_floors(path: Path, layouts: Sequence[Any]) -> None:
    """Each floor's largest layout: the map, every camera's view of the floor and the path; a
    camera's number tells which layouts hold it (the first k are the k-camera layout)."""
    largest: dict[str, Any] = {}
    for layout in layouts:
        if layout.floor not in largest or layout.cameras > largest[layout.floor].cameras:
            largest[layout.floor] = layout
    if not largest:
        return
    fig, axes = plt.subplots(len(largest), 1, figsize=(11, 4.2 * len(largest)), dpi=100, squeeze=False)
    for ax, layout in zip(axes[:, 0], largest.values(), strict=True):
        scenario = load_scenario(layout.scenario_file)
        grid = scenario.grid
        draw_map(ax, grid)
        x0, y0 = grid.origin
        extent = (x0, x0 + grid.width_m, y0, y0 + grid.height_m)
        for k, mount in enumerate(scenario.cameras):
            view = visible_floor_mask(mount.camera(), grid)
            colour = CAMERA_COLOURS[k % len(CAMERA_COLOURS)]
            ax.imshow(np.ma.masked_where(~view, np.ones(grid.shape)), origin="lower", extent=extent,
                      cmap=ListedColormap([colour]), alpha=0.35, interpolation="nearest")
            ax.plot(mount.position[0], mount.position[1], marker="s", color=colour, markersize=7)
            ax.annotate(str(k + 1), mount.position[:2], xytext=(4, 4), textcoords="offset points", fontsize=9)
        route = scenario.path_points(next(iter(scenario.paths)))
        ax.plot(route[:, 0], route[:, 1], color="tab:blue", lw=1.5, ls="--")
        for name in ("A", "B", "C"):
            if name in scenario.places:
                px, py, _ = scenario.places[name]
                ax.plot(px, py, "o", color="tab:blue", markersize=5)
                ax.annotate(name, (px, py), xytext=(3, -11), textcoords="offset points", fontsize=10)
        ax.set_title(f"{layout.floor}: {layout.cameras} cameras ({layout.coverage:.0%} of the free floor seen)",
                     fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
