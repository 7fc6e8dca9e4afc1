"""Scale ladders and calibration of regularized Kelvinlets (de Goes & James 2017, Eqs. 8–17), in float64."""

import numpy as np

from warp_kelvin.kernels.constants import SharpKernel

from ..errors import BrushError


def scale_ladder(radius: float, scales: int, scale_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """ε_i = radius·ratio^(i−1) and the compound weights w_i (Eqs. 8, 10).

    Returns:
        (eps, weights): two (3,) float64 arrays, unused entries zero.
    """
    eps = np.zeros(3)
    weights = np.zeros(3)
    eps[:scales] = radius * scale_ratio ** np.arange(scales)
    if scales == 1:
        weights[0] = 1.0
    elif scales == 2:
        weights[:2] = (1.0, -1.0)
    else:
        e1, e2, e3 = eps**2
        # Σ w = 0 and Σ w ε² = 0: the far field falls off like 1/r⁵.
        weights[:] = (1.0, -(e3 - e1) / (e3 - e2), (e2 - e1) / (e3 - e2))
    return eps, weights


def grab_center_coefficient(a: float, b: float, eps: np.ndarray, weights: np.ndarray) -> float:
    """A_c(0) = ((3a − 2b)/2) Σ w_i/ε_i: the compound grab moves its centre by A_c(0)·f."""
    used = eps > 0
    return 0.5 * (3.0 * a - 2.0 * b) * float(np.sum(weights[used] / eps[used]))


def affine_force_matrix(gradient: np.ndarray, a: float, b: float, eps: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Force matrix F whose compound affine Kelvinlet has ∇u(centre) = gradient.

    ∇ũ_ε(0) = [b(F + Fᵀ + tr(F) I) − (5/2) a F]/ε³ per scale, so split G = [ω]× + σI + Π and
    invert each part: skew −2/(5a), dilation 2/(5(2b − a)), pinch 2/(4b − 5a), then divide by
    Σ w_i/ε_i³ (compound-aware). Raises BrushError for a dilation at ν = ½ (2b − a = 0).
    """
    G = np.asarray(gradient, dtype=np.float64)
    skew = 0.5 * (G - G.T)
    sigma = np.trace(G) / 3.0
    pinch = 0.5 * (G + G.T) - sigma * np.eye(3)
    dilation_gain = 2.0 * b - a
    if sigma != 0.0 and abs(dilation_gain) <= 1e-12 * a:
        raise BrushError(
            "a volume change (a trace in the gradient, or a scale brush) is impossible for an "
            "incompressible material: the Kelvinlet scale brush vanishes at poisson_ratio = 0.5",
            key="material.poisson_ratio", value=0.5, allowed="poisson_ratio < 0.5 for scale brushes")
    F = -2.0 / (5.0 * a) * skew + 2.0 / (4.0 * b - 5.0 * a) * pinch
    if sigma != 0.0:
        F = F + 2.0 / (5.0 * dilation_gain) * sigma * np.eye(3)
    used = eps > 0
    return F / float(np.sum(weights[used] / eps[used] ** 3))


# Sharp Kelvinlets (de Goes & James 2019): A(0) = c·(3a − 2b)/ε^k, kernel -> (c, k).
SHARP_CENTER = {
    SharpKernel.LAPLACIAN: (-2.5, 3),
    SharpKernel.BILAPLACIAN: (52.5, 5),
    SharpKernel.CUSP: (1.0, 1),
    SharpKernel.CUSP_BILAPLACIAN: (315.0, 5),
}


def sharp_center_coefficient(kernel: SharpKernel | str, a: float, b: float, eps: float) -> float:

    """A(0) of a sharp grab (``kernel``: a SharpKernel or its scene-file name): the centre moves by A(0)·f."""
    if isinstance(kernel, str):
        kernel = SharpKernel[kernel.upper().replace("-", "_")]
    c, k = SHARP_CENTER[kernel]
    return c * (3.0 * a - 2.0 * b) / eps**k
