"""The family, mixed and long-shot workloads of `warp-kelvin bench`: the NumPy references against the
Simulator in float64."""

import numpy as np
import pytest

from warp_kelvin import BrushModel, Simulator, brush_from_dict
from warp_kelvin.apps import bench_families, bench_numpy


def _compare(brushes, x):
    sim = Simulator(BrushModel(brushes, material=bench_families.MATERIAL, vertex_count=len(x)), precision="float64")
    a, b = sim.state(x), sim.state(x)
    sim.step(a, b, bench_families.STEP_TIME, bench_families.H)
    got = b.numpy().reshape(-1, 3)
    want = bench_numpy.rk4_step(brushes, bench_families.MATERIAL, x, bench_families.STEP_TIME, bench_families.H)
    moved = np.abs(want - x).max()
    assert moved > 1e-6  # the step does something
    np.testing.assert_allclose(want, got, rtol=0, atol=1e-9 * moved)


@pytest.mark.parametrize("family", list(bench_families.FAMILIES))
def test_numpy_family_reference_agrees_with_the_simulator(family):
    brushes = bench_families.family_brushes(family, 3)
    rng = np.random.default_rng(5)
    # random points, points near a centre (the small-r forms) and one almost at it
    centre = np.asarray(brushes[0].center)
    x = np.concatenate([bench_families.family_points(400), centre + rng.normal(size=(40, 3)) * 1e-3,
                        centre[None] + 1e-7])
    _compare(brushes, x)


def test_numpy_reference_of_the_showcase_mix_agrees_with_the_simulator():
    tables = bench_families.showcase_mix()
    assert {t["type"] for t in tables} == {"kelvinlet.grab", "classic.grab", "kelvinlet.twist", "kelvinlet.pinch",
                                           "kelvinlet.scale"}
    assert any("path" in t for t in tables) and any(t.get("scales") == 2 for t in tables)
    _compare([brush_from_dict(t) for t in tables], bench_families.mixed_points(tables, 500))


def test_ringing_counts_the_impulses_whose_waves_have_not_passed():
    x = np.random.default_rng(0).random((200, 3))
    brushes = bench_families.long_shot_brushes(30, 240, evaluation="onset")
    t = 239 / 24
    still = bench_families.ringing(brushes, x, t)
    assert 0 < len(still) < len(brushes)
    assert all(b.start <= t for b in still) and min(b.start for b in still) > 0.0
