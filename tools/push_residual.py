"""How far a push is from the static field it tends to once its shear front is M radii past the
farthest vertex: |u_push(t) − u_static| relative to the static field's peak, with the papers' closed
forms in mpmath (tests/dynamic_reference.py's push, the static limit U_γ(r, ∞) = 1/(8πργ² r_e)).

    python tools/push_residual.py [--margin 26]

For ν ∈ {0, 0.3, 0.45, 0.5} and reach R/ε ∈ {0, 0.5, 1, 2, 5, 10}, at t = (R + (M + extra)ε)/β
(extra = 0, 2, 8), the largest residual over vertices at r ∈ (0, R]: for the grab, max(|ΔA|,
|ΔA + ΔB r²|) (the worst force direction) against the centre value (3a − 2b)/(2ε); for twist,
scale, pinch and a random force matrix, over six directions, against the static affine field's
largest displacement within 3ε. The centre bound is (1 + M²)^(−5/2) · 2a/(3a − 2b).
"""

import argparse
import math
import sys
from pathlib import Path

import mpmath as mp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.dynamic_reference import U_push  # noqa: E402


def U_static(r, t, eps, gamma, rho):
    return 1 / (8 * mp.pi * rho * gamma**2 * mp.sqrt(r * r + eps * eps))


def coefficients(U, r, t, eps, nu, dps):
    """(A, B, ∂rA, ∂rB) of the response U (μ = ρ = 1) at radius r, as mpmath numbers."""
    with mp.workdps(dps):
        r, t, eps, nu = (mp.mpf(v) for v in (r, t, eps, nu))
        Ub = lambda x: U(x, t, eps, mp.mpf(1), mp.mpf(1))  # noqa: E731
        if nu < 0.5:
            alpha = mp.sqrt(2 * nu / (1 - 2 * nu) + 2)
            Ua = lambda x: U(x, t, eps, alpha, mp.mpf(1))  # noqa: E731
        else:
            Ua = lambda x: mp.mpf(0)  # noqa: E731
        ua, dua, ddua = (mp.diff(Ua, r, n) for n in range(3))
        ub, dub, ddub = (mp.diff(Ub, r, n) for n in range(3))
        B = (dua - dub) / r
        return [ua + 2 * ub + r * dub, B, dua + 3 * dub + r * ddub, (ddua - ddub - B) / r]


def residual(r, t, eps, nu):
    """(push − static, static) coefficients at r, t, as floats."""
    push = coefficients(U_push, r, t, eps, nu, 60)
    static = coefficients(U_static, r, t, eps, nu, 60)
    return np.array([float(p - s) for p, s in zip(push, static)]), np.array([float(s) for s in static])


def affine(c, rvec, F):
    A, B, dA, dB = c
    r = np.linalg.norm(rvec)
    Fr = F @ rvec
    return dA / r * Fr + dB / r * (rvec @ Fr) * rvec + B * (F.T @ rvec + np.trace(F) * rvec)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--margin", type=float, default=26.0)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(6, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    matrices = {"twist": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0.0]]), "scale": np.eye(3),
                "pinch": np.diag([1, -1, 0.0]), "random": rng.normal(size=(3, 3))}
    eps, worst = 1.0, {}
    for nu in (0.0, 0.3, 0.45, 0.5):
        a = 1 / (4 * math.pi)
        b = a / (4 * (1 - nu))
        peaks = {k: 0.0 for k in matrices}
        for r in np.linspace(0.02, 3, 40) * eps:
            _, s = residual(r, 1.0, eps, nu)
            for k, F in matrices.items():
                peaks[k] = max([peaks[k]] + [float(np.linalg.norm(affine(s, r * n, F))) for n in dirs])
        for R in (0.0, 0.5, 1.0, 2.0, 5.0, 10.0):
            radii = sorted({1e-2 * eps, *np.linspace(0, R, 13)[1:], *((R - 0.5 * eps, R - 0.1 * eps) if R > 1 else ())})
            for extra in (0.0, 2.0, 8.0):
                t = R + (args.margin + extra) * eps
                row = {k: 0.0 for k in ("grab", *matrices)}
                for r in (r for r in radii if r > 0):
                    d, _ = residual(r, t, eps, nu)
                    row["grab"] = max(row["grab"], abs(d[0]), abs(d[0] + d[1] * r * r))
                    for k, F in matrices.items():
                        row[k] = max([row[k]] + [float(np.linalg.norm(affine(d, r * n, F))) for n in dirs])
                row["grab"] /= (3 * a - 2 * b) / (2 * eps)
                for k in matrices:
                    row[k] = row[k] / peaks[k] if peaks[k] > 1e-12 else float("nan")  # no scale brush at ν = ½
                print(f"nu={nu} R/eps={R} extra={extra}: " + " ".join(f"{k}={v:.3g}" for k, v in row.items()),
                      flush=True)
                for k, v in row.items():
                    if not math.isnan(v):
                        worst[k] = max(worst.get(k, 0.0), v)
    print("worst:", " ".join(f"{k}={v:.3g}" for k, v in worst.items()),
          f"centre bound (1 + M²)^(−5/2) = {(1 + args.margin ** 2) ** -2.5:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
