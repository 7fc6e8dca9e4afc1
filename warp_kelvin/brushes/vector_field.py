"""Divergence-free vector-field brushes (von Funck, Theisel & Seidel 2006): v = ∇p × ∇q."""

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .base import Brush, DragStroke, Vec3
from .fields import VectorFieldTerm
from .validation import check, unit_axis

if TYPE_CHECKING:
    from ..material import Material


@dataclass(frozen=True, kw_only=True)
class FieldBrush(Brush):
    """Divergence-free vector-field brushes (von Funck et al. 2006).

    Attributes:
        inner_radius: r_i ≥ 0: the full transformation inside it.
        outer_radius: r_o > r_i: exactly zero outside it; a quintic blend (C¹ velocity) between.
    """

    inner_radius: float
    outer_radius: float

    def _validate(self) -> None:
        super()._validate()
        check(self.inner_radius >= 0.0, "inner_radius", self.inner_radius, "a length ≥ 0")
        check(self.outer_radius > self.inner_radius, "outer_radius", self.outer_radius,
               f"a length > inner_radius ({self.inner_radius})")

    def _field(self, *, rotate: bool, grad_e: np.ndarray, direction: np.ndarray) -> VectorFieldTerm:
        return VectorFieldTerm(rotate=rotate, grad_e=np.asarray(grad_e, np.float64),
                               direction=np.asarray(direction, np.float64), inner_radius=self.inner_radius,
                               outer_radius=self.outer_radius)


@dataclass(frozen=True, kw_only=True)
class FieldTranslate(DragStroke, FieldBrush):
    """``field.translate``: a drag stroke by ``displacement`` (from ``center``, or along ``path``)."""

    type: ClassVar[str] = "field.translate"

    def _validate(self) -> None:
        FieldBrush._validate(self)
        self._validate_stroke()

    def field_term(self, material: "Material", *, time: float) -> VectorFieldTerm:

        d = self.center_velocity(time) * self.duration
        size = float(np.linalg.norm(d))
        if size == 0.0:
            return self._field(rotate=False, grad_e=np.zeros(3), direction=np.zeros(3))
        n = d / size
        # e = |d| u·r, f = w·r with u × w = d/|d|: pick u ⟂ d, w = n × u.
        helper = np.eye(3)[int(np.argmin(np.abs(n)))]
        u = np.cross(n, helper)
        u /= np.linalg.norm(u)
        return self._field(rotate=False, grad_e=size * u, direction=np.cross(n, u))


@dataclass(frozen=True, kw_only=True)
class FieldRotate(FieldBrush):
    """``field.rotate``: rotation by ``angle`` (radians) about the unit ``axis`` through the centre."""

    type: ClassVar[str] = "field.rotate"
    axis: Vec3
    angle: float

    def _validate(self) -> None:
        super()._validate()
        unit_axis("axis", self.axis)

    def field_term(self, material: "Material", *, time: float) -> VectorFieldTerm:

        a = np.asarray(self.axis, np.float64)
        return self._field(rotate=True, grad_e=self.angle * a, direction=a)
