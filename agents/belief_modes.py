"""The belief's modes, the hypotheses the scripted target-point planner tries to tell apart: the
robot computes them (:mod:`filters.mcl.modes`), so that an observation can encode them too."""

from __future__ import annotations

from filters.mcl.modes import Hypotheses, hypotheses

__all__ = ["Hypotheses", "hypotheses"]
