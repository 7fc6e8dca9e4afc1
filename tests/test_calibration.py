"""Calibrated brushes: the tip moves by Δ, the centre gradient equals the requested G, compounds included."""

import math

import numpy as np
import pytest

import warp_kelvin as wk

from .reference import brush_displacement

MATERIAL = wk.Material(shear_modulus=2.0, poisson_ratio=0.3)
CENTER = np.array([0.3, -0.2, 0.1])


def centre_gradient(brush, material=MATERIAL, h=1e-5):
    """∇u at the centre by central differences (float64): G[i, j] = ∂u_i/∂x_j."""
    pts = np.array([CENTER + s * h * e for e in np.eye(3) for s in (1, -1)])
    u = wk.displacement(brush, pts, material=material)
    return np.stack([(u[2 * j] - u[2 * j + 1]) / (2 * h) for j in range(3)], axis=1)


@pytest.mark.parametrize("ratio", [1.1, 2.0])
@pytest.mark.parametrize("scales", [1, 2, 3])
def test_grab_tip_moves_by_displacement(scales, ratio, device):
    delta = (0.1, -0.4, 0.25)
    brush = wk.KelvinletGrab(center=tuple(CENTER), radius=0.4, scales=scales, scale_ratio=ratio, displacement=delta)
    u = wk.displacement(brush, [CENTER], material=MATERIAL, device=device)
    np.testing.assert_allclose(u[0], delta, rtol=0, atol=1e-13)
    # The centre translates rigidly: no gradient there.
    np.testing.assert_allclose(centre_gradient(brush), 0, atol=1e-8)


GRADIENTS = {
    "twist": ({"axis": [0.0, 0.6, 0.8], "angle": 0.9}, 0.9 * np.array([[0, -0.8, 0.6], [0.8, 0, 0], [-0.6, 0, 0]])),
    "scale": ({"factor": 0.3}, math.log(1.3) * np.eye(3)),
    "pinch": ({"matrix": [[0.2, 0.1, 0], [0.1, -0.3, 0], [0, 0, 0.1]]},
              np.array([[0.2, 0.1, 0], [0.1, -0.3, 0], [0, 0, 0.1]])),
    "affine": ({"gradient": [[0.1, 0.5, -0.2], [0.0, 0.3, 0.4], [0.2, -0.1, -0.2]]},
               np.array([[0.1, 0.5, -0.2], [0.0, 0.3, 0.4], [0.2, -0.1, -0.2]])),
}


@pytest.mark.parametrize("scales", [1, 2, 3])
@pytest.mark.parametrize("family", list(GRADIENTS))
def test_affine_centre_gradient_is_calibrated(family, scales):
    keys, expected = GRADIENTS[family]
    brush = wk.brush_from_dict({"type": f"kelvinlet.{family}", "center": list(CENTER), "radius": 0.4,
                                "scales": scales, **keys})
    np.testing.assert_allclose(centre_gradient(brush), expected, rtol=0, atol=1e-7)
    # An affine brush leaves its centre in place.
    np.testing.assert_allclose(wk.displacement(brush, [CENTER], material=MATERIAL)[0], 0, atol=1e-15)


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.5])
def test_calibrated_twist_is_independent_of_the_material(nu):
    pts = CENTER + np.random.default_rng(1).normal(scale=0.5, size=(30, 3))
    table = {"type": "kelvinlet.twist", "center": list(CENTER), "radius": 0.4, "axis": [1, 0, 0], "angle": 0.5}
    brush = wk.brush_from_dict(table)
    u = wk.displacement(brush, pts, material=wk.Material(shear_modulus=7.0, poisson_ratio=nu))
    # The calibrated twist: u_twist = (2/5)(ε³/r_e³ + (3/2)ε⁵/r_e⁵)(ω × r), with no μ or ν in it.
    r = pts - CENTER
    re = np.sqrt((r * r).sum(1) + 0.16)
    expected = 0.4 * (0.4**3 / re**3 + 1.5 * 0.4**5 / re**5)[:, None] * np.cross([0.5, 0, 0], r)
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-14)


@pytest.mark.parametrize("table", [
    {"type": "kelvinlet.grab", "displacement": [0, 0.5, 0.1]},
    {"type": "kelvinlet.twist", "axis": [0, 0, 1], "angle": 0.4},
    {"type": "kelvinlet.pinch", "matrix": [[0.3, 0, 0], [0, -0.3, 0], [0, 0, 0]]},
], ids=lambda t: t["type"])
@pytest.mark.parametrize("scales", [1, 3])
def test_incompressible_material_works_for_grab_twist_pinch(table, scales):
    full = {**table, "center": [0, 0, 0], "radius": 0.5, "scales": scales}
    pts = np.random.default_rng(2).normal(scale=0.6, size=(50, 3))
    u = wk.displacement(wk.brush_from_dict(full), pts, material=wk.Material(poisson_ratio=0.5))
    ref = brush_displacement(full, pts, 1.0, 0.5)
    assert np.all(np.isfinite(u))
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("table", [
    {"type": "kelvinlet.scale", "factor": 0.2},
    {"type": "kelvinlet.affine", "gradient": [[0.1, 0, 0], [0, 0, 0], [0, 0, 0]]},
], ids=lambda t: t["type"])
def test_volume_change_at_incompressible_material_is_an_error(table):
    brush = wk.brush_from_dict({**table, "center": [0, 0, 0], "radius": 0.5})
    with pytest.raises(wk.BrushError, match="incompressible"):
        wk.displacement(brush, [[0, 0, 0]], material=wk.Material(poisson_ratio=0.5))
