"""Classic falloff brushes: a transformation generator times a falloff w(d)."""

from typing import Any

import warp as wp

from .constants import FALLOFF_CONSTANT, FALLOFF_GAUSSIAN, FALLOFF_LINEAR, FALLOFF_SMOOTH


@wp.func
def falloff_weight(d: Any, falloff: wp.int32):
    """w(d) for d = |x − c|/radius; every falloff is 0 for d ≥ 1."""
    zero = type(d)(0.0)
    one = type(d)(1.0)
    w = zero
    if d < one:
        if falloff == FALLOFF_SMOOTH:
            s = one - d * d
            w = s * s * s
        elif falloff == FALLOFF_LINEAR:
            w = one - d
        elif falloff == FALLOFF_CONSTANT:
            w = one
        elif falloff == FALLOFF_GAUSSIAN:
            # σ = radius/3, shifted so that it reaches 0 at the radius.
            tail = wp.exp(type(d)(-4.5))
            w = (wp.exp(type(d)(-4.5) * d * d) - tail) / (one - tail)
    return w


@wp.func
def classic_field(r: Any, translation: Any, L: Any, inv_radius: Any, falloff: wp.int32):
    """Generator of a classic brush: w(|r|/R)·(Δ + L r) (grab: L = 0; twist, scale, shear: Δ = 0)."""
    w = falloff_weight(wp.length(r) * inv_radius, falloff)
    return w * (translation + L * r)
