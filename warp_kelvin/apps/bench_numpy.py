"""Plain float64 NumPy velocity fields of the brush families, written from the formula sheet
(de Goes & James 2017, 2018, 2019; von Funck et al. 2006) as a user would write them: vectorized
over the vertices, a Python loop over the brushes. ``warp-kelvin bench`` times them as the
``numpy`` backend of the family and mixed workloads; tests check them against the Simulator.

A static brush acts over [start, start + duration) as the velocity generator/duration, its centre
moving along its stroke; an advected dynamic brush with a step profile adds the pulse (the
push's rate) from its start on. Only the brush fields the benchmarks use are read: centre,
displacement or path, radius, scales and scale ratio, the calibrated loads (angle and axis, factor,
matrix, gradient), kernel, falloff, the field radii, duration and start.
"""

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..material import Material


def _cross_matrix(v: np.ndarray) -> np.ndarray:
    """[v]×: [v]× r = v × r."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _ladder(radius: float, scales: int, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """ε_i = radius·ratio^(i−1) and the compound weights (Σw = 0, Σwε² = 0 for three scales)."""
    eps = radius * ratio ** np.arange(scales, dtype=np.float64)
    if scales == 1:
        return eps, np.array([1.0])
    if scales == 2:
        return eps, np.array([1.0, -1.0])
    e1, e2, e3 = eps**2
    return eps, np.array([1.0, -(e3 - e1) / (e3 - e2), (e2 - e1) / (e3 - e2)])


def _stroke(brush: Any, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(centre at t, Δ = stroke velocity × duration) of a static brush."""
    if getattr(brush, "path", None) is not None:
        knots = np.asarray(brush.path, dtype=np.float64)
        times, points = brush.start + knots[:, 0], knots[:, 1:]
        k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
        velocity = (points[k + 1] - points[k]) / (times[k + 1] - times[k])
        return points[k] + velocity * (t - times[k]), velocity * brush.duration
    c = np.asarray(brush.center, dtype=np.float64)
    d = getattr(brush, "displacement", None)
    if d is None:
        return c, np.zeros(3)
    d = np.asarray(d, dtype=np.float64)
    return c + d * (t - brush.start) / brush.duration, d


def _dot(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    return r @ v


# -- static Kelvinlets (regularized, compound, sharp) ----------------------------------------------------


def kelvinlet_grab(r: np.ndarray, f: np.ndarray, eps: np.ndarray, w: np.ndarray, a: float, b: float) -> np.ndarray:
    """Σ_i w_i [A_i I + B_i r rᵀ] f, A = (a − b)/r_e + aε²/(2r_e³), B = b/r_e³ (Eq. 6, 8, 10)."""
    r2 = np.einsum("ij,ij->i", r, r)
    rf = r @ f
    u = np.zeros_like(r)
    for e, wi in zip(eps, w):
        re2 = r2 + e * e
        re = np.sqrt(re2)
        A = (a - b) / re + 0.5 * a * e * e / (re * re2)
        B = b / (re * re2)
        u += wi * (A[:, None] * f + (B * rf)[:, None] * r)
    return u


def sharp_grab(r: np.ndarray, f: np.ndarray, eps: float, a: float, b: float, kernel: str) -> np.ndarray:
    """[A I + B r rᵀ] f of a sharp Kelvinlet (de Goes & James 2019)."""
    r2 = np.einsum("ij,ij->i", r, r)
    rn = np.sqrt(r2)
    re2 = r2 + eps * eps
    re = np.sqrt(re2)
    e2, e4 = eps * eps, eps**4
    if kernel == "laplacian":
        A = (b * re2 * (5 * e2 + 2 * r2) - 7.5 * a * e4) / re**7
        Brr = -3 * b * (7 * e2 + 2 * r2) / re**7
    elif kernel == "bilaplacian":
        A = 52.5 * e4 * (3 * a * (e2 - 2 * r2) - 2 * b * re2) / re**11
        Brr = 945 * b * e4 / re**11
    elif kernel == "cusp":
        A = (a / e2) * (r2 / re + 3 * re - 4 * rn) + (2 * b / e2) * (rn - re)
        with np.errstate(divide="ignore", invalid="ignore"):
            Brr = np.where(rn > 0, (2 * b / e2) * (1 / rn - 1 / re), 0.0)
    elif kernel == "cusp-bilaplacian":
        R2 = r2 / e2
        R = np.sqrt(R2)
        R1 = np.sqrt(R2 + 1)
        pa = (((((512 * R2 + 2304) * R2 + 4032) * R2 + 3360) * R2 + 1260) * R2 + 105) * R1 - 512 * R * R1**10
        pb = 128 * R * R1**10 - ((((128 * R2 + 448) * R2 + 560) * R2 + 280) * R2 + 35) * R1**3
        A = 9 * (a * pa + 2 * b * pb) / (eps**5 * R1**10)
        with np.errstate(divide="ignore", invalid="ignore"):
            Brr = np.where(R > 0, 18 * b * (128 * R1**9 - ((((128 * R2 + 576) * R2 + 1008) * R2 + 840) * R2 + 315)
                                            * R) / (eps**7 * R * R1**9), 0.0)
    else:
        raise ValueError(kernel)
    return A[:, None] * f + (Brr * (r @ f))[:, None] * r


SHARP_CENTRE = {"laplacian": (-2.5, 3), "bilaplacian": (52.5, 5), "cusp": (1.0, 1), "cusp-bilaplacian": (315.0, 5)}


def kelvinlet_affine(r: np.ndarray, F: np.ndarray, eps: np.ndarray, w: np.ndarray, a: float, b: float) -> np.ndarray:
    """Σ_i w_i ũ_εi(r; F): −a(1/r_e³ + 3ε²/(2r_e⁵)) F r + (b/r_e³)[(F + Fᵀ) r + tr F r] − (3b/r_e⁵)(rᵀFr) r."""
    r2 = np.einsum("ij,ij->i", r, r)
    Fr = r @ F.T
    sym = r @ (F + F.T).T + np.trace(F) * r
    rFr = np.einsum("ij,ij->i", r, Fr)
    u = np.zeros_like(r)
    for e, wi in zip(eps, w):
        re2 = r2 + e * e
        re3 = re2 * np.sqrt(re2)
        re5 = re3 * re2
        u += wi * ((-a * (1 / re3 + 1.5 * e * e / re5))[:, None] * Fr + (b / re3)[:, None] * sym
                   - (3 * b * rFr / re5)[:, None] * r)
    return u


def affine_calibration(G: np.ndarray, eps: np.ndarray, w: np.ndarray, a: float, b: float) -> np.ndarray:
    """F with ∇u(centre) = G: q = −2ε³ω/(5a), s = 2ε³σ/(5(2b − a)), P = 2ε³Π/(4b − 5a), the ε³ of one
    scale replaced by 1/Σ w_i/ε_i³ for a compound."""
    skew = 0.5 * (G - G.T)
    sigma = np.trace(G) / 3.0
    pinch = 0.5 * (G + G.T) - sigma * np.eye(3)
    F = -2.0 / (5.0 * a) * skew + 2.0 / (4.0 * b - 5.0 * a) * pinch
    if sigma != 0.0:
        F = F + 2.0 / (5.0 * (2.0 * b - a)) * sigma * np.eye(3)
    return F / float(np.sum(w / eps**3))


def _gradient(brush: Any) -> np.ndarray:
    kind = brush.type.split(".")[1]
    if kind == "twist":
        return _cross_matrix(np.asarray(brush.axis, dtype=np.float64) * brush.angle)
    if kind == "scale":
        return math.log1p(brush.factor) * np.eye(3)
    if kind == "pinch":
        return np.asarray(brush.matrix, dtype=np.float64)
    return np.asarray(brush.gradient, dtype=np.float64)


def kelvinlet_velocity(brush: Any, material: Material, x: np.ndarray, t: float) -> np.ndarray:
    a, b = material.a, material.b
    c, delta = _stroke(brush, t)
    r = x - c
    if brush.type == "kelvinlet.grab":
        if brush.kernel != "regularized":
            k, p = SHARP_CENTRE[brush.kernel]
            f = delta / (k * (3 * a - 2 * b) / brush.radius**p)
            return sharp_grab(r, f, brush.radius, a, b, brush.kernel) / brush.duration
        eps, w = _ladder(brush.radius, brush.scales, brush.scale_ratio)
        f = delta / (0.5 * (3 * a - 2 * b) * np.sum(w / eps))
        return kelvinlet_grab(r, f, eps, w, a, b) / brush.duration
    eps, w = _ladder(brush.radius, brush.scales, brush.scale_ratio)
    F = affine_calibration(_gradient(brush), eps, w, a, b)
    return kelvinlet_affine(r, F, eps, w, a, b) / brush.duration


# -- classic and vector-field brushes ---------------------------------------------------------------


def falloff(d: np.ndarray, name: str) -> np.ndarray:
    inside = d < 1.0
    if name == "smooth":
        w = (1 - d * d) ** 3
    elif name == "linear":
        w = 1 - d
    elif name == "constant":
        w = np.ones_like(d)
    else:
        tail = math.exp(-4.5)
        w = (np.exp(-4.5 * d * d) - tail) / (1 - tail)
    return np.where(inside, w, 0.0)


def classic_velocity(brush: Any, material: Material, x: np.ndarray, t: float) -> np.ndarray:
    c, delta = _stroke(brush, t)
    r = x - c
    w = falloff(np.linalg.norm(r, axis=1) / brush.radius, brush.falloff)
    kind = brush.type.split(".")[1]
    if kind == "grab":
        u = w[:, None] * delta
    elif kind == "twist":
        u = w[:, None] * np.cross(np.asarray(brush.axis, dtype=np.float64) * brush.angle, r)
    elif kind == "scale":
        u = (w * math.log1p(brush.factor))[:, None] * r
    else:
        u = w[:, None] * (r @ np.asarray(brush.matrix, dtype=np.float64).T)
    return u / brush.duration


def field_velocity(brush: Any, material: Material, x: np.ndarray, t: float) -> np.ndarray:
    """v = ∇p × ∇q, p = (1 − β)e, q = (1 − β)f, β the quintic blend of (|r| − r_i)/(r_o − r_i)."""
    c, delta = _stroke(brush, t)
    r = x - c
    ri, ro = brush.inner_radius, brush.outer_radius
    if brush.type == "field.translate":
        size = float(np.linalg.norm(delta))
        if size == 0.0:
            return np.zeros_like(x)
        n = delta / size
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        wv = np.cross(n, u)  # u × w = n
        grad_e = np.broadcast_to(size * u, r.shape)
        e, f = r @ (size * u), r @ wv
        grad_f = np.broadcast_to(wv, r.shape)
    else:
        axis = np.asarray(brush.axis, dtype=np.float64)
        grad_e = np.broadcast_to(brush.angle * axis, r.shape)
        e = r @ (brush.angle * axis)
        ar = r @ axis
        f = 0.5 * np.einsum("ij,ij->i", np.cross(axis, r), np.cross(axis, r))
        grad_f = r - ar[:, None] * axis
    s = np.linalg.norm(r, axis=1)
    t_blend = np.clip((s - ri) / (ro - ri), 0.0, 1.0)
    keep = 1 - t_blend**3 * (t_blend * (6 * t_blend - 15) + 10)
    slope = 30 * (t_blend * (1 - t_blend)) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        grad_b = np.where((s > ri)[:, None], (slope / ((ro - ri) * s))[:, None] * r, 0.0)
    v = (keep**2)[:, None] * np.cross(grad_e, grad_f) - keep[:, None] * np.cross(
        f[:, None] * grad_e - e[:, None] * grad_f, grad_b)
    return np.where((s < ro)[:, None], v, 0.0) / brush.duration


# -- dynamic Kelvinlets: the pulse, the rate of an advected push ---------------------------------------

SERIES_SWITCH = 0.05  # the small-r series below this fraction of S = sqrt(ε² + γ²t²)


def _pulse_wave(r: np.ndarray, t: float, eps: float, gamma: float, rho: float) -> tuple[np.ndarray, ...]:
    """U, ∂rU/r, ∂rrU and Q = (∂rrU − ∂rU/r)/r² of the pulse's U_γ(r, t) (Eq. 9, Appendix C; the
    small-r series of the formula sheet near the centre)."""
    e2, e4 = eps * eps, eps**4
    c = gamma * t
    c2 = c * c
    S2 = e2 + c2
    k = 1.0 / (16 * math.pi * rho * gamma)
    U0 = 5 * e4 * t / (8 * math.pi * rho * S2**3.5)
    U2 = -21 * e4 * t * (e2 - 2 * c2) / (16 * math.pi * rho * S2**5.5)
    U4 = 9 * e4 * t * (15 * e4 - 80 * e2 * c2 + 48 * c2 * c2) / (64 * math.pi * rho * S2**7.5)
    U6 = 55 * e4 * t * (-7 * e4 * e2 + 70 * e4 * c2 - 112 * e2 * c2 * c2 + 32 * c2**3) / (128 * math.pi * rho
                                                                                        * S2**9.5)
    r2 = r * r
    series = (U0 + U2 * r2 + U4 * r2**2 + U6 * r2**3, 2 * U2 + 4 * U4 * r2 + 6 * U6 * r2**2,
              2 * U2 + 12 * U4 * r2 + 30 * U6 * r2**2, 8 * U4 + 24 * U6 * r2)
    with np.errstate(divide="ignore", invalid="ignore"):
        def W(s: np.ndarray) -> np.ndarray:
            se2 = s * s + e2
            se = np.sqrt(se2)
            return (2 * s * s + e2 - 3 * r * s) / se + r * s**3 / (se * se2)

        dW, d1, d2 = np.zeros_like(r), np.zeros_like(r), np.zeros_like(r)
        for sign in (1.0, -1.0):
            R = r + sign * c
            Re2 = R * R + e2
            Re = np.sqrt(Re2)
            dW += sign * W(R)
            d1 += sign * (-3 * e4 * r / (Re2 * Re2 * Re))
            d2 += sign * (-3 * e4 * (Re2 - 5 * r * R) / (Re2**3 * Re))
        r3 = r2 * r
        U = k * dW / r3
        dU = k * (d1 - 3 * dW / r) / r3
        ddU = k * (d2 - 6 * d1 / r + 12 * dW / r2) / r3
        direct = (U, dU / r, ddU, (ddU - dU / r) / r2)
    use = r < SERIES_SWITCH * math.sqrt(S2)
    return tuple(np.where(use, s, d) for s, d in zip(series, direct))


def wave_speeds(material: Material) -> tuple[float, float]:
    mu, nu, rho = material.shear_modulus, material.poisson_ratio, material.density
    lam = 2 * mu * nu / (1 - 2 * nu)
    return math.sqrt((lam + 2 * mu) / rho), math.sqrt(mu / rho)


def dynamic_velocity(brush: Any, material: Material, x: np.ndarray, t: float) -> np.ndarray:
    """The pulse at age t − start: the velocity of an advected step-profile (push) dynamic brush,
    calibrated with the static factors (the push settles at the static brush)."""
    if brush.profile != "step" or brush.evaluation != "advected":
        raise ValueError("the NumPy reference has advected step-profile dynamic brushes only")
    tau = t - brush.start
    if tau <= 0.0:
        return np.zeros_like(x)
    a, b, rho, eps = material.a, material.b, material.density, brush.radius
    alpha, beta = wave_speeds(material)
    r = x - np.asarray(brush.center, dtype=np.float64)
    rn = np.linalg.norm(r, axis=1)
    Ua, dUa, ddUa, Qa = _pulse_wave(rn, tau, eps, alpha, rho)
    Ub, dUb, ddUb, Qb = _pulse_wave(rn, tau, eps, beta, rho)
    B = dUa - dUb  # (∂rUα − ∂rUβ)/r
    if brush.type == "dynamic.grab":
        f = np.asarray(brush.displacement, dtype=np.float64) * 2 * eps / (3 * a - 2 * b)
        A = Ua + 2 * Ub + rn * rn * dUb  # U_α + 2U_β + r∂rU_β
        return A[:, None] * f + (B * (r @ f))[:, None] * r
    F = affine_calibration(_gradient(brush), np.array([eps]), np.array([1.0]), a, b)
    dA_r = dUa + 3 * dUb + ddUb  # ∂rA/r
    dB_r = Qa - Qb  # ∂rB/r = (∂rrU_α − ∂rrU_β − B)/r²
    Fr = r @ F.T
    rFr = np.einsum("ij,ij->i", r, Fr)
    return dA_r[:, None] * Fr + (dB_r * rFr)[:, None] * r + B[:, None] * (r @ F + np.trace(F) * r)


# -- the step ----------------------------------------------------------------------------------------------


def velocity(brush: Any, material: Material, x: np.ndarray, t: float) -> np.ndarray:
    """One brush's velocity at x (N, 3) float64 at time t (the brush assumed active)."""
    family = brush.type.split(".")[0]
    if family == "kelvinlet":
        return kelvinlet_velocity(brush, material, x, t)
    if family == "classic":
        return classic_velocity(brush, material, x, t)
    if family == "field":
        return field_velocity(brush, material, x, t)
    return dynamic_velocity(brush, material, x, t)


def active(brushes: Sequence[Any], t: float) -> list[Any]:
    """The brushes acting at t: static ones over [start, start + duration), advected ones from start on."""
    return [b for b in brushes if b.start <= t < (math.inf if b.dynamic else b.start + b.duration)]


def field(brushes: Sequence[Any], material: Material, x: np.ndarray, t: float) -> np.ndarray:
    v = np.zeros_like(x)
    for brush in brushes:
        v += velocity(brush, material, x, t)
    return v


def rk4_step(brushes: Sequence[Any], material: Material, x: np.ndarray, t: float, h: float) -> np.ndarray:
    """One RK4 step from t to t + h (the step inside one segment: the brushes active at its midpoint)."""
    on = active(brushes, t + 0.5 * h)
    k1 = field(on, material, x, t)
    k2 = field(on, material, x + 0.5 * h * k1, t + 0.5 * h)
    k3 = field(on, material, x + 0.5 * h * k2, t + 0.5 * h)
    k4 = field(on, material, x + h * k3, t + h)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
