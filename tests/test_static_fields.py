"""wk.displacement against the independent float64 reference, for every static brush type."""

import numpy as np
import pytest

import warp_kelvin as wk

from .helpers import random_points, relative_error, seed
from .reference import brush_displacement

MU, NU = 1.3, 0.35
MATERIAL = wk.Material(shear_modulus=MU, poisson_ratio=NU)
SHEAR = [[0.1, 0.4, -0.2], [0.0, -0.3, 0.5], [0.2, 0.1, 0.25]]
PINCH = [[0.3, 0.1, 0.0], [0.1, -0.5, 0.2], [0.0, 0.2, 0.2]]

KELVINLET_TABLES = [
    {"type": "kelvinlet.grab", "displacement": [0.1, 0.4, -0.2]},
    {"type": "kelvinlet.grab", "force": [0.3, -0.2, 0.5]},
    {"type": "kelvinlet.twist", "axis": [0.0, 0.6, 0.8], "angle": 0.7},
    {"type": "kelvinlet.twist", "torque": [0.2, -0.1, 0.4]},
    {"type": "kelvinlet.scale", "factor": 0.25},
    {"type": "kelvinlet.scale", "strength": -0.4},
    {"type": "kelvinlet.pinch", "matrix": PINCH},
    {"type": "kelvinlet.pinch", "force_matrix": PINCH},
    {"type": "kelvinlet.affine", "gradient": SHEAR},
    {"type": "kelvinlet.affine", "force_matrix": SHEAR},
]
CLASSIC_TABLES = [
    {"type": "classic.grab", "displacement": [0.1, 0.4, -0.2]},
    {"type": "classic.twist", "axis": [0.0, 0.6, 0.8], "angle": 0.7},
    {"type": "classic.scale", "factor": 0.25},
    {"type": "classic.shear", "matrix": SHEAR},
]
TOLERANCE = {"float64": 1e-12, "float32": 1e-5}


def _ids(table):
    return table["type"] + "-" + [k for k in table if k != "type"][0]


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("scales", [1, 2, 3])
@pytest.mark.parametrize("table", KELVINLET_TABLES, ids=_ids)
def test_kelvinlet_matches_reference(table, scales, precision, device):
    rng = np.random.default_rng(seed(_ids(table), scales, precision))
    full = {**table, "center": [0.2, -0.1, 0.3], "radius": 0.6, "scales": scales, "scale_ratio": 1.3}
    pts = random_points(rng, full["center"], full["radius"])
    u = wk.displacement(wk.brush_from_dict(full), pts, material=MATERIAL, device=device, precision=precision)
    assert relative_error(u, brush_displacement(full, pts, MU, NU)) < TOLERANCE[precision]


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("falloff", ["smooth", "linear", "constant", "gaussian"])
@pytest.mark.parametrize("table", CLASSIC_TABLES, ids=_ids)
def test_classic_matches_reference(table, falloff, precision, device):
    rng = np.random.default_rng(7)
    full = {**table, "center": [0.2, -0.1, 0.3], "radius": 0.6, "falloff": falloff}
    pts = random_points(rng, full["center"], full["radius"] / 2.5)
    u = wk.displacement(wk.brush_from_dict(full), pts, material=MATERIAL, device=device, precision=precision)
    assert relative_error(u, brush_displacement(full, pts, MU, NU)) < TOLERANCE[precision]


@pytest.mark.parametrize("falloff", ["smooth", "linear", "constant", "gaussian"])
def test_classic_support_ends_at_radius(falloff):
    brush = wk.ClassicGrab(center=(0, 0, 0), radius=0.5, falloff=falloff, displacement=(0, 1, 0))
    pts = np.array([[0.5, 0, 0], [0, 0.7, 0], [0.4999, 0, 0]])
    u = wk.displacement(brush, pts, material=MATERIAL)
    assert np.all(u[:2] == 0)
    # Every falloff but "constant" (1 up to the radius) is continuous at the radius.
    assert (np.linalg.norm(u[2]) == 1.0) if falloff == "constant" else (np.linalg.norm(u[2]) < 1e-3)


def test_brushes_superpose(device):
    rng = np.random.default_rng(3)
    first = wk.KelvinletGrab(center=(0, 0, 0), radius=0.5, displacement=(0, 0.3, 0))
    second = wk.KelvinletTwist(center=(0.4, 0, 0), radius=0.3, scales=2, axis=(1, 0, 0), angle=0.5)
    pts = rng.normal(size=(50, 3))
    together = wk.displacement([first, second], pts, material=MATERIAL, device=device)
    apart = wk.displacement(first, pts, material=MATERIAL) + wk.displacement(second, pts, material=MATERIAL)
    np.testing.assert_allclose(together, apart, rtol=0, atol=1e-15)


@pytest.mark.parametrize("kind", ["force", "torque", "force_matrix"])
def test_field_is_linear_in_its_load(kind):
    rng = np.random.default_rng(11)
    pts = rng.normal(size=(40, 3))
    shape = (3, 3) if kind == "force_matrix" else (3,)
    cls = {"force": wk.KelvinletGrab, "torque": wk.KelvinletTwist, "force_matrix": wk.KelvinletAffine}[kind]
    loads = [rng.normal(size=shape) for _ in range(2)]
    alpha, beta = 1.7, -0.6

    def u(load):
        return wk.displacement(cls(center=(0, 0, 0), radius=0.4, scales=3, **{kind: load}), pts, material=MATERIAL)

    np.testing.assert_allclose(u(alpha * loads[0] + beta * loads[1]), alpha * u(loads[0]) + beta * u(loads[1]),
                               rtol=0, atol=1e-13)


@pytest.mark.parametrize("table", KELVINLET_TABLES[::2] + CLASSIC_TABLES, ids=_ids)
def test_float32_agrees_with_float64(table):
    rng = np.random.default_rng(5)
    full = {**table, "center": [0, 0, 0], "radius": 0.5}
    if table["type"].startswith("kelvinlet"):
        full["scales"] = 3
    pts = random_points(rng, full["center"], 0.5)
    brush = wk.brush_from_dict(full)
    u32 = wk.displacement(brush, pts, material=MATERIAL, precision="float32")
    u64 = wk.displacement(brush, pts, material=MATERIAL, precision="float64")
    assert u32.dtype == np.float32 and u64.dtype == np.float64
    assert relative_error(u32, u64) < 1e-5


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("n", [5, 1003])
def test_several_plain_grabs_sum_on_the_fast_path(n, precision, device):
    """Single-scale grabs on every mesh take the compact lane kernel in wk.displacement: the sum of
    three matches the sum of the references, with partial blocks of vertices."""
    rng = np.random.default_rng(n)
    tables = [{"type": "kelvinlet.grab", "center": list(rng.normal(size=3) * 0.2), "radius": 0.4,
               "displacement": list(rng.normal(size=3) * 0.1)} for _ in range(3)]
    pts = random_points(rng, [0, 0, 0], 0.6)[:n] if n <= 100 else rng.normal(scale=0.4, size=(n, 3))
    u = wk.displacement([wk.brush_from_dict(t) for t in tables], pts, material=MATERIAL, device=device,
                        precision=precision)
    expected = sum(brush_displacement(t, pts, MU, NU) for t in tables)
    assert relative_error(u, expected) < TOLERANCE[precision]
