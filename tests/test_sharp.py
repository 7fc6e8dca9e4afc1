"""Sharp Kelvinlets (de Goes & James 2019): reference values, calibration, decay, the cusp, the centre."""

import numpy as np
import pytest

import warp_kelvin as wk

from .helpers import random_points, relative_error
from .reference import coefficients, sharp_grab

MATERIAL = wk.Material(shear_modulus=1.0, poisson_ratio=0.4)
KERNELS = ["laplacian", "bilaplacian", "cusp", "cusp-bilaplacian"]


def grab(kernel, **keys):
    return wk.KelvinletGrab(center=(0, 0, 0), radius=0.5, kernel=kernel, **({"force": (0, 1.0, 0)} | keys))


@pytest.mark.parametrize(("kernel", "expected"), [
    ("laplacian", (-0.3270553913715, -0.6908978013127, 0.1090184637905)),
    ("bilaplacian", (20.85386855817, -5.329321964865, -6.95128951939)),
    ("cusp", (0.01705076054098, 0.1362732916318, -0.005683586846994)),
])
def test_math_sheet_values(kernel, expected, device):
    u = wk.displacement(grab(kernel), [[0.3, 0.2, -0.1]], material=MATERIAL, device=device)[0]
    assert np.abs(u - expected).max() / np.abs(expected).max() < 1e-10


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("kernel", KERNELS)
def test_matches_the_printed_formulas_near_the_centre(kernel, precision, device):
    """Within 2ε, where the paper's printed forms are accurate, the kernels' rewritten forms agree."""
    rng = np.random.default_rng(len(kernel))
    pts = random_points(rng, [0, 0, 0], 0.5 * 2 / 3)[1:]  # the printed cusp B is 0/0 at the centre
    f = np.array([0.2, 1.0, -0.4])
    u = wk.displacement(grab(kernel, force=tuple(f)), pts, material=MATERIAL, device=device, precision=precision)
    ref = sharp_grab(kernel, pts, f, 0.5, *coefficients(1.0, 0.4))
    assert relative_error(u, ref) < (1e-12 if precision == "float64" else 1e-5)


@pytest.mark.parametrize("kernel", KERNELS)
def test_calibrated_tip_moves_by_displacement(kernel):
    delta = (0.1, -0.2, 0.3)
    u = wk.displacement(grab(kernel, force=None, displacement=delta), [[0, 0, 0]], material=MATERIAL)[0]
    np.testing.assert_allclose(u, delta, rtol=0, atol=1e-14)


@pytest.mark.parametrize(("kernel", "slope"), [("laplacian", -3), ("bilaplacian", -9), ("cusp", -1),
                                               ("cusp-bilaplacian", -9)])
def test_far_field_slope(kernel, slope):
    radii = np.array([10.0, 20.0, 40.0, 80.0])
    for direction in ([0, 1.0, 0], [1.0, 0, 0]):  # along f and across it
        u = np.linalg.norm(wk.displacement(grab(kernel), radii[:, None] * direction, material=MATERIAL), axis=1)
        slopes = np.diff(np.log(u)) / np.diff(np.log(radii))
        np.testing.assert_allclose(slopes, slope, atol=0.05)


def test_cusp_has_a_nonzero_slope_at_the_centre():
    """A'(0) = (2b − 4a)/ε² for the cusp; the regularized grab is flat at its centre."""
    a, b = coefficients(1.0, 0.4)
    h = 1e-6
    for kernel, expected in (("cusp", (2 * b - 4 * a) / 0.25), ("regularized", 0.0)):
        u = wk.displacement(grab(kernel), [[0, 0, 0], [h, 0, 0]], material=MATERIAL)
        assert (u[1, 1] - u[0, 1]) / h == pytest.approx(expected, abs=1e-5)


@pytest.mark.parametrize("kernel", KERNELS)
def test_no_nan_anywhere(kernel, device):
    pts = np.array([[0, 0, 0], [1e-12, 0, 0], [0, 1e-7 * 0.5, 0], [0.5, 0.5, 0], [5e3, 0, 0], [0, 1e4, 0]])
    for precision in ("float32", "float64"):
        u = wk.displacement(grab(kernel), pts, material=MATERIAL, device=device, precision=precision)
        assert np.all(np.isfinite(u))


def test_sharp_kernels_are_single_scale_and_unpinned():
    with pytest.raises(wk.BrushError, match="single-scale"):
        grab("cusp", scales=2)
    with pytest.raises(wk.BrushError, match="no pins with sharp kernels"):
        grab("laplacian", pins=((1.0, 0, 0),))
