"""Dynamic brushes evaluated in closed form and added to the simulated positions.

``evaluation = "onset"`` (the default): each load term's displacement u_k(X_k, t) is evaluated at
X_k, the simulated positions at the term's onset (one snapshot per onset time, shared by the
terms that start together) — linear elastodynamics about the sculpted state. ``"rest"``: every
term is evaluated at the rest positions X (``dynamic.follow`` always is). Either way the result is
added to the positions the velocity fields produce, and a frame depends only on the loads, not on
the frames before it.

Settled impulses retire: an impulse term (a pulse) leaves the sum once its shear front — the
slower wave — is ``SETTLE_RADII`` radii past the farthest vertex it can reach, when the
regularized pulse is below 1e-7 of its peak at the centre everywhere it acts. Which terms are summed at time
t depends only on t, so the result never depends on which frames came before. Once every term of an
onset has retired, that onset's snapshot is released (time only moves forward in a run), so memory
stays flat in the number of past impulses.
"""

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import warp as wp

from warp_kelvin.kernels import (
    launch_add_displacement,
    launch_add_soft_limited,
    launch_add_soft_limited_rate,
    launch_evaluate_dynamic,
)
from warp_kelvin.kernels.constants import Response

from ..brushes.follow import SETTLE_RADII
from .packing import Packed, pack, to_device

if TYPE_CHECKING:
    from .simulator import Simulator

CLOSED_FORM = ("onset", "rest")
IMPULSE_RESPONSES = (int(Response.PULSE), int(Response.PULSE_RATE))


def closed_form_brushes(brushes: Sequence[Any]) -> list[int]:
    """Indices of the dynamic brushes evaluated in closed form."""
    return [i for i, b in enumerate(brushes) if b.dynamic and b.evaluation in CLOSED_FORM]


# (group key, positions, records, targets, soft limit)
Group = tuple[tuple[int, int], wp.array, wp.array, wp.array, float | None]


@dataclass
class _Term:
    """One packed load term: its brush, onset, retirement time and record."""

    brush: int
    onset: float
    retire: float
    record: Packed


class ClosedFormDynamics:
    """Σ u_k of the closed-form dynamic brushes of a simulation, on its device.

    Args:
        simulator: the ``Simulator`` (its events, packer and mesh index are shared).
        rest: (N,) device array of the rest positions.
    """

    def __init__(self, simulator: "Simulator", rest: wp.array) -> None:
        self.simulator = simulator
        self.device = simulator.device
        self.rest = rest
        self.indices = closed_form_brushes(simulator.events.brushes)
        self._snapshots: dict[float, wp.array] = {}  # onset time -> device array of the positions then (onset mode)
        self._released: set[float] = set()  # onsets whose terms have all retired: their snapshots are gone
        self._reaches: dict[tuple[float | None, int], float] = {}  # (onset or None at rest, brush) -> farthest vertex
        self._terms: dict[bool, list[_Term]] = {}  # velocity -> every term, sorted by onset
        self._onsets: dict[bool, np.ndarray] = {}
        self._retires: dict[bool, np.ndarray] = {}  # NaN until the term has started
        self._onset_mode: dict[bool, np.ndarray] = {}  # the term's brush is evaluated at its onset positions
        self._groups: dict[tuple[tuple[int, ...], bool], list[Group]] = {}
        self._scratch = wp.empty_like(rest)
        self._scratch_u: wp.array | None = None  # a limited brush's displacement, for its rate
        self._identity: tuple[int, ...] = ()

    @property
    def onsets(self) -> list[float]:
        """Onset times of the onset-mode load terms (where the simulation must stop for a snapshot)."""
        brushes = self.simulator.events.brushes
        return sorted({t for i in self.indices if brushes[i].evaluation == "onset"
                       for t in brushes[i].breakpoints()})

    def snapshot(self, t: float, state: wp.array, *, now: float | None = None) -> None:
        """Keep the positions in ``state`` as the reference of the load terms starting at time t; with
        ``now`` (a frame evaluated on its own, later than t), released at once if they have all retired
        by then, so that at most one settled snapshot is held at a time."""
        if t not in self._snapshots and t not in self._released:
            self.simulator.resolve(state, t)
            self._snapshots[t] = wp.clone(state)
            self._groups.clear()
            if now is not None and self._settled(t, now):
                del self._snapshots[t]
                self._released.add(t)

    def _positions(self, brush: Any, onset: float) -> wp.array:
        return self.rest if brush.evaluation == "rest" else self._snapshots[onset]

    def _term_list(self, *, velocity: bool) -> tuple[list[_Term], np.ndarray]:
        """Every load term of the closed-form brushes sorted by onset (packed once), and their onsets."""
        brushes = self.simulator.events.brushes
        identity = tuple(id(brushes[i]) for i in self.indices)  # an anchor resolved at its start replaces its brush
        if identity != self._identity:
            self._identity = identity
            self._terms.clear()
            self._groups.clear()
        if velocity not in self._terms:
            packer = self.simulator.segments.packer
            terms = []
            for i in self.indices:
                b = brushes[i]
                for p in pack(b, packer.material, time=b.start, velocity=velocity, targeted=b.targets is not None):
                    terms.append(_Term(i, p.onset, math.nan, p))
            terms.sort(key=lambda term: term.onset)
            self._terms[velocity] = terms
            self._onsets[velocity] = np.array([term.onset for term in terms], dtype=np.float64)
            self._retires[velocity] = np.full(len(terms), np.nan)
            self._onset_mode[velocity] = np.array([brushes[term.brush].evaluation == "onset" for term in terms],
                                                  dtype=bool)
        return self._terms[velocity], self._onsets[velocity]

    def _retire(self, term: _Term) -> float:
        """When a term settles: an impulse once its shear front is SETTLE_RADII radii past its farthest
        vertex; a push never (it settles to the static field, which it keeps)."""
        if term.record.response not in IMPULSE_RESPONSES:
            return math.inf
        b = self.simulator.events.brushes[term.brush]
        key = (term.onset if b.evaluation == "onset" else None, term.brush)
        if key not in self._reaches:
            positions = self._positions(b, term.onset)
            points = positions.numpy().reshape(-1, 3).astype(np.float64)
            if b.targets is not None:
                names = self.simulator.model.mesh_names
                wanted = [names.index(t) for t in b.targets]
                points = points[np.isin(np.asarray(self.simulator.model.mesh_index), wanted)]
            centre = np.asarray(term.record.center, dtype=np.float64)
            self._reaches[key] = float(np.linalg.norm(points - centre, axis=1).max(initial=0.0))
        eps = float(term.record.eps[0])
        return term.onset + (self._reaches[key] + SETTLE_RADII * eps) / term.record.beta

    def active(self, t: float, *, velocity: bool = False) -> list[_Term]:
        """The terms summed at time t, in onset order: started by t and not yet settled."""
        terms, onsets = self._term_list(velocity=velocity)
        started = int(np.searchsorted(onsets, t, side="right"))
        retires = self._retires[velocity]
        for k in np.nonzero(np.isnan(retires[:started]))[0]:
            retires[k] = terms[k].retire = self._retire(terms[k])
        self._release(t)
        return [terms[k] for k in np.nonzero(retires[:started] > t)[0]]

    def _settled(self, onset: float, t: float) -> bool:
        """Every term of an onset-mode brush starting at ``onset`` has retired by t, in both term lists
        (the displacement's and the velocity's: a step's velocity is a pulse, which retires, while its
        displacement, a push, never does); False when no such term starts then."""
        found = False
        for velocity in (False, True):
            terms, onsets = self._term_list(velocity=velocity)
            retires = self._retires[velocity]
            mine = np.nonzero((onsets == onset) & self._onset_mode[velocity])[0]
            for k in mine[np.isnan(retires[mine])]:
                retires[k] = terms[k].retire = self._retire(terms[k])
            if len(mine) and not bool(np.all(retires[mine] <= t)):
                return False
            found = found or len(mine) > 0
        return found

    def _release(self, t: float) -> None:
        """Drop the snapshots of the onsets (by t) whose every term has retired by t."""
        for onset in [s for s in self._snapshots if s <= t]:
            if self._settled(onset, t):
                del self._snapshots[onset]
                self._released.add(onset)
                self._groups.clear()

    def _group_list(self, t: float, *, velocity: bool) -> list["Group"]:
        """[(group key, positions, records, targets, limit)]: the active terms at time t, one group per
        positions array they are evaluated at and per soft-limited brush (packed once per set of
        active terms); the key is (id of the positions, the limited brush's index or −1)."""
        brushes = self.simulator.events.brushes
        active = self.active(t, velocity=velocity)
        key = (tuple(id(term) for term in active), velocity)
        if key not in self._groups:
            if len(self._groups) >= 4:  # active sets move on: older ones rarely come back
                self._groups.clear()
            groups: dict[tuple[int, int], tuple[wp.array, float | None, list[_Term]]] = {}
            for term in active:
                b = brushes[term.brush]
                positions = self._positions(b, term.onset)
                limit = getattr(b, "limit", None)
                group_key = (id(positions), term.brush if limit is not None else -1)
                groups.setdefault(group_key, (positions, limit, []))[2].append(term)
            self._groups[key] = [(group_key, positions, *self._pack_terms(members), limit)
                                 for group_key, (positions, limit, members) in groups.items()]
        return self._groups[key]

    def _pack_terms(self, members: list[_Term]) -> tuple[wp.array, wp.array]:
        """Device records and target table of the terms of one group."""
        packer = self.simulator.segments.packer
        brushes = self.simulator.events.brushes
        records = [term.record for term in members]
        owners = [brushes[term.brush] for term in members]
        return to_device(records, precision=packer.precision, device=self.device), packer.target_table(owners)

    def field(self, state: wp.array, t: float, out: wp.array, *, velocity: bool = False) -> None:
        """out = Σ u_k(X_k, t) (or, with ``velocity``, its time derivative) over the active terms; a
        soft-limited brush's rate is the limit's Jacobian at its displacement times its raw rate."""
        self.simulator.resolve(state, t)
        out.zero_()
        scalar = self.simulator.precision.scalar
        displacements = None
        for group_key, positions, records, targets, limit in self._group_list(t, velocity=velocity):
            launch_evaluate_dynamic(records, targets, self.simulator.mesh_index, scalar(t), positions, self._scratch,
                                    device=self.device)
            if limit is None:
                launch_add_displacement(out, self._scratch, out, device=self.device)
            elif not velocity:
                launch_add_soft_limited(out, self._scratch, limit, out, device=self.device)
            else:
                if displacements is None:
                    displacements = {g[0]: g for g in self._group_list(t, velocity=False)}
                    if self._scratch_u is None:
                        self._scratch_u = wp.empty_like(self._scratch)
                    self._scratch_u.zero_()
                if group_key in displacements:
                    _, u_positions, u_records, u_targets, _ = displacements[group_key]
                    launch_evaluate_dynamic(u_records, u_targets, self.simulator.mesh_index, scalar(t), u_positions,
                                            self._scratch_u, device=self.device)
                launch_add_soft_limited_rate(out, self._scratch_u, self._scratch, limit, out, device=self.device)
