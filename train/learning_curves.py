"""``coopmcl curves``: the learning curves of ``coopmcl train`` runs, as a PNG and a JSON.

Each run folder's held-out evaluations (``eval/evaluations.npz``: the success of every episode
at every evaluation; ``eval/episode_times.npz``: each episode's end time, the time to localize
or the time limit) give two curves against the decisions trained: the held-out success with its
Wilson interval, and the restricted mean time with its t interval. Runs written before the end
times were kept have the success curve only.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from train.evaluate import wilson_interval
from train.statistics import mean_ci


@dataclass(frozen=True)
class LearningCurve:
    """One run's held-out evaluations: per evaluation, the decisions trained, the success share
    and its interval, and (when recorded) the restricted mean time and its interval."""

    label: str
    decisions: list[int]
    episodes: int
    success: list[float]
    success_low: list[float]
    success_high: list[float]
    restricted_mean_s: list[float] | None
    restricted_low: list[float] | None
    restricted_high: list[float] | None

    @property
    def rise(self) -> float:
        """Final held-out success minus the first evaluation's (points of a share)."""
        return self.success[-1] - self.success[0]


def load_curve(run_dir: str | Path, label: str | None = None) -> LearningCurve:
    """The learning curve of the run in ``run_dir`` (an error naming the file if it has none)."""
    run = Path(run_dir)
    path = run / "eval" / "evaluations.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no held-out evaluations (train with --eval-freq > 0)")
    data = np.load(path)
    if "successes" not in data.files:
        raise ValueError(f"{path}: the evaluations carry no success flags (info['is_success'])")
    decisions = [int(t) for t in data["timesteps"]]
    successes = np.asarray(data["successes"], dtype=bool)
    n = successes.shape[1]
    intervals = [wilson_interval(int(row.sum()), n) for row in successes]
    times_path = run / "eval" / "episode_times.npz"
    means = lows = highs = None
    if times_path.is_file():
        times = np.load(times_path)
        by_step = dict(zip((int(t) for t in times["timesteps"]), np.asarray(times["times"], dtype=float), strict=True))
        if all(d in by_step for d in decisions):
            fits = [mean_ci(by_step[d]) for d in decisions]
            means = [f.estimate for f in fits]
            lows = [f.low for f in fits]
            highs = [f.high for f in fits]
    return LearningCurve(
        label=label or run.name,
        decisions=decisions,
        episodes=n,
        success=[float(row.mean()) for row in successes],
        success_low=[lo for lo, _ in intervals],
        success_high=[hi for _, hi in intervals],
        restricted_mean_s=means,
        restricted_low=lows,
        restricted_high=highs,
    )


def plot_curves(curves: list[LearningCurve], out: str | Path, title: str = "") -> Path:
    """Held-out success (left) and restricted mean time (right) against decisions, with bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    for curve in curves:
        x = np.asarray(curve.decisions) / 1000.0
        (line,) = left.plot(x, 100 * np.asarray(curve.success), marker="o", ms=3, label=curve.label)
        left.fill_between(x, 100 * np.asarray(curve.success_low), 100 * np.asarray(curve.success_high),
                          color=line.get_color(), alpha=0.15)
        if curve.restricted_mean_s is not None:
            right.plot(x, curve.restricted_mean_s, marker="o", ms=3, color=line.get_color(), label=curve.label)
            right.fill_between(x, curve.restricted_low, curve.restricted_high, color=line.get_color(), alpha=0.15)
    left.set(xlabel="decisions trained (thousands)", ylabel="held-out success (%)", ylim=(0, 102))
    right.set(xlabel="decisions trained (thousands)", ylabel="restricted mean time (s)")
    left.legend(fontsize=8, loc="lower right")
    for ax in (left, right):
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# ---------------------------------------------------------------------- command line
def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``curves`` on an argparse subparsers object; sets ``run``."""
    parser = subparsers.add_parser(
        "curves",
        help="learning curves (held-out success, restricted mean) of coopmcl train runs",
        description="Plot the held-out evaluations of one or more `coopmcl train` run folders against "
        "the decisions trained, and print each evaluation.",
    )
    parser.add_argument("runs", nargs="+", metavar="RUN[=LABEL]", help="run folder (optionally =its label)")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--json", default=None, help="also write the curves as JSON")
    parser.add_argument("--title", default="", help="figure title")
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    curves = []
    for item in args.runs:
        path, _, label = item.partition("=")
        curves.append(load_curve(path, label or None))
    for curve in curves:
        print(f"{curve.label}: {curve.episodes} held-out episodes per evaluation")
        rm = curve.restricted_mean_s or [None] * len(curve.decisions)
        for d, s, m in zip(curve.decisions, curve.success, rm, strict=True):
            tail = "" if m is None else f"  restricted mean {m:5.1f} s"
            print(f"  {d:>8,} decisions  success {100 * s:5.1f} %{tail}")
        print(f"  rise from the first evaluation: {100 * curve.rise:+.1f} points")
    print(f"wrote {plot_curves(curves, args.out, args.title)}")
    if args.json:
        Path(args.json).write_text(json.dumps([asdict(c) | {"rise": c.rise} for c in curves], indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
