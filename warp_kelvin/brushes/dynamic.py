"""Dynamic Kelvinlet brushes (de Goes & James 2018): elastic waves on the timeline.

A dynamic brush is a sum of load terms c_k·g(t − t_k) at a fixed centre: ``impulse`` (one pulse),
``step`` (one push), ``hold`` (push at start, minus push at start + hold) and ``keys`` (a push per
key, scaled by the jump in level). ``evaluation = "onset"`` (default) adds Σ u_k(X_k, t) to the
output, X_k being the positions at term k's onset; ``"rest"`` evaluates every term at the rest
positions X; ``"advected"`` adds the velocity ∂t u_k (the pulse for pushes, ∂t of the pulse for an
impulse) to the velocity field at the current positions.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from warp_kelvin.kernels.constants import Response

from ..errors import BrushError
from .base import BrushBase, Vec3
from .calibration import affine_force_matrix
from .fields import DynamicTerm
from .load_groups import AffineLoad, PinchLoad, ScaleLoad, TwistLoad
from .validation import check, exactly_one

if TYPE_CHECKING:
    from ..material import Material

PROFILES = ("impulse", "step", "hold", "keys")
EVALUATIONS = ("onset", "rest", "advected")


def wave_speeds(material: "Material") -> tuple[float, float, bool]:
    """(α, β, pressure): pressure and shear wave speeds; at ν = ½, α = ∞ and there is no pressure wave."""
    mu, nu, rho = material.shear_modulus, material.poisson_ratio, material.density
    beta = math.sqrt(mu / rho)
    if nu >= 0.5:
        return math.inf, beta, False
    lam = 2.0 * mu * nu / (1.0 - 2.0 * nu)
    return math.sqrt((lam + 2.0 * mu) / rho), beta, True


def _centre_series(t: float, eps: float, gamma: float, rho: float) -> tuple[float, float]:
    """U_γ(0, t) and its r² coefficient U₂ (de Goes & James 2018, Eq. 10 and its small-r series) for the pulse."""
    c2 = (gamma * t) ** 2
    S2 = eps * eps + c2
    U0 = 5 * eps**4 * t / (8 * math.pi * rho * S2**3.5)
    U2 = -21 * eps**4 * t * (eps * eps - 2 * c2) / (16 * math.pi * rho * S2**5.5)
    return U0, U2


def _peak(fn: Callable[[float], float], t_scale: float) -> float:
    """max over t > 0 of a smooth one-humped ``fn`` (float64): log-spaced scan, then golden section."""
    ts = t_scale * np.logspace(-4, 3, 1401)
    values = np.array([fn(t) for t in ts])
    i = int(np.argmax(values))
    lo, hi = ts[max(i - 1, 0)], ts[min(i + 1, len(ts) - 1)]
    g = (math.sqrt(5) - 1) / 2
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = fn(a), fn(b)
    for _ in range(200):
        if hi - lo <= 1e-15 * hi:
            break
        if fa < fb:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = fn(b)
        else:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = fn(a)
    return max(fa, fb, values[i])


@dataclass(frozen=True, kw_only=True)
class DynamicBrush(BrushBase):
    """Fields shared by the ``dynamic.*`` types (single-scale, no pins, fixed centre).

    Attributes:
        radius: ε > 0.
        profile: ``impulse``, ``step`` (default), ``hold`` or ``keys``.
        hold: seconds the load is held (``profile = "hold"``).
        keys: ``[[t, level], …]``: t relative to start (increasing, ≥ 0), the load level from then
            on (``profile = "keys"``); level 1 is the calibrated load.
        evaluation: ``onset`` (default): each load term in closed form at the positions the mesh
            has at the term's onset; ``rest``: at the rest positions; ``advected``: its velocity
            integrated along the moving vertices with the static brushes.
    """

    dynamic: ClassVar[bool] = True

    radius: float
    profile: str = "step"
    hold: float | None = None
    keys: tuple[tuple[float, float], ...] | None = None
    evaluation: str = "onset"

    def _validate(self) -> None:
        super()._validate()
        check(self.radius > 0.0, "radius", self.radius, "a length > 0")
        check(self.profile in PROFILES, "profile", self.profile, ", ".join(PROFILES))
        check(self.evaluation in EVALUATIONS, "evaluation", self.evaluation, ", ".join(EVALUATIONS))
        check((self.hold is not None) == (self.profile == "hold"), "hold", self.hold,
              "seconds > 0 with profile = \"hold\", and only then", "missing" if self.hold is None else "unused")
        if self.hold is not None:
            check(self.hold > 0.0, "hold", self.hold, "seconds > 0")
        check((self.keys is not None) == (self.profile == "keys"), "keys", self.keys,
              "[[t, level], …] with profile = \"keys\", and only then", "missing" if self.keys is None else "unused")
        if self.keys is not None:
            check(len(self.keys) >= 1, "keys", [], "at least one [t, level]")
            times = [k[0] for k in self.keys]
            check(times[0] >= 0.0, "keys[0][0]", times[0], "a time ≥ 0 (relative to start)")
            for i in range(1, len(times)):
                check(times[i] > times[i - 1], f"keys[{i}][0]", times[i], "key times strictly increasing")

    # -- the timeline --------------------------------------------------------------------------------

    @property
    def end(self) -> float:
        """Advected waves act from the start on; onset and rest brushes are never in the velocity field."""
        return math.inf if self.evaluation == "advected" else self.start

    def breakpoints(self) -> list[float]:
        """Load onsets: start, the hold's end, every key."""
        return sorted({t for t, _ in self._terms()})

    def center_at(self, t: float) -> np.ndarray:
        return np.asarray(self.center, dtype=np.float64)

    def center_velocity(self, t: float) -> np.ndarray:
        return np.zeros(3)

    def _terms(self) -> list[tuple[float, float]]:
        """Load terms (absolute onset, coefficient c_k) of the profile."""
        if self.profile in ("impulse", "step"):
            return [(self.start, 1.0)]
        if self.profile == "hold":
            assert self.hold is not None
            return [(self.start, 1.0), (self.start + self.hold, -1.0)]
        assert self.keys is not None
        terms, level = [], 0.0
        for t, new in self.keys:
            if new != level:
                terms.append((self.start + t, new - level))
            level = new
        return terms

    # -- calibration -----------------------------------------------------------------------------------

    def _static_grab_factor(self, material: "Material") -> float:
        """Static single-scale calibration f = 2ε/(3a − 2b)·Δ: the push settles at Δ."""
        return 2.0 * self.radius / (3.0 * material.a - 2.0 * material.b)

    def _impulse_peak(self, material: "Material",
                      fn: Callable[[tuple[float, float], tuple[float, float]], float]) -> float:
        alpha, beta, pressure = wave_speeds(material)
        rho, eps = material.density, self.radius

        def value(t: float) -> float:
            Ua = _centre_series(t, eps, alpha, rho) if pressure else (0.0, 0.0)
            Ub = _centre_series(t, eps, beta, rho)
            return fn(Ua, Ub)

        return _peak(value, eps / beta)

    def load_size(self, material: "Material") -> float | None:
        """The displacement the load asks for, scene units: |Δ|, ‖G‖·radius, or for a raw force the
        static centre displacement (3a − 2b)/(2ε)·|f|; None for a raw force matrix."""
        raise NotImplementedError

    def advection_warning(self, material: "Material") -> str | None:
        """A warning when ``advected`` carries a load larger than a quarter of the radius (the advected
        result then departs visibly from the closed form: it is exact only to first order)."""
        size = self.load_size(material) if self.evaluation == "advected" else None
        if size is None or size <= 0.25 * self.radius:
            return None
        return (f"evaluation = \"advected\" with a load of {size:.3g} (more than a quarter of the radius "
                f"{self.radius:g}) departs from the closed form; \"onset\" is exact")

    def load_terms(self, material: "Material", *, velocity: bool) -> list[DynamicTerm]:
        """One DynamicTerm per load term of the profile: displacement responses (push, or pulse for an
        impulse) or, with ``velocity``, their time derivatives (pulse, or ∂t pulse)."""
        alpha, beta, pressure = wave_speeds(material)
        grab, load = _calibrated_load(self, material)
        impulse = self.profile == "impulse"
        if velocity:
            response = Response.PULSE_RATE if impulse else Response.PULSE
        else:
            response = Response.PULSE if impulse else Response.PUSH
        out = []
        for onset, coefficient in self._terms():
            term = DynamicTerm(onset=onset, response=response, radius=self.radius, alpha=alpha if pressure else 0.0,
                               beta=beta, pressure=pressure, density=material.density, a=material.a, b=material.b)
            if grab:
                term.force = coefficient * load
            else:
                term.force_matrix = coefficient * load
            out.append(term)
        return out

    def _dynamic_load(self, material: "Material") -> tuple[bool, np.ndarray]:
        """(grab?, f or F) for one unit load term: True and a force, or False and a force matrix."""
        raise NotImplementedError


@lru_cache(maxsize=256)
def _calibrated_load(brush: DynamicBrush, material: "Material") -> tuple[bool, np.ndarray]:
    """(grab?, load) of one unit load term, computed once per brush and material (an impulse's
    calibration searches for the peak over time)."""
    return brush._dynamic_load(material)


@dataclass(frozen=True, kw_only=True)
class DynamicGrab(DynamicBrush):
    """``dynamic.grab``: a calibrated ``displacement`` of the centre, or a raw ``force``.

    Step-type profiles settle at the displacement once the waves have passed; an impulse peaks at
    it exactly (the maximum over time of the closed-form A(0, t), found in float64).
    """

    type: ClassVar[str] = "dynamic.grab"
    displacement: Vec3 | None = None
    force: Vec3 | None = None

    def _validate(self) -> None:
        super()._validate()
        exactly_one(self, ("displacement", "force"))

    def load_size(self, material: "Material") -> float:
        if self.force is not None:
            return float(np.linalg.norm(self.force)) / self._static_grab_factor(material)
        assert self.displacement is not None
        return float(np.linalg.norm(self.displacement))

    def _dynamic_load(self, material: "Material") -> tuple[bool, np.ndarray]:
        if self.force is not None:
            return True, np.asarray(self.force, np.float64)
        delta = np.asarray(self.displacement, np.float64)
        if self.profile != "impulse":
            return True, delta * self._static_grab_factor(material)
        peak = self._impulse_peak(material, lambda Ua, Ub: Ua[0] + 2 * Ub[0])  # A(0, t) = U_α + 2U_β
        return True, delta / peak


@dataclass(frozen=True, kw_only=True)
class DynamicAffineBrush(DynamicBrush):
    """Dynamic twist, scale, pinch and affine: the static twin's calibrated group (∇u at the centre)
    or raw force matrix. Step-type profiles settle at the static calibration; an impulse scales it
    so that the norm of the centre gradient peaks at the requested ‖G‖."""

    if TYPE_CHECKING:  # from the load group each type mixes in
        def _validate_load(self) -> None: ...
        def _load(self, *, time: float | None = None) -> tuple[str, np.ndarray]: ...

    def _validate(self) -> None:
        super()._validate()
        self._validate_load()

    def load_size(self, material: "Material") -> float | None:
        kind, value = self._load()
        return None if kind == "force_matrix" else float(np.linalg.norm(value)) * self.radius

    def _dynamic_load(self, material: "Material") -> tuple[bool, np.ndarray]:
        kind, value = self._load()
        if kind == "force_matrix":
            return False, value
        one = np.array([self.radius, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
        F = affine_force_matrix(value, material.a, material.b, *one)
        if self.profile == "impulse":
            eye = np.eye(3)

            def gradient_norm(Ua: tuple[float, float], Ub: tuple[float, float]) -> float:

                # ∇ũ(0, t) = a1 F + b1 (Fᵀ + tr(F) I), a1 = 2U₂α + 8U₂β, b1 = 2(U₂α − U₂β)
                a1, b1 = 2 * Ua[1] + 8 * Ub[1], 2 * (Ua[1] - Ub[1])
                return float(np.linalg.norm(a1 * F + b1 * (F.T + np.trace(F) * eye)))

            peak = self._impulse_peak(material, gradient_norm)
            if peak == 0.0:
                raise BrushError("this gradient produces no centre gradient", key="gradient")
            F = F * np.linalg.norm(value) / peak
        return False, F


@dataclass(frozen=True, kw_only=True)
class DynamicTwist(TwistLoad, DynamicAffineBrush):
    """``dynamic.twist``: a pure shear wave (independent of α)."""

    type: ClassVar[str] = "dynamic.twist"


@dataclass(frozen=True, kw_only=True)
class DynamicScale(ScaleLoad, DynamicAffineBrush):
    """``dynamic.scale``: a pure pressure wave (zero at ν = ½, where it is an input error)."""

    type: ClassVar[str] = "dynamic.scale"


@dataclass(frozen=True, kw_only=True)
class DynamicPinch(PinchLoad, DynamicAffineBrush):
    """``dynamic.pinch``."""

    type: ClassVar[str] = "dynamic.pinch"


@dataclass(frozen=True, kw_only=True)
class DynamicAffine(AffineLoad, DynamicAffineBrush):
    """``dynamic.affine``."""

    type: ClassVar[str] = "dynamic.affine"
