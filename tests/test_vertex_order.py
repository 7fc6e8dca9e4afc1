"""The vertex order in which CUDA's dynamic lane kernels take the vertices (sim/vertex_order.py):
a permutation along a Morton curve that keeps neighbours together, and one that changes no result
but in its last bits (in any order, on the CPU and CUDA, through the Simulator and the kernels alone)."""

import numpy as np
import pytest
import warp as wp

import warp_kelvin as wk
from tests.test_dynamic_lanes import BRUSHES, MATERIAL, STATIC_BRUSHES
from warp_kelvin.kernels.constants import BrushKind
from warp_kelvin.sim import stepping
from warp_kelvin.sim.vertex_order import morton_order


def test_morton_order_is_a_permutation_that_keeps_neighbours_together():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(20_000, 3)) * 0.5
    order = morton_order(x)
    assert order.dtype == np.int32
    np.testing.assert_array_equal(np.sort(order), np.arange(len(x)))
    step = np.linalg.norm(np.diff(x[order], axis=0), axis=1)
    random_step = np.linalg.norm(np.diff(x, axis=0), axis=1)
    assert np.median(step) < 0.1 * np.median(random_step)
    # a block of 32 consecutive vertices in the order spans a small part of the cloud
    spans = np.ptp(x[order[: len(x) // 32 * 32]].reshape(-1, 32, 3), axis=1).max(axis=1)
    assert np.median(spans) < 0.15 * np.ptp(x, axis=0).max()


DEGENERATE = {"empty": np.zeros((0, 3)), "equal": np.ones((5, 3)),
              "a-line": np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]),
              "non-finite": np.array([[np.nan, 0, 0], [1, 2, 3], [np.inf, 1, 1], [0, 0, 0]]),
              "no-finite": np.full((3, 3), np.nan)}


@pytest.mark.parametrize("points", DEGENERATE.values(), ids=DEGENERATE.keys())
def test_morton_order_of_degenerate_points_is_a_permutation(points):
    order = morton_order(points)
    np.testing.assert_array_equal(np.sort(order), np.arange(len(points)))
    if len(points) == 3 and np.isfinite(points).all():
        np.testing.assert_array_equal(order, [0, 1, 2])  # along the only axis that varies


def _run(points, precision, device, window, order, *, graph):
    brushes = [wk.brush_from_dict(b) for b in BRUSHES + STATIC_BRUSHES[:1]]
    sim = wk.Simulator(wk.BrushModel(brushes, material=MATERIAL, vertex_count=len(points)), precision=precision,
                       device=device, threads=1)
    if order is not None:
        sim.stepper.vertex_order = wp.array(order, dtype=wp.int32, device=device)
    a, b = sim.state(points), sim.state(points)
    plan = sim.schedule.substeps(*window, 6)
    if graph:
        assert sim._advance_graph(a, b, plan)
    else:
        for t, h in plan:
            sim.step(a, b, t, h)
            a, b = b, a
    segment = sim.segments.at(sum(window) / 2)
    assert segment.dynamic is not None and segment.dynamic.statics is not None  # the fused dynamic lanes ran
    used = sim.stepper.vertex_order
    assert (used is None) == (sim.stepper._ordered is None)  # with an order, a span's ordered state pair
    out = a.numpy()
    sim.close()
    return out, used


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("window", [(0.0, 0.024), (0.2, 0.28)], ids=["flagged", "working"])
def test_a_vertex_order_changes_no_result(device, precision, window, monkeypatch):
    """The same steps with the vertices taken in turn, in a random permutation and (CUDA's own)
    in Morton order: the same state to the last bits, early (float32 records flagged: the step with
    the float64 path) and later (the working step), step by step and as a span for a CUDA graph
    (whose steps between the first and the last run in the order, in a state pair of their own)."""
    rng = np.random.default_rng(21)
    points = rng.normal(size=(1003, 3)) * 0.4
    with monkeypatch.context() as m:  # the vertices in turn (CUDA makes no order)
        m.setattr(stepping.Stepper, "_order_from", lambda self, state: None)
        plain, used = _run(points, precision, device, window, None, graph=False)
        assert used is None
    shuffled, _ = _run(points, precision, device, window, rng.permutation(len(points)), graph=False)
    spanned, _ = _run(points, precision, device, window, rng.permutation(len(points)), graph=True)
    own, used = _run(points, precision, device, window, None, graph=True)
    moved = np.abs(plain - points).max()
    assert moved > 1e-3
    for other in (shuffled, spanned, own):
        # within 4 ulps of the cloud's largest coordinate: a vertex's last bits depend on its place
        # in a block (CUDA's two lanes of an affine's field round differently, the compiler's
        # multiply-adds; a CPU float32 vector with every lane outside both waves' series takes the
        # all-direct path, which combines the waves' factors in another order)
        assert np.abs(other - plain).max() <= 4 * np.spacing(np.abs(plain).max())
    if wp.get_device(device).is_cuda:
        np.testing.assert_array_equal(used.numpy(), morton_order(points))
    else:
        assert used is None  # the CPU takes its vertices in turn


def test_evaluation_in_any_vertex_order_is_the_same(device):
    from tests.test_dynamic_lanes import _records
    from warp_kelvin.kernels.dynamic_lanes import STATIC, launch_evaluate_dynamic_lanes
    from warp_kelvin.sim.dynamic_packing import dynamic_static_rows

    rng = np.random.default_rng(4)
    records, _, _, beta = _records(BrushKind.DYNAMIC_AFFINE, "push", 0.3, rng)
    rows = wp.array(dynamic_static_rows(records, segment_start=0.0), dtype=wp.float64, device=device)
    empty = wp.zeros((0, STATIC), dtype=wp.float64, device=device)
    x = wp.array(rng.normal(size=(517, 3)) * 0.4, dtype=wp.vec3f, device=device)
    out = []
    for order in (None, rng.permutation(517), np.arange(5)):  # the last of the wrong length: ignored
        u = wp.zeros_like(x)
        launch_evaluate_dynamic_lanes(wp.zeros(0, dtype=wp.vec4f, device=device), empty, rows, 0.4 / beta, x, u,
                                      device=device,
                                      order=None if order is None else wp.array(order, dtype=wp.int32, device=device))
        out.append(u.numpy())
    scale = np.abs(out[0]).max()
    assert scale > 0
    for other in out[1:]:  # to 4 ulps of the largest value (see above: the lanes of a block round differently)
        assert np.abs(other - out[0]).max() <= 4 * np.finfo(np.float32).eps * scale
