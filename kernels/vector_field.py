"""Divergence-free vector-field brushes (von Funck et al. 2006): v = ∇p × ∇q."""

from typing import Any

import warp as wp


@wp.func
def quintic_blend(t: Any):
    """b(t) = 6t⁵ − 15t⁴ + 10t³: 0 → 1 with zero first and second derivatives at both ends."""
    return t * t * t * (t * (t * type(t)(6.0) - type(t)(15.0)) + type(t)(10.0))


@wp.func
def quintic_blend_slope(t: Any):
    """b'(t) = 30 t²(1 − t)²."""
    s = t * (type(t)(1.0) - t)
    return type(t)(30.0) * s * s


@wp.func
def field_brush(r: Any, grad_e: Any, axis: Any, rotate: wp.int32, inner: Any, outer: Any):
    """v = ∇p × ∇q with p = (1 − b)e, q = (1 − b)f, b = b((|r| − r_i)/(r_o − r_i)) clamped.

    Translation: e = grad_e·r (grad_e = |d|u), f = axis·r (axis = w, u × w = d/|d|).
    Rotation: e = grad_e·r (grad_e = ω a), f = ½|a × r|² (axis = a).
    Expanding: v = (1 − b)² ∇e × ∇f − (1 − b)(f∇e − e∇f) × ∇b, exactly 0 for |r| ≥ r_o.
    """
    zero = type(inner)(0.0)
    one = type(inner)(1.0)
    v = r * zero
    s = wp.length(r)
    if s < outer:
        e = wp.dot(grad_e, r)
        f = wp.dot(axis, r)
        grad_f = axis
        if rotate != 0:
            f = type(inner)(0.5) * wp.length_sq(wp.cross(axis, r))
            grad_f = r - wp.dot(axis, r) * axis
        core = wp.cross(grad_e, grad_f)
        v = core
        if s > inner:
            t = (s - inner) / (outer - inner)
            keep = one - quintic_blend(t)
            grad_b = (quintic_blend_slope(t) / ((outer - inner) * s)) * r
            v = (keep * keep) * core - keep * wp.cross(f * grad_e - e * grad_f, grad_b)
    return v
