"""Classic falloff brushes: a transformation at the centre times a falloff w(|x − c|/radius)."""

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from warp_kelvin.kernels.constants import Falloff

from .base import Brush, DragStroke, Mat3, Vec3
from .fields import ClassicTerm
from .validation import check, skew, unit_axis

if TYPE_CHECKING:
    from ..material import Material


@dataclass(frozen=True, kw_only=True)
class ClassicBrush(Brush):
    """Classic falloff brush fields: a transformation at the centre times a falloff.

    Attributes:
        radius: support radius R > 0; the field is 0 for |x − c| ≥ R.
        falloff: ``smooth``, ``linear``, ``constant`` or ``gaussian`` (see ``Falloff``).
    """

    radius: float
    falloff: str = "smooth"

    def _validate(self) -> None:
        super()._validate()
        check(self.radius > 0.0, "radius", self.radius, "a length > 0")
        names = [f.name.lower() for f in Falloff]
        check(self.falloff in names, "falloff", self.falloff, ", ".join(names))

    def _classic(self, *, translation: np.ndarray | None = None,
                 generator: np.ndarray | Mat3 | None = None) -> ClassicTerm:
        term = ClassicTerm(falloff=Falloff[self.falloff.upper()], radius=self.radius)
        if translation is not None:
            term.translation = np.asarray(translation, np.float64)
        if generator is not None:
            term.generator = np.asarray(generator, np.float64)
        return term


@dataclass(frozen=True, kw_only=True)
class ClassicGrab(DragStroke, ClassicBrush):
    """``classic.grab``: w·Δ, a drag stroke (``displacement`` from ``center``, or ``path``)."""

    type: ClassVar[str] = "classic.grab"

    def _validate(self) -> None:
        ClassicBrush._validate(self)
        self._validate_stroke()

    def field_term(self, material: "Material", *, time: float) -> ClassicTerm:

        return self._classic(translation=self.center_velocity(time) * self.duration)


@dataclass(frozen=True, kw_only=True)
class ClassicTwist(ClassicBrush):
    """``classic.twist``: w·θ a × (x − c), a rotation by ``angle`` about the unit ``axis`` at the centre."""

    type: ClassVar[str] = "classic.twist"
    axis: Vec3
    angle: float

    def _validate(self) -> None:
        super()._validate()
        unit_axis("axis", self.axis)

    def field_term(self, material: "Material", *, time: float) -> ClassicTerm:

        return self._classic(generator=skew(np.asarray(self.axis) * self.angle))


@dataclass(frozen=True, kw_only=True)
class ClassicScale(ClassicBrush):
    """``classic.scale``: w·ln(1 + factor)(x − c); ``factor`` is the final stretch at the centre."""

    type: ClassVar[str] = "classic.scale"
    factor: float

    def _validate(self) -> None:
        super()._validate()
        check(self.factor > -1.0, "factor", self.factor, "a number > -1 (the final stretch is 1 + factor)")

    def field_term(self, material: "Material", *, time: float) -> ClassicTerm:

        return self._classic(generator=math.log1p(self.factor) * np.eye(3))


@dataclass(frozen=True, kw_only=True)
class ClassicShear(ClassicBrush):
    """``classic.shear``: w·L(x − c) for a 3×3 generator ``matrix`` L."""

    type: ClassVar[str] = "classic.shear"
    matrix: Mat3

    def field_term(self, material: "Material", *, time: float) -> ClassicTerm:

        return self._classic(generator=self.matrix)
