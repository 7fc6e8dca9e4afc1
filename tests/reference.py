"""Independent float64 NumPy reference of the static brushes, written straight from the papers' closed forms.

Nothing here imports warp_kelvin: the affine Kelvinlets are built from the separate twist, scale
and pinch formulas (de Goes & James 2017, Eqs. 15–17; the kernels use the single general-F form),
and the compound weights and calibrations are re-derived from the compound forms (Eqs. 8, 10).
"""

import math

import numpy as np


def coefficients(mu, nu):
    a = 1.0 / (4.0 * math.pi * mu)
    return a, a / (4.0 * (1.0 - nu))


def ladder(radius, scales, ratio):
    eps = [radius * ratio**i for i in range(scales)]
    if scales == 1:
        return eps, [1.0]
    if scales == 2:
        return eps, [1.0, -1.0]
    e1, e2, e3 = (e * e for e in eps)
    return eps, [1.0, -(e3 - e1) / (e3 - e2), (e2 - e1) / (e3 - e2)]


def grab(r, f, eps, a, b):
    """Eq. 6: u = [A I + B r rᵀ] f for points r (N, 3)."""
    r = np.atleast_2d(r)
    re = np.sqrt((r * r).sum(1) + eps * eps)
    A = (a - b) / re + a * eps * eps / (2 * re**3)
    B = b / re**3
    return A[:, None] * f + (B * (r @ f))[:, None] * r


def twist(r, q, eps, a, b):
    r = np.atleast_2d(r)
    re = np.sqrt((r * r).sum(1) + eps * eps)
    return (-a * (1 / re**3 + 1.5 * eps**2 / re**5))[:, None] * np.cross(q, r)


def scale(r, s, eps, a, b):
    r = np.atleast_2d(r)
    re = np.sqrt((r * r).sum(1) + eps * eps)
    return ((2 * b - a) * (1 / re**3 + 1.5 * eps**2 / re**5) * s)[:, None] * r


def pinch(r, P, eps, a, b):
    r = np.atleast_2d(r)
    re = np.sqrt((r * r).sum(1) + eps * eps)
    Pr = r @ P.T
    rPr = (r * Pr).sum(1)
    return ((2 * b - a) / re**3)[:, None] * Pr - (1.5 / re**5)[:, None] * (2 * b * rPr[:, None] * r + a * eps**2 * Pr)


def affine(r, F, eps, a, b):
    """ũ for a general F = [q]× + sI + P, summed from the three parts."""
    F = np.asarray(F, float)
    W = 0.5 * (F - F.T)
    q = np.array([W[2, 1], W[0, 2], W[1, 0]])
    s = np.trace(F) / 3
    P = 0.5 * (F + F.T) - s * np.eye(3)
    return twist(r, q, eps, a, b) + scale(r, s, eps, a, b) + pinch(r, P, eps, a, b)


def compound(part, r, load, eps_list, weights, a, b):
    return sum(w * part(r, load, e, a, b) for e, w in zip(eps_list, weights))


def calibrated_grab_force(delta, eps_list, weights, a, b):
    """Compounds: divide by the compound centre value ((3a − 2b)/2) Σ w_i/ε_i."""
    return np.asarray(delta, float) / ((3 * a - 2 * b) / 2 * sum(w / e for e, w in zip(eps_list, weights)))


def calibrated_force_matrix(G, eps_list, weights, a, b):
    """Affine calibration: q = −(2ε³/(5a))ω, s = 2ε³/(5(2b−a))σ, P = 2ε³/(4b−5a)Π, with ε³ → 1/Σ w_i/ε_i³."""
    G = np.asarray(G, float)
    inv = 1.0 / sum(w / e**3 for e, w in zip(eps_list, weights))
    W = 0.5 * (G - G.T)
    sigma = np.trace(G) / 3
    Pi = 0.5 * (G + G.T) - sigma * np.eye(3)
    F = -2 * inv / (5 * a) * W + 2 * inv / (4 * b - 5 * a) * Pi
    if sigma:
        F = F + 2 * inv / (5 * (2 * b - a)) * sigma * np.eye(3)
    return F


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], float)


def falloff(d, kind):
    d = np.asarray(d, float)
    if kind == "smooth":
        w = (1 - d * d) ** 3
    elif kind == "linear":
        w = 1 - d
    elif kind == "constant":
        w = np.ones_like(d)
    else:
        w = (np.exp(-4.5 * d * d) - math.exp(-4.5)) / (1 - math.exp(-4.5))
    return np.where(d < 1, w, 0.0)


def classic(r, radius, kind, translation=None, L=None):
    translation = np.zeros(3) if translation is None else translation
    L = np.zeros((3, 3)) if L is None else L
    r = np.atleast_2d(r)
    w = falloff(np.linalg.norm(r, axis=1) / radius, kind)
    return w[:, None] * (translation + r @ np.asarray(L, float).T)


def brush_displacement(d, points, mu, nu):
    """Generator of one brush given as a [[brush]] dict (static types), at points (N, 3)."""
    a, b = coefficients(mu, nu)
    kind = d["type"]
    r = np.atleast_2d(points) - np.asarray(d["center"], float)
    if kind.startswith("classic."):
        R, fall = d["radius"], d.get("falloff", "smooth")
        if kind == "classic.grab":
            return classic(r, R, fall, translation=np.asarray(d["displacement"], float))
        if kind == "classic.twist":
            L = d["angle"] * skew(np.asarray(d["axis"], float))
        elif kind == "classic.scale":
            L = math.log(1 + d["factor"]) * np.eye(3)
        else:
            L = np.asarray(d["matrix"], float)
        return classic(r, R, fall, L=L)
    eps, w = ladder(d["radius"], d.get("scales", 1), d.get("scale_ratio", 1.1))
    if kind == "kelvinlet.grab":
        f = np.asarray(d["force"], float) if "force" in d else calibrated_grab_force(d["displacement"], eps, w, a, b)
        return compound(grab, r, f, eps, w, a, b)
    raw = {"torque": lambda v: skew(v), "strength": lambda s: s * np.eye(3),
           "force_matrix": lambda m: np.asarray(m, float)}
    calibrated = {"angle": lambda _: d["angle"] * skew(np.asarray(d["axis"], float)),
                  "factor": lambda f: math.log(1 + f) * np.eye(3),
                  "matrix": lambda m: np.asarray(m, float), "gradient": lambda m: np.asarray(m, float)}
    for key, make in raw.items():
        if key in d:
            return compound(affine, r, make(d[key]), eps, w, a, b)
    for key, make in calibrated.items():
        if key in d:
            return compound(affine, r, calibrated_force_matrix(make(d[key]), eps, w, a, b), eps, w, a, b)
    raise KeyError(kind)


def twist_flow(table, pts, mu, nu):
    """Exact flow of a calibrated twist over its event: a rotation about the axis through the
    centre by angle·s(|r|), where u = s(|r|)·(ω × r) is the twist's generator (|r| is conserved)."""
    from scipy.spatial.transform import Rotation

    center = np.asarray(table["center"], float)
    axis = np.asarray(table["axis"], float)
    r = np.atleast_2d(pts) - center
    u = brush_displacement(table, pts, mu, nu)
    w = np.cross(table["angle"] * axis, r)
    s = (u * w).sum(1) / np.maximum((w * w).sum(1), 1e-300)
    return center + Rotation.from_rotvec((table["angle"] * s)[:, None] * axis).apply(r)


def sharp_AB(kind, r, eps, a, b):
    """The sharp Kelvinlets' A(r), B(r) exactly as printed (de Goes & James 2019) (accurate near the
    centre; the cusp B diverges at 0)."""
    r = np.asarray(r, float)
    re = np.sqrt(r * r + eps * eps)
    if kind == "laplacian":
        return ((b * re**2 * (5 * eps**2 + 2 * r**2) - 7.5 * a * eps**4) / re**7,
                -3 * b * (7 * eps**2 + 2 * r**2) / re**7)
    if kind == "bilaplacian":
        return 52.5 * eps**4 * (3 * a * (eps**2 - 2 * r**2) - 2 * b * re**2) / re**11, 945 * b * eps**4 / re**11
    if kind == "cusp":
        return ((a / eps**2) * (r**2 / re + 3 * re - 4 * r) + (2 * b / eps**2) * (r - re),
                (2 * b / eps**2) * (1 / r - 1 / re))
    R = r / eps
    R1 = np.sqrt(R * R + 1)
    A = 9 * (a * ((((((512 * R**2 + 2304) * R**2 + 4032) * R**2 + 3360) * R**2 + 1260) * R**2 + 105) * R1
                  - 512 * R * R1**10)
             + 2 * b * (128 * R * R1**10 - ((((128 * R**2 + 448) * R**2 + 560) * R**2 + 280) * R**2 + 35) * R1**3)
             ) / (eps**5 * R1**10)
    B = (18 * b * (128 * R1**9 - ((((128 * R**2 + 576) * R**2 + 1008) * R**2 + 840) * R**2 + 315) * R)
         / (eps**7 * R * R1**9))
    return A, B


def sharp_grab(kind, r, f, eps, a, b):
    r = np.atleast_2d(r)
    A, B = sharp_AB(kind, np.linalg.norm(r, axis=1), eps, a, b)
    return A[:, None] * f + (B * (r @ f))[:, None] * r


def field_velocity(kind, x, center, inner, outer, load, axis=None, h=1e-6):
    """von Funck et al. 2006: v = ∇p × ∇q, the gradients of p and q taken by central differences (float64).

    translate: load = d (e = |d| u·r, f = w·r with u × w = d/|d|); rotate: load = ω, axis = a.
    """
    x = np.atleast_2d(x)
    if kind == "translate":
        n = np.asarray(load, float) / np.linalg.norm(load)
        u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        e = lambda r: np.linalg.norm(load) * (r @ u)  # noqa: E731
        f = lambda r: r @ w  # noqa: E731
    else:
        a = np.asarray(axis, float)
        e = lambda r: load * (r @ a)  # noqa: E731
        f = lambda r: 0.5 * (np.cross(a, r) ** 2).sum(-1)  # noqa: E731

    def blend(r):
        t = np.clip((np.linalg.norm(r, axis=-1) - inner) / (outer - inner), 0, 1)
        return 6 * t**5 - 15 * t**4 + 10 * t**3

    p = lambda r: (1 - blend(r)) * e(r)  # noqa: E731
    q = lambda r: (1 - blend(r)) * f(r)  # noqa: E731
    r = x - center
    grad = lambda g: np.stack([(g(r + h * d) - g(r - h * d)) / (2 * h) for d in np.eye(3)], axis=-1)  # noqa: E731
    return np.cross(grad(p), grad(q))


def grab_sum(x, centers, forces, eps, a, b):
    """Σ over raw single-scale grabs (de Goes & James 2017, Eq. 6) at points x (N, 3), float64."""
    out = np.zeros_like(x, dtype=np.float64)
    for c, f in zip(centers, forces):
        out += grab(x - c, f, eps, a, b)
    return out


def rk4_grab_step(x, centers, forces, eps, a, b, h):
    """One classical RK4 step of dx/dt = Σ grabs, for brushes of duration 1 (so the
    velocity is the generator), float64."""
    k1 = grab_sum(x, centers, forces, eps, a, b)
    k2 = grab_sum(x + 0.5 * h * k1, centers, forces, eps, a, b)
    k3 = grab_sum(x + 0.5 * h * k2, centers, forces, eps, a, b)
    k4 = grab_sum(x + h * k3, centers, forces, eps, a, b)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
