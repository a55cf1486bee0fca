"""Foreground blobs in a laser scan: the beams that most likely hit a person, not the map.

People are not on the map. The beam model explains a reading on a person as a "short" one
(p_short), but a person close to the laser covers a whole arc of beams at once — a walker half a
metre ahead hides 40° of a 180° scan — and those readings are one object, not independent
noise: they end up favouring whichever pose happens to have a wall where the person stands.
In the office's kidnapping test a walker waiting in front of the robot at a doorway made the
half-turned twin of the true pose fit the scans better for ten seconds, and recovery moved
the belief there.

So the filter drops, before weighing, the beams that fall on a *foreground blob*: a run of
adjacent returns that (a) has a range jump of more than ``min_jump`` to both neighbouring beams,
both neighbours being farther away (the blob stands free in front of what lies behind it), and
(b) spans at most ``max_width`` metres (chord from its first to its last return) — a person's
body or legs. Runs are found on a median-of-3 copy of the scan, so that a single spurious
reading neither splits a person in two nor counts as a blob itself. Walls do not qualify: a wall continues on at
least one side, or it is wider; a small mapped object standing free (the hall's 0.5 m pillar
seen across a diagonal, a thin partition seen end on) may, and then only costs its few beams.
A blob touching either end of the scan is kept (one side of it is not seen). The test uses
only the scan itself, so every pose hypothesis is weighed on the same beams.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray


def foreground_blobs(
    ranges: NDArray[np.float64], angle_increment: float, range_max: float, max_width: float, min_jump: float
) -> NDArray[np.bool_]:
    """Mask (same shape as ``ranges``) of the beams on foreground blobs (module docstring).

    ``ranges`` is the full scan, already clipped to ``range_max`` (a reading at ``range_max`` is
    "no return" and never part of a blob). ``max_width <= 0`` flags nothing.
    """
    r = np.ascontiguousarray(ranges, dtype=np.float64)
    out = np.zeros(r.shape[0], dtype=np.bool_)
    if max_width > 0.0 and r.shape[0] >= 3:
        _flag_blobs(r, float(angle_increment), float(range_max), float(max_width), float(min_jump), out)
    return out


@numba.njit(cache=True)
def _flag_blobs(raw, increment, range_max, max_width, min_jump, out):
    n = raw.shape[0]
    # segment a median-of-3 copy: one spurious reading inside a person (the laser's own short,
    # random and no-return readings, ~4 % of beams) must not split it into two halves that
    # each have a nearer neighbour
    r = raw.copy()
    for i in range(1, n - 1):
        a, b, c = raw[i - 1], raw[i], raw[i + 1]
        r[i] = max(min(a, b), min(max(a, b), c))
    start = 0
    for i in range(1, n + 1):
        if i < n and abs(r[i] - r[i - 1]) <= min_jump:
            continue
        # r[start .. i-1] is a segment (no jump above min_jump inside it)
        stop = i - 1
        if start > 0 and stop < n - 1 and r[start - 1] > r[start] and r[stop + 1] > r[stop]:
            returns = True
            for k in range(start, stop + 1):
                if r[k] >= range_max:
                    returns = False
                    break
            if returns:
                a, b = r[start], r[stop]
                span = increment * (stop - start)
                chord = math.sqrt(max(0.0, a * a + b * b - 2.0 * a * b * math.cos(span)))
                if chord <= max_width:
                    for k in range(start, stop + 1):
                        out[k] = True
        start = i
