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


# -- Compounds without cancellation ------------------------------------------------------------
# With Σw = 0 (bi-scale) and also Σwε² = 0 (tri-scale), Σ_i w_i f(ε_i²) is c·f[x1, x2] or
# c·f[x1, x2, x3], the divided differences of f over x_i = ε_i² with c = w1(x1 − x2) or
# w1(x1 − x2)(x1 − x3). Every f the Kelvinlets need is a product of g(x) = (r² + x)^(−1/2),
# s(x) = 1/(r² + x) and x, whose divided differences have closed forms of one sign each:
#   g[x1, x2] = −1/(R1 R2 (R1 + R2)), g[x1, x2, x3] = (R1 + R2 + R3)/(R1 R2 R3 (R1 + R2)(R2 + R3)(R1 + R3)),
#   s[x1, x2] = −s1 s2, s[x1, x2, x3] = s1 s2 s3  (R_i = r_eεi = 1/g_i),
# and products by Leibniz' rule, (uv)[x1, x2, x3] = u1 v[x1, x2, x3] + u[x1, x2] v[x2, x3] + u[x1, x2, x3] v3,
# whose terms share one sign for these completely monotone factors. Only the factor x brings a
# cancellation, bounded (about 5× at r = 0 for the 1 : 1.1 : 1.21 ladder, none in the far field),
# where the plain sum cancels like (r/ε)² and (r/ε)⁴. So a compound is as accurate in float32 as a
# single scale.


@wp.func
def _dd_mul(u: Any, du: Any, v: Any, dv: Any):
    """Leibniz' rule: tables (values f1, f2, f3; differences f[x1,x2], f[x2,x3], f[x1,x2,x3]) of u·v."""
    value = wp.cw_mul(u, v)
    diff = type(u)(u[0] * dv[0] + du[0] * v[1], u[1] * dv[1] + du[1] * v[2],
                   u[0] * dv[2] + du[0] * dv[1] + du[2] * v[2])
    return value, diff


@wp.func
def _dd_tables(r2: Any, x: Any):
    """Tables of g, s, p = g³ = g s, t = g⁵ = p s, x·p and x·t at r² over the nodes x (a vec3)."""
    one = type(r2)(1.0)
    R = type(x)(wp.sqrt(r2 + x[0]), wp.sqrt(r2 + x[1]), wp.sqrt(r2 + x[2]))
    g = type(x)(one / R[0], one / R[1], one / R[2])
    dg = type(x)(-one / (R[0] * R[1] * (R[0] + R[1])), -one / (R[1] * R[2] * (R[1] + R[2])),
                 (R[0] + R[1] + R[2]) / (R[0] * R[1] * R[2] * (R[0] + R[1]) * (R[1] + R[2]) * (R[0] + R[2])))
    sv = wp.cw_mul(g, g)
    ds = type(x)(-sv[0] * sv[1], -sv[1] * sv[2], sv[0] * sv[1] * sv[2])
    p, dp = _dd_mul(g, dg, sv, ds)
    t, dt = _dd_mul(p, dp, sv, ds)
    dx = type(x)(one, one, type(r2)(0.0))
    xp, dxp = _dd_mul(x, dx, p, dp)
    xt, dxt = _dd_mul(x, dx, t, dt)
    return dg, dp, dt, dxp, dxt


@wp.func
def _dd_pick(d: Any, scale_count: wp.int32):
    """f[x1, x2] (bi-scale) or f[x1, x2, x3] (tri-scale) from a table's differences."""
    return wp.where(scale_count == 2, d[0], d[2])


@wp.func
def compound_grab_dd(r: Any, f: Any, x: Any, c: Any, scale_count: wp.int32, a: Any, b: Any):
    """Σ_i w_i u_εi(r; f) for a bi- or tri-scale ladder (x_i = ε_i², c as above), cancellation-free:
    A = c[(a − b) g[…] + (a/2)(x p)[…]], B = c b p[…]."""
    dg, dp, dt, dxp, dxt = _dd_tables(wp.dot(r, r), x)
    A = c * ((a - b) * _dd_pick(dg, scale_count) + type(a)(0.5) * a * _dd_pick(dxp, scale_count))
    B = c * b * _dd_pick(dp, scale_count)
    return A * f + (B * wp.dot(r, f)) * r


@wp.func
def compound_affine_dd(r: Any, F: Any, x: Any, c: Any, scale_count: wp.int32, a: Any, b: Any):
    """Σ_i w_i ũ_εi(r; F) for a bi- or tri-scale ladder, cancellation-free (``kelvinlet_affine`` with
    1/r_e³ → c p[…], ε²/r_e⁵ → c (x t)[…], 1/r_e⁵ → c t[…])."""
    dg, dp, dt, dxp, dxt = _dd_tables(wp.dot(r, r), x)
    P = c * _dd_pick(dp, scale_count)
    T = c * _dd_pick(dt, scale_count)
    XT = c * _dd_pick(dxt, scale_count)
    Fr = F * r
    FTr = wp.transpose(F) * r
    trF = F[0, 0] + F[1, 1] + F[2, 2]
    u = (-a * (P + type(a)(1.5) * XT)) * Fr
    u = u + (b * P) * (Fr + FTr + trF * r)
    u = u - (type(a)(3.0) * b * T * wp.dot(r, Fr)) * r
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
