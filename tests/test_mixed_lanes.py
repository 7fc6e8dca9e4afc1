"""The mixed lane kernel (plain grabs and plain affine Kelvinlets, compact records) against the
general kernel: the same RK4 steps with the same brushes, once as they are (lane kernel) and once
targeted at their one mesh (which sends them through the general kernel), on every device and in
both precisions; strokes that move and pinned brushes included."""

import dataclasses

import numpy as np
import pytest
import warp as wp

import warp_kelvin as wk
from warp_kelvin.kernels import launch_evaluate, launch_evaluate_mixed
from warp_kelvin.sim.packing import (
    affines_to_device,
    compounds_to_device,
    grabs_to_device,
    is_plain_affine,
    is_plain_compound,
    is_plain_grab,
    pack,
    to_device,
)

BRUSHES = [
    {"type": "kelvinlet.twist", "path": [[0, -0.2, 0, 0], [0.5, 0.2, 0.1, 0]], "radius": 0.3, "axis": [0, 1, 0],
     "angle": 0.9, "duration": 0.5},
    {"type": "kelvinlet.grab", "center": [0.1, 0.1, 0], "radius": 0.2, "displacement": [0, 0.1, 0.05],
     "duration": 0.5},
    {"type": "kelvinlet.pinch", "center": [-0.2, 0, 0.1], "radius": 0.25,
     "matrix": [[0.2, 0.05, 0], [0.05, -0.1, 0], [0, 0, -0.1]], "duration": 0.5},
    {"type": "kelvinlet.scale", "center": [0, 0.2, -0.1], "radius": 0.2, "factor": 0.3, "duration": 0.5},
    {"type": "kelvinlet.affine", "center": [0.2, -0.1, 0.1], "radius": 0.3,
     "gradient": [[0.1, 0.2, 0], [-0.1, 0, 0.1], [0, 0.05, -0.1]], "duration": 0.5},
    {"type": "kelvinlet.twist", "center": [0, 0, 0], "radius": 0.2, "axis": [1, 0, 0], "angle": 0.5,
     "duration": 0.5, "pins": [[0.4, 0, 0], [-0.4, 0, 0]]},
    {"type": "kelvinlet.grab", "center": [-0.1, 0.2, 0], "radius": 0.15, "displacement": [0.05, 0, 0.05],
     "duration": 0.5, "scales": 3},
    {"type": "kelvinlet.twist", "path": [[0, 0, 0.2, 0], [0.5, 0, -0.1, 0.2]], "radius": 0.2, "axis": [0, 0, 1],
     "angle": 0.4, "duration": 0.5, "scales": 2},
    {"type": "kelvinlet.pinch", "center": [0.2, 0.2, -0.2], "radius": 0.3, "scales": 3, "scale_ratio": 1.5,
     "matrix": [[0.1, 0, 0], [0, -0.1, 0], [0, 0, 0]], "duration": 0.5},
]
MATERIAL = wk.Material(poisson_ratio=0.3)


def simulate(brushes, points, *, precision, device, steps=4):
    sim = wk.Simulator(wk.BrushModel(brushes, material=MATERIAL, vertex_count=len(points)), precision=precision,
                       device=device, threads=1)
    a, b = sim.state(points), sim.state(points)
    for k in range(steps):
        sim.step(a, b, 0.1 * k, 0.1)
        a, b = b, a
    segment = sim.segments.at(0.05)
    sim.close()
    return a.numpy().astype(np.float64), segment


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_mixed_lanes_step_like_the_general_kernel(device, precision):
    rng = np.random.default_rng(7)
    # an odd count (partial blocks), and two vertices at brush centres
    points = np.concatenate([rng.normal(size=(997, 3)) * 0.4, [[0, -0.2, 0], [0.1, 0.1, 0]]])
    brushes = [wk.brush_from_dict(b) for b in BRUSHES]
    lanes, segment = simulate(brushes, points, precision=precision, device=device)
    assert segment.mixed is not None and segment.grabs is None  # the lane kernel ran
    general, other = simulate([dataclasses.replace(b, targets=("mesh",)) for b in brushes], points,
                              precision=precision, device=device)
    assert other.mixed is None
    moved = np.abs(general - points).max()
    assert moved > 0.05
    tolerance = 1e-12 if precision == "float64" else 2e-6
    assert np.abs(lanes - general).max() <= tolerance * max(moved, np.abs(points).max())


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_mixed_evaluation_matches_the_general_kernel(device, precision):
    rng = np.random.default_rng(8)
    points = rng.normal(size=(333, 3)) * 0.4
    picked = BRUSHES[1:5] + BRUSHES[6:]
    records = [p for b in picked for p in pack(wk.brush_from_dict(b), MATERIAL, time=0.0, velocity=False)]
    grabs = grabs_to_device([p for p in records if is_plain_grab(p)], precision=precision, device=device)
    affines = affines_to_device([p for p in records if is_plain_affine(p)], precision=precision, device=device)
    compounds = compounds_to_device([p for p in records if is_plain_compound(p)], precision=precision, device=device)
    order = ([p for p in records if is_plain_grab(p)] + [p for p in records if is_plain_affine(p)]
             + [p for p in records if is_plain_compound(p)])
    assert len(order) == len(records)
    vec = wp.vec3f if precision == "float32" else wp.vec3d
    x = wp.array(points, dtype=vec, device=device)
    out_lanes, out_general = wp.zeros_like(x), wp.zeros_like(x)
    launch_evaluate_mixed(grabs, affines, compounds, 0.0, x, out_lanes, device=device)
    general = to_device(records, precision=precision, device=device)
    targets = wp.ones((len(records), 1), dtype=wp.uint8, device=device)
    mesh_index = wp.zeros(len(points), dtype=wp.int32, device=device)
    scalar = wp.float32 if precision == "float32" else wp.float64
    launch_evaluate(general, targets, mesh_index, scalar(0.0), x, out_general, device=device)
    u, ref = out_lanes.numpy().astype(np.float64), out_general.numpy().astype(np.float64)
    tolerance = 1e-13 if precision == "float64" else 1e-6
    assert np.abs(u - ref).max() <= tolerance * np.abs(ref).max()


def test_each_affine_record_takes_the_lanes_of_the_parts_it_has():
    """A twist's force matrix is a rotation, a scale's isotropic, a pinch's symmetric and a general
    gradient's all three (the mixed-evaluation test above then checks every variant's lanes)."""
    from warp_kelvin.kernels.constants import AffineVariant
    from warp_kelvin.sim.packing import affine_variant

    expected = {"kelvinlet.twist": AffineVariant.ROTATION, "kelvinlet.scale": AffineVariant.ISOTROPIC,
                "kelvinlet.pinch": AffineVariant.SYMMETRIC, "kelvinlet.affine": AffineVariant.GENERAL}
    seen = set()
    for table in BRUSHES:
        if table["type"] in expected and "pins" not in table and table.get("scales", 1) == 1:
            (record,) = pack(wk.brush_from_dict(table), MATERIAL, time=0.0, velocity=False)
            F = np.asarray(record.matrix, dtype=np.float64)
            S, w, variant = affine_variant(F)
            assert variant == expected[table["type"]], table["type"]
            W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
            np.testing.assert_allclose(S + W, F, rtol=0, atol=1e-15 * np.abs(F).max())
            seen.add(table["type"])
    assert seen == set(expected)
