"""Bi- and tri-scale Kelvinlets in their cancellation-free (divided-difference) form: float64
against the plain float64 NumPy sum of tests/reference.py, and float32 within 1e-5 of float64
relative to the largest displacement, on random brushes and points (the centre and the far field
included)."""

import numpy as np
import pytest

import warp_kelvin as wk

from . import reference as ref
from .helpers import seed

MU, NU = 1.0, 0.3
LOADS = {
    "kelvinlet.grab": lambda rng: {"displacement": list(rng.normal(size=3) * 0.1)},
    "kelvinlet.twist": lambda rng: {"axis": list(np.array([0.0, 0.6, 0.8])), "angle": float(rng.uniform(0.2, 1.5))},
    "kelvinlet.scale": lambda rng: {"factor": float(rng.uniform(-0.3, 0.5))},
    "kelvinlet.pinch": lambda rng: {"matrix": [[0.2, 0.05, 0.0], [0.05, -0.1, 0.0], [0.0, 0.0, -0.1]]},
    "kelvinlet.affine": lambda rng: {"gradient": (rng.normal(size=(3, 3)) * 0.2).tolist()},
}


def points(rng, centre, radius):
    near = centre + rng.normal(size=(400, 3)) * radius
    far = centre + rng.normal(size=(100, 3)) * 40 * radius
    shell = centre + radius * np.array([[1.0, 0, 0], [0, 1.1, 0], [0, 0, 1.21], [1e-4, 0, 0]])
    return np.concatenate([[centre], near, far, shell])


@pytest.mark.parametrize("kind", sorted(LOADS))
@pytest.mark.parametrize("scales", [2, 3])
def test_compounds_match_the_plain_sum_and_hold_in_float32(kind, scales, device):
    rng = np.random.default_rng(seed(kind, scales))
    material = wk.Material(shear_modulus=MU, poisson_ratio=NU)
    for _ in range(3):
        centre = rng.normal(size=3)
        table = {"type": kind, "center": list(centre), "radius": float(rng.uniform(0.05, 0.5)), "scales": scales,
                 "scale_ratio": float(rng.choice([1.1, 1.5, 2.0]))} | LOADS[kind](rng)
        brush = wk.brush_from_dict(table)
        pts = points(rng, centre, table["radius"])
        expected = ref.brush_displacement(table, pts, MU, NU)
        u64 = wk.displacement([brush], pts, material=material, precision="float64", device=device)
        u32 = wk.displacement([brush], pts, material=material, precision="float32", device=device)
        scale = np.abs(expected).max()
        assert np.abs(u64 - expected).max() <= 1e-12 * scale
        assert np.abs(u32 - u64).max() <= 1e-5 * scale
