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

from .constants import (
    FALLOFF_CONSTANT,
    FALLOFF_GAUSSIAN,
    FALLOFF_LINEAR,
    FALLOFF_SMOOTH,
    SHARP_BILAPLACIAN,
    SHARP_CUSP,
    SHARP_CUSP_BILAPLACIAN,
    SHARP_LAPLACIAN,
)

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


# -- Scene brushes: calibrated parameters, sharp Kelvinlets, classic and vector-field brushes ---------------
#
# A scene brush is differentiated with respect to the parameters a user writes (``displacement``, ``axis`` and
# ``angle``, ``factor``, ``matrix``, ``gradient``, radii, centre) and the material's a and b. Its calibration
# (the map from those parameters to the field's load) is a kernel of its own, ``s_calibrate_kernel``, launched
# under the tape: so d/d radius and d/d a, b include the calibration's dependence on ε and ν. Its outputs (the
# "derived" arrays: centre at t = 0, centre velocity, load vector and matrix, direction, radii) feed the field
# and step kernels. Generators of duration 1, t in [0, 1]: a drag stroke's centre is c0 + t·Δ.


class SceneKind(IntEnum):
    """Field families of a differentiable scene brush (what the derived arrays hold)."""

    KELVINLET_GRAB = 0  # compound regularized grab: vector = f, eps = ε_i
    KELVINLET_AFFINE = 1  # compound affine Kelvinlet: matrix = F, eps = ε_i
    SHARP_GRAB = 2  # sharp Kelvinlet grab, sub = SharpKernel: vector = f, eps[0] = ε
    CLASSIC = 3  # w(|r|/R)(T + L r), sub = Falloff: vector = T, matrix = L, eps[0] = R
    FIELD_TRANSLATE = 4  # ∇p × ∇q: vector = ∇e, direction = w, eps = (r_i, r_o)
    FIELD_ROTATE = 5  # ∇p × ∇q: vector = ∇e = angle·axis, direction = axis, eps = (r_i, r_o)


class Calibration(IntEnum):
    """How a scene brush's parameters (``vector``, ``scalar``, ``matrix``) become its load."""

    FORCE = 0  # vector: a raw force f (fixed centre)
    DISPLACEMENT = 1  # vector: a drag stroke Δ (the centre moves by Δ); Kelvinlet grabs: f = Δ/A_c(0)
    TORQUE = 2  # vector: a raw torque q, F = [q]×
    STRENGTH = 3  # scalar: a raw strength s, F = s I
    FORCE_MATRIX = 4  # matrix: a raw force matrix F
    AXIS_ANGLE = 5  # vector = axis, scalar = angle: centre gradient G = [angle·axis]×
    FACTOR = 6  # scalar = factor: G = ln(1 + factor) I
    GRADIENT = 7  # matrix = G (pinch ``matrix``, affine ``gradient``, classic shear's L)


SK_KELVINLET_GRAB = wp.constant(int(SceneKind.KELVINLET_GRAB))
SK_KELVINLET_AFFINE = wp.constant(int(SceneKind.KELVINLET_AFFINE))
SK_SHARP_GRAB = wp.constant(int(SceneKind.SHARP_GRAB))
SK_CLASSIC = wp.constant(int(SceneKind.CLASSIC))
SK_FIELD_TRANSLATE = wp.constant(int(SceneKind.FIELD_TRANSLATE))
SK_FIELD_ROTATE = wp.constant(int(SceneKind.FIELD_ROTATE))

CAL_FORCE = wp.constant(int(Calibration.FORCE))
CAL_DISPLACEMENT = wp.constant(int(Calibration.DISPLACEMENT))
CAL_TORQUE = wp.constant(int(Calibration.TORQUE))
CAL_STRENGTH = wp.constant(int(Calibration.STRENGTH))
CAL_FORCE_MATRIX = wp.constant(int(Calibration.FORCE_MATRIX))
CAL_AXIS_ANGLE = wp.constant(int(Calibration.AXIS_ANGLE))
CAL_FACTOR = wp.constant(int(Calibration.FACTOR))
CAL_GRADIENT = wp.constant(int(Calibration.GRADIENT))


@wp.func
def d_skew(v: vec3d):
    """[v]×: [v]× r = v × r."""
    z = f64(0.0)
    return mat33d(z, -v[2], v[1], v[2], z, -v[0], -v[1], v[0], z)


@wp.func
def d_affine_force_matrix(G: mat33d, a: f64, b: f64, s3: f64):
    """F whose compound affine Kelvinlet has centre gradient G: G = [ω]× + σI + Π inverted part by part
    (skew −2/(5a), dilation 2/(5(2b − a)), pinch 2/(4b − 5a)), divided by s3 = Σ w_i/ε_i³."""
    GT = wp.transpose(G)
    ident = wp.identity(n=3, dtype=f64)
    sigma = (G[0, 0] + G[1, 1] + G[2, 2]) / f64(3.0)
    skew = f64(0.5) * (G - GT)
    pinch = f64(0.5) * (G + GT) - sigma * ident
    F = (f64(-2.0) / (f64(5.0) * a)) * skew + (f64(2.0) / (f64(4.0) * b - f64(5.0) * a)) * pinch
    if sigma != f64(0.0):  # as the host calibration: no dilation term (and no 1/(2b − a)) without a trace
        F = F + (f64(2.0) * sigma / (f64(5.0) * (f64(2.0) * b - a))) * ident
    return (f64(1.0) / s3) * F


@wp.func
def d_sharp_center(kernel: int, eps: f64, a: f64, b: f64):
    """A(0) of a sharp grab: −5(3a−2b)/(2ε³), 105(3a−2b)/(2ε⁵), (3a−2b)/ε, 315(3a−2b)/ε⁵ (MATH.md §6)."""
    c = f64(3.0) * a - f64(2.0) * b
    e2 = eps * eps
    A = c / eps
    if kernel == SHARP_LAPLACIAN:
        A = f64(-2.5) * c / (e2 * eps)
    if kernel == SHARP_BILAPLACIAN:
        A = f64(52.5) * c / (e2 * e2 * eps)
    if kernel == SHARP_CUSP_BILAPLACIAN:
        A = f64(315.0) * c / (e2 * e2 * eps)
    return A


@wp.func
def d_translate_gradient(d: vec3d, helper: vec3d):
    """∇e = |d| u of a vector-field translation, u = unit(n × helper), n = d/|d| (0 for d = 0)."""
    g = vec3d()
    size = wp.length(d)
    if size > f64(0.0):
        u = wp.cross(d / size, helper)
        g = (size / wp.length(u)) * u
    return g


@wp.func
def d_translate_direction(d: vec3d, helper: vec3d):
    """w = n × u of a vector-field translation (u × w = n = d/|d|; 0 for d = 0)."""
    w = vec3d()
    size = wp.length(d)
    if size > f64(0.0):
        n = d / size
        u = wp.cross(n, helper)
        w = wp.cross(n, u / wp.length(u))
    return w


@wp.kernel
def s_calibrate_kernel(kind: wp.array(dtype=int), sub: wp.array(dtype=int), calibration: wp.array(dtype=int),
                       scale_count: wp.array(dtype=int), ladder: wp.array(dtype=vec3d),
                       weights: wp.array(dtype=vec3d), helper: wp.array(dtype=vec3d),
                       center: wp.array(dtype=vec3d), radius: wp.array(dtype=f64), outer: wp.array(dtype=f64),
                       vector: wp.array(dtype=vec3d), scalar: wp.array(dtype=f64), matrix: wp.array(dtype=mat33d),
                       a: wp.array(dtype=f64), b: wp.array(dtype=f64),
                       c0: wp.array(dtype=vec3d), cvel: wp.array(dtype=vec3d), load_vector: wp.array(dtype=vec3d),
                       load_matrix: wp.array(dtype=mat33d), direction: wp.array(dtype=vec3d),
                       eps: wp.array(dtype=vec3d)):
    """Parameters -> derived arrays, one brush per thread: the calibration, on the tape."""
    k = wp.tid()
    kd = kind[k]
    cal = calibration[k]
    n = scale_count[k]
    aa = a[0]
    bb = b[0]
    R = radius[k]
    lad = ladder[k]
    w = weights[k]
    v = vector[k]
    s = scalar[k]
    ident = wp.identity(n=3, dtype=f64)
    e = vec3d(R * lad[0], R * lad[1], R * lad[2])
    if kd == SK_FIELD_TRANSLATE or kd == SK_FIELD_ROTATE:
        e = vec3d(R, outer[k], f64(0.0))
    # Compound sums Σ w_i/ε_i (the grab's centre coefficient) and Σ w_i/ε_i³ (the affine calibration).
    s1 = w[0] / e[0]
    s3 = w[0] / (e[0] * e[0] * e[0])
    if n > 1:
        s1 = s1 + w[1] / e[1]
        s3 = s3 + w[1] / (e[1] * e[1] * e[1])
    if n > 2:
        s1 = s1 + w[2] / e[2]
        s3 = s3 + w[2] / (e[2] * e[2] * e[2])
    # The centre gradient G (calibrated) or the raw force matrix F.
    G = mat33d()
    if cal == CAL_AXIS_ANGLE:
        G = d_skew(s * v)
    if cal == CAL_FACTOR:
        G = wp.log(f64(1.0) + s) * ident
    if cal == CAL_GRADIENT or cal == CAL_FORCE_MATRIX:
        G = matrix[k]
    if cal == CAL_TORQUE:
        G = d_skew(v)
    if cal == CAL_STRENGTH:
        G = s * ident
    f = vec3d()
    vel = vec3d()
    if cal == CAL_FORCE or cal == CAL_DISPLACEMENT:
        f = v
    if cal == CAL_DISPLACEMENT:
        vel = v
    L = G
    dirn = vec3d()
    if kd == SK_KELVINLET_GRAB and cal == CAL_DISPLACEMENT:
        f = v / (f64(0.5) * (f64(3.0) * aa - f64(2.0) * bb) * s1)
    if kd == SK_SHARP_GRAB and cal == CAL_DISPLACEMENT:
        f = v / d_sharp_center(sub[k], e[0], aa, bb)
    if kd == SK_KELVINLET_AFFINE and (cal == CAL_AXIS_ANGLE or cal == CAL_FACTOR or cal == CAL_GRADIENT):
        L = d_affine_force_matrix(G, aa, bb, s3)
    if kd == SK_FIELD_TRANSLATE:
        f = d_translate_gradient(v, helper[k])
        dirn = d_translate_direction(v, helper[k])
    if kd == SK_FIELD_ROTATE:
        f = s * v
        dirn = v
    c0[k] = center[k]
    cvel[k] = vel
    load_vector[k] = f
    load_matrix[k] = L
    direction[k] = dirn
    eps[k] = e


@wp.func
def d_sharp(r: vec3d, f: vec3d, eps: f64, a: f64, b: f64, kernel: int):
    """Sharp Kelvinlet grabs (de Goes & James 2019; MATH.md §6), u = [A I + B r rᵀ] f.

    Laplacian: A = [b r_e²(5ε² + 2r²) − (15/2)aε⁴]/r_e⁷, B = −3b(7ε² + 2r²)/r_e⁷.
    Bi-Laplacian: A = (105/2)ε⁴[3a(ε² − 2r²) − 2b r_e²]/r_e¹¹, B = 945bε⁴/r_e¹¹.
    Cusp: A = a(3r_e − r)/(r_e(r_e + r)) − 2b/(r_e + r), B r rᵀ f = 2b (r̂·f) r̂ · r/(r_e(r_e + r)).
    Cusp bi-Laplacian: the cancellation-free numerators N_a, N_b, N_B of kernels/kelvinlet.py.
    """
    r2 = wp.dot(r, r)
    e2 = eps * eps
    re2 = r2 + e2
    u = vec3d()
    if kernel == SHARP_LAPLACIAN:
        inv7 = f64(1.0) / (re2 * re2 * re2 * wp.sqrt(re2))
        A = (b * re2 * (f64(5.0) * e2 + f64(2.0) * r2) - f64(7.5) * a * e2 * e2) * inv7
        B = f64(-3.0) * b * (f64(7.0) * e2 + f64(2.0) * r2) * inv7
        u = A * f + (B * wp.dot(r, f)) * r
    if kernel == SHARP_BILAPLACIAN:
        inv11 = f64(1.0) / (re2 * re2 * re2 * re2 * re2 * wp.sqrt(re2))
        A = f64(52.5) * e2 * e2 * (f64(3.0) * a * (e2 - f64(2.0) * r2) - f64(2.0) * b * re2) * inv11
        B = f64(945.0) * b * e2 * e2 * inv11
        u = A * f + (B * wp.dot(r, f)) * r
    if kernel == SHARP_CUSP:
        s = wp.sqrt(r2)
        re = wp.sqrt(re2)
        u = (a * (f64(3.0) * re - s) / (re * (re + s)) - f64(2.0) * b / (re + s)) * f
        if s > f64(0.0):
            u = u + (f64(2.0) * b * wp.dot(r, f) / (s * re * (re + s))) * r
    if kernel == SHARP_CUSP_BILAPLACIAN:
        s = wp.sqrt(r2)
        R = s / eps
        R2 = R * R
        X = R2 + f64(1.0)
        R1 = wp.sqrt(X)
        X4 = X * X * X * X
        X5 = X4 * X
        Q = (((((f64(512.0) * R2 + f64(2304.0)) * R2 + f64(4032.0)) * R2 + f64(3360.0)) * R2 + f64(1260.0)) * R2
             + f64(105.0))
        S = (((f64(128.0) * R2 + f64(448.0)) * R2 + f64(560.0)) * R2 + f64(280.0)) * R2 + f64(35.0)
        P = (((f64(128.0) * R2 + f64(576.0)) * R2 + f64(1008.0)) * R2 + f64(840.0)) * R2 + f64(315.0)
        Na = ((((f64(21504.0) * R2 + f64(86016.0)) * R2 + f64(123264.0)) * R2 + f64(66096.0)) * R2
              - f64(2456.0)) * R2 - f64(11025.0)
        Nb = ((f64(896.0) * R2 + f64(2912.0)) * R2 + f64(3216.0)) * R2 + f64(1225.0)
        NB = (((f64(8064.0) * R2 + f64(35616.0)) * R2 + f64(60624.0)) * R2 + f64(48231.0)) * R2 + f64(16384.0)
        a_part = -X * Na / (Q * R1 + f64(512.0) * R * X5)
        b_part = -X * X * X * Nb / (f64(128.0) * R * X5 + S * X * R1)
        e5 = e2 * e2 * eps
        u = (f64(9.0) * (a * a_part + f64(2.0) * b * b_part) / (e5 * X5)) * f
        if s > f64(0.0):
            # B (r·f) r = 18b N_B/(128 X⁴ R₁ + P R) · (r·f) r/(ε⁷ R R₁⁹), finite (→ 0) at the centre.
            c = f64(18.0) * b * NB / (f64(128.0) * X4 * R1 + P * R) / (e5 * e2 * R * X4 * R1)
            u = u + (c * wp.dot(r, f)) * r
    return u


@wp.func
def d_falloff(d: f64, falloff: int):
    """Classic falloffs w(d), d = |r|/R, 0 for d ≥ 1: (1 − d²)³, 1 − d, 1, (e^(−4.5d²) − e^(−4.5))/(1 − e^(−4.5))."""
    w = f64(0.0)
    if d < f64(1.0):
        if falloff == FALLOFF_SMOOTH:
            s = f64(1.0) - d * d
            w = s * s * s
        if falloff == FALLOFF_LINEAR:
            w = f64(1.0) - d
        if falloff == FALLOFF_CONSTANT:
            w = f64(1.0)
        if falloff == FALLOFF_GAUSSIAN:
            tail = wp.exp(f64(-4.5))
            w = (wp.exp(f64(-4.5) * d * d) - tail) / (f64(1.0) - tail)
    return w


@wp.func
def d_blend(t: f64):
    """Quintic blend b(t) = 6t⁵ − 15t⁴ + 10t³."""
    return t * t * t * (t * (f64(6.0) * t - f64(15.0)) + f64(10.0))


@wp.func
def d_vector_field(r: vec3d, grad_e: vec3d, w: vec3d, rotate: int, inner: f64, outer: f64):
    """v = ∇p × ∇q, p = (1 − β)e, q = (1 − β)f, β = b((|r| − r_i)/(r_o − r_i)) (MATH.md §8):
    v = (1 − β)² ∇e × ∇f − (1 − β)(f∇e − e∇f) × ∇β; translation f = w·r, rotation f = ½|a × r|²."""
    v = vec3d()
    s = wp.length(r)
    if s < outer:
        e = wp.dot(grad_e, r)
        f = wp.dot(w, r)
        grad_f = w
        if rotate != 0:
            ar = wp.cross(w, r)
            f = f64(0.5) * wp.dot(ar, ar)
            grad_f = r - wp.dot(w, r) * w
        core = wp.cross(grad_e, grad_f)
        v = core
        if s > inner:
            width = outer - inner
            t = (s - inner) / width
            keep = f64(1.0) - d_blend(t)
            tt = t * (f64(1.0) - t)
            grad_b = (f64(30.0) * tt * tt / (width * s)) * r
            v = (keep * keep) * core - keep * wp.cross(f * grad_e - e * grad_f, grad_b)
    return v


@wp.func
def s_brush(r: vec3d, kind: int, sub: int, scale_count: int, weights: vec3d, f: vec3d, F: mat33d, w: vec3d,
            eps: vec3d, a: f64, b: f64):
    """One scene brush's generator at offset r from its centre."""
    u = vec3d()
    if kind == SK_KELVINLET_GRAB:
        u = d_compound(r, FIT_GRAB, scale_count, f64(1.0), eps, weights, f, f64(0.0), F, a, b)
    if kind == SK_KELVINLET_AFFINE:
        u = d_compound(r, FIT_AFFINE, scale_count, f64(1.0), eps, weights, f, f64(0.0), F, a, b)
    if kind == SK_SHARP_GRAB:
        u = d_sharp(r, f, eps[0], a, b, sub)
    if kind == SK_CLASSIC:
        u = d_falloff(wp.length(r) / eps[0], sub) * (f + F * r)
    if kind == SK_FIELD_TRANSLATE:
        u = d_vector_field(r, f, w, 0, eps[0], eps[1])
    if kind == SK_FIELD_ROTATE:
        u = d_vector_field(r, f, w, 1, eps[0], eps[1])
    return u


@wp.func
def s_velocity(x: vec3d, tau: f64, kind: wp.array(dtype=int), sub: wp.array(dtype=int),
               scale_count: wp.array(dtype=int), weights: wp.array(dtype=vec3d), c0: wp.array(dtype=vec3d),
               cvel: wp.array(dtype=vec3d), load_vector: wp.array(dtype=vec3d),
               load_matrix: wp.array(dtype=mat33d), direction: wp.array(dtype=vec3d), eps: wp.array(dtype=vec3d),
               a: f64, b: f64):
    """Σ over the scene brushes at time tau (centres c0 + tau·cvel): a plain sum."""
    v = vec3d()
    for k in range(kind.shape[0]):
        v = v + s_brush(x - (c0[k] + tau * cvel[k]), kind[k], sub[k], scale_count[k], weights[k], load_vector[k],
                        load_matrix[k], direction[k], eps[k], a, b)
    return v


@wp.kernel
def s_field_kernel(points: wp.array(dtype=vec3d), kind: wp.array(dtype=int), sub: wp.array(dtype=int),
                   scale_count: wp.array(dtype=int), weights: wp.array(dtype=vec3d), c0: wp.array(dtype=vec3d),
                   cvel: wp.array(dtype=vec3d), load_vector: wp.array(dtype=vec3d),
                   load_matrix: wp.array(dtype=mat33d), direction: wp.array(dtype=vec3d),
                   eps: wp.array(dtype=vec3d), a: wp.array(dtype=f64), b: wp.array(dtype=f64),
                   out: wp.array(dtype=vec3d)):
    """out = Σ u_k(points) with the centres at t = 0 (what ``wk.displacement`` returns)."""
    i = wp.tid()
    out[i] = s_velocity(points[i], f64(0.0), kind, sub, scale_count, weights, c0, cvel, load_vector, load_matrix,
                        direction, eps, a[0], b[0])


@wp.kernel
def s_euler_kernel(x_in: wp.array(dtype=vec3d), t: f64, h: f64, kind: wp.array(dtype=int),
                   sub: wp.array(dtype=int), scale_count: wp.array(dtype=int), weights: wp.array(dtype=vec3d),
                   c0: wp.array(dtype=vec3d), cvel: wp.array(dtype=vec3d), load_vector: wp.array(dtype=vec3d),
                   load_matrix: wp.array(dtype=mat33d), direction: wp.array(dtype=vec3d),
                   eps: wp.array(dtype=vec3d), a: wp.array(dtype=f64), b: wp.array(dtype=f64),
                   x_out: wp.array(dtype=vec3d)):
    """x' = x + h v(x, t)."""
    i = wp.tid()
    x = x_in[i]
    x_out[i] = x + h * s_velocity(x, t, kind, sub, scale_count, weights, c0, cvel, load_vector, load_matrix,
                                  direction, eps, a[0], b[0])


@wp.kernel
def s_rk4_kernel(x_in: wp.array(dtype=vec3d), t: f64, h: f64, kind: wp.array(dtype=int),
                 sub: wp.array(dtype=int), scale_count: wp.array(dtype=int), weights: wp.array(dtype=vec3d),
                 c0: wp.array(dtype=vec3d), cvel: wp.array(dtype=vec3d), load_vector: wp.array(dtype=vec3d),
                 load_matrix: wp.array(dtype=mat33d), direction: wp.array(dtype=vec3d),
                 eps: wp.array(dtype=vec3d), a: wp.array(dtype=f64), b: wp.array(dtype=f64),
                 x_out: wp.array(dtype=vec3d)):
    """Classical RK4, stages at t, t + h/2, t + h/2, t + h (moving centres), fused per vertex."""
    i = wp.tid()
    x = x_in[i]
    aa = a[0]
    bb = b[0]
    half = f64(0.5) * h
    tm = t + half
    k1 = s_velocity(x, t, kind, sub, scale_count, weights, c0, cvel, load_vector, load_matrix, direction, eps, aa, bb)
    k2 = s_velocity(x + half * k1, tm, kind, sub, scale_count, weights, c0, cvel, load_vector, load_matrix,
                    direction, eps, aa, bb)
    k3 = s_velocity(x + half * k2, tm, kind, sub, scale_count, weights, c0, cvel, load_vector, load_matrix,
                    direction, eps, aa, bb)
    k4 = s_velocity(x + h * k3, t + h, kind, sub, scale_count, weights, c0, cvel, load_vector, load_matrix,
                    direction, eps, aa, bb)
    x_out[i] = x + (h / f64(6.0)) * (k1 + f64(2.0) * k2 + f64(2.0) * k3 + k4)


SCENE_STEP_KERNELS = {"euler": s_euler_kernel, "rk4": s_rk4_kernel}


def launch_calibrate(params, *, device):
    """The derived arrays of ``params`` (a ``warp_kelvin.sim.gradients.SceneArrays``) from its parameters."""
    wp.launch(s_calibrate_kernel, dim=params.count, inputs=params.calibration_inputs(),
              outputs=params.derived_outputs(), device=device)


def launch_scene_field(points, params, out, *, device):
    """Static field (generators, centres at t = 0) of the scene brushes ``params`` at ``points``."""
    wp.launch(s_field_kernel, dim=points.shape[0], inputs=[points, *params.inputs()], outputs=[out], device=device)


def launch_scene_step(integrator, x_in, t, h, params, x_out, *, device):
    """One ``integrator`` step from time ``t`` of size ``h`` through the scene brushes ``params``."""
    wp.launch(SCENE_STEP_KERNELS[integrator], dim=x_in.shape[0],
              inputs=[x_in, wp.float64(t), wp.float64(h), *params.inputs()], outputs=[x_out], device=device)
