"""Static regularized Kelvinlets (de Goes & James 2017), precision-generic ``@wp.func``s.

Every function is written for any float type: the scalar type is taken from the arguments, so
the same code compiles for float32 and float64 overloads of the field kernels.
"""

from typing import Any

import warp as wp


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
