"""Compact records of advected dynamic Kelvinlets for the dynamic lane kernels (kernels/dynamic_lanes.py).

A segment whose records are all untargeted dynamic grab/affine load terms (any response, with or
without the pressure wave), plain grabs or records of the mixed lane kernel's other families
(single-scale affines, compounds, classic, vector-field and sharp brushes), with at least one
dynamic term, is stepped by one fused lane kernel: the plain grabs and the static families in
kernels/grab.py's compact rows, the dynamic terms as two homogeneous float64 arrays (grab, affine)
of static rows, and for each a (3, records, ROW) array of coefficient rows that
``launch_stage_coefficients`` fills at the three RK4 stage times of every step.
"""

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from warp_kelvin.kernels.constants import BrushKind
from warp_kelvin.kernels.dynamic_lanes import (
    ROW,
    S_ALPHA,
    S_BETA,
    S_CENTER,
    S_EPS,
    S_LOAD,
    S_ONSET,
    S_PRESSURE,
    S_RESPONSE,
    S_RHO,
    S_TRACE,
    STATIC,
)

from ..brushes.dynamic import wave_speeds
from ..brushes.follow import SETTLE_RADII
from .packing import LANE_FAMILIES, Packed, grabs_to_device, is_plain_grab, lane_sharps_fit

DYNAMIC_KINDS = (BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE)


def is_lane_dynamic(p: Packed) -> bool:
    """A record the dynamic lanes can take: a dynamic grab or affine load term on every mesh."""
    return p.kind in DYNAMIC_KINDS and not p.targeted


def dynamic_static_rows(packed_list: Sequence[Packed], *, segment_start: float) -> np.ndarray:
    """(records, STATIC) float64: centre, onset since ``segment_start``, ε, α, β, ρ, response,
    pressure, f or F (row-major), tr F."""
    rows = np.zeros((len(packed_list), STATIC), dtype=np.float64)
    for row, p in zip(rows, packed_list):
        row[S_CENTER:S_CENTER + 3] = p.center
        row[S_ONSET] = p.onset - segment_start
        row[S_EPS] = float(p.eps[0])
        row[S_ALPHA] = p.alpha
        row[S_BETA] = p.beta
        row[S_RHO] = p.density
        row[S_RESPONSE] = int(p.response)
        row[S_PRESSURE] = 1.0 if p.pressure else 0.0
        if p.kind == BrushKind.DYNAMIC_GRAB:
            row[S_LOAD:S_LOAD + 3] = p.vector
        else:
            F = np.asarray(p.matrix, dtype=np.float64)
            row[S_LOAD:S_LOAD + 9] = F.ravel()
            row[S_TRACE] = np.trace(F)
    return rows


@dataclass
class DynamicLanes:
    """The device arrays of one segment for the dynamic lane kernels.

    Attributes:
        grabs: plain-grab rows (``packing.grabs_to_device``; may hold none).
        dgrabs, daffines: (records, STATIC) float64 static rows of the dynamic grab and affine terms.
        dgrab_coeffs, daffine_coeffs: (3, max(records, 1), ROW) float64 coefficient rows, per stage.
        statics: the compact rows of the static lane families (dynamic_lanes.STATIC_FAMILIES, in
            order; an empty array where a family has no record), or None when none has one.
    """

    grabs: wp.array
    dgrabs: wp.array
    daffines: wp.array
    dgrab_coeffs: wp.array
    daffine_coeffs: wp.array
    statics: tuple[wp.array, ...] | None = None
    _spans: dict[int, tuple[wp.array, wp.array]] = field(default_factory=dict, init=False, repr=False,
                                                          compare=False)

    def span_coeffs(self, steps: int) -> tuple[wp.array, wp.array]:
        """(grab, affine) coefficient arrays of (3·steps, max(records, 1), ROW) float64 for the rows
        of ``steps`` steps written at once (the segment's own arrays for one step), kept for the
        segment's graphs."""
        if steps == 1:
            return self.dgrab_coeffs, self.daffine_coeffs
        if steps not in self._spans:
            g, a = self.dgrab_coeffs, self.daffine_coeffs
            self._spans[steps] = (wp.zeros((3 * steps, *g.shape[1:]), dtype=wp.float64, device=g.device),
                                  wp.zeros((3 * steps, *a.shape[1:]), dtype=wp.float64, device=a.device))
        return self._spans[steps]

    @property
    def count(self) -> int:
        """Dynamic load terms in the segment."""
        return int(self.dgrabs.shape[0] + self.daffines.shape[0])


def compact_dynamic(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device",
                    segment_start: float) -> DynamicLanes | None:
    """The dynamic lane arrays when every record is a lane-capable dynamic term, a plain grab or a
    record of another family of the mixed lane kernel (packing.LANE_FAMILIES), and at least one is
    dynamic, else None."""
    dynamic = [p for p in packed_list if is_lane_dynamic(p)]
    grabs = [p for p in packed_list if is_plain_grab(p)]
    statics = [[p for p in packed_list if takes(p)] for takes, _ in LANE_FAMILIES[1:]]
    if not dynamic or len(dynamic) + len(grabs) + sum(map(len, statics)) != len(packed_list) or \
            not lane_sharps_fit(statics[-1], precision=precision):
        return None
    vec4 = wp.vec4f if precision == "float32" else wp.vec4d
    grab_rows = grabs_to_device(grabs, precision=precision, device=device) if grabs else \
        wp.zeros(0, dtype=vec4, device=device)
    static_rows = None
    if any(statics):
        static_rows = tuple(to_rows(records, precision=precision, device=device) if records else
                            wp.zeros(0, dtype=vec4, device=device)
                            for records, (_, to_rows) in zip(statics, LANE_FAMILIES[1:]))

    def arrays(kind: BrushKind) -> tuple[wp.array, wp.array]:
        members = [p for p in dynamic if p.kind == kind]
        static = wp.array(dynamic_static_rows(members, segment_start=segment_start).reshape(len(members), STATIC),
                          dtype=wp.float64, device=device)
        return static, wp.zeros((3, max(len(members), 1), ROW), dtype=wp.float64, device=device)

    dgrabs, dgrab_coeffs = arrays(BrushKind.DYNAMIC_GRAB)
    daffines, daffine_coeffs = arrays(BrushKind.DYNAMIC_AFFINE)
    return DynamicLanes(grab_rows, dgrabs, daffines, dgrab_coeffs, daffine_coeffs, static_rows)


class Settling:
    """Retirement of settled advected dynamic load terms.

    A term (brush, onset) of an ``evaluation = "advected"`` brush leaves the segments once its shear
    front, the slower wave, is SETTLE_RADII radii past the farthest point of the current positions'
    bounding box seen from its centre: β(t − onset) ≥ R + SETTLE_RADII·ε. The front then keeps
    moving away at β, so a vertex that moves slower than the shear wave stays where the term's
    velocity is below the settled residual. The positions are read only at a term's first step and
    when its predicted retirement time (from the last bounding box) has come. A term retired at time
    T is left out only of what is packed for times ≥ T, so a simulator asked about an earlier time
    (``velocity``, a step from an earlier state) still sums it.
    """

    def __init__(self, material: Any) -> None:
        self.material = material
        self.retired: dict[tuple[int, float], float] = {}  # (id of the brush, onset) -> the time it retired
        self._times: list[float] = []  # the retirement times, sorted
        self._due: dict[tuple[int, float], float] = {}  # -> predicted retirement time

    def _terms(self, brushes: Sequence[Any], t: float) -> list[tuple[Any, float]]:
        return [(b, onset) for b in brushes if b.dynamic and b.evaluation == "advected" and b.start <= t
                for onset in b.breakpoints() if onset < t and (id(b), onset) not in self.retired]

    def count(self, t: float) -> int:
        """How many terms had retired by time t (with the segment index, it names what a segment packed
        for time t holds)."""
        return bisect.bisect_right(self._times, t)

    def settle(self, brushes: Sequence[Any], state: wp.array, t: float) -> bool:
        """Retire the terms settled by time t at the positions in ``state``; True when one retired."""
        _, beta, _ = wave_speeds(self.material)
        terms = [(b, onset) for b, onset in self._terms(brushes, t) if self._due.get((id(b), onset), -math.inf) <= t]
        if not terms:
            return False
        points = state.numpy().reshape(-1, 3)
        if not len(points):
            return False
        lo, hi = points.min(axis=0).astype(np.float64), points.max(axis=0).astype(np.float64)
        changed = False
        for b, onset in terms:
            centre = np.asarray(b.center_at(onset), dtype=np.float64)
            reach = float(np.linalg.norm(np.maximum(np.abs(lo - centre), np.abs(hi - centre))))
            retire = onset + (reach + SETTLE_RADII * b.radius) / beta
            key = (id(b), onset)
            if retire <= t:
                self.retired[key] = t
                bisect.insort(self._times, t)
                self._due.pop(key, None)
                changed = True
            else:
                self._due[key] = retire
        return changed
