"""Load groups shared by a static Kelvinlet and its dynamic twin: one calibrated or raw group each.

``_load()`` gives (kind, value): ``gradient`` G (the centre gradient ∇u(x0) of the generator) or
``force_matrix`` F (the paper's raw load).
"""

import math
from dataclasses import dataclass

import numpy as np

from .base import Mat3, Vec3
from .validation import check, exactly_one, skew, unit_axis


@dataclass(frozen=True, kw_only=True)
class TwistLoad:
    """Rotation by ``angle`` (radians) about a unit ``axis`` at the centre, or a raw ``torque`` q."""

    axis: Vec3 | None = None
    angle: float | None = None
    torque: Vec3 | None = None

    def _validate_load(self) -> None:
        if exactly_one(self, ("angle", "torque")) == "angle":
            check(self.axis is not None, "axis", None, "a unit vector [x, y, z]", "missing")
            assert self.axis is not None
            unit_axis("axis", self.axis)
        else:
            check(self.axis is None, "axis", self.axis, "no axis with a raw torque", "contradicts torque")

    def _load(self, *, time: float | None = None) -> tuple[str, np.ndarray]:
        if self.torque is not None:
            return "force_matrix", skew(self.torque)
        return "gradient", skew(np.asarray(self.axis) * self.angle)


@dataclass(frozen=True, kw_only=True)
class ScaleLoad:
    """Final linear stretch ``factor`` at the centre (0.1: +10 %), or raw ``strength`` s."""

    factor: float | None = None
    strength: float | None = None

    def _validate_load(self) -> None:
        if exactly_one(self, ("factor", "strength")) == "factor":
            assert self.factor is not None
            check(self.factor > -1.0, "factor", self.factor, "a number > -1 (the final stretch is 1 + factor)")

    def _load(self, *, time: float | None = None) -> tuple[str, np.ndarray]:
        if self.strength is not None:
            return "force_matrix", self.strength * np.eye(3)
        # The flow realizes exp(G) at the centre: G = ln(1 + factor)·I.
        assert self.factor is not None
        return "gradient", math.log1p(self.factor) * np.eye(3)


def _check_symmetric_trace_free(key: str, matrix: Mat3) -> None:

    M = np.asarray(matrix, dtype=np.float64)
    scale = max(1.0, float(np.abs(M).max()))
    ok = np.abs(M - M.T).max() <= 1e-9 * scale and abs(np.trace(M)) <= 1e-9 * scale
    check(ok, key, [list(r) for r in matrix], "a symmetric trace-free 3×3 matrix", "not symmetric trace-free")


@dataclass(frozen=True, kw_only=True)
class PinchLoad:
    """Centre gradient ``matrix`` Π (symmetric trace-free), or raw ``force_matrix``."""

    matrix: Mat3 | None = None
    force_matrix: Mat3 | None = None

    def _validate_load(self) -> None:
        key = exactly_one(self, ("matrix", "force_matrix"))
        _check_symmetric_trace_free(key, getattr(self, key))

    def _load(self, *, time: float | None = None) -> tuple[str, np.ndarray]:
        if self.force_matrix is not None:
            return "force_matrix", np.asarray(self.force_matrix, np.float64)
        return "gradient", np.asarray(self.matrix, np.float64)


@dataclass(frozen=True, kw_only=True)
class AffineLoad:
    """Centre gradient ``gradient`` G (any 3×3), or raw ``force_matrix`` F."""

    gradient: Mat3 | None = None
    force_matrix: Mat3 | None = None

    def _validate_load(self) -> None:
        exactly_one(self, ("gradient", "force_matrix"))

    def _load(self, *, time: float | None = None) -> tuple[str, np.ndarray]:
        if self.force_matrix is not None:
            return "force_matrix", np.asarray(self.force_matrix, np.float64)
        return "gradient", np.asarray(self.gradient, np.float64)
