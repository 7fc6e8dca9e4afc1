"""``dynamic.follow``: secondary motion driven by the animation — jiggle and follow-through.

The load is the inertial force of a region's motion, f(t) = −m·a(t): on the load grid
t_j = j·h (h = 1/(fps·substeps), anchored at t = 0), an impulse of momentum
p_j = −m (c(t_j + h) − 2c(t_j) + c(t_j − h))/h, c being the region's centre in the animation (the
momentum the region's acceleration carries over one grid step; exact superposition of impulse
Kelvinlets, de Goes & James 2018). Each impulse is evaluated in the body's frame: its direction
is taken back to the rest pose by the region's rotation at t_j, it acts at the region's rest
centre on the rest pose, and the displacement it makes is carried onto the animated pose with
every vertex's own rotation — so the waves travel with the body.

The scene computes the loads from the animation (``with_loads``); a brush made by hand has none.
"""

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar, Self

import numpy as np

from warp_kelvin.kernels.constants import Response

from ..errors import BrushError
from ..material import MAX_MAGNITUDE, Material
from .base import BrushBase, Vec3
from .dynamic import wave_speeds
from .fields import DynamicTerm
from .validation import check

# A settled impulse (of any dynamic brush) leaves the sum once its shear front, the slower wave, is SETTLE_RADII
# radii past the farthest vertex it reaches: the regularized pulse is then below 1e-7 of its peak at the centre
# (2.2e-8 at most over ν ∈ {0.3, 0.5} and reach/ε ∈ [0, 10], measured with the closed forms in mpmath).
SETTLE_RADII = 24.0


@dataclass(frozen=True)
class FollowRegion:
    """What the load follows: the vertices of ``mesh`` inside ``box`` ([[x0, y0, z0], [x1, y1, z1]],
    rest pose), in the USD GeomSubset ``group``, or the single ``vertex``."""

    mesh: str
    box: tuple[Vec3, Vec3] | None = None
    group: str | None = None
    vertex: int | None = None


@dataclass(frozen=True, kw_only=True)
class DynamicFollow(BrushBase):
    """``dynamic.follow``: the inertial load of a region's motion, as elastic waves that ride along.

    Attributes:
        radius: ε > 0.
        region: ``{mesh, box | group | vertex}``: the part of the body whose motion is the load.
        mass: m, the mass whose inertia loads the body (default: ρ·(4/3)πε³, the mass of a ball of
            the radius in the brush's material).
        limit: a soft bound on the displacement, L·tanh(|u|/L) (none by default).
        shear_modulus, poisson_ratio, density: the brush's own material (default: ``[material]``).
    """

    type: ClassVar[str] = "dynamic.follow"
    dynamic: ClassVar[bool] = True
    evaluation: ClassVar[str] = "rest"  # closed form, on the rest pose

    radius: float
    region: FollowRegion | None = None
    mass: float | None = None
    limit: float | None = None
    shear_modulus: float | None = None
    poisson_ratio: float | None = None
    density: float | None = None

    def _validate(self) -> None:
        if self.center is not None:
            raise BrushError("not used: the region's motion places the load", key="center", value=list(self.center),
                             allowed="no center (region = {mesh, box | group | vertex})")
        if self.anchor is not None:
            raise BrushError("not used", key="anchor", value=dataclasses.asdict(self.anchor),
                             allowed="region = {mesh, vertex} for one vertex")
        if self.region is None:
            raise BrushError("missing key", key="region", allowed="{mesh, box}, {mesh, group} or {mesh, vertex}")
        given = [k for k in ("box", "group", "vertex") if getattr(self.region, k) is not None]
        if len(given) != 1:
            got = f" (got {', '.join(given)})" if given else ""
            raise BrushError(f"give exactly one of box, group or vertex{got}",
                             key=f"region.{given[-1] if given else 'box'}",
                             allowed="exactly one of region.box, region.group and region.vertex")
        if self.region.box is not None:
            lo, hi = np.asarray(self.region.box)
            check(bool(np.all(lo <= hi)), "region.box", [list(lo), list(hi)], "[[x0, y0, z0], [x1, y1, z1]], x0 ≤ x1 …")
        if self.region.vertex is not None:
            check(self.region.vertex >= 0, "region.vertex", self.region.vertex, "a vertex index ≥ 0")
        check(self.radius > 0.0, "radius", self.radius, "a length > 0")
        for key in ("mass", "limit"):
            value = getattr(self, key)
            if value is not None:
                check(value > 0.0, key, value, "a number > 0")
        for key in ("shear_modulus", "density"):  # the material's range: wave speeds √(μ/ρ) within 1e15
            value = getattr(self, key)
            if value is not None:
                check(1.0 / MAX_MAGNITUDE <= value <= MAX_MAGNITUDE, key, value,
                      f"a number in [{1.0 / MAX_MAGNITUDE:g}, {MAX_MAGNITUDE:g}]")
        if self.poisson_ratio is not None:
            check(0.0 <= self.poisson_ratio <= 0.5, "poisson_ratio", self.poisson_ratio, "a number in [0, 0.5]")

    # -- the loads, from the scene ------------------------------------------------------------------

    def with_loads(self, center: np.ndarray, times: np.ndarray, momenta: np.ndarray) -> Self:
        """This brush with its resolved rest centre, impulse times (s) and rest-frame momenta (k, 3)."""
        out = dataclasses.replace(self)
        object.__setattr__(out, "_center", np.asarray(center, dtype=np.float64))
        object.__setattr__(out, "_times", np.asarray(times, dtype=np.float64))
        object.__setattr__(out, "_momenta", np.asarray(momenta, dtype=np.float64).reshape(-1, 3))
        return out

    @property
    def impulses(self) -> tuple[np.ndarray, np.ndarray]:
        """(times (k,), rest-frame momenta (k, 3)); empty before the scene resolves the loads."""
        return getattr(self, "_times", np.zeros(0)), getattr(self, "_momenta", np.zeros((0, 3)))

    def material_of(self, scene: Material) -> Material:
        """The brush's material: the scene's, with the brush's own keys over it."""
        return Material(shear_modulus=self.shear_modulus or scene.shear_modulus,
                        poisson_ratio=scene.poisson_ratio if self.poisson_ratio is None else self.poisson_ratio,
                        density=self.density or scene.density)

    def mass_in(self, scene: Material) -> float:
        return self.mass if self.mass is not None else self.material_of(scene).density * 4.0 / 3.0 * math.pi \
            * self.radius**3

    # -- the timeline ------------------------------------------------------------------------------

    @property
    def end(self) -> float:
        return self.start  # closed form: never in the velocity field

    def breakpoints(self) -> list[float]:
        return []  # nothing to cut the integration at

    def center_at(self, t: float) -> np.ndarray:
        return getattr(self, "_center", np.zeros(3))

    def center_velocity(self, t: float) -> np.ndarray:
        return np.zeros(3)

    def load_size(self, material: Material) -> float | None:
        return None

    def advection_warning(self, material: Material) -> str | None:
        return None

    def load_terms(self, material: Material, *, velocity: bool) -> list[DynamicTerm]:
        """One pulse (or pulse-rate) term per impulse, in the brush's material."""
        own = self.material_of(material)
        alpha, beta, pressure = wave_speeds(own)
        response = Response.PULSE_RATE if velocity else Response.PULSE
        times, momenta = self.impulses
        return [DynamicTerm(onset=float(t), response=response, radius=self.radius, alpha=alpha if pressure else 0.0,
                            beta=beta, pressure=pressure, density=own.density, a=own.a, b=own.b, force=p.copy())
                for t, p in zip(times, momenta)]
