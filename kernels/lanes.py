"""The compact records of the mixed lane kernel (kernels/grab.py) beyond plain grabs and affines:
classic falloff brushes, vector-field brushes, sharp Kelvinlets and bi-/tri-scale compounds.

Each ``*_lanes`` function sums its records' fields at a 3 × lanes block of points (vertex ``lane``
in column ``lane``), tau seconds into the segment (centres move linearly). A record's category
(falloff, rotate or translate, sharp kernel, scale count, grab or affine) is the same for every
lane, so it is branched on once per record, outside the lane loops; inside them every lane runs
the same straight-line code (selects, no branches), which LLVM's SLP vectorizer turns into SIMD
on the CPU. A branch computes each lane's coefficients into a small matrix (one row per
coefficient), and one loop after it adds the lanes' fields.

Every constant that depends only on the brush (powers of ε, material factors, compound weights)
is formed in float64 when the record is packed (``warp_kelvin.sim.packing``).
"""

from typing import Any

import warp as wp

from .constants import (
    FALLOFF_CONSTANT,
    FALLOFF_GAUSSIAN,
    FALLOFF_LINEAR,
    SHARP_BILAPLACIAN,
    SHARP_CUSP,
    SHARP_LAPLACIAN,
)


# 1/√x: one reciprocal-square-root instruction on CUDA (MUFU.RSQ, 2 ulp), where 1 / sqrt(x) takes
# a square root and a reciprocal even with fast math; IEEE 1 / sqrt(x) on the CPU.
@wp.func_native("""
#if defined(__CUDA_ARCH__)
    return rsqrtf(x);
#else
    return 1.0f / sqrtf(x);
#endif
""")
def rsqrt(x: wp.float32) -> wp.float32: ...


@wp.func_native("return 1.0 / sqrt(x);")
def rsqrt(x: wp.float64) -> wp.float64: ...  # noqa: F811  (the float64 overload)


# √x beside rsqrt(x) of the same x: x·rsqrtf(x) on CUDA, sharing rsqrt's one MUFU.RSQ; sqrtf on the
# CPU, the square root rsqrt divides by, so that what needs only √x does not wait on the division.
@wp.func_native("""
#if defined(__CUDA_ARCH__)
    return x * rsqrtf(x);
#else
    return sqrtf(x);
#endif
""")
def sqrt_by_rsqrt(x: wp.float32) -> wp.float32: ...


@wp.func_native("return sqrt(x);")
def sqrt_by_rsqrt(x: wp.float64) -> wp.float64: ...  # noqa: F811  (the float64 overload)


# Row i of a contiguous array of float4 rows: one 128-bit load on CUDA (the array's allocation is
# 16-byte aligned), where Warp loads a vec4f as four 32-bit loads.
@wp.func_native("""
#if defined(__CUDA_ARCH__)
    const float4 v = __ldg(reinterpret_cast<const float4*>(rows.data) + i);
    return wp::vec4f(v.x, v.y, v.z, v.w);
#else
    return wp::index(rows, i);
#endif
""")
def load_row(rows: wp.array(dtype=wp.vec4f), i: wp.int32) -> wp.vec4f: ...


@wp.func_native("return wp::index(rows, i);")
def load_row(rows: wp.array(dtype=wp.vec4d), i: wp.int32) -> wp.vec4d: ...  # noqa: F811  (the float64 overload)


@wp.func
def gaussian_falloff(d2: wp.float32):
    """(e^(−4.5d²) − e^(−4.5))/(1 − e^(−4.5)) for d² in [0, 1], as (1 − d²)·h(2d² − 1) with h the
    degree-10 Chebyshev interpolant of the quotient (error 8e-9; 2e-7 after float32 rounding): a
    polynomial vectorizes where expf does not, and the factor (1 − d²) makes it exactly 0 at d = 1."""
    t = wp.float32(2.0) * d2 - wp.float32(1.0)
    # Estrin's scheme: a shallow expression tree, which the SLP vectorizer takes whole
    t2 = t * t
    t4 = t2 * t2
    low = (wp.float32(0.1906989297982192) + wp.float32(-0.2889258034531035) * t
           + t2 * (wp.float32(0.25065202501929623) + wp.float32(-0.15402981518645126) * t))
    mid = (wp.float32(0.07360280964002465) + wp.float32(-0.02884064788915099) * t
           + t2 * (wp.float32(0.009582331728064612) + wp.float32(-0.00274750432608392) * t))
    high = (wp.float32(0.000703153855071712) + wp.float32(-0.00018018864180678986) * t
            + t2 * wp.float32(3.678234574683808e-05))
    h = low + t4 * (mid + t4 * high)
    return (wp.float32(1.0) - d2) * h


@wp.func
def gaussian_falloff(d2: wp.float64):  # noqa: F811  (the float64 overload)
    """(e^(−4.5d²) − e^(−4.5))/(1 − e^(−4.5)), directly."""
    tail = wp.exp(wp.float64(-4.5))
    return (wp.exp(wp.float64(-4.5) * d2) - tail) / (wp.float64(1.0) - tail)


@wp.func
def _c(like: Any, value: float):
    """``value`` in the precision of ``like``."""
    return type(like)(value)


@wp.func
def _tri_differences(q: Any, x0: Any, x1: Any, x2: Any):
    """(g[x0, x1, x2], p[x1, x2], p[x0, x1, x2], p[x0, x1], t[x0, x1, x2], t[x1, x2]) at r² = q
    (see ``compound_lanes``): three reciprocal square roots and one division."""
    one = type(q)(1.0)
    q0 = q + x0
    q1 = q + x1
    q2 = q + x2
    h0 = rsqrt(q0)
    h1 = rsqrt(q1)
    h2 = rsqrt(q2)
    e0 = q0 * h0
    e1 = q1 * h1
    e2 = q2 * h2
    s01 = e0 + e1
    s12 = e1 + e2
    s02 = e0 + e2
    inv = one / (s01 * s12 * s02)
    h01 = h0 * h1
    dg01 = -h01 * s12 * s02 * inv
    dg12 = -h1 * h2 * s01 * s02 * inv
    dg012 = (e0 + e1 + e2) * h01 * h2 * inv
    v0 = h0 * h0
    v1 = h1 * h1
    v2 = h2 * h2
    ds01 = -v0 * v1
    ds12 = -v1 * v2
    ds012 = -ds01 * v2
    p1 = h1 * v1
    dp01 = h0 * ds01 + dg01 * v1
    dp12 = h1 * ds12 + dg12 * v2
    dp012 = h0 * ds012 + dg01 * ds12 + dg012 * v2
    dt012 = h0 * v0 * ds012 + dp01 * ds12 + dp012 * v2
    dt12 = p1 * ds12 + dp12 * v2
    return dg012, dp12, dp012, dp01, dt012, dt12


@wp.func
def _bi_differences(q: Any, x0: Any, x1: Any):
    """(g[x0, x1], p[x0, x1], p1, t[x0, x1], t1) at r² = q (see ``compound_lanes``)."""
    q0 = q + x0
    q1 = q + x1
    h0 = rsqrt(q0)
    h1 = rsqrt(q1)
    dg01 = -h0 * h1 / (q0 * h0 + q1 * h1)
    v0 = h0 * h0
    v1 = h1 * h1
    ds01 = -v0 * v1
    p1 = h1 * v1
    dp01 = h0 * ds01 + dg01 * v1
    dt01 = h0 * v0 * ds01 + dp01 * v1
    return dg01, dp01, p1, dt01, p1 * v1


@wp.func
def _field_blend(s2: Any, inner_w: Any, w: Any):
    """(keep, t m, s, 1/s) of a vector-field record at s² = |r|² (see ``vector_field_lanes``):
    t = (s − r_i) w clamped to [0, 1], m = 1 − t, keep = B(m) = m³(6m² − 15m + 10)."""
    zero = type(s2)(0.0)
    one = type(s2)(1.0)
    s2 = wp.max(s2, type(s2)(1.0e-30))
    s = sqrt_by_rsqrt(s2)
    inv_s = rsqrt(s2)
    t = wp.min(wp.max(s * w - inner_w, zero), one)
    m = one - t
    m2 = m * m
    # Estrin's scheme: a shallow tree for the SLP vectorizer
    keep = (m2 * m) * ((type(s2)(10.0) - type(s2)(15.0) * m) + type(s2)(6.0) * m2)
    return keep, t * m, s, inv_s


# Beyond R = |r|/ε = cutoff the cusp bi-Laplacian is set to 0. At the float32 cutoff R = 8 it is
# 2e-9 of its centre value (7.8e-11 along f), below float32's resolution of the centre value; the
# float64 records cut at R = 1000. The lanes' largest product, (R + R₁) R R₁⁹ ≈ 2R¹¹, stays in
# float32 range to R ≈ 3000.
CUSP_BILAPLACIAN_CUTOFF = {"float32": 8.0, "float64": 1000.0}
# Blocks of this many lanes or more (the CPU's: kernels/grab.py's CPU_LANES, the dynamic lanes'
# 16) take the cusp bi-Laplacian's shorter-chain form, narrower ones (CUDA's) its fewer-operations form.
WIDE_LANES = 16


def family_lanes(lanes, module):
    """(classic_lanes, vector_field_lanes, sharp_lanes, compound_lanes) for ``lanes`` vertices a block,
    in the Warp module ``module``."""

    @wp.func(module=module)
    def classic_lanes(classics: wp.array(dtype=Any), p: Any, tau: Any):
        """Σ of compact classic records: w(|r|/R)·(Δ + L r), every falloff 0 for |r| ≥ R."""
        zero = type(tau)(0.0)
        one = type(tau)(1.0)
        u = p * zero
        for k in range(classics.shape[0] // CLASSIC_ROWS):
            # (centre, 1/R²), (centre velocity, falloff), (L row 0, Δx), (L row 1, Δy), (L row 2, Δz)
            j = k * CLASSIC_ROWS
            g0 = load_row(classics, j)
            g1 = load_row(classics, j + 1)
            l0 = load_row(classics, j + 2)
            l1 = load_row(classics, j + 3)
            l2 = load_row(classics, j + 4)
            cx = g0[0] + tau * g1[0]
            cy = g0[1] + tau * g1[1]
            cz = g0[2] + tau * g1[2]
            falloff = wp.int32(g1[3])
            w = p * zero  # row 0: d², then w(d)
            for lane in range(lanes):
                rx = p[0, lane] - cx
                ry = p[1, lane] - cy
                rz = p[2, lane] - cz
                w[0, lane] = wp.min((rx * rx + ry * ry + rz * rz) * g0[3], one)
            if falloff == FALLOFF_LINEAR:
                for lane in range(lanes):
                    w[0, lane] = one - wp.sqrt(w[0, lane])
            elif falloff == FALLOFF_CONSTANT:
                for lane in range(lanes):
                    w[0, lane] = wp.where(w[0, lane] < one, one, zero)
            elif falloff == FALLOFF_GAUSSIAN:
                for lane in range(lanes):
                    w[0, lane] = gaussian_falloff(w[0, lane])
            else:  # smooth
                for lane in range(lanes):
                    s = one - w[0, lane]
                    w[0, lane] = s * s * s
            for lane in range(lanes):
                rx = p[0, lane] - cx
                ry = p[1, lane] - cy
                rz = p[2, lane] - cz
                wk = w[0, lane]
                u[0, lane] = u[0, lane] + wk * (l0[3] + l0[0] * rx + l0[1] * ry + l0[2] * rz)
                u[1, lane] = u[1, lane] + wk * (l1[3] + l1[0] * rx + l1[1] * ry + l1[2] * rz)
                u[2, lane] = u[2, lane] + wk * (l2[3] + l2[0] * rx + l2[1] * ry + l2[2] * rz)
        return u

    @wp.func(module=module)
    def vector_field_lanes(fields: wp.array(dtype=Any), p: Any, tau: Any):
        """Σ of compact vector-field records. With s = |r|, t = (s − r_i)/(r_o − r_i) clamped to
        [0, 1], keep = 1 − B(t) = B(1 − t) and h = keep·B'(t)/((r_o − r_i)s), v = ∇p × ∇q expands to
          translate: v = (keep² − h s²) D + h (r·D) r   (D = ∇e × ∇f, the stroke velocity),
          rotate:    v = [keep² − (h/2)(|a|²s² + (a·r)²)] (ω a × r)   (e = ω a·r, f = ½|a × r|²,
                     ∇f = r − (a·r) a as in ``field_brush``),
        exactly 0 for s ≥ r_o (keep = 0) and the rigid motion for s ≤ r_i (h = 0). With B'(t) = 30(t m)²
        (m = 1 − t) and W = 30/(r_o − r_i), h = keep W (t m)²/s, so that
          translate: v = keep (keep − W (t m)² s) D + keep W (t m)²/s (r·D) r,
          rotate:    v = keep [keep − (t m)²/s (½W|a|² s² + ½W (a·r)²)] (ω a × r),
        one pass over the lanes a record."""
        zero = type(tau)(0.0)
        half = type(tau)(0.5)
        u = p * zero
        for k in range(fields.shape[0] // FIELD_ROWS):
            # (centre, r_i w), (centre velocity, w), (D or ω a, |a|² for a rotation, 0 for a translation),
            # (a, W = 30 w); w = 1/(r_o − r_i)
            j = k * FIELD_ROWS
            g0 = load_row(fields, j)
            g1 = load_row(fields, j + 1)
            v = load_row(fields, j + 2)
            axis = load_row(fields, j + 3)
            cx = g0[0] + tau * g1[0]
            cy = g0[1] + tau * g1[1]
            cz = g0[2] + tau * g1[2]
            if v[3] != zero:
                ka = half * axis[3] * v[3]
                kb = half * axis[3]
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    s2 = rx * rx + ry * ry + rz * rz
                    keep, tm, s, inv_s = _field_blend(s2, g0[3], g1[3])
                    ar = axis[0] * rx + axis[1] * ry + axis[2] * rz
                    q = keep * (keep - (tm * tm * inv_s) * (ka * s2 + kb * ar * ar))
                    u[0, lane] = u[0, lane] + q * (v[1] * rz - v[2] * ry)
                    u[1, lane] = u[1, lane] + q * (v[2] * rx - v[0] * rz)
                    u[2, lane] = u[2, lane] + q * (v[0] * ry - v[1] * rx)
            else:
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    keep, tm, s, inv_s = _field_blend(rx * rx + ry * ry + rz * rz, g0[3], g1[3])
                    g = tm * tm * axis[3]
                    q = keep * (keep - g * s)
                    hd = (keep * g * inv_s) * (rx * v[0] + ry * v[1] + rz * v[2])
                    u[0, lane] = u[0, lane] + q * v[0] + hd * rx
                    u[1, lane] = u[1, lane] + q * v[1] + hd * ry
                    u[2, lane] = u[2, lane] + q * v[2] + hd * rz
        return u

    @wp.func(module=module)
    def sharp_lanes(sharps: wp.array(dtype=Any), p: Any, tau: Any):
        """Σ of compact sharp-Kelvinlet records, u = A f + C (r·f) r (C = B, or B times the 1/|r|
        the cusps' B carries), in forms scaled by ε so that no power overflows float32:
        ρ = ε/r_e ≤ 1 for the Laplacians, R = |r|/ε ≤ the cutoff for the cusp bi-Laplacian."""
        zero = type(tau)(0.0)
        one = type(tau)(1.0)
        tiny = type(tau)(1.0e-30)
        u = p * zero
        for k in range(sharps.shape[0] // SHARP_ROWS):
            # (centre, ε² or the cutoff), (centre velocity, kernel), (f, ε or 1/ε²), (k0, k1, k2, k3)
            j = k * SHARP_ROWS
            g0 = load_row(sharps, j)
            g1 = load_row(sharps, j + 1)
            f = load_row(sharps, j + 2)
            kk = load_row(sharps, j + 3)
            cx = g0[0] + tau * g1[0]
            cy = g0[1] + tau * g1[1]
            cz = g0[2] + tau * g1[2]
            kernel = wp.int32(g1[3])
            c = p * zero  # rows: A, C, |r|²
            for lane in range(lanes):
                rx = p[0, lane] - cx
                ry = p[1, lane] - cy
                rz = p[2, lane] - cz
                c[2, lane] = rx * rx + ry * ry + rz * rz
            if kernel == SHARP_LAPLACIAN:
                # A = ρ³[k0(3ρ² + 2) − k1ρ⁴], C = k2ρ⁵(5ρ² + 2); k = (b/ε³, 7.5a/ε³, −3b/ε⁵)
                for lane in range(lanes):
                    rho = f[3] * rsqrt(c[2, lane] + g0[3])
                    rho2 = rho * rho
                    rho3 = rho * rho2
                    c[0, lane] = rho3 * (kk[0] * (type(tau)(3.0) * rho2 + type(tau)(2.0)) - kk[1] * rho2 * rho2)
                    c[1, lane] = kk[2] * rho3 * rho2 * (type(tau)(5.0) * rho2 + type(tau)(2.0))
            elif kernel == SHARP_BILAPLACIAN:
                # A = ρ⁹(k0ρ² + k1), C = k2ρ¹¹; k = (472.5a/ε⁵, −(315a + 105b)/ε⁵, 945b/ε⁷)
                for lane in range(lanes):
                    rho = f[3] * rsqrt(c[2, lane] + g0[3])
                    rho2 = rho * rho
                    rho4 = rho2 * rho2
                    rho9 = rho4 * rho4 * rho
                    c[0, lane] = rho9 * (kk[0] * rho2 + kk[1])
                    c[1, lane] = kk[2] * rho9 * rho2
            elif kernel == SHARP_CUSP:
                # A = [a(3 − s/r_e) − 2b]/(r_e + s), C = 2b/(s r_e (r_e + s)); k = (a, 2b)
                for lane in range(lanes):
                    s2 = c[2, lane]
                    inv_s = rsqrt(wp.max(s2, tiny))
                    re2 = s2 + g0[3]
                    inv = rsqrt(re2)
                    s = s2 * inv_s
                    d = one / (re2 * inv + s)
                    c[0, lane] = (kk[0] * (type(tau)(3.0) - s * inv) - kk[1]) * d
                    c[1, lane] = kk[1] * inv * d * inv_s
            else:  # cusp bi-Laplacian: kernels.kelvinlet.sharp_cusp_bilaplacian, R = |r|/ε ≤ the cutoff
                # With q = R₁ − R = 1/(R + R₁) and w = q² in (0, 1], the printed A and B are (sympy)
                #   A = 9(a − b/2)[G(w) − κ]/(ε⁵ R₁⁹),  G = w(w⁴ + 8w³ + 27w² + 48w + 42),  κ = (21a + 7b)/(a − b/2),
                #   B = 9b q H(w)/(ε⁷ R R₁⁹),  H = w⁴ + 9w³ + 36w² + 84w + 126:
                # polynomials with positive coefficients, so nothing cancels but A's own zero; k = (9(a − b/2)/ε⁵,
                # κ, 9b/ε⁷, 1/ε), and f[3] = 1/ε², R₁ = √(|r|²/ε² + 1). One division gives every factor:
                # inv = 1/((R + R₁) R R₁⁹) is q/(R R₁⁹), then q = inv R R₁⁹ and 1/R₁⁹ = inv (R + R₁) R, with R
                # floored at 1e-10 (B diverges like 1/R; its product with (r·f) r → 0 at the centre; in float32
                # 9b/ε⁷ times 1e10 stays finite for ε ≥ 2e-4, and float32 sharp records are taken only for
                # ε ≥ 1e-3, SHARP_FLOAT32_MIN_RADIUS). Two square roots and one division a lane. Two forms of
                # the same quantities: in narrow blocks (CUDA's) R = √Y and R₁ = √(Y + 1) from one clamped
                # Y = min(|r|²/ε², cutoff²), the cutoff tested on Y, and G − κ and H by Horner's rule: four
                # operations fewer a lane, and on an H100 at 1M × 16 float32 396–400 → 428–431 G evaluations/s
                # (benchmarks/gpu_h100_cusp_bilaplacian_ab.json); in wide blocks (the CPU's vectorized loops,
                # WIDE_LANES or more) R = min(√|r|²/ε, cutoff) beside X = min(|r|²/ε², cutoff²) + 1, Estrin's
                # scheme and q = 1/(R + R₁) from a division of its own, shorter dependency chains: the narrow
                # form ran 0.97× as fast there (the clamped Y alone 0.91×; 200k × 16, 1 thread, in turns,
                # eight times each; benchmarks/cpu_2core_cusp_bilaplacian_forms_ab.json), and the second
                # division took the cusp bi-Laplacian from 0.48 to 0.51 of the plain grab
                # (benchmarks/cpu_2core_cusp_bilaplacian_division_ab.json).
                cut2 = g0[3] * g0[3]
                for lane in range(lanes):
                    if wp.static(lanes >= WIDE_LANES):  # √|r|² beside X: the shorter chain
                        R = wp.min(wp.sqrt(c[2, lane]) * kk[3], g0[3])
                        X = wp.min(c[2, lane] * f[3], cut2) + one
                        inside = R < g0[3]
                    else:  # fewer operations
                        Y = wp.min(c[2, lane] * f[3], cut2)
                        R = wp.sqrt(Y)
                        X = Y + one
                        inside = Y < cut2
                    R1 = wp.sqrt(X)
                    X2 = X * X
                    Rm = wp.max(R, _c(tau, 1.0e-10))
                    T = Rm * (X2 * X2) * R1
                    Rs = R + R1
                    inv = one / (Rs * T)
                    if wp.static(lanes >= WIDE_LANES):  # q from its own division: a shorter chain
                        q = one / Rs
                    else:  # one division for every factor
                        q = inv * T
                    w = q * q
                    h = wp.where(inside, inv, zero)
                    if wp.static(lanes >= WIDE_LANES):  # Estrin's scheme: a shallow tree
                        w2 = w * w
                        G = ((w * (_c(tau, 42.0) + _c(tau, 48.0) * w) - kk[1])
                             + w * w2 * ((_c(tau, 27.0) + _c(tau, 8.0) * w) + w2))
                        H = (_c(tau, 126.0) + _c(tau, 84.0) * w) + w2 * ((_c(tau, 36.0) + _c(tau, 9.0) * w) + w2)
                    else:  # Horner's rule: fewer operations
                        G = (((((w + _c(tau, 8.0)) * w + _c(tau, 27.0)) * w + _c(tau, 48.0)) * w + _c(tau, 42.0)) * w
                             - kk[1])
                        H = (((w + _c(tau, 9.0)) * w + _c(tau, 36.0)) * w + _c(tau, 84.0)) * w + _c(tau, 126.0)
                    c[0, lane] = G * (kk[0] * h * (Rs * Rm))
                    c[1, lane] = H * (kk[2] * h)
            for lane in range(lanes):
                rx = p[0, lane] - cx
                ry = p[1, lane] - cy
                rz = p[2, lane] - cz
                a = c[0, lane]
                b = c[1, lane] * (rx * f[0] + ry * f[1] + rz * f[2])
                u[0, lane] = u[0, lane] + a * f[0] + b * rx
                u[1, lane] = u[1, lane] + a * f[1] + b * ry
                u[2, lane] = u[2, lane] + a * f[2] + b * rz
        return u

    @wp.func(module=module)
    def compound_lanes(compounds: wp.array(dtype=Any), p: Any, tau: Any):
        """Σ of compact bi-/tri-scale records in the divided-difference form of
        ``kelvinlet.compound_grab_dd``/``compound_affine_dd`` (no cancellation in either precision),
        with only the differences each form needs: over the nodes x_i = ε_i², with R_i = √(r² + x_i),
        g = 1/R, s = g², p = g s, t = p s,
          g[x0, x1] = −g0 g1/(R0 + R1), g[x0, x1, x2] = (R0 + R1 + R2) g0 g1 g2/((R0 + R1)(R1 + R2)(R0 + R2)),
          s[x0, x1] = −s0 s1, s[x0, x1, x2] = s0 s1 s2, and products by Leibniz' rule
        ((x p)[x0, x1, x2] = x0 p[x0, x1, x2] + p[x1, x2]; one division a lane).
        grab: A = k0 g[…] + k1 (x p)[…], B = k2 p[…]  (k = c(a − b), ca/2, cb);
        affine: β = k0 p[…], α = k1 p[…] − k2 (x t)[…], γ = β tr F − k3 t[…] rᵀFr  (k = cb, c(b − a), 1.5ca, 3cb)."""
        zero = type(tau)(0.0)
        u = p * zero
        for k in range(compounds.shape[0] // COMPOUND_ROWS):
            # (centre, x0), (centre velocity, x1), (f or F row 0, x2), (F row 1, tr F),
            # (F row 2, 1 for tri-scale + 2 for affine), (k0, k1, k2, k3)
            j = k * COMPOUND_ROWS
            g0 = load_row(compounds, j)
            g1 = load_row(compounds, j + 1)
            f0 = load_row(compounds, j + 2)
            f1 = load_row(compounds, j + 3)
            f2 = load_row(compounds, j + 4)
            kk = load_row(compounds, j + 5)
            cx = g0[0] + tau * g1[0]
            cy = g0[1] + tau * g1[1]
            cz = g0[2] + tau * g1[2]
            x0 = g0[3]
            x1 = g1[3]
            x2 = f0[3]
            variant = wp.int32(f2[3])
            c = p * zero  # grab rows: A, B; affine rows: α, β, k3 t[…]
            if variant == 1:  # tri-scale grab
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    dg, dp12, dp, dp01, dt, dt12 = _tri_differences(rx * rx + ry * ry + rz * rz, x0, x1, x2)
                    c[0, lane] = kk[0] * dg + kk[1] * (x0 * dp + dp12)
                    c[1, lane] = kk[2] * dp
            elif variant == 3:  # tri-scale affine
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    dg, dp12, dp, dp01, dt, dt12 = _tri_differences(rx * rx + ry * ry + rz * rz, x0, x1, x2)
                    c[0, lane] = kk[1] * dp - kk[2] * (x0 * dt + dt12)
                    c[1, lane] = kk[0] * dp
                    c[2, lane] = kk[3] * dt
            elif variant == 2:  # bi-scale affine
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    dg, dp, p1, dt, t1 = _bi_differences(rx * rx + ry * ry + rz * rz, x0, x1)
                    c[0, lane] = kk[1] * dp - kk[2] * (x0 * dt + t1)
                    c[1, lane] = kk[0] * dp
                    c[2, lane] = kk[3] * dt
            else:  # bi-scale grab
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    dg, dp, p1, dt, t1 = _bi_differences(rx * rx + ry * ry + rz * rz, x0, x1)
                    c[0, lane] = kk[0] * dg + kk[1] * (x0 * dp + p1)
                    c[1, lane] = kk[2] * dp
            if variant >= 2:
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    frx = f0[0] * rx + f0[1] * ry + f0[2] * rz
                    fry = f1[0] * rx + f1[1] * ry + f1[2] * rz
                    frz = f2[0] * rx + f2[1] * ry + f2[2] * rz
                    ftx = f0[0] * rx + f1[0] * ry + f2[0] * rz
                    fty = f0[1] * rx + f1[1] * ry + f2[1] * rz
                    ftz = f0[2] * rx + f1[2] * ry + f2[2] * rz
                    alpha = c[0, lane]
                    beta = c[1, lane]
                    gamma = beta * f1[3] - c[2, lane] * (rx * frx + ry * fry + rz * frz)
                    u[0, lane] = u[0, lane] + alpha * frx + beta * ftx + gamma * rx
                    u[1, lane] = u[1, lane] + alpha * fry + beta * fty + gamma * ry
                    u[2, lane] = u[2, lane] + alpha * frz + beta * ftz + gamma * rz
            else:
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    a = c[0, lane]
                    b = c[1, lane] * (rx * f0[0] + ry * f0[1] + rz * f0[2])
                    u[0, lane] = u[0, lane] + a * f0[0] + b * rx
                    u[1, lane] = u[1, lane] + a * f0[1] + b * ry
                    u[2, lane] = u[2, lane] + a * f0[2] + b * rz
        return u

    return classic_lanes, vector_field_lanes, sharp_lanes, compound_lanes


CLASSIC_ROWS = 5  # vec4 rows per compact classic record (packing.classics_to_device writes them)
FIELD_ROWS = 4  # vec4 rows per compact vector-field record (packing.fields_to_device)
SHARP_ROWS = 4  # vec4 rows per compact sharp-Kelvinlet record (packing.sharps_to_device)
COMPOUND_ROWS = 6  # vec4 rows per compact bi-/tri-scale record (packing.compounds_to_device)
