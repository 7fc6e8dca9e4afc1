"""Independent reference for dynamic Kelvinlets: the paper's direct closed forms in mpmath at high
precision (enough digits to survive the small-r cancellation), derivatives by mpmath.diff.

Nothing here uses the kernels' series or their hand-derived radial derivatives.
"""

import math

import mpmath as mp
import numpy as np


def _W(r, s, eps):
    se = mp.sqrt(s * s + eps * eps)
    return (2 * s * s + eps * eps - 3 * r * s) / se + r * s**3 / se**3


def U_pulse(r, t, eps, gamma, rho):
    return (_W(r, r + gamma * t, eps) - _W(r, r - gamma * t, eps)) / (16 * mp.pi * rho * gamma * r**3)


def U_push(r, t, eps, gamma, rho):
    c = gamma * t
    Rp, Rm = r + c, r - c
    Rpe, Rme = mp.sqrt(Rp**2 + eps**2), mp.sqrt(Rm**2 + eps**2)
    num = 2 * r**3 / mp.sqrt(r * r + eps * eps) - Rp * Rm * (Rp / Rpe + Rm / Rme) + c * eps**2 * (1 / Rpe - 1 / Rme)
    return num / (16 * mp.pi * rho * gamma**2 * r**3)


def U_rate(r, t, eps, gamma, rho):
    return mp.diff(lambda tt: U_pulse(r, tt, eps, gamma, rho), t)


RESPONSES = {"pulse": U_pulse, "push": U_push, "rate": U_rate}


def coefficients(response, r, t, eps, mu, nu, rho, digits=None):
    """(A, B, ∂rA, ∂rB) at radius r > 0 (de Goes & James 2018, Eqs. 8–9, Appendix C), as mpmath numbers."""
    r_float = float(r)
    dps = digits or int(40 + 8 * max(0.0, -math.log10(max(r_float, 1e-300) / math.hypot(eps, t))))
    with mp.workdps(dps):
        r, t, eps, mu, nu, rho = (mp.mpf(v) for v in (r, t, eps, mu, nu, rho))
        beta = mp.sqrt(mu / rho)
        U = RESPONSES[response]
        Ub = lambda x: U(x, t, eps, beta, rho)  # noqa: E731
        if nu < mp.mpf("0.5"):
            lam = 2 * mu * nu / (1 - 2 * nu)
            alpha = mp.sqrt((lam + 2 * mu) / rho)
            Ua = lambda x: U(x, t, eps, alpha, rho)  # noqa: E731
        else:
            Ua = lambda x: mp.mpf(0)  # noqa: E731
        ua, dua, ddua = (mp.diff(Ua, r, n) for n in range(3))
        ub, dub, ddub = (mp.diff(Ub, r, n) for n in range(3))
        A = ua + 2 * ub + r * dub
        B = (dua - dub) / r
        dA = dua + 3 * dub + r * ddub
        dB = (ddua - ddub - B) / r
        return A, B, dA, dB


def grab(response, r_vec, f, t, eps, mu, nu, rho):
    r_vec = np.asarray(r_vec, float)
    A, B, _, _ = coefficients(response, np.linalg.norm(r_vec), t, eps, mu, nu, rho)
    return float(A) * np.asarray(f, float) + float(B) * (r_vec @ f) * r_vec


def affine(response, r_vec, F, t, eps, mu, nu, rho):
    r_vec = np.asarray(r_vec, float)
    F = np.asarray(F, float)
    A, B, dA, dB = coefficients(response, np.linalg.norm(r_vec), t, eps, mu, nu, rho)
    r = np.linalg.norm(r_vec)
    Fr = F @ r_vec
    return (float(dA) / r * Fr + float(dB) / r * (r_vec @ Fr) * r_vec
            + float(B) * (F.T @ r_vec + np.trace(F) * r_vec))
