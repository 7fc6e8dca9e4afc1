"""Volume change by finite differences, and far-field decay of the compounds."""

import numpy as np
import pytest

import warp_kelvin as wk

MU = 1.0


def divergence(brush, pts, material, h=1e-5):
    """∇·u by central differences in float64."""
    total = np.zeros(len(pts))
    for j, e in enumerate(np.eye(3)):
        up = wk.displacement(brush, pts + h * e, material=material)[:, j]
        down = wk.displacement(brush, pts - h * e, material=material)[:, j]
        total += (up - down) / (2 * h)
    return total


def expected_divergence(kind, r, load, eps, nu):
    """The divergence closed forms of the grab, twist, scale and pinch."""
    a = 1 / (4 * np.pi * MU)
    b = a / (4 * (1 - nu))
    re2 = (r * r).sum(1) + eps * eps
    D = (2 * b - a) * (re2**-1.5 + 1.5 * eps**2 * re2**-2.5)
    if kind == "grab":
        return D * (r @ load)
    if kind == "twist":
        return np.zeros(len(r))
    if kind == "scale":
        return 7.5 * (2 * b - a) * load * eps**4 * re2**-3.5
    rPr = np.einsum("ni,ij,nj->n", r, load, r)
    return -(2 * b - a) * 3 * (2 * (r * r).sum(1) + 7 * eps**2) / (2 * re2**3.5) * rPr


LOADS = {
    "grab": ("force", np.array([0.2, -0.5, 0.3])),
    "twist": ("torque", np.array([0.4, 0.1, -0.3])),
    "scale": ("strength", 0.7),
    "pinch": ("force_matrix", np.array([[0.3, 0.2, 0], [0.2, -0.1, 0.1], [0, 0.1, -0.2]])),
}


# No scale brush exists at ν = ½ (an input error, tested in test_calibration.py).
CASES = [(kind, nu) for kind in LOADS for nu in (0.0, 0.3, 0.49, 0.5) if not (kind == "scale" and nu == 0.5)]


@pytest.mark.parametrize(("kind", "nu"), CASES)
def test_divergence_matches_closed_form(kind, nu):
    key, load = LOADS[kind]
    eps = 0.5
    brush = wk.brush_from_dict({"type": f"kelvinlet.{kind}", "center": [0, 0, 0], "radius": eps,
                                key: load.tolist() if hasattr(load, "tolist") else load})
    rng = np.random.default_rng(int(nu * 100))
    pts = rng.normal(scale=0.7, size=(40, 3))
    pts[0] = 0
    material = wk.Material(shear_modulus=MU, poisson_ratio=nu)
    measured = divergence(brush, pts, material)
    expected = expected_divergence(kind, pts, load, eps, nu)
    scale = np.abs(wk.displacement(brush, pts, material=material)).max() / eps
    np.testing.assert_allclose(measured, expected, rtol=0, atol=1e-7 * scale)
    if nu == 0.5 or kind == "twist":
        # Grab and pinch are divergence-free for an incompressible material, twist for every ν.
        assert np.abs(measured).max() < 1e-7 * scale


@pytest.mark.parametrize(("scales", "slope"), [(1, -1), (2, -3), (3, -5)])
def test_far_field_slope(scales, slope):
    """Log-log slope of |u| along r ∥ f between r = 10, 20, 40, 80 (float64)."""
    brush = wk.KelvinletGrab(center=(0, 0, 0), radius=0.5, scales=scales, force=(0, 1.0, 0))
    radii = np.array([10.0, 20.0, 40.0, 80.0])
    pts = radii[:, None] * np.array([0, 1.0, 0])
    u = np.linalg.norm(wk.displacement(brush, pts, material=wk.Material(poisson_ratio=0.4)), axis=1)
    slopes = np.diff(np.log(u)) / np.diff(np.log(radii))
    np.testing.assert_allclose(slopes, slope, atol=0.02)
