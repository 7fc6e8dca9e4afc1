"""Linear elastic material of a scene."""

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from .errors import SceneError


@dataclass(frozen=True, kw_only=True)
class Material:
    """Isotropic linear elastic material.

    Attributes:
        shear_modulus: μ > 0 (Pa in consistent units). Calibrated brushes do not depend on it.
        poisson_ratio: ν ∈ [0, 0.5]; 0.5 is incompressible (grab, twist and pinch are then
            divergence-free; the scale brush does not exist).
        density: ρ > 0, used by dynamic brushes.
    """

    shear_modulus: float = 1.0
    poisson_ratio: float = 0.45
    density: float = 1.0

    def __post_init__(self) -> None:
        for key, value, ok, allowed in (
            ("shear_modulus", self.shear_modulus, lambda v: v > 0, "a finite number > 0"),
            ("poisson_ratio", self.poisson_ratio, lambda v: 0.0 <= v <= 0.5, "a number in [0, 0.5]"),
            ("density", self.density, lambda v: v > 0, "a finite number > 0"),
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
