"""Linear elastic material of a scene."""

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from .errors import SceneError, did_you_mean

# Every number of a scene or brush: |value| ≤ 1e15. Beyond, the squares the kernels form (r² + ε²)
# overflow float32 (from ~1.8e19) and then float64 (from ~1.3e154).
MAX_MAGNITUDE = 1e15
# μ and ρ in [1e-15, 1e15]: the wave speeds √(μ/ρ) then stay within 1e15 (1e300 and 1e-300 made NaN fields)
_RANGE = f"a number in [{1 / MAX_MAGNITUDE:g}, {MAX_MAGNITUDE:g}]"


def _in_range(value: float) -> bool:
    return 1.0 / MAX_MAGNITUDE <= value <= MAX_MAGNITUDE


class _MaterialType(type):
    """A keyword ``Material`` lacks is a SceneError naming it (with a did-you-mean), not a TypeError."""

    def __call__(cls, *args: object, **kwargs: object) -> object:
        names: list[str] = [f.name for f in dataclasses.fields(cls)] if dataclasses.is_dataclass(cls) else []
        for key in kwargs:
            if names and key not in names:
                raise SceneError(f"unknown key{did_you_mean(key, names)}", key=f"material.{key}",
                                 allowed=", ".join(names))
        if args and names:
            raise SceneError("Material takes its values as keyword arguments", key="material",
                             allowed=", ".join(names))
        return super().__call__(*args, **kwargs)


@dataclass(frozen=True, kw_only=True)
class Material(metaclass=_MaterialType):
    """Isotropic linear elastic material.

    Attributes:
        shear_modulus: μ in [1e-15, 1e15] (Pa in consistent units). Calibrated brushes do not depend on it.
        poisson_ratio: ν ∈ [0, 0.5]; 0.5 is incompressible (grab, twist and pinch are then
            divergence-free; the scale brush does not exist).
        density: ρ in [1e-15, 1e15], used by dynamic brushes.
    """

    shear_modulus: float = 1.0
    poisson_ratio: float = 0.45
    density: float = 1.0

    def __post_init__(self) -> None:
        for key, value, ok, allowed in (
            ("shear_modulus", self.shear_modulus, _in_range, _RANGE),
            ("poisson_ratio", self.poisson_ratio, lambda v: 0.0 <= v <= 0.5, "a number in [0, 0.5]"),
            ("density", self.density, _in_range, _RANGE),
        ):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
                raise SceneError("must be a number", key=f"material.{key}", value=value, allowed=allowed)
            value = float(value)  # NumPy scalars of either precision, plain ints and floats alike
            if not math.isfinite(value) or not ok(value):
                raise SceneError("out of range", key=f"material.{key}", value=value, allowed=allowed)
            object.__setattr__(self, key, value)

    @property
    def a(self) -> float:
        """a = 1/(4πμ)."""
        return 1.0 / (4.0 * math.pi * self.shear_modulus)

    @property
    def b(self) -> float:
        """b = a/(4(1 − ν))."""
        return self.a / (4.0 * (1.0 - self.poisson_ratio))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Self:

        """Build from a ``[material]`` table; unknown keys are errors."""
        allowed = ("shear_modulus", "poisson_ratio", "density")
        for key in d:
            if key not in allowed:
                raise SceneError("unknown key", key=f"material.{key}", allowed=", ".join(allowed))
        return cls(**d)
