"""Reference values of the static Kelvinlets and compounds (computed at 40 digits from the closed forms)
(μ = 1, ν = 0.4, ε = 0.5, x0 = 0, r = (0.3, 0.2, −0.1))."""

import numpy as np
import pytest

import warp_kelvin as wk

MATERIAL = wk.Material(shear_modulus=1.0, poisson_ratio=0.4)
R = [[0.3, 0.2, -0.1]]
BASE = {"center": [0.0, 0.0, 0.0], "radius": 0.5}

CASES = [
    ({"type": "kelvinlet.grab", "force": [0, 1, 0]}, (0.00816832923277529, 0.120618995003982, -0.0027227764109251)),
    ({"type": "kelvinlet.grab", "displacement": [0, 1, 0]},
     (0.0473751934334577, 0.699573689700726, -0.0157917311444859)),
    ({"type": "kelvinlet.twist", "torque": [0, 0, 1]}, (0.128179935652781, -0.192269903479172, 0)),
    ({"type": "kelvinlet.scale", "strength": 1.0}, (-0.0320449839131954, -0.0213633226087969, 0.0106816613043985)),
    ({"type": "kelvinlet.pinch", "force_matrix": [[1, 0, 0], [0, -1, 0], [0, 0, 0]]},
     (-0.126294936599064, 0.063252190469183, 0.00523610848254826)),
    ({"type": "kelvinlet.twist", "axis": [0, 0, 1], "angle": 0.3}, (-0.0241613486510634, 0.0362420229765952, 0)),
]


@pytest.mark.parametrize(("table", "expected"), CASES, ids=lambda c: c.get("type") if isinstance(c, dict) else "")
def test_math_sheet_value(table, expected, device):
    u = wk.displacement(wk.brush_from_dict({**BASE, **table}), R, material=MATERIAL, device=device)
    np.testing.assert_allclose(u[0], expected, rtol=0, atol=1e-13 * max(abs(e) for e in expected))


def test_math_sheet_value_float32(device):
    brush = wk.brush_from_dict({**BASE, "type": "kelvinlet.grab", "displacement": [0, 1, 0]})
    u = wk.displacement(brush, R, material=MATERIAL, device=device, precision="float32")
    np.testing.assert_allclose(u[0], CASES[1][1], rtol=0, atol=1e-6)


@pytest.mark.parametrize(
    ("scales", "ratio", "expected"),
    [
        (1, 1.1, 0.17241785501621995),
        (2, 1.1, 0.015674350456019995),
        (3, 1.1, 0.0038979789638937779),
        (2, 2.0, 0.086208927508109974),
        (3, 2.0, 0.075432811569596227),
    ],
)
def test_compound_centre_coefficient(scales, ratio, expected, device):
    """A raw compound grab moves its centre by A_c(0)·f."""
    brush = wk.KelvinletGrab(center=(0, 0, 0), radius=0.5, scales=scales, scale_ratio=ratio, force=(1.0, 0, 0))
    u = wk.displacement(brush, [[0.0, 0.0, 0.0]], material=MATERIAL, device=device)
    np.testing.assert_allclose(u[0], (expected, 0, 0), rtol=0, atol=1e-14)


def test_raw_grab_divergence_value():
    """∇·u of the raw grab at r is −0.0213633226087969 (central differences, float64)."""
    brush = wk.KelvinletGrab(center=(0, 0, 0), radius=0.5, force=(0, 1.0, 0))
    h = 1e-5
    x = np.array(R[0])
    pts = np.array([x + s * h * e for e in np.eye(3) for s in (1, -1)])
    u = wk.displacement(brush, pts, material=MATERIAL)
    div = sum((u[2 * i, i] - u[2 * i + 1, i]) / (2 * h) for i in range(3))
    assert abs(div - (-0.0213633226087969)) < 1e-9
