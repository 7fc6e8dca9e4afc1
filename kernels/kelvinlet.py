"""Static regularized Kelvinlets (de Goes & James 2017), precision-generic ``@wp.func``s.

Every function is written for any float type: the scalar type is taken from the arguments, so
the same code compiles for float32 and float64 overloads of the field kernels.
"""

from typing import Any

import warp as wp

from .constants import SHARP_BILAPLACIAN, SHARP_CUSP, SHARP_CUSP_BILAPLACIAN, SHARP_LAPLACIAN


@wp.func
def grab_AB(r2: Any, eps: Any, a: Any, b: Any):
    """Coefficients of the regularized grab u = [A I + B r rᵀ] f (paper Eq. 6).

    A = (a − b)/r_e + a ε²/(2 r_e³), B = b/r_e³, r_e = sqrt(r² + ε²): finite at r = 0.
    """
    one = type(r2)(1.0)
    e2 = eps * eps
    inv_re = one / wp.sqrt(r2 + e2)
    inv_re3 = inv_re * inv_re * inv_re
    A = (a - b) * inv_re + type(r2)(0.5) * a * e2 * inv_re3
    B = b * inv_re3
    return A, B


@wp.func
def kelvinlet_grab(r: Any, f: Any, eps: Any, a: Any, b: Any):
    """Single-scale regularized grab displacement at offset r from the centre (Eq. 6)."""
    A, B = grab_AB(wp.dot(r, r), eps, a, b)
    return A * f + (B * wp.dot(r, f)) * r


@wp.func
def kelvinlet_affine(r: Any, F: Any, eps: Any, a: Any, b: Any):
    """Locally affine Kelvinlet ũ(r) = Σ_j ∂_j[K_ε(r) F e_j] for a force matrix F (Eqs. 12, 15–17).

    ũ = −a(1/r_e³ + 3ε²/(2r_e⁵)) F r + (b/r_e³)[(F + Fᵀ) r + tr(F) r] − (3b/r_e⁵)(rᵀFr) r.
    Twist ([q]×), scale (sI) and pinch (symmetric trace-free P) are the parts of one F.
    """
    one = type(eps)(1.0)
    e2 = eps * eps
    inv_re2 = one / (wp.dot(r, r) + e2)
    inv_re = wp.sqrt(inv_re2)
    inv_re3 = inv_re * inv_re2
    inv_re5 = inv_re3 * inv_re2
    Fr = F * r
    FTr = wp.transpose(F) * r
    trF = F[0, 0] + F[1, 1] + F[2, 2]
    u = (-a * (inv_re3 + type(eps)(1.5) * e2 * inv_re5)) * Fr
    u = u + (b * inv_re3) * (Fr + FTr + trF * r)
    u = u - (type(eps)(3.0) * b * inv_re5 * wp.dot(r, Fr)) * r
    return u


@wp.func
def compound_grab(r: Any, f: Any, eps: Any, weights: Any, scale_count: wp.int32, a: Any, b: Any):
    """Multi-scale grab Σ_i w_i u_εi(r; f) (Eqs. 8, 10): falloff 1/r, 1/r³, 1/r⁵."""
    u = kelvinlet_grab(r, f, eps[0], a, b) * weights[0]
    for i in range(1, scale_count):
        u = u + kelvinlet_grab(r, f, eps[i], a, b) * weights[i]
    return u


@wp.func
def compound_affine(r: Any, F: Any, eps: Any, weights: Any, scale_count: wp.int32, a: Any, b: Any):
    """Multi-scale affine Kelvinlet Σ_i w_i ũ_εi(r; F)."""
    u = kelvinlet_affine(r, F, eps[0], a, b) * weights[0]
    for i in range(1, scale_count):
        u = u + kelvinlet_affine(r, F, eps[i], a, b) * weights[i]
    return u


# -- Sharp Kelvinlets (de Goes & James 2019) --------------------------------------------
# Grab-type u = [A I + B r rᵀ] f. Evaluated in float64 (the bi-Laplacian family reaches r_e¹¹).

@wp.func
def sharp_laplacian_AB(r2: wp.float64, eps: wp.float64, a: wp.float64, b: wp.float64):
    """Δu_ε: A = [b r_e²(5ε² + 2r²) − (15/2)aε⁴]/r_e⁷, B = −3b(7ε² + 2r²)/r_e⁷ (falloff 1/r³)."""
    e2 = eps * eps
    re2 = r2 + e2
    inv7 = wp.float64(1.0) / (re2 * re2 * re2 * wp.sqrt(re2))
    A = (b * re2 * (wp.float64(5.0) * e2 + wp.float64(2.0) * r2) - wp.float64(7.5) * a * e2 * e2) * inv7
    B = wp.float64(-3.0) * b * (wp.float64(7.0) * e2 + wp.float64(2.0) * r2) * inv7
    return A, B


@wp.func
def sharp_bilaplacian_AB(r2: wp.float64, eps: wp.float64, a: wp.float64, b: wp.float64):
    """Δ²u_ε: A = (105/2)ε⁴[3a(ε² − 2r²) − 2b r_e²]/r_e¹¹, B = 945bε⁴/r_e¹¹ (falloff 1/r⁹)."""
    e2 = eps * eps
    re2 = r2 + e2
    inv11 = wp.float64(1.0) / (re2 * re2 * re2 * re2 * re2 * wp.sqrt(re2))
    A = wp.float64(52.5) * e2 * e2 * (wp.float64(3.0) * a * (e2 - wp.float64(2.0) * r2) - wp.float64(2.0) * b * re2) * inv11
    B = wp.float64(945.0) * b * e2 * e2 * inv11
    return A, B


@wp.func
def sharp_cusp(r: wp.vec3d, f: wp.vec3d, eps: wp.float64, a: wp.float64, b: wp.float64):
    """Cusp (2/ε²)∫₀^ε s u_s ds, rewritten without cancellation (r_e − r = ε²/(r_e + r)):

    A = a(3r_e − r)/(r_e(r_e + r)) − 2b/(r_e + r); B r rᵀ f = 2b (r̂·f) r̂ · r/(r_e(r_e + r)).
    The paper's B = (2b/ε²)(1/r − 1/r_e) diverges at r = 0; the product B (r·f) r tends to 0.
    """
    s = wp.length(r)
    re = wp.sqrt(s * s + eps * eps)
    A = a * (wp.float64(3.0) * re - s) / (re * (re + s)) - wp.float64(2.0) * b / (re + s)
    u = A * f
    if s > wp.float64(0.0):
        n = r / s
        u = u + (wp.float64(2.0) * b * wp.dot(n, f) * s / (re * (re + s))) * n
    return u


@wp.func
def sharp_cusp_bilaplacian(r: wp.vec3d, f: wp.vec3d, eps: wp.float64, a: wp.float64, b: wp.float64):
    """Cusp bi-Laplacian (6/ε⁶)∫₀^ε s⁵ Δ²u_s ds in a cancellation-free form (R = r/ε, X = R² + 1).

    The printed polynomials cancel like R⁹ in the far field. Multiplying each difference by its
    conjugate leaves numerators with no cancellation (derived with sympy):
      Q R₁ − 512 R X⁵ = −X N_a/(Q R₁ + 512 R X⁵),   128 R X⁵ − S X R₁ = −X³ N_b/(128 R X⁵ + S X R₁),
      128 X⁴ R₁ − P R = N_B/(128 X⁴ R₁ + P R),
    N_a = 21504R¹⁰ + 86016R⁸ + 123264R⁶ + 66096R⁴ − 2456R² − 11025,
    N_b = 896R⁶ + 2912R⁴ + 3216R² + 1225, N_B = 8064R⁸ + 35616R⁶ + 60624R⁴ + 48231R² + 16384.
    """
    s = wp.length(r)
    R = s / eps
    R2 = R * R
    X = R2 + wp.float64(1.0)
    R1 = wp.sqrt(X)
    X2 = X * X
    X4 = X2 * X2
    X5 = X4 * X
    Q = (((((wp.float64(512.0) * R2 + wp.float64(2304.0)) * R2 + wp.float64(4032.0)) * R2 + wp.float64(3360.0)) * R2
          + wp.float64(1260.0)) * R2 + wp.float64(105.0))
    S = (((wp.float64(128.0) * R2 + wp.float64(448.0)) * R2 + wp.float64(560.0)) * R2 + wp.float64(280.0)) * R2 + wp.float64(35.0)
    P = (((wp.float64(128.0) * R2 + wp.float64(576.0)) * R2 + wp.float64(1008.0)) * R2 + wp.float64(840.0)) * R2 + wp.float64(315.0)
    Na = ((((wp.float64(21504.0) * R2 + wp.float64(86016.0)) * R2 + wp.float64(123264.0)) * R2 + wp.float64(66096.0)) * R2
          - wp.float64(2456.0)) * R2 - wp.float64(11025.0)
    Nb = ((wp.float64(896.0) * R2 + wp.float64(2912.0)) * R2 + wp.float64(3216.0)) * R2 + wp.float64(1225.0)
    NB = (((wp.float64(8064.0) * R2 + wp.float64(35616.0)) * R2 + wp.float64(60624.0)) * R2 + wp.float64(48231.0)) * R2 + wp.float64(16384.0)
    a_part = -X * Na / (Q * R1 + wp.float64(512.0) * R * X5)
    b_part = -X2 * X * Nb / (wp.float64(128.0) * R * X5 + S * X * R1)
    e5 = eps * eps * eps * eps * eps
    A = wp.float64(9.0) * (a * a_part + wp.float64(2.0) * b * b_part) / (e5 * X5)
    u = A * f
    if s > wp.float64(0.0):
        n = r / s
        # B (r·f) r = 18b N_B/(128 X⁴ R₁ + P R) · R/(ε⁵ R₁⁹) (r̂·f) r̂, finite (→ 0) at the centre.
        R19 = X4 * R1
        u = u + (wp.float64(18.0) * b * NB / (wp.float64(128.0) * X4 * R1 + P * R) * R / (e5 * R19) * wp.dot(n, f)) * n
    return u


@wp.func
def sharp_grab(r: wp.vec3d, f: wp.vec3d, eps: wp.float64, a: wp.float64, b: wp.float64, kernel: wp.int32):
    """Sharp grab of the given kernel (a SharpKernel: Laplacian, bi-Laplacian, cusp, cusp bi-Laplacian)."""
    u = wp.vec3d()
    if kernel == SHARP_LAPLACIAN:
        A, B = sharp_laplacian_AB(wp.dot(r, r), eps, a, b)
        u = A * f + (B * wp.dot(r, f)) * r
    elif kernel == SHARP_BILAPLACIAN:
        A, B = sharp_bilaplacian_AB(wp.dot(r, r), eps, a, b)
        u = A * f + (B * wp.dot(r, f)) * r
    elif kernel == SHARP_CUSP:
        u = sharp_cusp(r, f, eps, a, b)
    elif kernel == SHARP_CUSP_BILAPLACIAN:
        u = sharp_cusp_bilaplacian(r, f, eps, a, b)
    return u
