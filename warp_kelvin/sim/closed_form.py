"""Dynamic brushes evaluated in closed form and added to the simulated positions.

``evaluation = "onset"`` (the default): each load term's displacement u_k(X_k, t) is evaluated at
X_k, the simulated positions at the term's onset (one snapshot per onset time, shared by the
terms that start together) — linear elastodynamics about the sculpted state. ``"rest"``: every
term is evaluated at the rest positions X (``dynamic.follow`` always is). Either way the result is
added to the positions the velocity fields produce, and a frame depends only on the loads, not on
the frames before it.

Settled impulses retire: an impulse term (a pulse) leaves the sum once its shear front — the
slower wave — is ``SETTLE_RADII`` radii past the farthest vertex it can reach, when the
regularized pulse is below 1e-7 of its peak at the centre everywhere it acts.

Settled pushes become static: a push (the displacement of a step load) tends to the static
regularized Kelvinlet of the same force (or force matrix) as its waves pass, and once its shear
front is ``PUSH_SETTLE_RADII`` radii past the farthest vertex it can reach, its contribution is
replaced by that static field. The term is evaluated at fixed positions (its onset snapshot X_k or
the rest pose), so the static field is a fixed per-vertex vector: it is evaluated once, in float64,
and added into one array of settled displacements that every later frame starts from; the term
leaves the sum. After the margin, |u_push(t) − u_static| ≤ (1 + M²)^(−5/2) of the static centre
value (M = PUSH_SETTLE_RADII): the residual is −∫_t^∞ u_pulse, largest at the centre of a brush
whose reach is 0, where 2ΔU_β(0, t) = −aε⁴/S⁵ (S² = ε² + β²t²) against the centre value
(3a − 2b)/(2ε), a ratio 2a/(3a − 2b) ≤ 1 (equality at ν = ½); the affine pushes' residuals are
below 5e-9 of their peak. A settled push has no velocity (its velocity terms are pulses, which
retire on their own).

Which terms are summed at time t depends only on t, so the result never depends on which frames
came before. For the settled array that needs one more thing, since floating-point sums depend on
their order: pushes are folded in onset order, a push once it and every push before it have
settled (its fold time is the largest settling time of the pushes up to it, a function of the
terms alone), so the array at time t is the same sum in the same order however t was reached.
Once every term of an onset has retired or been folded, that onset's snapshot is released (time
only moves forward in a run), so memory stays flat in the number of past impulses and pushes.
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
    launch_evaluate,
    launch_evaluate_dynamic,
)
from warp_kelvin.kernels.constants import BrushKind, Response, SharpKernel

from ..brushes.follow import SETTLE_RADII
from .packing import Packed, pack, to_device

if TYPE_CHECKING:
    from .simulator import Simulator

CLOSED_FORM = ("onset", "rest")
IMPULSE_RESPONSES = (int(Response.PULSE), int(Response.PULSE_RATE))

# A push is replaced by its static field once its shear front is PUSH_SETTLE_RADII radii past the farthest
# vertex it reaches: the residual is then at most (1 + 26²)^(−5/2) = 8.4e-8 of the static centre value (the
# bound is reached at the centre of a brush of reach 0 at ν = ½: 7.0e-8 at ν = 0 to 8.4e-8 at ν = ½, measured
# over ν ∈ {0, 0.3, 0.45, 0.5} and reach/ε ∈ [0, 10] with the closed forms in mpmath, tools/push_residual.py;
# affine pushes stay below 5e-9 of their peak). At SETTLE_RADII it would be 1.3e-7: the push decays like t⁻⁵,
# the pulse like t⁻⁶.
PUSH_SETTLE_RADII = 26.0
STATIC_KINDS = {int(BrushKind.DYNAMIC_GRAB): BrushKind.KELVINLET_GRAB,
                int(BrushKind.DYNAMIC_AFFINE): BrushKind.KELVINLET_AFFINE}


def closed_form_brushes(brushes: Sequence[Any]) -> list[int]:
    """Indices of the dynamic brushes evaluated in closed form."""
    return [i for i, b in enumerate(brushes) if b.dynamic and b.evaluation in CLOSED_FORM]


# (group key, positions, records, targets, soft limit)
Group = tuple[tuple[int, int], wp.array, wp.array, wp.array, float | None]


@dataclass
class _Term:
    """One packed load term: its brush, onset, retirement time and record; ``folds``: a push that is
    replaced by its static field once settled (its retirement time is then its fold time)."""

    brush: int
    onset: float
    retire: float
    record: Packed
    folds: bool = False


def static_record(record: Packed) -> Packed:
    """The static regularized Kelvinlet a push record tends to: the same force (or force matrix),
    radius, centre and material constants (U_γ(r, ∞) = 1/(8πργ² r_e) recombines into the static
    grab's A and B, and the affine push into the static affine brush)."""
    return Packed(kind=STATIC_KINDS[int(record.kind)], vector=np.array(record.vector, dtype=np.float64),
                  matrix=np.array(record.matrix, dtype=np.float64), kernel=int(SharpKernel.REGULARIZED),
                  eps=np.array(record.eps, dtype=np.float64), weights=np.array([1.0, 0.0, 0.0]), scale_count=1,
                  a=record.a, b=record.b, center=np.array(record.center, dtype=np.float64),
                  targeted=record.targeted)


class ClosedFormDynamics:
    """Σ u_k of the closed-form dynamic brushes of a simulation, on its device.

    Args:
        simulator: the ``Simulator`` (its events, packer and mesh index are shared).
        rest: (N,) device array of the rest positions.
        fold_pushes: replace settled pushes by their static fields (False: every push keeps its
            dynamic formula for ever, the reference the folding is measured against).
    """

    def __init__(self, simulator: "Simulator", rest: wp.array, *, fold_pushes: bool = True) -> None:
        self.simulator = simulator
        self.fold_pushes = fold_pushes
        self.device = simulator.device
        self.rest = rest
        self.indices = closed_form_brushes(simulator.events.brushes)
        self._snapshots: dict[float, wp.array] = {}  # onset time -> device array of the positions then (onset mode)
        self._released: set[float] = set()  # onsets whose terms have all retired: their snapshots are gone
        self._reaches: dict[tuple[float | None, int], float] = {}  # (onset or None at rest, brush) -> farthest vertex
        self._terms: dict[bool, list[_Term]] = {}  # velocity -> every term, sorted by onset
        self._onsets: dict[bool, np.ndarray] = {}
        self._retires: dict[bool, np.ndarray] = {}  # NaN until the term has started
        self._computed: dict[bool, int] = {}  # the retirement times of the first terms are known
        self._latest_settle = -math.inf  # the largest settling time of the pushes computed so far
        self._onset_mode: dict[bool, np.ndarray] = {}  # the term's brush is evaluated at its onset positions
        self._pushes: np.ndarray = np.zeros(0, dtype=np.int64)  # indices of the folding pushes, in onset order
        self._folded = 0  # pushes[:folded] are in the settled array
        self._settled_u: wp.array | None = None  # float64 Σ of the folded pushes' static fields at their positions
        self._static_u: wp.array | None = None  # one push's static field (scratch)
        self._settled_out: wp.array | None = None  # the same in the run's precision
        self._settled_stale = False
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
        ``now`` (a frame evaluated on its own, later than t), the pushes settled by then are folded and
        the snapshot is released at once if its terms have all retired or been folded, so that at most
        one settled snapshot is held at a time."""
        if t not in self._snapshots and t not in self._released:
            self.simulator.resolve(state, t)
            self._snapshots[t] = wp.clone(state)
            self._groups.clear()
            if now is not None:  # only the brushes resolved by t: one starting later may move yet
                self._fold(now, resolved=t)
                if self._settled(t, now):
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
                # a soft limit is not additive: a limited brush's pushes keep their dynamic formula
                folds = self.fold_pushes and not velocity and getattr(b, "limit", None) is None
                for p in pack(b, packer.material, time=b.start, velocity=velocity, targeted=b.targets is not None):
                    terms.append(_Term(i, p.onset, math.nan, p, folds and p.response == int(Response.PUSH)))
            terms.sort(key=lambda term: term.onset)
            self._terms[velocity] = terms
            self._onsets[velocity] = np.array([term.onset for term in terms], dtype=np.float64)
            self._retires[velocity] = np.full(len(terms), np.nan)
            self._computed[velocity] = 0
            if not velocity:
                self._latest_settle = -math.inf
                self._pushes = np.array([k for k, term in enumerate(terms) if term.folds], dtype=np.int64)
            self._onset_mode[velocity] = np.array([brushes[term.brush].evaluation == "onset" for term in terms],
                                                  dtype=bool)
        return self._terms[velocity], self._onsets[velocity]

    def _retire(self, term: _Term) -> float:
        """When a term settles: an impulse once its shear front is SETTLE_RADII radii past its farthest
        vertex, a folding push once it is PUSH_SETTLE_RADII radii past; any other push never (it keeps
        its dynamic formula, which tends to the static field)."""
        if term.record.response in IMPULSE_RESPONSES:
            margin = SETTLE_RADII
        elif term.folds:
            margin = PUSH_SETTLE_RADII
        else:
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
        return term.onset + (self._reaches[key] + margin * eps) / term.record.beta

    def _compute_retires(self, count: int, *, velocity: bool) -> None:
        """The retirement times of the first ``count`` terms (in onset order, each once): a folding
        push's is its fold time, the largest settling time of the pushes up to it, so that the pushes
        folded by any time are a prefix of the pushes in onset order."""
        terms, retires = self._terms[velocity], self._retires[velocity]
        for k in range(self._computed[velocity], count):
            retire = self._retire(terms[k])
            if terms[k].folds:
                retire = self._latest_settle = max(self._latest_settle, retire)
            retires[k] = terms[k].retire = retire
        self._computed[velocity] = max(self._computed[velocity], count)

    def active(self, t: float, *, velocity: bool = False) -> list[_Term]:
        """The terms summed at time t, in onset order: started by t, not yet settled and not folded."""
        terms, onsets = self._term_list(velocity=velocity)
        if self._folded:
            last = self._terms[False][int(self._pushes[self._folded - 1])]
            if last.retire > t:
                raise RuntimeError(f"closed-form dynamics go forward in time: asked for t = {t:g} after the pushes "
                                   f"settled by t = {last.retire:g} were folded into the static field; "
                                   "evaluate earlier times with a new Run")
        started = int(np.searchsorted(onsets, t, side="right"))
        self._compute_retires(started, velocity=velocity)
        if not velocity:
            self._fold(t)
        self._release(t)
        live = self._retires[velocity][:started] > t
        if not velocity:
            live[self._pushes[:self._folded][self._pushes[:self._folded] < started]] = False
        return [terms[k] for k in np.nonzero(live)[0]]

    def _fold(self, t: float, *, resolved: float | None = None) -> None:
        """Add the static field of every push whose fold time is ≤ t into the settled array, in onset
        order, from the first push not yet folded; stops at a push whose onset has no snapshot yet
        (a frame evaluated on its own takes the onsets one at a time) or, with ``resolved``, starts
        after the time the brushes are resolved to (an anchored brush is placed at its start)."""
        terms, onsets = self._term_list(velocity=False)
        brushes = self.simulator.events.brushes
        last_onset = t if resolved is None else min(t, resolved)
        while self._folded < len(self._pushes):
            k = int(self._pushes[self._folded])
            term = terms[k]
            b = brushes[term.brush]
            if term.onset > last_onset or (b.evaluation == "onset" and term.onset not in self._snapshots):
                return
            self._compute_retires(int(np.searchsorted(onsets, term.onset, side="right")), velocity=False)
            if term.retire > t:
                return
            self._add_static(term, self._positions(b, term.onset))
            self._folded += 1
            self._groups.clear()

    def _add_static(self, term: _Term, positions: wp.array) -> None:
        """settled += the static field of a push at ``positions``, evaluated in float64."""
        if self._settled_u is None or self._static_u is None:
            self._settled_u = wp.zeros(positions.shape[0], dtype=wp.vec3d, device=self.device)
            self._static_u = wp.empty_like(self._settled_u)
        points = positions
        if positions.dtype != wp.vec3d:
            points = wp.array(positions.numpy().astype(np.float64), dtype=wp.vec3d, device=self.device)
        packer = self.simulator.segments.packer
        records = to_device([static_record(term.record)], precision="float64", device=self.device)
        targets = packer.target_table([self.simulator.events.brushes[term.brush]])
        launch_evaluate(records, targets, self.simulator.mesh_index, wp.float64(0.0), points, self._static_u,
                        device=self.device)
        launch_add_displacement(self._settled_u, self._static_u, self._settled_u, device=self.device)
        self._settled_stale = True

    def settled(self) -> wp.array | None:
        """The settled array in the run's precision (None before the first push has been folded)."""
        if self._settled_u is None:
            return None
        if self._settled_stale:
            if self.rest.dtype == wp.vec3d:
                self._settled_out = self._settled_u
            else:
                values = self._settled_u.numpy().astype(self.simulator.precision.numpy)
                if self._settled_out is None:
                    self._settled_out = wp.array(values, dtype=self.rest.dtype, device=self.device)
                else:
                    self._settled_out.assign(values)
            self._settled_stale = False
        return self._settled_out

    def _settled(self, onset: float, t: float) -> bool:
        """Every term of an onset-mode brush starting at ``onset`` has retired (or, a push, been folded)
        by t, in both term lists (the displacement's and the velocity's: a step's velocity is a pulse);
        False when no such term starts then."""
        found = False
        for velocity in (False, True):
            _, onsets = self._term_list(velocity=velocity)
            self._compute_retires(int(np.searchsorted(onsets, onset, side="right")), velocity=velocity)
            retires = self._retires[velocity]
            mine = np.nonzero((onsets == onset) & self._onset_mode[velocity])[0]
            if len(mine) and not bool(np.all(retires[mine] <= t)):
                return False
            if not velocity and len(np.setdiff1d(np.intersect1d(mine, self._pushes), self._pushes[:self._folded])):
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
        """out = Σ u_k(X_k, t) over the active terms plus the folded pushes' static fields (or, with
        ``velocity``, the active terms' time derivative: a folded push has none); a soft-limited
        brush's rate is the limit's Jacobian at its displacement times its raw rate."""
        self.simulator.resolve(state, t)
        groups = self._group_list(t, velocity=velocity)  # folds the pushes settled by t
        settled = None if velocity else self.settled()
        if settled is None:
            out.zero_()
        else:
            wp.copy(out, settled)
        scalar = self.simulator.precision.scalar
        displacements = None
        for group_key, positions, records, targets, limit in groups:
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
