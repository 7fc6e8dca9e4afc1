"""Dynamic brushes evaluated in closed form and added to the simulated positions.

``evaluation = "onset"`` (the default): each load term's displacement u_k(X_k, t) is evaluated at
X_k, the simulated positions at the term's onset (one snapshot per onset time, shared by the
terms that start together) — linear elastodynamics about the sculpted state. ``"rest"``: every
term is evaluated at the rest positions X. Either way the result is added to the positions the
velocity fields produce, and a frame depends only on the loads, not on the frames before it.
"""

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import warp as wp

from warp_kelvin.kernels import launch_add_displacement, launch_evaluate

from .packing import Packed, pack, to_device

if TYPE_CHECKING:
    from .simulator import Simulator

CLOSED_FORM = ("onset", "rest")


def closed_form_brushes(brushes: Sequence[Any]) -> list[int]:
    """Indices of the dynamic brushes evaluated in closed form."""
    return [i for i, b in enumerate(brushes) if b.dynamic and b.evaluation in CLOSED_FORM]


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
        # (started brushes, velocity) -> [(positions, records, targets)]
        self._groups: dict[tuple[tuple[tuple[int, float], ...], bool], list[tuple[wp.array, wp.array, wp.array]]] = {}
        self._scratch = wp.empty_like(rest)

    @property
    def onsets(self) -> list[float]:
        """Onset times of the onset-mode load terms (where the simulation must stop for a snapshot)."""
        brushes = self.simulator.events.brushes
        return sorted({t for i in self.indices if brushes[i].evaluation == "onset"
                       for t in brushes[i].breakpoints()})

    def snapshot(self, t: float, state: wp.array) -> None:
        """Keep the positions in ``state`` as the reference of the load terms starting at time t."""
        if t not in self._snapshots:
            self.simulator.resolve(state, t)
            self._snapshots[t] = wp.clone(state)
            self._groups.clear()

    def _group_list(self, t: float, *, velocity: bool) -> list[tuple[wp.array, wp.array, wp.array]]:
        """[(positions, records, targets)]: the load terms started by time t, one group per positions
        array they are evaluated at (packed once per set of started terms)."""
        brushes = self.simulator.events.brushes
        started = tuple((i, onset) for i in self.indices for onset in brushes[i].breakpoints() if onset <= t)
        key = (started, velocity)
        if key not in self._groups:
            if len(self._groups) >= 4:  # started sets only grow: older ones never come back
                self._groups.clear()
            groups: dict[int, tuple[wp.array, list[tuple[Any, float]]]] = {}
            for i, onset in started:
                positions = self.rest if brushes[i].evaluation == "rest" else self._snapshots[onset]
                groups.setdefault(id(positions), (positions, []))[1].append((brushes[i], onset))
            self._groups[key] = [(positions, *self._pack_terms(members, velocity=velocity))
                                 for positions, members in groups.values()]
        return self._groups[key]

    def _pack_terms(self, members: list[tuple[Any, float]], *, velocity: bool) -> tuple[wp.array, wp.array]:
        """Device records and target table of the load terms (brush, onset) of one positions group."""
        packer = self.simulator.segments.packer
        records: list[Packed] = []
        owners: list[Any] = []
        for b, onset in members:
            for p in pack(b, packer.material, time=b.start, velocity=velocity, targeted=b.targets is not None):
                if np.isclose(p.onset, onset, rtol=0.0, atol=1e-12 * max(1.0, abs(onset))):
                    records.append(p)
                    owners.append(b)
        return to_device(records, precision=packer.precision, device=self.device), packer.target_table(owners)

    def field(self, state: wp.array, t: float, out: wp.array, *, velocity: bool = False) -> None:
        """out = Σ u_k(X_k, t) (or, with ``velocity``, its time derivative) over the started terms."""
        self.simulator.resolve(state, t)
        out.zero_()
        scalar = self.simulator.precision.scalar
        for positions, records, targets in self._group_list(t, velocity=velocity):
            launch_evaluate(records, targets, self.simulator.mesh_index, scalar(t), positions, self._scratch,
                            device=self.device)
            launch_add_displacement(out, self._scratch, out, device=self.device)
