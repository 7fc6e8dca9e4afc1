"""Brushes: frozen dataclasses, validated once at construction.

Each class is one ``type`` of ``[[brush]]`` table (DESIGN.md). Values given as lists are
normalised to tuples; every check raises :class:`BrushError` naming the key, the value and what
is allowed. The physics of each brush (its generator, MATH.md §1–2, §7) is in ``generator``.
"""

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar

import numpy as np

from .errors import BrushError

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Knot = tuple[float, float, float, float]


class Falloff(IntEnum):
    """Classic falloffs of d = |x − c|/radius (mirrored by ``FALLOFF_*`` in the kernels)."""

    SMOOTH = 0  # (1 − d²)³
    LINEAR = 1  # 1 − d
    CONSTANT = 2  # 1
    GAUSSIAN = 3  # (e^(−4.5d²) − e^(−4.5))/(1 − e^(−4.5))


# ---------------------------------------------------------------------------------------------
# Conversion of one value to its annotated type


def _fail(key, value, allowed, reason="wrong type"):
    raise BrushError(reason, key=key, value=value, allowed=allowed)


def _to_float(key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        _fail(key, value, "a number")
    value = float(value)
    if not math.isfinite(value):
        _fail(key, value, "a finite number", "not finite")
    return value


def _to_tuple(key, value, element, length=None):
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        _fail(key, value, f"a list of {length or 'any number of'} values")
    if length is not None and len(value) != length:
        _fail(key, value, f"a list of {length} values", f"has {len(value)} values")
    return tuple(_convert(f"{key}[{i}]", v, element) for i, v in enumerate(value))


def _to_dataclass(key, value, cls):
    if not isinstance(value, dict):
        _fail(key, value, f"a table with keys {', '.join(f.name for f in dataclasses.fields(cls))}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for k in value:
        if k not in names:
            raise BrushError("unknown key", key=f"{key}.{k}", allowed=", ".join(names))
    for k in names:
        if k not in value:
            raise BrushError("missing", key=f"{key}.{k}")
    return cls(**{k: _convert(f"{key}.{k}", value[k], hints[k]) for k in names})


def _convert(key, value, annotation):
    """Check ``value`` against ``annotation`` (float, int, str, bool, tuples, dataclasses, Optional)."""
    if dataclasses.is_dataclass(annotation):
        return value if isinstance(value, annotation) else _to_dataclass(key, value, annotation)
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _convert(key, value, inner)
    if annotation is float:
        return _to_float(key, value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            _fail(key, value, "an integer")
        return int(value)
    if annotation is bool:
        if not isinstance(value, bool):
            _fail(key, value, "true or false")
        return value
    if annotation is str:
        if not isinstance(value, str):
            _fail(key, value, "a string")
        return value
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _to_tuple(key, value, args[0])
        return _to_tuple(key, value, args[0], len(args))
    raise TypeError(f"unsupported annotation {annotation!r}")  # a programming error


def _exactly_one(brush, keys, *, required=True):
    given = [k for k in keys if getattr(brush, k) is not None]
    if len(given) > 1 or (required and not given):
        names = " or ".join(keys)
        reason = f"give exactly one of {names}" + (f" (got {', '.join(given)})" if given else "")
        raise BrushError(reason, key=given[-1] if given else keys[0], allowed=f"exactly one of {names}")
    return given[0] if given else None


def _check(condition, key, value, allowed, reason="out of range"):
    if not condition:
        raise BrushError(reason, key=key, value=value, allowed=allowed)


def _unit_axis(key, axis):
    norm = math.sqrt(sum(c * c for c in axis))
    _check(abs(norm - 1.0) <= 1e-6, key, list(axis), "a unit vector (|axis| = 1 within 1e-6)",
           "zero axis" if norm == 0.0 else f"not a unit vector (|axis| = {norm:.6g})")
    return np.asarray(axis, dtype=np.float64)


def _skew(v):
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


# ---------------------------------------------------------------------------------------------
# The brush families


@dataclass(frozen=True)
class Anchor:
    """A centre given as a mesh vertex: its position when the event starts."""

    mesh: str
    vertex: int


@dataclass(frozen=True, kw_only=True)
class Brush:
    """Fields shared by every static brush.

    Attributes:
        name: used in messages.
        center: world-space centre (scene units). Exactly one of ``center``, ``path`` and ``anchor``.
        path: ``[[t, x, y, z], …]`` stroke keys, t relative to ``start`` (first 0, last ``duration``),
            piecewise linear; replaces ``center``.
        start: event start, seconds (≥ 0).
        duration: event length, seconds (> 0); the brush is active on [start, start + duration).
        targets: names of the meshes it deforms (default: all).
        anchor: ``{mesh, vertex}``: the centre is that vertex's position when the event starts.
    """

    type: ClassVar[str] = ""

    name: str | None = None
    center: Vec3 | None = None
    path: tuple[Knot, ...] | None = None
    start: float = 0.0
    duration: float = 1.0
    targets: tuple[str, ...] | None = None
    anchor: Anchor | None = None

    def __post_init__(self):
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _convert(f.name, getattr(self, f.name), hints[f.name]))
        _check(self.start >= 0.0, "start", self.start, "a time ≥ 0 seconds")
        _check(self.duration > 0.0, "duration", self.duration, "a time > 0 seconds")
        if self.path is not None:
            self._validate_path()
        if self.anchor is not None:
            _check(self.anchor.vertex >= 0, "anchor.vertex", self.anchor.vertex, "a vertex index ≥ 0")
        self._validate()

    def _validate(self):
        _exactly_one(self, ("center", "path", "anchor"))

    def _require_centre(self):
        """For strokes given by a displacement or a raw load: a ``center`` or an ``anchor``."""
        _exactly_one(self, ("center", "anchor"))

    def anchored(self, position):
        """This brush with its anchor resolved to a fixed ``center`` (the vertex position at start)."""
        return dataclasses.replace(self, center=tuple(float(c) for c in position), anchor=None)

    def _validate_path(self):
        path = self.path
        _check(len(path) >= 2, "path", [list(k) for k in path], "at least two knots [t, x, y, z]")
        times = [k[0] for k in path]
        _check(times[0] == 0.0, "path[0][0]", times[0], "0 (knot times are relative to start)")
        _check(abs(times[-1] - self.duration) <= 1e-9 * max(1.0, self.duration), f"path[{len(path) - 1}][0]",
               times[-1], f"the duration ({self.duration})")
        for i in range(1, len(times)):
            _check(times[i] > times[i - 1], f"path[{i}][0]", times[i], "knot times strictly increasing")

    # -- the stroke: where the centre is and how fast it moves --------------------------------

    @property
    def end(self) -> float:
        return self.start + self.duration

    def breakpoints(self):
        """Absolute times where this brush's field is discontinuous (start, end, path knots)."""
        if self.path is None:
            return [self.start, self.end]
        return [self.start + k[0] for k in self.path[:-1]] + [self.end]

    def _knots(self):
        """Stroke keys as (times, positions), absolute times; a fixed centre has one segment."""
        if self.path is not None:
            p = np.asarray(self.path, dtype=np.float64)
            return self.start + p[:, 0], p[:, 1:]
        c = np.asarray(self.center, dtype=np.float64)
        return np.array([self.start, self.end]), np.stack([c, c + self._stroke_translation()])

    def _stroke_translation(self):
        """How far a ``center``-based stroke travels over the event (zero: a fixed centre)."""
        return np.zeros(3)

    def center_at(self, t):
        """Stroke centre (3,) float64 at absolute time t, clamped to the event."""
        times, points = self._knots()
        return np.array([np.interp(t, times, points[:, i]) for i in range(3)])

    def center_velocity(self, t):
        """Stroke velocity (3,) float64, units/s, on the segment holding time t."""
        times, points = self._knots()
        k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
        return (points[k + 1] - points[k]) / (times[k + 1] - times[k])

    def generator(self, material, *, time):
        """The displacement field of the whole event at ``time`` (velocity × duration), packed.

        Returns a :class:`warp_kelvin.packing.Packed` (float64, host side).
        """
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True)
class KelvinletBrush(Brush):
    """Regularized Kelvinlet fields shared by the ``kelvinlet.*`` types.

    Attributes:
        radius: ε > 0, the regularization radius (scene units).
        scales: 1, 2 or 3 (single-, bi-, tri-scale compound; falloff 1/r, 1/r³, 1/r⁵).
        scale_ratio: ε_i = radius·scale_ratio^(i−1); > 1.
    """

    radius: float
    scales: int = 1
    scale_ratio: float = 1.1

    def _validate(self):
        super()._validate()
        _check(self.radius > 0.0, "radius", self.radius, "a length > 0")
        _check(self.scales in (1, 2, 3), "scales", self.scales, "1, 2 or 3")
        _check(self.scale_ratio > 1.0, "scale_ratio", self.scale_ratio, "a number > 1")

    def _ladder(self):
        from .calibration import scale_ladder

        return scale_ladder(self.radius, self.scales, self.scale_ratio)

    def _affine(self, material, *, gradient=None, force_matrix=None):
        """Packed affine Kelvinlet: calibrated from a centre gradient, or a raw force matrix."""
        from .calibration import affine_force_matrix
        from .packing import Packed, BrushKind

        eps, weights = self._ladder()
        if gradient is not None:
            F = affine_force_matrix(gradient, material.a, material.b, eps, weights)
        else:
            F = np.asarray(force_matrix, dtype=np.float64)
        return Packed(kind=BrushKind.KELVINLET_AFFINE, matrix=F, eps=eps, weights=weights,
                      scale_count=self.scales, a=material.a, b=material.b)


@dataclass(frozen=True, kw_only=True)
class KelvinletGrab(KelvinletBrush):
    """``kelvinlet.grab``: a drag stroke (``displacement`` or ``path``) or a raw ``force``.

    Attributes:
        kernel: ``regularized``.
        displacement: the tip's travel Δ; the centre moves from ``center`` to ``center + Δ``.
        force: the paper's raw f (fixed centre); the generator is u(f).
    """

    type: ClassVar[str] = "kelvinlet.grab"
    kernel: str = "regularized"
    displacement: Vec3 | None = None
    force: Vec3 | None = None

    def _validate(self):
        super()._validate()
        _check(self.kernel == "regularized", "kernel", self.kernel, "regularized")
        if _exactly_one(self, ("displacement", "path", "force")) != "path":
            self._require_centre()

    def _stroke_translation(self):
        if self.displacement is None:
            return np.zeros(3)
        return np.asarray(self.displacement, dtype=np.float64)

    def generator(self, material, *, time):
        from .calibration import grab_center_coefficient
        from .packing import Packed, BrushKind

        eps, weights = self._ladder()
        if self.force is not None:
            f = np.asarray(self.force, dtype=np.float64)
        else:
            # The tip velocity equals the stroke velocity: divide by the compound centre value.
            stroke = self.center_velocity(time) * self.duration
            f = stroke / grab_center_coefficient(material.a, material.b, eps, weights)
        return Packed(kind=BrushKind.KELVINLET_GRAB, vector=f, eps=eps, weights=weights,
                      scale_count=self.scales, a=material.a, b=material.b)


@dataclass(frozen=True, kw_only=True)
class KelvinletTwist(KelvinletBrush):
    """``kelvinlet.twist``: rotation by ``angle`` (radians) about a unit ``axis`` at the centre, or a raw ``torque`` q."""

    type: ClassVar[str] = "kelvinlet.twist"
    axis: Vec3 | None = None
    angle: float | None = None
    torque: Vec3 | None = None

    def _validate(self):
        super()._validate()
        group = _exactly_one(self, ("angle", "torque"))
        if group == "angle":
            _check(self.axis is not None, "axis", None, "a unit vector [x, y, z]", "missing")
            _unit_axis("axis", self.axis)
        else:
            _check(self.axis is None, "axis", self.axis, "no axis with a raw torque", "contradicts torque")

    def generator(self, material, *, time):
        if self.torque is not None:
            return self._affine(material, force_matrix=_skew(self.torque))
        return self._affine(material, gradient=_skew(np.asarray(self.axis) * self.angle))


@dataclass(frozen=True, kw_only=True)
class KelvinletScale(KelvinletBrush):
    """``kelvinlet.scale``: final linear stretch ``factor`` at the centre (0.1: +10 %), or raw ``strength`` s."""

    type: ClassVar[str] = "kelvinlet.scale"
    factor: float | None = None
    strength: float | None = None

    def _validate(self):
        super()._validate()
        if _exactly_one(self, ("factor", "strength")) == "factor":
            _check(self.factor > -1.0, "factor", self.factor, "a number > -1 (the final stretch is 1 + factor)")

    def generator(self, material, *, time):
        if self.strength is not None:
            return self._affine(material, force_matrix=self.strength * np.eye(3))
        # The flow realizes exp(G) at the centre: G = ln(1 + factor)·I.
        return self._affine(material, gradient=math.log1p(self.factor) * np.eye(3))


def _check_symmetric_trace_free(key, matrix):
    M = np.asarray(matrix, dtype=np.float64)
    scale = max(1.0, float(np.abs(M).max()))
    ok = np.abs(M - M.T).max() <= 1e-9 * scale and abs(np.trace(M)) <= 1e-9 * scale
    _check(ok, key, [list(r) for r in matrix], "a symmetric trace-free 3×3 matrix", "not symmetric trace-free")


@dataclass(frozen=True, kw_only=True)
class KelvinletPinch(KelvinletBrush):
    """``kelvinlet.pinch``: centre gradient ``matrix`` Π (symmetric trace-free), or raw ``force_matrix``."""

    type: ClassVar[str] = "kelvinlet.pinch"
    matrix: Mat3 | None = None
    force_matrix: Mat3 | None = None

    def _validate(self):
        super()._validate()
        key = _exactly_one(self, ("matrix", "force_matrix"))
        _check_symmetric_trace_free(key, getattr(self, key))

    def generator(self, material, *, time):
        if self.force_matrix is not None:
            return self._affine(material, force_matrix=self.force_matrix)
        return self._affine(material, gradient=self.matrix)


@dataclass(frozen=True, kw_only=True)
class KelvinletAffine(KelvinletBrush):
    """``kelvinlet.affine``: centre gradient ``gradient`` G (any 3×3), or raw ``force_matrix`` F."""

    type: ClassVar[str] = "kelvinlet.affine"
    gradient: Mat3 | None = None
    force_matrix: Mat3 | None = None

    def _validate(self):
        super()._validate()
        _exactly_one(self, ("gradient", "force_matrix"))

    def generator(self, material, *, time):
        if self.force_matrix is not None:
            return self._affine(material, force_matrix=self.force_matrix)
        return self._affine(material, gradient=self.gradient)


@dataclass(frozen=True, kw_only=True)
class ClassicBrush(Brush):
    """Classic falloff brush fields (MATH.md §7).

    Attributes:
        radius: support radius R > 0; the field is 0 for |x − c| ≥ R.
        falloff: ``smooth``, ``linear``, ``constant`` or ``gaussian`` (DESIGN.md).
    """

    radius: float
    falloff: str = "smooth"

    def _validate(self):
        super()._validate()
        _check(self.radius > 0.0, "radius", self.radius, "a length > 0")
        names = [f.name.lower() for f in Falloff]
        _check(self.falloff in names, "falloff", self.falloff, ", ".join(names))

    def _classic(self, *, translation=None, generator=None):
        from .packing import Packed, BrushKind

        return Packed(kind=BrushKind.CLASSIC,
                      vector=np.zeros(3) if translation is None else translation,
                      matrix=np.zeros((3, 3)) if generator is None else np.asarray(generator, np.float64),
                      falloff=Falloff[self.falloff.upper()], inv_radius=1.0 / self.radius)


@dataclass(frozen=True, kw_only=True)
class ClassicGrab(ClassicBrush):
    """``classic.grab``: w·Δ, a drag stroke (``displacement`` from ``center``, or ``path``)."""

    type: ClassVar[str] = "classic.grab"
    displacement: Vec3 | None = None

    def _validate(self):
        super()._validate()
        if _exactly_one(self, ("displacement", "path")) == "displacement":
            self._require_centre()

    def _stroke_translation(self):
        return np.asarray(self.displacement, dtype=np.float64)

    def generator(self, material, *, time):
        return self._classic(translation=self.center_velocity(time) * self.duration)


@dataclass(frozen=True, kw_only=True)
class ClassicTwist(ClassicBrush):
    """``classic.twist``: w·θ a × (x − c), a rotation by ``angle`` about the unit ``axis`` at the centre."""

    type: ClassVar[str] = "classic.twist"
    axis: Vec3
    angle: float

    def _validate(self):
        super()._validate()
        _unit_axis("axis", self.axis)

    def generator(self, material, *, time):
        return self._classic(generator=_skew(np.asarray(self.axis) * self.angle))


@dataclass(frozen=True, kw_only=True)
class ClassicScale(ClassicBrush):
    """``classic.scale``: w·ln(1 + factor)(x − c); ``factor`` is the final stretch at the centre."""

    type: ClassVar[str] = "classic.scale"
    factor: float

    def _validate(self):
        super()._validate()
        _check(self.factor > -1.0, "factor", self.factor, "a number > -1 (the final stretch is 1 + factor)")

    def generator(self, material, *, time):
        return self._classic(generator=math.log1p(self.factor) * np.eye(3))


@dataclass(frozen=True, kw_only=True)
class ClassicShear(ClassicBrush):
    """``classic.shear``: w·L(x − c) for a 3×3 generator ``matrix`` L."""

    type: ClassVar[str] = "classic.shear"
    matrix: Mat3

    def generator(self, material, *, time):
        return self._classic(generator=self.matrix)


BRUSH_TYPES = {
    cls.type: cls
    for cls in (KelvinletGrab, KelvinletTwist, KelvinletScale, KelvinletPinch, KelvinletAffine,
                ClassicGrab, ClassicTwist, ClassicScale, ClassicShear)
}


def brush_from_dict(d):
    """Build one brush from a ``[[brush]]`` table (a dict shaped like the TOML).

    Raises:
        BrushError: unknown type or key, missing key, wrong type, out-of-range value or
            contradictory group; the message names the key, the value and what is allowed.
    """
    if not isinstance(d, dict):
        raise BrushError("a brush must be a table", value=d, allowed="a table of keys")
    name = d.get("name") if isinstance(d.get("name"), str) else None
    try:
        kind = d.get("type")
        if kind not in BRUSH_TYPES:
            raise BrushError("unknown brush type" if "type" in d else "missing", key="type",
                             value=kind, allowed=", ".join(BRUSH_TYPES))
        cls = BRUSH_TYPES[kind]
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for key in d:
            if key != "type" and key not in fields:
                raise BrushError(f"unknown key for {kind}", key=key, allowed=", ".join(fields))
        for f in fields.values():
            required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if required and f.name not in d:
                raise BrushError(f"missing key for {kind}", key=f.name)
        return cls(**{k: v for k, v in d.items() if k != "type"})
    except BrushError as err:
        raise err.located(brush=(None, name) if name else None) from None
