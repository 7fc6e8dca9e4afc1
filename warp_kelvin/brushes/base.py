"""The brush base class and the value checks every brush field goes through.

Each brush class is one ``type`` of ``[[brush]]`` table of the scene format, a frozen dataclass
validated once at construction. Values given as lists are normalised to tuples; every check
raises :class:`BrushError` naming the key, the value and what is allowed.
"""

import dataclasses
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Self, cast

import numpy as np

from ..errors import BrushError, did_you_mean
from .validation import check, convert, exactly_one

if TYPE_CHECKING:
    from ..material import Material
    from .fields import FieldTerm

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Knot = tuple[float, float, float, float]


# ---------------------------------------------------------------------------------------------
# The brush families


@dataclass(frozen=True)
class Anchor:
    """A centre given as a mesh vertex: its position when the event starts."""

    mesh: str
    vertex: int


class _BrushType(type):
    """The brush classes' metaclass: a keyword the class lacks, or a positional argument, is a
    BrushError naming it (with a did-you-mean), as ``brush_from_dict`` says of a table's key,
    instead of the dataclass's TypeError."""

    def __call__(cls, *args: object, **kwargs: object) -> object:
        if dataclasses.is_dataclass(cls):
            names = [f.name for f in dataclasses.fields(cls) if f.init]
            kind = getattr(cls, "type", "") or cls.__name__
            for key in kwargs:
                if key not in names:
                    raise BrushError(f"unknown key for {kind}{did_you_mean(key, names)}", key=key,
                                     allowed=", ".join(names))
            if args:
                raise BrushError(f"{cls.__name__} takes its keys as keyword arguments, not {len(args)} positional",
                                 allowed=", ".join(names))
            for f in dataclasses.fields(cls):
                if f.init and f.name not in kwargs and f.default is dataclasses.MISSING \
                        and f.default_factory is dataclasses.MISSING:
                    raise BrushError(f"missing key for {kind}", key=f.name)
        return super().__call__(*args, **kwargs)


@dataclass(frozen=True, kw_only=True)
class BrushBase(metaclass=_BrushType):
    """Fields shared by every brush.

    Attributes:
        name: used in messages.
        center: world-space centre (scene units); or ``anchor`` (static brushes: or ``path``).
        start: event start, seconds (≥ 0).
        targets: names of the meshes it deforms (default: all).
        anchor: ``{mesh, vertex}``: the centre is that vertex's position when the event starts.
    """

    type: ClassVar[str] = ""
    dynamic: ClassVar[bool] = False

    name: str | None = None
    center: Vec3 | None = None
    start: float = 0.0
    targets: tuple[str, ...] | None = None
    anchor: Anchor | None = None

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, convert(f.name, getattr(self, f.name), hints[f.name]))
        check(self.start >= 0.0, "start", self.start, "a time ≥ 0 seconds")
        if self.anchor is not None:
            check(self.anchor.vertex >= 0, "anchor.vertex", self.anchor.vertex, "a vertex index ≥ 0")
        self._validate()

    def _validate(self) -> None:
        self._require_centre()

    def _require_centre(self) -> None:
        """For strokes given by a displacement or a raw load: a ``center`` or an ``anchor``."""
        exactly_one(self, ("center", "anchor"))

    def anchored(self, position: Sequence[float] | np.ndarray) -> Self:
        """This brush with its anchor resolved to a fixed ``center`` (the vertex position at start)."""
        return dataclasses.replace(self, center=cast(Vec3, tuple(float(c) for c in position)), anchor=None)


@dataclass(frozen=True, kw_only=True)
class Brush(BrushBase):
    """Fields shared by every static brush (its field acts over [start, start + duration)).

    Attributes:
        path: ``[[t, x, y, z], …]`` stroke keys, t relative to ``start`` (first 0, last ``duration``),
            piecewise linear; replaces ``center``. Exactly one of ``center``, ``path`` and ``anchor``.
        duration: event length, seconds (> 0).
    """

    path: tuple[Knot, ...] | None = None
    duration: float = 1.0

    def _validate(self) -> None:
        check(self.duration > 0.0, "duration", self.duration, "a time > 0 seconds")
        if self.path is not None:
            self._validate_path()
        exactly_one(self, ("center", "path", "anchor"))

    def _validate_path(self) -> None:
        path = self.path
        assert path is not None
        check(len(path) >= 2, "path", [list(k) for k in path], "at least two knots [t, x, y, z]")
        times = [k[0] for k in path]
        check(times[0] == 0.0, "path[0][0]", times[0], "0 (knot times are relative to start)")
        check(abs(times[-1] - self.duration) <= 1e-9 * max(1.0, self.duration), f"path[{len(path) - 1}][0]",
               times[-1], f"the duration ({self.duration})")
        for i in range(1, len(times)):
            check(times[i] > times[i - 1], f"path[{i}][0]", times[i], "knot times strictly increasing")

    # -- the stroke: where the centre is and how fast it moves --------------------------------

    @property
    def end(self) -> float:
        return self.start + self.duration

    def breakpoints(self) -> list[float]:
        """Absolute times where this brush's field is discontinuous (start, end, path knots)."""
        if self.path is None:
            return [self.start, self.end]
        return [self.start + k[0] for k in self.path[:-1]] + [self.end]

    def _knots(self) -> tuple[np.ndarray, np.ndarray]:
        """Stroke keys as (times, positions), absolute times; a fixed centre has one segment."""
        if self.path is not None:
            p = np.asarray(self.path, dtype=np.float64)
            return self.start + p[:, 0], p[:, 1:]
        c = np.asarray(self.center, dtype=np.float64)
        return np.array([self.start, self.end]), np.stack([c, c + self._stroke_translation()])

    def _stroke_translation(self) -> np.ndarray:
        """How far a ``center``-based stroke travels over the event (zero: a fixed centre)."""
        return np.zeros(3)

    def center_at(self, t: float) -> np.ndarray:
        """Stroke centre (3,) float64 at absolute time t, clamped to the event."""
        times, points = self._knots()
        return np.array([np.interp(t, times, points[:, i]) for i in range(3)])

    def center_velocity(self, t: float) -> np.ndarray:
        """Stroke velocity (3,) float64, units/s, on the segment holding time t."""
        times, points = self._knots()
        k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
        return (points[k + 1] - points[k]) / (times[k + 1] - times[k])

    def field_terms(self, material: "Material", *, center: np.ndarray, time: float) -> list["FieldTerm"]:
        """The generator's terms at ``time`` with the centre at ``center`` (one for most brushes)."""
        return [self.field_term(material, time=time)]

    def field_term(self, material: "Material", *, time: float) -> "FieldTerm":
        """The displacement field of the whole event at ``time`` (velocity × duration), as one term
        of ``warp_kelvin.brushes.fields`` (float64)."""
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True)
class DragStroke:
    """A ``displacement`` drag stroke: the centre travels from ``center`` (or ``anchor``) to
    ``center + displacement`` over the event; or the stroke follows ``path``."""

    displacement: Vec3 | None = None

    if TYPE_CHECKING:  # from the brush class it is mixed into
        def _require_centre(self) -> None: ...

    def _validate_stroke(self) -> None:
        if exactly_one(self, ("displacement", "path")) == "displacement":
            self._require_centre()

    def _stroke_translation(self) -> np.ndarray:
        return np.asarray(self.displacement
, dtype=np.float64)
