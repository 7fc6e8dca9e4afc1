"""The packed brush records of each timeline segment, on the device.

Inside a segment the set of active brushes is fixed and every centre moves linearly, so its
brushes are packed once (cached) and a step is one kernel launch. A pinned stroke whose centre
moves re-solves its pins at every stage time: its segment is packed per stage instead.
"""

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import warp as wp

from .dynamic_packing import DynamicLanes, Settling, compact_dynamic
from .packing import Mixed, Packed, compact_grabs, compact_mixed, pack, to_device

if TYPE_CHECKING:
    from ..material import Material
    from .events import Events
    from .schedule import Schedule

# the clock entry of one step: (tau_a, tau_b, tau_c, h)
ClockEntry = tuple[float, float, float, float]


class Segment:
    """Active brushes of one time segment, packed on the device.

    Attributes:
        start: absolute time of the segment start, seconds (the kernels' tau counts from it).
        records: wp.array of BrushF32/BrushF64.
        targets: wp.array2d uint8 (records, meshes): 1 where the record acts on the mesh.
        active: the active brushes when they must be packed per stage time, else None.
        grabs: compact grab rows (``packing.grabs_to_device``) when every record is a plain grab.
        mixed: the compact rows of each family of ``packing.LANE_FAMILIES`` when every record belongs
            to one (plain grabs and affine Kelvinlets, bi-/tri-scale compounds, classic, vector-field
            and sharp brushes, none targeted), not all plain grabs.
        dynamic: the dynamic lane arrays (``dynamic_packing.DynamicLanes``) when every record is an
            untargeted dynamic grab or affine term or a record of a mixed lane family, at least one
            dynamic.
    """

    def __init__(self, start: float, records: wp.array, targets: wp.array, active: list[Any] | None = None,
                 grabs: wp.array | None = None, mixed: Mixed | None = None,
                 dynamic: DynamicLanes | None = None) -> None:
        self.start = start
        self.records = records
        self.targets = targets
        self.active = active
        self.grabs = grabs
        self.mixed = mixed
        self.dynamic = dynamic


class Packer:
    """Packs brushes for the kernels in one precision on one device.

    Args:
        material: ``wk.Material``.
        mesh_names: the meshes in index order (columns of the target table).
        precision: ``"float32"`` or ``"float64"``.
        device: the Warp device.
    """

    def __init__(self, material: "Material", mesh_names: Sequence[str], *, precision: str, device: wp.Device) -> None:
        self.material = material
        self.mesh_names = list(mesh_names)
        self.precision = precision
        self.device = device

    def pack(self, brushes: Sequence[Any], *, time: float, inside: float | None = None,
             velocity: bool = True, retired: Mapping[tuple[int, float], float] | None = None,
             ) -> tuple[wp.array, list[Any], wp.array | None,
                                             Mixed | None, DynamicLanes | None]:
        """(device records, the brush each record belongs to, compact grab rows or None, compact grab
        and affine rows or None, dynamic lane arrays or None) of ``brushes`` with their centres where
        they are at ``time``; ``retired``: (id of the brush, onset) -> the time a settled load term
        retired, left out where that is at or before ``inside`` (default ``time``)."""
        records: list[Packed] = []
        owners: list[Any] = []
        for b in brushes:
            mine = pack(b, self.material, time=time, inside=inside, velocity=velocity, targeted=b.targets is not None)
            if retired and b.dynamic:
                now = time if inside is None else inside
                mine = [p for p in mine if retired.get((id(b), p.onset), math.inf) > now]
            records += mine
            owners += [b] * len(mine)
        grabs = compact_grabs(records, precision=self.precision, device=self.device)
        mixed = None if grabs is not None else compact_mixed(records, precision=self.precision, device=self.device)
        dynamic = None if grabs is not None or mixed is not None else \
            compact_dynamic(records, precision=self.precision, device=self.device, segment_start=time)
        device_records = to_device(records, precision=self.precision, device=self.device, segment_start=time)
        return device_records, owners, grabs, mixed, dynamic

    def target_table(self, owners: Sequence[Any]) -> wp.array:
        """(records, meshes) uint8 on the device: 1 where the record's brush acts on the mesh (one row
        per record: a pinned or keyed brush packs several)."""
        table = np.ones((len(owners), len(self.mesh_names)), dtype=np.uint8)
        for row, b in zip(table, owners):
            if b.targets is not None:
                row[:] = [name in b.targets for name in self.mesh_names]
        return wp.array(table.reshape(len(owners), len(self.mesh_names)), dtype=wp.uint8, device=self.device)


class Segments:
    """The segments of a schedule, packed on first use from the current brush list.

    Args:
        events: the ``Events`` whose brushes are packed (rebuild with ``clear`` when they change).
        schedule: the ``Schedule``.
        packer: the ``Packer``.
    """

    def __init__(self, events: "Events", schedule: "Schedule", packer: Packer) -> None:
        self.events = events
        self.schedule = schedule
        self.packer = packer
        self.settling = Settling(packer.material)
        self._cache: dict[tuple[int, int], Segment] = {}

    def clear(self) -> None:
        self._cache.clear()

    def settle(self, state: wp.array, t: float) -> bool:
        """Retire the advected dynamic load terms settled by time t (``dynamic_packing.Settling``); True
        when one did (the segments are then packed again without it)."""
        if not self.settling.settle(self.events.brushes, state, t):
            return False
        self._cache.clear()
        return True

    def key(self, t_mid: float) -> tuple[int, int]:
        """What names the segment packed for time ``t_mid``: its index and how many terms had retired by then."""
        return self.schedule.segment_index(t_mid), self.settling.count(t_mid)

    def at(self, t_mid: float) -> Segment:
        """The segment holding time ``t_mid``."""
        key = self.key(t_mid)
        if key not in self._cache:
            k = key[0]
            start = self.schedule.segment_start(k)
            active = [b for b in self.events.brushes if b.start <= t_mid < b.end]
            records, owners, grabs, mixed, dynamic = self.packer.pack(active, time=start, inside=t_mid,
                                                                      retired=self.settling.retired)
            moving = [b for b in active if getattr(b, "pins", None) and np.any(b.center_velocity(t_mid) != 0)]
            self._cache[key] = Segment(start, records, self.packer.target_table(owners),
                                       active=active if moving else None, grabs=grabs, mixed=mixed, dynamic=dynamic)
        return self._cache[key]

    def stages(self, t: float, h: float) -> tuple[Segment, tuple[wp.array, ...], ClockEntry]:
        """(segment, its three record arrays at t, t + h/2, t + h, the step's clock entry) of one step."""
        mid = t + 0.5 * h
        segment = self.at(mid)
        if segment.active is None:
            return segment, (segment.records,) * 3, entry(segment, t, h)
        records = tuple(self.packer.pack(segment.active, time=s, inside=mid, retired=self.settling.retired)[0]
                        for s in (t, mid, t + h))
        return segment, records, (0.0, 0.0, 0.0, h)


def entry(segment: Segment, t: float, h: float) -> ClockEntry:
    """The clock entry of a step inside a segment packed once: its stage times since the segment
    start, and h."""
    return t - segment.start, t + 0.5 * h - segment.start, t + h - segment.start, h
