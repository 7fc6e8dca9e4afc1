"""Differentiable float64 static Kelvinlets and integrator steps (for fitting brushes by autodiff).

The production kernels (kelvinlet.py, integrators.py, grab.py) are built without adjoints; this
module is built with them (``enable_backward``) and holds its own ``@wp.func`` field code, written
from the closed forms of de Goes & James 2017 (Eqs. 6, 8, 10, 12, 15–17), so that ``wp.Tape``
reaches every brush parameter: centre, radius, the raw load (f, q, s, P or F) and the material's
a = 1/(4πμ) and b = a/(4(1−ν)).

Parameters are 2D arrays of shape (R, B): B brushes, R = 1 (one set shared by every vertex) or
R = N (one replica per vertex: vertices move independently, so one backward pass seeded with the
same output component at every vertex gives that component's whole Jacobian, row by row).
``replicated`` is 0 or 1 and picks the row ``i·replicated``.

Adjoint-safe forms only: the loop over brushes is a plain sum (no iteration reads another's
result), no in-place ``*=`` or ``/=``, and the compound scales are unrolled conditionals.
"""

from enum import IntEnum

import warp as wp

wp.set_module_options({"enable_backward": True})


class FitFamily(IntEnum):
    """Static Kelvinlet families of the differentiable kernels (raw loads, fixed centres)."""

    GRAB = 0  # vector load: the force f (Eq. 6)
    TWIST = 1  # vector load: the torque q, F = [q]× (Eq. 15)
    SCALE = 2  # scalar load: the strength s, F = s I (Eq. 16)
    PINCH = 3  # matrix load: P, symmetric trace-free (Eq. 17)
    AFFINE = 4  # matrix load: any force matrix F (Eq. 12)


FIT_GRAB = wp.constant(int(FitFamily.GRAB))
FIT_TWIST = wp.constant(int(FitFamily.TWIST))
FIT_SCALE = wp.constant(int(FitFamily.SCALE))
FIT_PINCH = wp.constant(int(FitFamily.PINCH))
FIT_AFFINE = wp.constant(int(FitFamily.AFFINE))

vec3d = wp.vec3d
mat33d = wp.mat33d
f64 = wp.float64


@wp.func
def d_grab(r: vec3d, f: vec3d, eps: f64, a: f64, b: f64):
    """u = [A I + B r rᵀ] f, A = (a − b)/r_e + a ε²/(2 r_e³), B = b/r_e³ (Eq. 6)."""
    e2 = eps * eps
    re = wp.sqrt(wp.dot(r, r) + e2)
    A = (a - b) / re + f64(0.5) * a * e2 / (re * re * re)
    B = b / (re * re * re)
    return A * f + (B * wp.dot(r, f)) * r


@wp.func
def d_twist(r: vec3d, q: vec3d, eps: f64, a: f64, b: f64):
    """t(r) = −a (1/r_e³ + 3ε²/(2 r_e⁵)) (q × r) (Eq. 15)."""
    e2 = eps * eps
    re2 = wp.dot(r, r) + e2
    re3 = re2 * wp.sqrt(re2)
    re5 = re3 * re2
    return (-a * (f64(1.0) / re3 + f64(1.5) * e2 / re5)) * wp.cross(q, r)


@wp.func
def d_scale(r: vec3d, s: f64, eps: f64, a: f64, b: f64):
    """s(r) = (2b − a)(1/r_e³ + 3ε²/(2 r_e⁵)) s r (Eq. 16)."""
    e2 = eps * eps
    re2 = wp.dot(r, r) + e2
    re3 = re2 * wp.sqrt(re2)
    re5 = re3 * re2
    return ((f64(2.0) * b - a) * (f64(1.0) / re3 + f64(1.5) * e2 / re5) * s) * r


@wp.func
def d_pinch(r: vec3d, P: mat33d, eps: f64, a: f64, b: f64):
    """p(r) = (2b − a)/r_e³ P r − (3/(2 r_e⁵)) [2b (rᵀPr) I + a ε² P] r (Eq. 17; P symmetric trace-free)."""
    e2 = eps * eps
    re2 = wp.dot(r, r) + e2
    re3 = re2 * wp.sqrt(re2)
    re5 = re3 * re2
    Pr = P * r
    c = f64(1.5) / re5
    return ((f64(2.0) * b - a) / re3 - c * a * e2) * Pr - (c * f64(2.0) * b * wp.dot(r, Pr)) * r


@wp.func
def d_affine(r: vec3d, F: mat33d, eps: f64, a: f64, b: f64):
    """ũ(r) = −a(1/r_e³ + 3ε²/(2 r_e⁵)) F r + (b/r_e³)[(F + Fᵀ) r + tr(F) r] − (3b/r_e⁵)(rᵀFr) r (Eq. 12)."""
    e2 = eps * eps
    re2 = wp.dot(r, r) + e2
    re3 = re2 * wp.sqrt(re2)
    re5 = re3 * re2
    Fr = F * r
    trF = F[0, 0] + F[1, 1] + F[2, 2]
    u = (-a * (f64(1.0) / re3 + f64(1.5) * e2 / re5)) * Fr
    u = u + (b / re3) * (Fr + wp.transpose(F) * r + trF * r)
    return u - (f64(3.0) * b / re5 * wp.dot(r, Fr)) * r


@wp.func
def d_single(r: vec3d, family: int, eps: f64, vector: vec3d, scalar: f64, matrix: mat33d, a: f64, b: f64):
    """One scale of one brush: the family picks which load is read."""
    u = vec3d()
    if family == FIT_GRAB:
        u = d_grab(r, vector, eps, a, b)
    if family == FIT_TWIST:
        u = d_twist(r, vector, eps, a, b)
    if family == FIT_SCALE:
        u = d_scale(r, scalar, eps, a, b)
    if family == FIT_PINCH:
        u = d_pinch(r, matrix, eps, a, b)
    if family == FIT_AFFINE:
        u = d_affine(r, matrix, eps, a, b)
    return u


@wp.func
def d_compound(r: vec3d, family: int, scale_count: int, radius: f64, ladder: vec3d, weights: vec3d,
               vector: vec3d, scalar: f64, matrix: mat33d, a: f64, b: f64):
    """Σ_i w_i u_εi with ε_i = radius·ladder_i (Eqs. 8, 10); the same raw load at every scale."""
    u = weights[0] * d_single(r, family, radius * ladder[0], vector, scalar, matrix, a, b)
    if scale_count > 1:
        u = u + weights[1] * d_single(r, family, radius * ladder[1], vector, scalar, matrix, a, b)
    if scale_count > 2:
        u = u + weights[2] * d_single(r, family, radius * ladder[2], vector, scalar, matrix, a, b)
    return u


@wp.func
def d_velocity(x: vec3d, row: int, families: wp.array(dtype=int), scale_counts: wp.array(dtype=int),
               ladders: wp.array(dtype=vec3d), weights: wp.array(dtype=vec3d),
               center: wp.array2d(dtype=vec3d), radius: wp.array2d(dtype=f64),
               vector: wp.array2d(dtype=vec3d), scalar: wp.array2d(dtype=f64),
               matrix: wp.array2d(dtype=mat33d), a: f64, b: f64):
    """Σ over brushes of the generator (duration 1): a plain sum, safe to differentiate."""
    v = vec3d()
    for k in range(families.shape[0]):
        v = v + d_compound(x - center[row, k], families[k], scale_counts[k], radius[row, k], ladders[k],
                           weights[k], vector[row, k], scalar[row, k], matrix[row, k], a, b)
    return v


@wp.kernel
def d_field_kernel(points: wp.array(dtype=vec3d), replicated: int, families: wp.array(dtype=int),
                   scale_counts: wp.array(dtype=int), ladders: wp.array(dtype=vec3d),
                   weights: wp.array(dtype=vec3d), center: wp.array2d(dtype=vec3d),
                   radius: wp.array2d(dtype=f64), vector: wp.array2d(dtype=vec3d),
                   scalar: wp.array2d(dtype=f64), matrix: wp.array2d(dtype=mat33d),
                   a: wp.array(dtype=f64), b: wp.array(dtype=f64), out: wp.array(dtype=vec3d)):
    """out = Σ u_k(points): the static field (generators of duration 1)."""
    i = wp.tid()
    out[i] = d_velocity(points[i], i * replicated, families, scale_counts, ladders, weights, center, radius,
                        vector, scalar, matrix, a[0], b[0])


@wp.kernel
def d_euler_kernel(x_in: wp.array(dtype=vec3d), h: f64, replicated: int, families: wp.array(dtype=int),
                   scale_counts: wp.array(dtype=int), ladders: wp.array(dtype=vec3d),
                   weights: wp.array(dtype=vec3d), center: wp.array2d(dtype=vec3d),
                   radius: wp.array2d(dtype=f64), vector: wp.array2d(dtype=vec3d),
                   scalar: wp.array2d(dtype=f64), matrix: wp.array2d(dtype=mat33d),
                   a: wp.array(dtype=f64), b: wp.array(dtype=f64), x_out: wp.array(dtype=vec3d)):
    """x' = x + h v(x): one explicit Euler step."""
    i = wp.tid()
    x = x_in[i]
    v = d_velocity(x, i * replicated, families, scale_counts, ladders, weights, center, radius, vector,
                   scalar, matrix, a[0], b[0])
    x_out[i] = x + h * v


@wp.kernel
def d_rk4_kernel(x_in: wp.array(dtype=vec3d), h: f64, replicated: int, families: wp.array(dtype=int),
                 scale_counts: wp.array(dtype=int), ladders: wp.array(dtype=vec3d),
                 weights: wp.array(dtype=vec3d), center: wp.array2d(dtype=vec3d),
                 radius: wp.array2d(dtype=f64), vector: wp.array2d(dtype=vec3d),
                 scalar: wp.array2d(dtype=f64), matrix: wp.array2d(dtype=mat33d),
                 a: wp.array(dtype=f64), b: wp.array(dtype=f64), x_out: wp.array(dtype=vec3d)):
    """x' = x + h/6 (k1 + 2k2 + 2k3 + k4): one RK4 step of a static field, fused per vertex (the
    adjoint recomputes the stages from x_in: only the states are stored)."""
    i = wp.tid()
    row = i * replicated
    x = x_in[i]
    aa = a[0]
    bb = b[0]
    half = f64(0.5) * h
    k1 = d_velocity(x, row, families, scale_counts, ladders, weights, center, radius, vector, scalar, matrix, aa, bb)
    k2 = d_velocity(x + half * k1, row, families, scale_counts, ladders, weights, center, radius, vector, scalar,
                    matrix, aa, bb)
    k3 = d_velocity(x + half * k2, row, families, scale_counts, ladders, weights, center, radius, vector, scalar,
                    matrix, aa, bb)
    k4 = d_velocity(x + h * k3, row, families, scale_counts, ladders, weights, center, radius, vector, scalar,
                    matrix, aa, bb)
    x_out[i] = x + (h / f64(6.0)) * (k1 + f64(2.0) * k2 + f64(2.0) * k3 + k4)


STEP_KERNELS = {"euler": d_euler_kernel, "rk4": d_rk4_kernel}


def launch_field(points, params, out, *, device):
    """Static field of ``params`` (a ``warp_kelvin.sim.gradients.BrushArrays``) at ``points``."""
    wp.launch(d_field_kernel, dim=points.shape[0], inputs=[points, *params.inputs()], outputs=[out], device=device)


def launch_step(integrator, x_in, h, params, x_out, *, device):
    """One ``integrator`` step (``euler`` or ``rk4``) of size ``h`` (seconds, duration-1 generators)."""
    wp.launch(STEP_KERNELS[integrator], dim=x_in.shape[0], inputs=[x_in, wp.float64(h), *params.inputs()],
              outputs=[x_out], device=device)
