"""Dynamic Kelvinlets (de Goes & James 2018), evaluated in float64.

Each wave speed γ ∈ {α, β} contributes U_γ(r, t) = V(s = r², t). Everything the grab and the
affine brushes need is a combination of V, V' = ∂V/∂s and V'' = ∂²V/∂s² (the paper's Eqs. 8–9 and Appendix C):

    A = Vα + 2Vβ + 2sVβ',   B = 2(Vα' − Vβ'),   ∂rA/r = 2Vα' + 8Vβ' + 4sVβ'',   ∂rB/r = 4(Vα'' − Vβ'')

Responses: PULSE (impulse g = δ), PUSH (step g = H) and PULSE_RATE (∂t of the pulse: the velocity
of an advected impulse). Near the centre the direct forms cancel like (S/r)³ … (S/r)⁷, so for
r < SERIES_SWITCH·S (S² = ε² + γ²t²) a series in s is used. Its coefficients are Taylor
coefficients of W's parts at s = γt, which are Gegenbauer polynomials of x = −γt/S: the loop below
generates as many terms as needed from three-term recurrences instead of typing them out.
"""

import warp as wp

from .constants import RESPONSE_PULSE, RESPONSE_PULSE_RATE, RESPONSE_PUSH

# Series for r < SERIES_SWITCH·S with terms up to s^SERIES_ORDER: truncation ~ (r/S)^(2·order − 4)
# for V'' (< 1e-13 at the switch), while the direct V'' there loses ~1e-16·(S/r)⁷ ≈ 6e-11.
SERIES_SWITCH = wp.constant(wp.float64(0.15))
SERIES_ORDER = wp.constant(9)

_PI = wp.constant(wp.float64(3.141592653589793))


@wp.func
def _power(y: wp.float64, k: wp.int32):
    p = wp.float64(1.0)
    for _ in range(k):
        p = p * y
    return p


@wp.func
def _accumulate(v: wp.vec3d, term: wp.float64, k: wp.int32, y: wp.float64):
    """Add term·(y^k, k y^(k−1), k(k−1) y^(k−2)) to (Σ, Σ', Σ'')."""
    out = v
    out[0] = out[0] + term * _power(y, k)
    if k >= 1:
        out[1] = out[1] + term * wp.float64(k) * _power(y, k - 1)
    if k >= 2:
        out[2] = out[2] + term * wp.float64(k * (k - 1)) * _power(y, k - 2)
    return out


# The three Gegenbauer recurrences of the series, degree n: (P_(n−1), P_n, Cm_(n−1), Cm_n, C3_(n−3),
# C3_(n−2), C3_(n−1), C3_n) with P (λ = ½), Cm (λ = −½) and C3 (λ = 3/2) of x.
Gegenbauer = wp.types.vector(length=8, dtype=wp.float64)


@wp.func
def gegenbauer_start():
    """The recurrences at degree 0."""
    return Gegenbauer(wp.float64(0.0), wp.float64(1.0), wp.float64(0.0), wp.float64(1.0), wp.float64(0.0),
                      wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))


@wp.func
def gegenbauer_next(g: Gegenbauer, n: wp.int32, x: wp.float64):
    """The recurrences at degree n ≥ 1 from degree n − 1."""
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    three = wp.float64(3.0)
    if n == 1:
        return Gegenbauer(one, x, one, -x, wp.float64(0.0), wp.float64(0.0), one, three * x)
    fn = wp.float64(n)
    P_next = ((two * fn - one) * x * g[1] - (fn - one) * g[0]) / fn
    Cm_next = (two * x * (fn - wp.float64(1.5)) * g[3] - (fn - three) * g[2]) / fn
    C3_next = (two * x * (fn + wp.float64(0.5)) * g[7] - (fn + one) * g[6]) / fn
    return Gegenbauer(g[1], P_next, g[3], Cm_next, g[5], g[6], g[7], C3_next)


@wp.func
def series_weights(g: Gegenbauer, ch: wp.float64, e2: wp.float64):
    """(ŵ0_n, ŵ1_n, p̂_n, 2ĉ²p̂_n + 2ĉ(ε/S)²P_n) of degree n (see ``dynamic_series``), e2 = (ε/S)²."""
    two = wp.float64(2.0)
    three = wp.float64(3.0)
    w0 = two * g[3] - e2 * g[1]
    w1 = -((two * ch * ch * ch + three * e2 * ch) * g[7] + (wp.float64(6.0) * ch * ch + three * e2) * g[6]
           + wp.float64(6.0) * ch * g[5] + two * g[4])
    p_hat = ch * g[1] + g[0]
    return wp.vec4d(w0, w1, p_hat, two * ch * ch * p_hat + two * ch * e2 * g[1])


@wp.func
def dynamic_series(s: wp.float64, c: wp.float64, eps: wp.float64, response: wp.int32):
    """Dimensionless series sums (Σ, Σ', Σ'') in y = s/S² for one response (see module doc).

    pulse: U_2k ∝ ŵ0_(2k+3) + ŵ1_(2k+2);  rate: ∝ (2k+4)ŵ0_(2k+4) + (2k+3)ŵ1_(2k+3);
    push (without its exact 2/r_e part): ∝ −2p̂_(2k+1) + 2ĉ²p̂_(2k+3) + 2ĉ(ε/S)²P_(2k+3), with
    ŵ0_n = 2C_n^(−1/2) − (ε/S)²P_n, ŵ1_n = −[(2ĉ³ + 3ĉ(ε/S)²)C_n^(3/2) + (6ĉ² + 3(ε/S)²)C_(n−1)^(3/2)
    + 6ĉ C_(n−2)^(3/2) + 2C_(n−3)^(3/2)], p̂_n = ĉP_n + P_(n−1), ĉ = c/S.
    """
    S2 = eps * eps + c * c
    S = wp.sqrt(S2)
    x = -c / S
    ch = c / S
    e2 = eps * eps / S2
    y = s / S2
    two = wp.float64(2.0)
    g = gegenbauer_start()
    sums = wp.vec3d()
    n_max = 2 * SERIES_ORDER + 4
    for n in range(n_max + 1):
        if n >= 1:
            g = gegenbauer_next(g, n, x)
        w = series_weights(g, ch, e2)
        w0 = w[0]
        w1 = w[1]
        p_hat = w[2]
        odd = n % 2 == 1
        if response == RESPONSE_PULSE:
            if n >= 2 and (n - 2) // 2 <= SERIES_ORDER:
                sums = _accumulate(sums, wp.where(odd, w0, w1), (n - 2) // 2, y)
        elif response == RESPONSE_PULSE_RATE:
            if n >= 3 and (n - 3) // 2 <= SERIES_ORDER:
                sums = _accumulate(sums, wp.float64(n) * wp.where(odd, w1, w0), (n - 3) // 2, y)
        else:
            if odd:
                if (n - 1) // 2 <= SERIES_ORDER:
                    sums = _accumulate(sums, -two * p_hat, (n - 1) // 2, y)
                if n >= 3 and (n - 3) // 2 <= SERIES_ORDER:
                    sums = _accumulate(sums, w[3], (n - 3) // 2, y)
    return sums


@wp.func
def _pulse_W(r: wp.float64, s: wp.float64, eps: wp.float64):
    """W(r, s) = (2s² + ε² − 3rs)/s_e + r s³/s_e³ (Eq. 9)."""
    se2 = s * s + eps * eps
    se = wp.sqrt(se2)
    return (wp.float64(2.0) * s * s + eps * eps - wp.float64(3.0) * r * s) / se + r * s * s * s / (se * se2)


@wp.func
def _pulse_Ws(r: wp.float64, s: wp.float64, eps: wp.float64):
    """∂W/∂s = (2s⁵ + 5ε²s³ + 3ε⁴s − 3ε⁴r)/s_e⁵."""
    e2 = eps * eps
    se2 = s * s + e2
    s3 = s * s * s
    return (wp.float64(2.0) * s3 * s * s + wp.float64(5.0) * e2 * s3 + wp.float64(3.0) * e2 * e2 * (s - r)) / (
        se2 * se2 * wp.sqrt(se2))


@wp.func
def _push_G(u: wp.float64, eps: wp.float64):
    """G(u) = u(2u² + 3ε²)/u_e³, with ∫(u² + ε²)^(−5/2) du = G(u)/(3ε⁴)."""
    ue2 = u * u + eps * eps
    return u * (wp.float64(2.0) * u * u + wp.float64(3.0) * eps * eps) / (ue2 * wp.sqrt(ue2))


@wp.func
def dynamic_direct(r: wp.float64, c: wp.float64, eps: wp.float64, response: wp.int32):
    """(D, D', D'') with U = k·D(r)/r³ for the direct closed forms (r away from the centre).

    pulse: D = W(r, r + c) − W(r, r − c), D' = −3ε⁴r(R₊e⁻⁵ − R₋e⁻⁵), D'' from Appendix C.
    rate:  D = W_s(r, r + c) + W_s(r, r − c), D' = 15ε⁴r(R₊/R₊e⁷ + R₋/R₋e⁷), D'' its r-derivative.
    push:  D = 2r³/r_e − R₊R₋(R₊/R₊e + R₋/R₋e) + cε²(1/R₊e − 1/R₋e) (Eq. 13); since the push is
           ∫₀^c of the pulse's D in c, D' = −r[G(R₊) + G(R₋) − 2G(r)] and
           D'' = −[G(R₊) + G(R₋) − 2G(r)] − 3ε⁴r[R₊e⁻⁵ + R₋e⁻⁵ − 2r_e⁻⁵].
    """
    e2 = eps * eps
    e4 = e2 * e2
    Rp = r + c
    Rm = r - c
    Rpe2 = Rp * Rp + e2
    Rme2 = Rm * Rm + e2
    Rpe = wp.sqrt(Rpe2)
    Rme = wp.sqrt(Rme2)
    inv5p = wp.float64(1.0) / (Rpe2 * Rpe2 * Rpe)
    inv5m = wp.float64(1.0) / (Rme2 * Rme2 * Rme)
    out = wp.vec3d()
    if response == RESPONSE_PULSE:
        out[0] = _pulse_W(r, Rp, eps) - _pulse_W(r, Rm, eps)
        out[1] = wp.float64(-3.0) * e4 * r * (inv5p - inv5m)
        out[2] = wp.float64(-3.0) * e4 * ((Rpe2 - wp.float64(5.0) * r * Rp) * inv5p / Rpe2
                                          - (Rme2 - wp.float64(5.0) * r * Rm) * inv5m / Rme2)
    elif response == RESPONSE_PULSE_RATE:
        inv7p = inv5p / Rpe2
        inv7m = inv5m / Rme2
        out[0] = _pulse_Ws(r, Rp, eps) + _pulse_Ws(r, Rm, eps)
        out[1] = wp.float64(15.0) * e4 * r * (Rp * inv7p + Rm * inv7m)
        out[2] = wp.float64(15.0) * e4 * ((Rp * inv7p + Rm * inv7m)
                                          + r * ((Rpe2 - wp.float64(7.0) * Rp * Rp) * inv7p / Rpe2
                                                 + (Rme2 - wp.float64(7.0) * Rm * Rm) * inv7m / Rme2))
    else:
        re2 = r * r + e2
        re = wp.sqrt(re2)
        out[0] = (wp.float64(2.0) * r * r * r / re - Rp * Rm * (Rp / Rpe + Rm / Rme)
                  + c * e2 * (wp.float64(1.0) / Rpe - wp.float64(1.0) / Rme))
        G = _push_G(Rp, eps) + _push_G(Rm, eps) - wp.float64(2.0) * _push_G(r, eps)
        out[1] = -r * G
        out[2] = -G - wp.float64(3.0) * e4 * r * (inv5p + inv5m - wp.float64(2.0) / (re2 * re2 * re))
    return out


@wp.func
def dynamic_V_direct(s: wp.float64, c: wp.float64, eps: wp.float64, gamma: wp.float64, rho: wp.float64,
                     response: wp.int32):
    """(V, ∂V/∂s, ∂²V/∂s²) of U_γ at s = r² from the direct closed forms (c = γt; r ≥ SERIES_SWITCH·S)."""
    r = wp.sqrt(s)
    D = dynamic_direct(r, c, eps, response)
    k = wp.float64(1.0) / (wp.float64(16.0) * _PI * rho * gamma)
    if response == RESPONSE_PUSH:
        k = k / gamma
    elif response == RESPONSE_PULSE_RATE:
        k = k * gamma
    r2 = r * r
    r3 = r2 * r
    # V = kD/r³, V' = k(D' − 3D/r)/(2r⁴), V'' = k(D'' − 7D'/r + 15D/r²)/(4r⁵).
    return wp.vec3d(k * D[0] / r3,
                    k * (D[1] - wp.float64(3.0) * D[0] / r) / (wp.float64(2.0) * r2 * r2),
                    k * (D[2] - wp.float64(7.0) * D[1] / r + wp.float64(15.0) * D[0] / r2)
                    / (wp.float64(4.0) * r2 * r3))


@wp.func
def dynamic_V(s: wp.float64, t: wp.float64, eps: wp.float64, gamma: wp.float64, rho: wp.float64,
              response: wp.int32):
    """(V, ∂V/∂s, ∂²V/∂s²) of U_γ at s = r², time t > 0."""
    c = gamma * t
    S2 = eps * eps + c * c
    out = wp.vec3d()
    if s < SERIES_SWITCH * SERIES_SWITCH * S2:
        sums = dynamic_series(s, c, eps, response)
        S = wp.sqrt(S2)
        if response == RESPONSE_PULSE:
            k = wp.float64(2.0) / (wp.float64(16.0) * _PI * rho * gamma * S2)
            out = wp.vec3d(k * sums[0], k * sums[1] / S2, k * sums[2] / (S2 * S2))
        elif response == RESPONSE_PULSE_RATE:
            k = wp.float64(2.0) / (wp.float64(16.0) * _PI * rho * S2 * S)
            out = wp.vec3d(k * sums[0], k * sums[1] / S2, k * sums[2] / (S2 * S2))
        else:
            k2 = wp.float64(1.0) / (wp.float64(16.0) * _PI * rho * gamma * gamma)
            k = k2 / S
            re2 = s + eps * eps
            re = wp.sqrt(re2)
            # The push's 2/r_e part is exact (its own series would only converge for r < ε).
            out = wp.vec3d(k * sums[0] + wp.float64(2.0) * k2 / re,
                           k * sums[1] / S2 - k2 / (re2 * re),
                           k * sums[2] / (S2 * S2) + wp.float64(1.5) * k2 / (re2 * re2 * re))
    else:
        out = dynamic_V_direct(s, c, eps, gamma, rho, response)
    return out


@wp.func
def dynamic_coefficients(s: wp.float64, t: wp.float64, eps: wp.float64, alpha: wp.float64, beta: wp.float64,
                         rho: wp.float64, pressure: wp.int32, response: wp.int32):
    """(A, B, ∂rA/r, ∂rB/r) at s = r²; the pressure wave (α) is absent at ν = ½ (pressure = 0)."""
    Vb = dynamic_V(s, t, eps, beta, rho, response)
    Va = wp.vec3d()
    if pressure != 0:
        Va = dynamic_V(s, t, eps, alpha, rho, response)
    A = Va[0] + wp.float64(2.0) * Vb[0] + wp.float64(2.0) * s * Vb[1]
    B = wp.float64(2.0) * (Va[1] - Vb[1])
    Ar = wp.float64(2.0) * Va[1] + wp.float64(8.0) * Vb[1] + wp.float64(4.0) * s * Vb[2]
    Br = wp.float64(4.0) * (Va[2] - Vb[2])
    return wp.vec4d(A, B, Ar, Br)


@wp.func
def dynamic_grab(r: wp.vec3d, f: wp.vec3d, t: wp.float64, eps: wp.float64, alpha: wp.float64, beta: wp.float64,
                 rho: wp.float64, pressure: wp.int32, response: wp.int32):
    """u = [A I + B r rᵀ] f (Eq. 8 for the pulse, Eq. 12 for the push); exactly 0 for t ≤ 0."""
    u = wp.vec3d()
    if t > wp.float64(0.0):
        k = dynamic_coefficients(wp.dot(r, r), t, eps, alpha, beta, rho, pressure, response)
        u = k[0] * f + (k[1] * wp.dot(r, f)) * r
    return u


@wp.func
def dynamic_affine(r: wp.vec3d, F: wp.mat33d, t: wp.float64, eps: wp.float64, alpha: wp.float64,
                   beta: wp.float64, rho: wp.float64, pressure: wp.int32, response: wp.int32):
    """ũ = (∂rA/r) F r + (∂rB/r)(rᵀFr) r + B(Fᵀr + tr(F) r) (the affine form of the paper's Appendix C); 0 for t ≤ 0."""
    u = wp.vec3d()
    if t > wp.float64(0.0):
        k = dynamic_coefficients(wp.dot(r, r), t, eps, alpha, beta, rho, pressure, response)
        Fr = F * r
        trF = F[0, 0] + F[1, 1] + F[2, 2]
        u = k[2] * Fr + (k[3] * wp.dot(r, Fr)) * r + k[1] * (wp.transpose(F) * r + trF * r)
    return u
