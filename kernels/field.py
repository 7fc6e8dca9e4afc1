"""The summed velocity (or displacement) field of all packed brushes at one point."""

from typing import Any

import warp as wp

from .classic import classic_field
from .constants import (
    KIND_CLASSIC,
    KIND_DYNAMIC_AFFINE,
    KIND_DYNAMIC_GRAB,
    KIND_FIELD_ROTATE,
    KIND_FIELD_TRANSLATE,
    KIND_KELVINLET_AFFINE,
    KIND_KELVINLET_GRAB,
    SHARP_REGULARIZED,
)
from .dynamic import dynamic_affine, dynamic_grab
from .grab import plain_grab
from .kelvinlet import (
    compound_affine,
    compound_affine_dd,
    compound_grab,
    compound_grab_dd,
    kelvinlet_affine,
    kelvinlet_grab,
    sharp_grab,
)
from .vector_field import field_brush


@wp.func
def kelvinlet_single(brush: Any, r: Any, eps: Any, a: Any, b: Any):
    """Single-scale Kelvinlet in the precision of r."""
    if brush.kind == KIND_KELVINLET_GRAB:
        return kelvinlet_grab(r, brush.vector, eps, a, b)
    return kelvinlet_affine(r, brush.matrix, eps, a, b)


@wp.func
def kelvinlet_compound(brush: Any, r: wp.vec3d):
    """Multi-scale Kelvinlet Σ_i w_i u_εi, or a sharp Kelvinlet, evaluated in float64."""
    if brush.kernel != SHARP_REGULARIZED:
        return sharp_grab(r, wp.vec3d(brush.vector), brush.eps[0], brush.a, brush.b, brush.kernel)
    if brush.kind == KIND_KELVINLET_GRAB:
        return compound_grab(r, wp.vec3d(brush.vector), brush.eps, brush.weights, brush.scale_count, brush.a, brush.b)
    return compound_affine(r, wp.mat33d(brush.matrix), brush.eps, brush.weights, brush.scale_count, brush.a, brush.b)


@wp.func
def kelvinlet_compound_dd(brush: Any, r: Any, tau: Any):
    """A bi- or tri-scale regularized Kelvinlet in the precision of r, cancellation-free (see
    ``compound_grab_dd``): nodes x_i = ε_i² and c = w1(x1 − x2)[(x1 − x3)] formed in float64."""
    e = brush.eps
    x1 = e[0] * e[0]
    x2 = e[1] * e[1]
    x3 = wp.where(brush.scale_count == 3, e[2] * e[2], x2)  # bi-scale: a repeated node, never read
    c = brush.weights[0] * (x1 - x2)
    if brush.scale_count == 3:
        c = c * (x1 - x3)
    x = type(r)(type(tau)(x1), type(tau)(x2), type(tau)(x3))
    if brush.kind == KIND_KELVINLET_GRAB:
        return compound_grab_dd(r, brush.vector, x, type(tau)(c), brush.scale_count, type(tau)(brush.a),
                                type(tau)(brush.b))
    return compound_affine_dd(r, brush.matrix, x, type(tau)(c), brush.scale_count, type(tau)(brush.a),
                              type(tau)(brush.b))


@wp.func
def dynamic_field(brush: Any, r: wp.vec3d, t: wp.float64):
    """A dynamic Kelvinlet load term, t seconds after its onset (float64)."""
    if brush.kind == KIND_DYNAMIC_GRAB:
        return dynamic_grab(r, wp.vec3d(brush.vector), t, brush.eps[0], brush.alpha, brush.beta, brush.density,
                            brush.pressure, brush.response)
    return dynamic_affine(r, wp.mat33d(brush.matrix), t, brush.eps[0], brush.alpha, brush.beta, brush.density,
                          brush.pressure, brush.response)


@wp.func
def brush_field(brush: Any, x: Any, tau: Any):
    """One brush's field at x, tau seconds after the segment start (its centre moves linearly)."""
    c = brush.center + tau * brush.center_velocity
    r = x - c
    u = r * type(tau)(0.0)
    if brush.kind == KIND_KELVINLET_GRAB or brush.kind == KIND_KELVINLET_AFFINE:
        if brush.scale_count == 1 and brush.kernel == SHARP_REGULARIZED:
            u = kelvinlet_single(brush, r, type(tau)(brush.eps[0]), type(tau)(brush.a), type(tau)(brush.b))
        elif brush.kernel == SHARP_REGULARIZED:
            # The plain sum of a compound cancels (Σw = 0): the 1 : 1.1 : 1.21 tri-scale sum is ~45×
            # smaller than its terms. Its divided-difference form does not, in either precision.
            u = kelvinlet_compound_dd(brush, r, tau)
        else:
            # Sharp kernels in float64: the bi-Laplacian family reaches r_e¹¹, beyond float32's range.
            u = type(r)(kelvinlet_compound(brush, wp.vec3d(r)))
    elif brush.kind == KIND_CLASSIC:
        u = classic_field(r, brush.vector, brush.matrix, brush.inv_radius, brush.falloff)
    elif brush.kind == KIND_DYNAMIC_GRAB or brush.kind == KIND_DYNAMIC_AFFINE:
        u = type(r)(dynamic_field(brush, wp.vec3d(r), wp.float64(tau) - brush.onset))
    elif brush.kind == KIND_FIELD_TRANSLATE or brush.kind == KIND_FIELD_ROTATE:
        rotate = wp.where(brush.kind == KIND_FIELD_ROTATE, 1, 0)
        u = field_brush(r, brush.vector, brush.direction, rotate, type(tau)(brush.eps[0]), type(tau)(brush.eps[1]))
    return u


@wp.func
def fast_grab(brush: Any, x: Any, tau: Any):
    """The general record's hot path: a single-scale regularized grab."""
    return plain_grab(brush.center + tau * brush.center_velocity, brush.vector, brush.grab_terms, x)


@wp.func
def field_at(
    brushes: wp.array(dtype=Any),
    targets: wp.array2d(dtype=wp.uint8),
    mesh: wp.int32,
    x: Any,
    tau: Any,
):
    """Σ over the brushes of one segment, skipping brushes that do not target this vertex's mesh."""
    u = x * type(tau)(0.0)
    for j in range(brushes.shape[0]):
        brush = brushes[j]
        if brush.targeted == 0 or targets[j, mesh] != wp.uint8(0):
            if brush.kind == KIND_KELVINLET_GRAB and brush.scale_count == 1 and brush.kernel == SHARP_REGULARIZED:
                u = u + fast_grab(brush, x, tau)
            else:
                u = u + brush_field(brush, x, tau)
    return u
