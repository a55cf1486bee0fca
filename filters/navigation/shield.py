"""The reactive safety layer: which (v, ω) commands would bring the robot (a disc) within a margin
of a point of the *current laser scan* within a short horizon. It needs no pose at all, so it
protects a robot whose belief is still wrong; every belief-driven driver goes through it (a
collision it could have avoided is one the scan showed coming)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.messages import LaserScan


@dataclass
class LaserShield:
    """Collision check of (v, ω) commands against the latest scan (robot frame, no pose needed).

    A command is unsafe when the robot, driving it for ``horizon`` seconds (sampled every
    ``sample_s``), would come within ``radius + margin`` of a scan point. Turning in place
    cannot bring a disc closer to a wall, so it is always allowed; when the robot is already too
    close, only commands that bring it no closer to the nearest point (or turn in place) pass.
    Returns from inside the robot's own body (under half its radius) are ignored.
    """

    radius: float = 0.25
    margin: float = 0.04
    horizon: float = 1.0
    sample_s: float = 0.1
    max_points: float = 3.0

    def points(self, scans: LaserScan | Sequence[LaserScan | None] | None) -> NDArray[np.float64]:
        """(P, 2) returns within ``max_points`` m of one scan or of several recent ones, in the
        robot frame (a few ticks of scans together: a person right at the robot flickers in and
        out of a single scan)."""
        if scans is None:
            return np.zeros((0, 2))
        if isinstance(scans, LaserScan):
            scans = [scans]
        out = [np.zeros((0, 2))]
        for scan in scans:
            if scan is None:
                continue
            r = denoised_ranges(scan)
            a = scan.angle_min + scan.angle_increment * np.arange(r.size)
            # Returns from within half the robot's radius come from inside its own body: sensor
            # artefacts, not obstacles. Kept, a stray 1 cm reading became the distance "not to get
            # closer than" and cleared a command that drove into the wall beside it.
            keep = np.isfinite(r) & (r < min(scan.range_max - 1e-6, self.max_points)) & (r >= 0.5 * self.radius)
            out.append(np.stack([r[keep] * np.cos(a[keep]), r[keep] * np.sin(a[keep])], axis=1))
        return np.concatenate(out)

    def safe(self, commands: ArrayLike, scan: LaserScan | Sequence[LaserScan | None] | None) -> NDArray[np.bool_]:
        """(K,) whether each (v, ω) of ``commands`` (K, 2) is safe against the scan(s)."""
        return self.safe_among(commands, self.points(scan))

    def safe_among(self, commands: ArrayLike, pts: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(K,) whether each (v, ω) of ``commands`` (K, 2) is safe against the robot-frame points
        ``pts`` (P, 2) of :meth:`points` (for a caller that keeps each scan's points)."""
        cmd = np.atleast_2d(np.asarray(commands, dtype=np.float64))
        if pts.shape[0] == 0:
            return np.ones(cmd.shape[0], dtype=bool)
        t = np.arange(1, round(self.horizon / self.sample_s) + 1) * self.sample_s  # (T,)
        v, w = cmd[:, :1], cmd[:, 1:]
        th = w * t  # (K, T)
        small = np.abs(w) < 1e-6
        safe_w = np.where(small, 1.0, w)
        x = np.where(small, v * t, v / safe_w * np.sin(th))
        y = np.where(small, 0.0, v / safe_w * (1.0 - np.cos(th)))
        d2 = (x[:, :, None] - pts[None, None, :, 0]) ** 2 + (y[:, :, None] - pts[None, None, :, 1]) ** 2
        reach = self.radius + self.margin
        now = float(np.min(pts[:, 0] ** 2 + pts[:, 1] ** 2))
        worst = d2.min(axis=(1, 2))
        ok = worst >= reach * reach
        # Already inside the margin: a command is fine if it does not get any closer.
        if now < reach * reach:
            ok |= worst >= now - 1e-9
        ok |= np.abs(cmd[:, 0]) < 1e-9
        return ok

    def open_side(self, scan: LaserScan | None) -> float:
        """+1 to turn left, −1 to turn right: toward the side with more free range."""
        if scan is None:
            return 1.0
        r = denoised_ranges(scan)
        a = scan.angle_min + scan.angle_increment * np.arange(r.size)
        return 1.0 if float(r[a > 0].sum()) >= float(r[a < 0].sum()) else -1.0


#: Fractions of a refused (v, ω) tried in turn: the same arc, slower (the shield projects each
#: command over its horizon, so a slower one reaches less far).
SLOWER = (1.0, 0.5, 0.25)


class ShieldedCommands:
    """The shield applied tick by tick to the commands of a driver that follows the latest scans.

    :meth:`points` keeps each scan's points while the scan stays among the latest (a scan is one
    of the few the shield looks at for several ticks); :meth:`slowed` is the first of a
    command's :data:`SLOWER` versions the shield lets pass.
    """

    def __init__(self, shield: LaserShield) -> None:
        self.shield = shield
        self._scan_points: dict[int, tuple[LaserScan, NDArray[np.float64]]] = {}

    def points(self, scans: Sequence[LaserScan | None]) -> NDArray[np.float64]:
        """The shield's points of ``scans`` together, each scan's computed once."""
        kept: dict[int, tuple[LaserScan, NDArray[np.float64]]] = {}
        for scan in scans:
            if scan is None:
                continue
            known = self._scan_points.get(id(scan))
            kept[id(scan)] = known if known is not None and known[0] is scan else (scan, self.shield.points(scan))
        self._scan_points = kept
        return np.concatenate([np.zeros((0, 2)), *(pts for _, pts in kept.values())])

    def slowed(self, v: float, w: float, scans: Sequence[LaserScan | None]) -> tuple[float, float] | None:
        """(v, ω) at the first of the :data:`SLOWER` fractions that is safe against ``scans``;
        None when none is."""
        candidates = np.array([[v * f, w * f] for f in SLOWER])
        ok = self.shield.safe_among(candidates, self.points(scans))
        if not ok.any():
            return None
        best = candidates[int(np.argmax(ok))]
        return float(best[0]), float(best[1])

    def guard(self, command: tuple[float, float], scans: Sequence[LaserScan | None]) -> tuple[float, float]:
        """A held command made safe: as it is, or the same arc slower, or, when no speed along
        it is safe, its turn alone in place (standing still for a straight command)."""
        v, w = command
        if v == 0.0:  # turning in place: the shield always lets it pass
            return command
        slowed = self.slowed(v, w, scans)
        return (0.0, w) if slowed is None else slowed


def denoised_ranges(scan: LaserScan) -> NDArray[np.float64]:
    """The scan's ranges (clipped to ``range_max``) with isolated readings removed: the median of
    each beam and its two neighbours. A laser's random and short readings come one beam at a
    time, while a wall or a person within a few metres spans many beams at 1° spacing; without
    this the shield would stop for phantom obstacles every few scans."""
    r = np.minimum(np.asarray(scan.ranges, dtype=np.float64), scan.range_max)
    if r.size < 3:
        return r
    padded = np.r_[r[0], r, r[-1]]
    return np.median(np.stack([padded[:-2], padded[1:-1], padded[2:]]), axis=0)
