"""Classic falloff brushes (MATH.md §7) and divergence-free vector-field brushes (§8)."""

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .brush_base import Brush, DragStroke, Falloff, Mat3, Vec3, check, skew, unit_axis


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
        check(self.radius > 0.0, "radius", self.radius, "a length > 0")
        names = [f.name.lower() for f in Falloff]
        check(self.falloff in names, "falloff", self.falloff, ", ".join(names))

    def _classic(self, *, translation=None, generator=None):
        from .packing import Packed, BrushKind

        return Packed(kind=BrushKind.CLASSIC,
                      vector=np.zeros(3) if translation is None else translation,
                      matrix=np.zeros((3, 3)) if generator is None else np.asarray(generator, np.float64),
                      falloff=Falloff[self.falloff.upper()], inv_radius=1.0 / self.radius)


@dataclass(frozen=True, kw_only=True)
class ClassicGrab(DragStroke, ClassicBrush):
    """``classic.grab``: w·Δ, a drag stroke (``displacement`` from ``center``, or ``path``)."""

    type: ClassVar[str] = "classic.grab"

    def _validate(self):
        ClassicBrush._validate(self)
        self._validate_stroke()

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
        unit_axis("axis", self.axis)

    def generator(self, material, *, time):
        return self._classic(generator=skew(np.asarray(self.axis) * self.angle))


@dataclass(frozen=True, kw_only=True)
class ClassicScale(ClassicBrush):
    """``classic.scale``: w·ln(1 + factor)(x − c); ``factor`` is the final stretch at the centre."""

    type: ClassVar[str] = "classic.scale"
    factor: float

    def _validate(self):
        super()._validate()
        check(self.factor > -1.0, "factor", self.factor, "a number > -1 (the final stretch is 1 + factor)")

    def generator(self, material, *, time):
        return self._classic(generator=math.log1p(self.factor) * np.eye(3))


@dataclass(frozen=True, kw_only=True)
class ClassicShear(ClassicBrush):
    """``classic.shear``: w·L(x − c) for a 3×3 generator ``matrix`` L."""

    type: ClassVar[str] = "classic.shear"
    matrix: Mat3

    def generator(self, material, *, time):
        return self._classic(generator=self.matrix)


@dataclass(frozen=True, kw_only=True)
class FieldBrush(Brush):
    """Divergence-free vector-field brushes (von Funck et al. 2006; MATH.md §8).

    Attributes:
        inner_radius: r_i ≥ 0: the full transformation inside it.
        outer_radius: r_o > r_i: exactly zero outside it; a quintic blend (C¹ velocity) between.
    """

    inner_radius: float
    outer_radius: float

    def _validate(self):
        super()._validate()
        check(self.inner_radius >= 0.0, "inner_radius", self.inner_radius, "a length ≥ 0")
        check(self.outer_radius > self.inner_radius, "outer_radius", self.outer_radius,
               f"a length > inner_radius ({self.inner_radius})")

    def _field(self, kind, grad_e, direction):
        from .packing import Packed

        return Packed(kind=kind, vector=np.asarray(grad_e, np.float64), direction=np.asarray(direction, np.float64),
                      eps=np.array([self.inner_radius, self.outer_radius, 0.0]))


@dataclass(frozen=True, kw_only=True)
class FieldTranslate(DragStroke, FieldBrush):
    """``field.translate``: a drag stroke by ``displacement`` (from ``center``, or along ``path``)."""

    type: ClassVar[str] = "field.translate"

    def _validate(self):
        FieldBrush._validate(self)
        self._validate_stroke()

    def generator(self, material, *, time):
        from .packing import BrushKind

        d = self.center_velocity(time) * self.duration
        size = float(np.linalg.norm(d))
        if size == 0.0:
            return self._field(BrushKind.FIELD_TRANSLATE, np.zeros(3), np.zeros(3))
        n = d / size
        # e = |d| u·r, f = w·r with u × w = d/|d|: pick u ⟂ d, w = n × u.
        helper = np.eye(3)[int(np.argmin(np.abs(n)))]
        u = np.cross(n, helper)
        u /= np.linalg.norm(u)
        return self._field(BrushKind.FIELD_TRANSLATE, size * u, np.cross(n, u))


@dataclass(frozen=True, kw_only=True)
class FieldRotate(FieldBrush):
    """``field.rotate``: rotation by ``angle`` (radians) about the unit ``axis`` through the centre."""

    type: ClassVar[str] = "field.rotate"
    axis: Vec3
    angle: float

    def _validate(self):
        super()._validate()
        unit_axis("axis", self.axis)

    def generator(self, material, *, time):
        from .packing import BrushKind

        a = np.asarray(self.axis, np.float64)
        return self._field(BrushKind.FIELD_ROTATE, self.angle * a, a)
