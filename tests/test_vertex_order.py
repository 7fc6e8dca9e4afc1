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


def _run(points, precision, device, window, order, *, steps, graph):
    """(the state after ``steps`` steps over ``window``, the stepper's vertex order, the state it
    was made from). With ``graph`` the span runs as advance() launches it for a CUDA graph, twice
    from the points with the same buffers (on CUDA: eagerly, then captured and replayed), and both
    runs must agree bit for bit."""
    brushes = [wk.brush_from_dict(b) for b in BRUSHES + STATIC_BRUSHES[:1]]
    sim = wk.Simulator(wk.BrushModel(brushes, material=MATERIAL, vertex_count=len(points)), precision=precision,
                       device=device, threads=1)
    if order is not None:
        sim.stepper.vertex_order = wp.array(order, dtype=wp.int32, device=device)
    a, b = sim.state(points), sim.state(points)
    start = a.numpy().copy()  # (a CPU array's numpy() is a view)
    plan = sim.schedule.substeps(*window, steps)
    if graph:
        runs = []
        for _ in range(2):
            a.assign(start)
            b.assign(start)
            assert sim._advance_graph(a, b, plan)
            runs.append((b if steps % 2 else a).numpy().copy())
        np.testing.assert_array_equal(runs[1], runs[0])
        out = runs[1]
    else:
        for t, h in plan:
            sim.step(a, b, t, h)
            a, b = b, a
        out = a.numpy().copy()
    segment = sim.segments.at(sum(window) / 2)
    assert segment.dynamic is not None and segment.dynamic.statics is not None  # the fused dynamic lanes ran
    used = sim.stepper.vertex_order
    # with an order, a span (not single steps) makes its ordered state pair
    assert (sim.stepper._ordered is not None) == (used is not None and graph)
    sim.close()
    return out, used, start


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("window", [(0.0, 0.024), (0.2, 0.28)], ids=["flagged", "working"])
@pytest.mark.parametrize("steps", [5, 6])
def test_a_vertex_order_changes_no_result(device, precision, window, steps, monkeypatch):
    """The same steps with the vertices taken in turn, in a random permutation and (CUDA's own)
    in Morton order: the same state to the last bits, early (float32 records flagged: the step with
    the float64 path) and later (the working step), step by step and as a span for a CUDA graph
    (whose steps between the first and the last run in the order, in a state pair of their own),
    an odd and an even number of steps, the span's coefficient rows written 2 steps a launch."""
    monkeypatch.setattr(stepping, "SPAN_STEPS", 2)
    rng = np.random.default_rng(21)
    points = rng.normal(size=(1003, 3)) * 0.4
    with monkeypatch.context() as m:  # the vertices in turn (CUDA makes no order)
        m.setattr(stepping.Stepper, "_order_from", lambda self, state, pair: None)
        plain, used, _ = _run(points, precision, device, window, None, steps=steps, graph=False)
        assert used is None
    shuffled, _, _ = _run(points, precision, device, window, rng.permutation(len(points)), steps=steps, graph=False)
    spanned, _, _ = _run(points, precision, device, window, rng.permutation(len(points)), steps=steps, graph=True)
    own, used, start = _run(points, precision, device, window, None, steps=steps, graph=True)
    moved = np.abs(plain - points).max()
    assert moved > 1e-3
    for other in (shuffled, spanned, own):
        # within 4 ulps of the cloud's largest coordinate: a vertex's last bits depend on its place
        # in a block (CUDA's two lanes of an affine's field round differently, the compiler's
        # multiply-adds; a CPU float32 vector with every lane outside both waves' series takes the
        # all-direct path, which combines the waves' factors in another order); a vertex in
        # another's place is off by 1e-2
        assert np.abs(other - plain).max() <= 4 * np.spacing(np.abs(plain).max())
    if wp.get_device(device).is_cuda:
        np.testing.assert_array_equal(used.numpy(), morton_order(start))
    else:
        assert used is None  # the CPU takes its vertices in turn


def _kernel_step(device, precision, x, order_in=None, order_out=None):
    """One RK4 step of dynamic grab and affine records (and plain grabs) by launch_rk4_dynamic."""
    from tests.test_dynamic_lanes import _records
    from warp_kelvin.kernels.dynamic_lanes import ROW, launch_rk4_dynamic, launch_stage_coefficients
    from warp_kelvin.sim.dynamic_packing import dynamic_static_rows

    rng = np.random.default_rng(6)
    grabs_, _, _, beta = _records(BrushKind.DYNAMIC_GRAB, "push", 0.3, rng)
    affines_, _, _, _ = _records(BrushKind.DYNAMIC_AFFINE, "pulse", 0.3, rng)
    scalar, vec, vec4 = (wp.float32, wp.vec3f, wp.vec4f) if precision == "float32" else (wp.float64, wp.vec3d, wp.vec4d)
    rows = [wp.array(dynamic_static_rows(r, segment_start=0.0), dtype=wp.float64, device=device)
            for r in (grabs_, affines_)]
    coeffs = [wp.zeros((3, a.shape[0], ROW), dtype=wp.float64, device=device) for a in rows]
    t, h = 0.4 / beta, 0.04 / beta
    clock = wp.array([t, t + 0.5 * h, t + h, h], dtype=scalar, device=device)
    launch_stage_coefficients(rows[0], coeffs[0], rows[1], coeffs[1], clock, 0, device=device)
    x_in = wp.array(x, dtype=vec, device=device)
    out = wp.zeros_like(x_in)

    def as_order(o):
        return None if o is None else wp.array(o, dtype=wp.int32, device=device)
    launch_rk4_dynamic(wp.zeros(0, dtype=vec4, device=device), rows[0], coeffs[0], rows[1], coeffs[1], clock, 0,
                       x_in, out, device=device, order_in=as_order(order_in), order_out=as_order(order_out))
    return out.numpy().astype(np.float64)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_the_kernels_read_and_write_through_the_order(device, precision):
    """The i-th vertex of the step kernels is x_in[order_in[i]], its result goes to
    x_out[order_out[i]]: reading through a permutation gives the step's result permuted, writing
    through it the inverse, both the result in turn."""
    rng = np.random.default_rng(8)
    x = rng.normal(size=(515, 3)) * 0.4 + np.array([0.1, -0.2, 0.05])
    perm = rng.permutation(len(x))
    plain = _kernel_step(device, precision, x)
    assert np.abs(plain - x).max() > 1e-4
    bound = 4 * np.spacing(np.float32(np.abs(plain).max()) if precision == "float32" else np.abs(plain).max())
    assert np.abs(_kernel_step(device, precision, x, order_in=perm) - plain[perm]).max() <= bound
    assert np.abs(_kernel_step(device, precision, x, order_out=perm)[perm] - plain).max() <= bound
    assert np.abs(_kernel_step(device, precision, x, order_in=perm, order_out=perm) - plain).max() <= bound
    assert np.abs(plain[perm] - plain).max() > 1e-2  # a permutation that moves the results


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
