"""Where the lane kernels hand records back to the general kernel, and retirement seen from an
earlier time."""

import numpy as np
import pytest
import warp as wp

import warp_kelvin as wk


def one_step(brushes, points, precision, t=0.25, h=0.05, sim=None):
    sim = sim or wk.Simulator(wk.BrushModel(brushes, material=wk.Material(poisson_ratio=0.3),
                                            vertex_count=len(points)), precision=precision)
    a, b = sim.state(points), sim.state(points)
    sim.step(a, b, t, h)
    wp.synchronize()
    return b.numpy().astype(np.float64), sim


@pytest.mark.parametrize("kernel", ["laplacian", "bilaplacian", "cusp", "cusp-bilaplacian"])
@pytest.mark.parametrize("radius", [1e-4, 1e-6])
def test_tiny_sharp_brushes_stay_finite_in_float32(kernel, radius):
    """Below SHARP_FLOAT32_MIN_RADIUS the float32 sharp lanes would overflow (powers up to 1/ε⁷): such
    records take the general kernel (float64 sharp kernels), finite and within 1e-5 of float64."""
    rng = np.random.default_rng(2)
    points = np.concatenate([rng.normal(size=(64, 3)) * radius * 2, rng.normal(size=(64, 3)) * 0.3])
    brushes = [wk.brush_from_dict({"type": "kelvinlet.grab", "center": [0.0, 0.0, 0.0], "radius": radius,
                                   "kernel": kernel, "displacement": [0.0, 0.3 * radius, 0.0], "duration": 0.5}),
               wk.brush_from_dict({"type": "kelvinlet.grab", "center": [0.5, 0.0, 0.0], "radius": 0.2,
                                   "displacement": [0.0, 0.01, 0.0], "duration": 0.5})]
    f32, _ = one_step(brushes, points, "float32")
    f64, _ = one_step(brushes, points, "float64")
    assert np.isfinite(f32).all()
    scale = np.abs(f64 - points).max()
    assert np.abs(f32 - f64).max() <= 1e-5 * scale + 1e-7


def test_retired_terms_still_act_at_earlier_times():
    """A term retired at a late step is left out only from then on: a step or a velocity at an earlier
    time on the same simulator sums it as a fresh simulator does."""
    brush = wk.brush_from_dict({"type": "dynamic.grab", "center": [0, 0, 0], "radius": 0.1, "profile": "impulse",
                                "displacement": [0, 0, 0.02], "evaluation": "advected", "start": 0.0})
    points = np.random.default_rng(0).normal(size=(500, 3)) * 0.2
    expected, fresh = one_step([brush], points, "float64", t=0.05, h=0.01)
    _, used = one_step([brush], points, "float64", t=10.0, h=0.01)
    assert len(used.segments.settling.retired) == 1
    got, _ = one_step([brush], points, "float64", t=0.05, h=0.01, sim=used)
    assert np.abs(expected - points).max() > 1e-3
    assert got.tobytes() == expected.tobytes()
    v_fresh, v_used = fresh.state(points), used.state(points)
    fresh.velocity(fresh.state(points), 0.05, v_fresh)
    used.velocity(used.state(points), 0.05, v_used)
    assert np.abs(v_used.numpy()).max() > 0.1
    assert v_used.numpy().tobytes() == v_fresh.numpy().tobytes()
