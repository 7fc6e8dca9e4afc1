"""When the fields change, and the steps that cover a span of time (pure: no device, no state)."""

from collections.abc import Sequence
from typing import Any

import numpy as np


class Schedule:
    """The breakpoints of a list of brushes and the steps between them.

    Steps are cut at every breakpoint (event starts and ends, path knots, load onsets), so no step
    straddles a time where a field is discontinuous; between two breakpoints the set of active
    brushes is fixed (a *segment*).
    """

    def __init__(self, brushes: Sequence[Any]) -> None:
        self.breakpoints = np.array(sorted({t for b in brushes for t in b.breakpoints()}), dtype=np.float64)
        self._spans = [(b.start, b.end) for b in brushes]

    def segment_index(self, t: float) -> int:
        """The segment holding time t (−1 before the first breakpoint)."""
        return int(np.searchsorted(self.breakpoints, t, side="right")) - 1

    def segment_start(self, index: int) -> float:
        """Absolute start time of segment ``index`` (0 for the segment before every breakpoint)."""
        return float(self.breakpoints[index]) if index >= 0 else 0.0

    def is_idle(self, t0: float, t1: float) -> bool:
        """True when no brush is active anywhere in [t0, t1)."""
        return not any(start < t1 and end > t0 for start, end in self._spans)

    def substeps(self, t0: float, t1: float, steps: int, *, cuts: Sequence[float] = ()) -> list[tuple[float, float]]:
        """The (t, h) steps covering [t0, t1]: ``steps`` equal steps, each cut at every breakpoint and
        at every time of ``cuts``; idle steps (no active brush) are left out."""
        edges = np.linspace(t0, t1, steps + 1)
        marks = np.union1d(self.breakpoints, np.asarray(cuts, dtype=np.float64))
        inside = marks[(marks > t0) & (marks < t1)]
        times = np.union1d(edges, inside)
        out = []
        for a, b in zip(times[:-1], times[1:]):
            if b - a > 1e-12 * max(1.0, abs(b)) and not self.is_idle(a, b):
                out.append((float(a), float(b - a)))
        return out
