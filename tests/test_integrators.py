"""Integrators on problems with known solutions: the exact twist flow, a drag stroke, volume."""

import math

import numpy as np
import pytest
import warp as wp
from scipy.integrate import solve_ivp

import warp_kelvin as wk
from warp_kelvin.kernels.grab import CPU_CHUNKS, CPU_LANES, CUDA_CHUNKS, CUDA_LANES

from .reference import brush_displacement, rk4_grab_step, twist_flow

MATERIAL = wk.Material(shear_modulus=1.0, poisson_ratio=0.4)
CENTER = np.array([0.1, 0.2, -0.3])
AXIS = np.array([0.0, 0.6, 0.8])


def twist_table(angle, scales=1):
    return {"type": "kelvinlet.twist", "center": CENTER.tolist(), "radius": 0.5, "scales": scales,
            "axis": AXIS.tolist(), "angle": angle, "duration": 1.0}


def test_rk4_follows_the_exact_twist_flow(device):
    table = twist_table(1.2, scales=2)
    pts = CENTER + np.random.default_rng(4).normal(scale=0.4, size=(100, 3))
    out = wk.integrate(wk.brush_from_dict(table), pts, material=MATERIAL, steps=32, device=device)
    np.testing.assert_allclose(out, twist_flow(table, pts, 1.0, 0.4), rtol=0, atol=1e-8)


def measured_order(integrator, steps, table=None, pts=None, exact=None):
    table = table or twist_table(1.5)
    if pts is None:
        pts = CENTER + np.random.default_rng(8).normal(scale=0.3, size=(40, 3))
    exact = twist_flow(table, pts, 1.0, 0.4) if exact is None else exact
    brush = wk.brush_from_dict(table)
    errors = [np.abs(wk.integrate(brush, pts, material=MATERIAL, steps=n, integrator=integrator) - exact).max()
              for n in steps]
    return -np.polyfit(np.log(steps), np.log(errors), 1)[0], errors


@pytest.mark.parametrize(("integrator", "steps", "order"), [
    ("euler", [32, 64, 128, 256], 1.0),
    ("implicit-euler", [32, 64, 128, 256], 1.0),
    ("rk4", [4, 8, 16, 32], 4.0),
])
def test_convergence_order(integrator, steps, order):
    measured, errors = measured_order(integrator, steps)
    print(f"{integrator}: errors {errors}, order {measured:.3f}")
    assert abs(measured - order) < 0.15


def test_rk4_order_on_a_moving_stroke():
    """A drag stroke (time-varying centre) against scipy's DOP853 on the reference field."""
    table = {"type": "kelvinlet.grab", "center": [0, 0, 0], "radius": 0.5, "scales": 2,
             "displacement": [0.8, 0.3, 0.0], "duration": 1.0}
    delta = np.array(table["displacement"])
    pts = np.random.default_rng(9).normal(scale=0.4, size=(20, 3))

    def velocity(t, y):
        moving = {**table, "center": (t * delta).tolist()}
        return brush_displacement(moving, y.reshape(-1, 3), 1.0, 0.4).ravel()

    exact = solve_ivp(velocity, (0, 1), pts.ravel(), method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1].reshape(-1, 3)
    order, _ = measured_order("rk4", [4, 8, 16, 32], table=table, pts=pts, exact=exact)
    assert abs(order - 4.0) < 0.25


@pytest.mark.parametrize("integrator", ["euler", "rk4", "implicit-euler"])
def test_grabbed_point_follows_the_stroke(integrator, device):
    """The tip velocity equals the stroke velocity, so the centre lands on the stroke end."""
    table = {"type": "kelvinlet.grab", "path": [[0, 0, 0, 0], [0.5, 0.3, 0.2, 0], [1.0, 0.3, 0.6, 0.4]],
             "radius": 0.4, "scales": 3, "duration": 1.0}
    out = wk.integrate(wk.brush_from_dict(table), [[0.0, 0.0, 0.0]], material=MATERIAL, steps=7,
                       integrator=integrator, device=device)
    np.testing.assert_allclose(out[0], [0.3, 0.6, 0.4], rtol=0, atol=1e-9)


def flow_jacobian_det(table, steps, integrator, h=1e-5):
    pts = np.array([CENTER + s * h * e for e in np.eye(3) for s in (1, -1)])
    out = wk.integrate(wk.brush_from_dict(table), pts, material=MATERIAL, steps=steps, integrator=integrator)
    J = np.stack([(out[2 * j] - out[2 * j + 1]) / (2 * h) for j in range(3)], axis=1)
    return np.linalg.det(J)


def test_twist_volume_euler_versus_rk4():
    """A calibrated 45° twist: one Euler step det = 1 + θ², four RK4 steps within 1e-5 of 1."""
    table = twist_table(math.pi / 4)
    assert flow_jacobian_det(table, 1, "euler") == pytest.approx(1 + (math.pi / 4) ** 2, abs=1e-6)
    assert flow_jacobian_det(table, 1, "euler") == pytest.approx(1.616850, abs=1e-6)
    assert flow_jacobian_det(table, 1, "rk4") == pytest.approx(0.996991, abs=1e-6)
    assert abs(flow_jacobian_det(table, 4, "rk4") - 1) < 1e-5


def test_implicit_euler_reports_its_iteration_cap():
    table = twist_table(20.0)
    with pytest.raises(wk.ConvergenceError, match="did not converge"):
        wk.integrate(wk.brush_from_dict(table), [CENTER + 0.01], material=MATERIAL, steps=1,
                     integrator="implicit-euler", max_iterations=5)


def test_float32_integration_agrees_with_float64(device):
    table = twist_table(0.8, scales=3)
    pts = CENTER + np.random.default_rng(3).normal(scale=0.4, size=(50, 3))
    brush = wk.brush_from_dict(table)
    single = wk.integrate(brush, pts, material=MATERIAL, steps=8, precision="float32", device=device)
    double = wk.integrate(brush, pts, material=MATERIAL, steps=8, precision="float64", device=device)
    np.testing.assert_allclose(single, double, rtol=0, atol=2e-6)


def test_brush_is_inactive_outside_its_event():
    table = {**twist_table(1.0), "start": 0.5, "duration": 0.25}
    pts = CENTER + np.random.default_rng(1).normal(scale=0.4, size=(10, 3))
    brush = wk.brush_from_dict(table)
    before = wk.integrate(brush, pts, material=MATERIAL, t0=0.0, t1=0.5, steps=3)
    np.testing.assert_array_equal(before, pts)
    whole = wk.integrate(brush, pts, material=MATERIAL, t0=0.0, t1=2.0, steps=5)
    event = wk.integrate(brush, pts, material=MATERIAL, t0=0.5, t1=0.75, steps=1)
    # Steps of 0.4 s are cut at the event's start and end: the event itself is one step [0.5, 0.75].
    np.testing.assert_array_equal(whole, event)


def test_rerun_is_bit_identical(device):
    brushes = [wk.brush_from_dict(twist_table(0.9, scales=3)),
               wk.KelvinletGrab(center=(0, 0, 0), radius=0.3, displacement=(0.2, 0, 0), start=0.2, duration=0.6)]
    pts = np.random.default_rng(5).normal(scale=0.5, size=(300, 3))
    runs = [wk.integrate(brushes, pts, material=MATERIAL, steps=9, precision="float32", device=device)
            for _ in range(2)]
    assert np.array_equal(runs[0], runs[1])


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_compact_grab_kernel_matches_the_general_kernel(precision, device):
    """Plain grabs on every mesh take the compact RK4 kernel; a targets list forces the general one.
    They agree to rounding (the CUDA build of the compact kernel uses fast math)."""
    rng = np.random.default_rng(12)
    pts = rng.normal(scale=0.5, size=(500, 3))
    common = [dict(center=tuple(rng.normal(size=3) * 0.3), radius=0.3, force=tuple(rng.normal(size=3)))
              for _ in range(5)]
    plain = [wk.KelvinletGrab(**c) for c in common]
    targeted = [wk.KelvinletGrab(**c, targets=("mesh",)) for c in common]
    a = wk.integrate(plain, pts, material=MATERIAL, steps=3, precision=precision, device=device)
    b = wk.integrate(targeted, pts, material=MATERIAL, steps=3, precision=precision, device=device)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6 if precision == "float32" else 1e-14)
    assert not np.allclose(a, pts, rtol=0, atol=1e-3)


GRAB_MATERIAL = wk.Material(shear_modulus=1.0, poisson_ratio=0.45)
GRAB_RADIUS, GRAB_H = 0.1, 1.0 / 96.0


def grab_problem(n, count, seed):
    """n random points in the unit cube, ``count`` raw grabs (centres, forces) and their brushes."""
    rng = np.random.default_rng(seed)
    x, centers, forces = rng.random((n, 3)), rng.random((count, 3)), rng.normal(size=(count, 3))
    brushes = [wk.KelvinletGrab(center=tuple(c), radius=GRAB_RADIUS, force=tuple(f)) for c, f in zip(centers, forces)]
    return x, centers, forces, brushes


def grab_step(brushes, x, *, device, precision="float32", threads=1):
    """One RK4 step of GRAB_H from t = 0 through Simulator.step; the new positions (N, 3)."""
    model = wk.BrushModel(brushes, material=GRAB_MATERIAL, vertex_count=len(x))
    with wk.Simulator(model, precision=precision, device=device, threads=threads) as sim:
        a, b = sim.state(x), sim.state(x)
        sim.step(a, b, 0.0, GRAB_H)
        return b.numpy().reshape(-1, 3).copy()


def expected_grab_step(x, centers, forces):
    return rk4_grab_step(x, centers, forces, GRAB_RADIUS, GRAB_MATERIAL.a, GRAB_MATERIAL.b, GRAB_H)


@pytest.mark.parametrize("precision, atol", [("float32", 2e-6), ("float64", 1e-13)])
@pytest.mark.parametrize("n", [1, 15, 16, 17, 31, 32, 33, 250, 1003])
def test_lane_blocked_grab_step_on_every_vertex_count(n, precision, atol, device):
    """The CPU plain-grab kernel works CPU_LANES (32) vertices per thread: full blocks, a partial last
    block and fewer vertices than one block all match an independent float64 NumPy RK4 step."""
    x, centers, forces, brushes = grab_problem(n, 7, seed=n)
    np.testing.assert_allclose(grab_step(brushes, x, device=device, precision=precision),
                               expected_grab_step(x, centers, forces), rtol=0, atol=atol)


@pytest.mark.parametrize("n", [72, 1003, 4099, 70_000])
def test_threaded_grab_steps_are_bitwise_identical(n, monkeypatch):
    """Python-thread slices (edges on lane-block multiples) give bit for bit the one-thread result.
    Below 70,000 vertices the minimum slice is lowered to one lane block so that they split."""
    import warp_kelvin.sim.threads as threads_module

    if n < 2 * threads_module.MIN_SLICE_VERTICES:
        monkeypatch.setattr(threads_module, "MIN_SLICE_VERTICES", threads_module.CPU_LANES)
    slices = []
    original = threads_module.SliceRunner.__call__

    def counting(self, launch):
        return original(self, lambda sl: (slices.append(sl), launch(sl)))

    monkeypatch.setattr(threads_module.SliceRunner, "__call__", counting)
    x, _, _, brushes = grab_problem(n, 5, seed=3)
    results = []
    for threads in (1, 2, 3):
        slices.clear()
        results.append(grab_step(brushes, x, device="cpu", threads=threads))
        expected = min(threads, n // threads_module.MIN_SLICE_VERTICES)
        distinct = {(sl.start, sl.stop) for sl in slices}
        assert len(slices) >= max(expected, 1) and (expected <= 1 or len(distinct) >= expected)  # it split
    assert all(np.array_equal(results[0], r) for r in results[1:])
    assert not np.array_equal(results[0], x.astype(np.float32))


def test_small_steps_are_not_split():
    """Below MIN_SLICE_VERTICES a thread's share, one launch does all (a hand-off costs more)."""
    import warp as wp

    from warp_kelvin.sim.threads import MIN_SLICE_VERTICES, SliceRunner

    runner = SliceRunner(MIN_SLICE_VERTICES + 100, threads=2, device=wp.get_device("cpu"))
    seen = []
    runner(seen.append)
    assert seen == [slice(0, MIN_SLICE_VERTICES + 100)]
    runner = SliceRunner(2 * MIN_SLICE_VERTICES, threads=2, device=wp.get_device("cpu"))
    seen.clear()
    runner(seen.append)
    runner.close()
    seen.sort(key=lambda sl: sl.start)
    assert len(seen) == 2 and seen[0].start == 0 and seen[0].stop == seen[1].start
    assert seen[1].stop == 2 * MIN_SLICE_VERTICES


@pytest.mark.parametrize("dynamic", [False, True], ids=["mixed", "dynamic"])
def test_threaded_steps_make_the_family_kernels_on_the_calling_thread(monkeypatch, dynamic):
    """The lane kernels of a family set are made on first use; with threads, the stepper makes and
    loads them before the slices launch (two threads making them at once raced in Warp's module
    hashing). Each kernel factory call is recorded with its thread; the result matches 1 thread."""
    import threading

    import warp as wp

    from warp_kelvin.kernels import dynamic_lanes, grab
    from warp_kelvin.sim.threads import MIN_SLICE_VERTICES

    tables = [{"type": "classic.grab", "center": [0.1, 0, 0], "radius": 0.4, "displacement": [0, 0.05, 0],
               "duration": 0.5, "falloff": "linear"},
              {"type": "field.rotate", "center": [0, 0, 0], "axis": [0, 1, 0], "angle": 0.3, "inner_radius": 0.1,
               "outer_radius": 0.35, "duration": 0.5}]
    if dynamic:
        tables.append({"type": "dynamic.grab", "center": [0, 0.1, 0], "radius": 0.2, "displacement": [0.02, 0, 0],
                       "profile": "step", "evaluation": "advected"})
    brushes = [wk.brush_from_dict(t) for t in tables]
    pts = np.random.default_rng(4).normal(scale=0.4, size=(2 * MIN_SLICE_VERTICES + 17, 3))
    made = []
    for module, name in ((grab, "_mixed_kernel"), (dynamic_lanes, "_lane_kernel")):
        real = getattr(module, name)

        def recording(*args, real=real, **kwargs):
            made.append(threading.current_thread() is threading.main_thread())
            return real(*args, **kwargs)
        monkeypatch.setattr(module, name, recording)
    # forget the family sets made so far (the tables keep the kernels of every family)
    monkeypatch.setattr(grab, "_MIXED_KERNELS", {k: v for k, v in grab._MIXED_KERNELS.items() if len(k) == 2})
    monkeypatch.setattr(dynamic_lanes, "_KERNELS", {k: v for k, v in dynamic_lanes._KERNELS.items() if not k[2]})
    out = {}
    for threads in (2, 1):
        sim = wk.Simulator(wk.BrushModel(brushes, material=wk.Material(), vertex_count=len(pts)), precision="float32",
                           device="cpu",
                           threads=threads)
        a, b = sim.state(pts), sim.state(pts)
        a, _ = sim.advance(a, b, 0.0, 0.1, steps=2)
        segment = sim.segments.at(0.05)
        assert (segment.dynamic if dynamic else segment.mixed) is not None
        out[threads] = a.numpy()
        sim.close()
    assert made and all(made), made  # at least one family set made, none by a pool thread
    assert np.array_equal(out[1], out[2])
    wp.synchronize()


@pytest.mark.parametrize("dynamic", [False, True], ids=["static", "dynamic"])
def test_frames_as_cuda_graphs_match_step_by_step_launches(device, dynamic):
    """advance() over many frames (a moving stroke, a static grab, a twist, breakpoints inside
    frames; or advected dynamic grabs and an affine impulse with a static grab, whose coefficient
    rows a frame's graph writes for its substeps at once) gives bit for bit the result of launching
    every substep by hand. On CUDA the frames inside one segment replay captured graphs, so the
    comparison covers the graph path."""
    brushes = [
        wk.KelvinletGrab(center=(0, 0, 0), radius=0.3, displacement=(0.2, 0, 0), start=0.05, duration=0.5),
        wk.KelvinletGrab(center=(0.2, 0.1, 0), radius=0.2, force=(0, 0.5, 0), start=0.0, duration=1.0),
        wk.brush_from_dict(twist_table(0.7)),
    ]
    if dynamic:
        brushes = [brushes[1]] + [wk.brush_from_dict(b) for b in (
            {"type": "dynamic.grab", "center": [0.1, 0.0, 0.0], "radius": 0.2, "displacement": [0.0, 0.04, 0.02],
             "profile": "step", "evaluation": "advected"},
            {"type": "dynamic.grab", "center": [-0.2, 0.1, 0.0], "radius": 0.25, "displacement": [0.03, 0.0, 0.0],
             "profile": "impulse", "evaluation": "advected", "start": 0.3},
            {"type": "dynamic.affine", "center": [0.2, 0.2, -0.1], "radius": 0.2, "profile": "impulse",
             "gradient": [[0.05, 0.1, 0], [-0.05, 0, 0.05], [0, 0.02, -0.05]], "evaluation": "advected",
             "start": 0.1})]
    pts = np.random.default_rng(9).normal(scale=0.4, size=(2000, 3))
    frames = np.linspace(0.0, 1.0, 25)

    def run(graphs, by_hand):
        model = wk.BrushModel(brushes, material=MATERIAL, vertex_count=len(pts))
        sim = wk.Simulator(model, precision="float32", device=device, graphs=graphs)
        state, scratch = sim.state(pts), sim.state(pts)
        for t0, t1 in zip(frames[:-1], frames[1:]):
            if by_hand:
                for t, h in sim.schedule.substeps(t0, t1, 3):
                    sim.step(state, scratch, t, h)
                    state, scratch = scratch, state
            else:
                state, scratch = sim.advance(state, scratch, t0, t1, steps=3)
        return state.numpy(), sim

    graphed, sim = run(True, False)
    by_hand, _ = run(False, True)
    if dynamic:
        assert sim.segments.at(0.5).dynamic is not None  # the dynamic lane kernel ran
    assert np.array_equal(graphed, by_hand)
    assert not np.array_equal(graphed, pts.astype(np.float32))
    if wp.get_device(device).is_cuda:
        assert sim.graph_cache.captured >= 2  # replayed, not only launched


@pytest.mark.parametrize("lanes, chunks", [(CPU_LANES, CPU_CHUNKS), (CUDA_LANES, CUDA_CHUNKS)])
@pytest.mark.parametrize("n", [1, 17, 1003])
def test_both_block_shapes_of_the_grab_kernel(lanes, chunks, n, device):
    """Both built (vertices per block, blocks per thread) shapes of the plain-grab kernel (the CPU's
    and the CUDA's; each runs on either device), with partial blocks and threads past the last
    block, match the float64 NumPy RK4 step."""
    from warp_kelvin.kernels import launch_rk4_grabs

    x, centers, forces, brushes = grab_problem(n, 3, seed=lanes + n)
    sim = wk.Simulator(wk.BrushModel(brushes, material=GRAB_MATERIAL, vertex_count=n), device=device)
    a, b = sim.state(x), sim.state(np.zeros_like(x))
    segment, _, entry = sim.segments.stages(0.0, GRAB_H)
    sim.clock.write([entry])
    launch_rk4_grabs((segment.grabs,) * 3, sim.clock.array, 0, a, b, device=device, lanes=lanes, chunks=chunks)
    np.testing.assert_allclose(b.numpy(), expected_grab_step(x, centers, forces), rtol=0, atol=2e-6)


def test_grab_kernels_refuse_rows_they_cannot_index():
    """The lane kernels read records by raw row index: a strided view or a partial record is an
    error, not a silent misread."""
    from warp_kelvin.kernels import GRAB_ROWS, launch_evaluate_grabs

    points = wp.zeros(4, dtype=wp.vec3f, device="cpu")
    out = wp.zeros_like(points)
    rows = wp.zeros(2 * GRAB_ROWS * 2, dtype=wp.vec4f, device="cpu")
    with pytest.raises(ValueError, match="contiguous"):
        launch_evaluate_grabs(rows[::2], 0.0, points, out, device="cpu")
    with pytest.raises(ValueError, match=f"{GRAB_ROWS} rows per grab"):
        launch_evaluate_grabs(rows[:GRAB_ROWS + 1], 0.0, points, out, device="cpu")
    launch_evaluate_grabs(rows[:GRAB_ROWS], 0.0, points, out, device="cpu")  # a whole record: fine
