"""Regularized (and sharp) Kelvinlet brushes, with optional pins (de Goes & James 2017, 2019)."""

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, ClassVar, Self, cast

import numpy as np

from warp_kelvin.kernels.constants import SharpKernel

from . import pins as pin_solver
from .base import Brush, Vec3
from .calibration import affine_force_matrix, grab_center_coefficient, scale_ladder, sharp_center_coefficient
from .fields import KelvinletTerm
from .load_groups import AffineLoad, PinchLoad, ScaleLoad, TwistLoad
from .validation import check, exactly_one

if TYPE_CHECKING:
    from ..material import Material
    from .fields import FieldTerm
    from .pins import PinSolution

SHARP = tuple(k.label for k in SharpKernel if k is not SharpKernel.REGULARIZED)


@dataclass(frozen=True)
class PinsFrom:
    """Pin a region of a mesh: its vertices inside ``box`` ([[x0, y0, z0], [x1, y1, z1]], rest pose) or
    in the USD GeomSubset ``group``. Thinned to about the brush radius apart."""

    mesh: str
    box: tuple[Vec3, Vec3] | None = None
    group: str | None = None


@dataclass(frozen=True, kw_only=True)
class KelvinletBrush(Brush):
    """Regularized Kelvinlet fields shared by the ``kelvinlet.*`` types.

    Attributes:
        radius: ε > 0, the regularization radius (scene units).
        scales: 1, 2 or 3 (single-, bi-, tri-scale compound; falloff 1/r, 1/r³, 1/r⁵).
        scale_ratio: ε_i = radius·scale_ratio^(i−1); > 1.
        pins: world positions where the displacement is held at zero.
        pin_gradients: also hold ∇u = 0 at the pins.
        pins_from: pin a mesh region (resolved to ``pins`` when the event starts).
    """

    radius: float
    scales: int = 1
    scale_ratio: float = 1.1
    pins: tuple[Vec3, ...] | None = None
    pin_gradients: bool = False
    pins_from: PinsFrom | None = None

    def _validate(self) -> None:
        super()._validate()
        check(self.radius > 0.0, "radius", self.radius, "a length > 0")
        check(self.scales in (1, 2, 3), "scales", self.scales, "1, 2 or 3")
        check(self.scale_ratio > 1.0, "scale_ratio", self.scale_ratio, "a number > 1")
        check(not self.pin_gradients or self.pinned, "pin_gradients", value=True, allowed="pins or pins_from as well",
              reason="needs pins")
        if self.pins_from is not None:
            exactly_one(self.pins_from, ("box", "group"))
            if self.pins_from.box is not None:
                lo, hi = np.asarray(self.pins_from.box)
                check(np.all(lo <= hi), "pins_from.box", [list(lo), list(hi)],
                      "[[x0, y0, z0], [x1, y1, z1]], x0 ≤ x1 …")

    @property
    def pinned(self) -> bool:
        return bool(self.pins) or self.pins_from is not None

    def with_pins(self, positions: Sequence[Sequence[float]] | np.ndarray) -> Self:
        """This brush with ``pins_from`` resolved to explicit pins (added to any given ones)."""
        pins = tuple(self.pins or ()) + tuple(tuple(float(c) for c in p) for p in positions)
        return replace(self, pins=cast(tuple[Vec3, ...], pins), pins_from=None)

    def _ladder(self) -> tuple[np.ndarray, np.ndarray]:
        return scale_ladder(self.radius, self.scales, self.scale_ratio)

    def _load(self, *, time: float) -> tuple[str, np.ndarray]:
        """(kind, value): ``displacement`` Δ, ``force`` f, ``gradient`` G or ``force_matrix`` F."""
        raise NotImplementedError

    def center_coefficient(self, material: "Material") -> float:
        """A_c(0): a raw grab force f moves the centre by A_c(0)·f (compound-aware)."""
        return grab_center_coefficient(material.a, material.b, *self._ladder())

    def field_term(self, material: "Material", *, time: float) -> KelvinletTerm:
        """The unpinned brush's generator at ``time``: one KelvinletTerm (see ``field_terms`` for pins)."""
        eps, weights = self._ladder()
        kind, load = self._load(time=time)
        common: dict[str, Any] = dict(eps=eps, weights=weights, scale_count=self.scales, a=material.a, b=material.b)
        if kind in ("displacement", "force"):
            f = load / self.center_coefficient(material) if kind == "displacement" else load
            return KelvinletTerm(force=f, kernel=self._sharp_kernel(), **common)
        F = affine_force_matrix(load, material.a, material.b, eps, weights) if kind == "gradient" else load
        return KelvinletTerm(force_matrix=F, **common)

    def _sharp_kernel(self) -> SharpKernel:
        return SharpKernel.REGULARIZED

    def field_terms(self, material: "Material", *, center: np.ndarray, time: float) -> list["FieldTerm"]:
        """The generator's terms at ``time`` with the centre at ``center``: the brush, and one (or two,
        with gradients) Kelvinlets per pin, solved so that the pins stay put and the calibration holds."""
        if not self.pins:
            return [self.field_term(material, time=time)]
        eps, weights = self._ladder()
        kind, solution, _ = self._solve_pins(material, center=center, time=time)
        common: dict[str, Any] = dict(eps=eps, weights=weights, scale_count=self.scales, a=material.a, b=material.b)
        terms: list[FieldTerm] = [KelvinletTerm(force=solution.force, **common)]
        if kind in ("gradient", "force_matrix"):
            terms.append(KelvinletTerm(force_matrix=solution.force_matrix, **common))
        for i, p in enumerate(np.asarray(self.pins)):
            terms.append(KelvinletTerm(force=solution.pin_forces[i], fixed=p, **common))
            if solution.pin_matrices is not None:
                terms.append(KelvinletTerm(force_matrix=solution.pin_matrices[i], fixed=p, **common))
        return terms

    def _solve_pins(self, material: "Material", *, center: np.ndarray,
                    time: float) -> tuple[str, "PinSolution", tuple[np.ndarray, np.ndarray, float, float]]:
        """(load kind, PinSolution, ladder) for the centre at ``center`` and the load at ``time``."""
        eps, weights = self._ladder()
        used = eps > 0
        ladder = (eps[used], weights[used], material.a, material.b)
        kind, load = self._load(time=time)
        assert self.pins is not None
        solution = pin_solver.solve(center=center, pins=self.pins, gradients=self.pin_gradients, load_kind=kind,
                                    load=load, ladder=ladder, radius=self.radius)
        return kind, solution, ladder

    def pin_residual(self, material: "Material", points: np.ndarray, *, time: float) -> float:
        """max |u| over ``points`` relative to the brush's scale (|Δ|, or |G|·radius), in float64."""
        center = self.center_at(time)
        kind, solution, ladder = self._solve_pins(material, center=center, time=time)
        u = pin_solver.field_at(points, solution, center=center, pins=np.asarray(self.pins), ladder=ladder)
        _, load = self._load(time=time)
        scale = np.linalg.norm(load) * (1.0 if kind in ("displacement", "force") else self.radius)
        return float(np.linalg.norm(u, axis=1).max() / max(scale, 1e-300))


@dataclass(frozen=True, kw_only=True)
class KelvinletGrab(KelvinletBrush):
    """``kelvinlet.grab``: a drag stroke (``displacement`` or ``path``) or a raw ``force``.

    Attributes:
        kernel: ``regularized`` (default), or a sharp Kelvinlet (single-scale, no pins):
            ``laplacian``, ``bilaplacian``, ``cusp``, ``cusp-bilaplacian``.
        displacement: the tip's travel Δ; the centre moves from ``center`` to ``center + Δ``.
        force: the paper's raw f (fixed centre); the generator is u(f).
    """

    type: ClassVar[str] = "kelvinlet.grab"
    kernel: str = "regularized"
    displacement: Vec3 | None = None
    force: Vec3 | None = None

    def _validate(self) -> None:
        super()._validate()
        check(self.kernel in ("regularized",) + SHARP, "kernel", self.kernel, ", ".join(("regularized",) + SHARP))
        if self.kernel != "regularized":
            check(self.scales == 1, "scales", self.scales, "1 for sharp kernels", "sharp kernels are single-scale")
            check(not self.pinned, "pins", self.pins, "no pins with sharp kernels",
                  "pins superpose regularized Kelvinlets")
        if exactly_one(self, ("displacement", "path", "force")) != "path":
            self._require_centre()

    def _stroke_translation(self) -> np.ndarray:
        if self.displacement is None:
            return np.zeros(3)
        return np.asarray(self.displacement, dtype=np.float64)

    def _load(self, *, time: float) -> tuple[str, np.ndarray]:
        if self.force is not None:
            return "force", np.asarray(self.force, dtype=np.float64)
        # The tip velocity equals the stroke velocity.
        return "displacement", self.center_velocity(time) * self.duration

    def center_coefficient(self, material: "Material") -> float:
        if self.kernel != "regularized":
            return sharp_center_coefficient(self.kernel, material.a, material.b, self.radius)
        return super().center_coefficient(material)

    def _sharp_kernel(self) -> SharpKernel:
        return SharpKernel[self.kernel.upper().replace("-", "_")]


@dataclass(frozen=True, kw_only=True)
class KelvinletTwist(TwistLoad, KelvinletBrush):
    """``kelvinlet.twist``: rotation by ``angle`` (radians) about a unit ``axis`` at the centre, or a raw
    ``torque`` q."""

    type: ClassVar[str] = "kelvinlet.twist"

    def _validate(self) -> None:
        KelvinletBrush._validate(self)

        self._validate_load()


@dataclass(frozen=True, kw_only=True)
class KelvinletScale(ScaleLoad, KelvinletBrush):
    """``kelvinlet.scale``: final linear stretch ``factor`` at the centre (0.1: +10 %), or raw ``strength`` s."""

    type: ClassVar[str] = "kelvinlet.scale"

    def _validate(self) -> None:
        KelvinletBrush._validate(self)

        self._validate_load()


@dataclass(frozen=True, kw_only=True)
class KelvinletPinch(PinchLoad, KelvinletBrush):
    """``kelvinlet.pinch``: centre gradient ``matrix`` Π (symmetric trace-free), or raw ``force_matrix``."""

    type: ClassVar[str] = "kelvinlet.pinch"

    def _validate(self) -> None:
        KelvinletBrush._validate(self)

        self._validate_load()


@dataclass(frozen=True, kw_only=True)
class KelvinletAffine(AffineLoad, KelvinletBrush):
    """``kelvinlet.affine``: centre gradient ``gradient`` G (any 3×3), or raw ``force_matrix`` F."""

    type: ClassVar[str] = "kelvinlet.affine"

    def _validate(self) -> None:
        KelvinletBrush._validate(self)

        self._validate_load()
