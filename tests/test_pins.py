"""Pinned Kelvinlets: pins held, gradients held, calibration kept, the worked example."""

import numpy as np
import pytest

import warp_kelvin as wk
from warp_kelvin.brushes import pins as pin_solver

from . import reference
from .helpers import open_stage, stage_points

MATERIAL = wk.Material(shear_modulus=1.0, poisson_ratio=0.4)
PIN = (0.8, 0.0, 0.0)


def gradient_at(brush, x, h=1e-5):
    pts = np.array([np.asarray(x) + s * h * e for e in np.eye(3) for s in (1, -1)])
    u = wk.displacement(brush, pts, material=MATERIAL)
    return np.stack([(u[2 * j] - u[2 * j + 1]) / (2 * h) for j in range(3)], axis=1)


def test_worked_example_displacement_pin():
    ladder = (np.array([0.5]), np.array([1.0]), MATERIAL.a, MATERIAL.b)
    s = pin_solver.solve(center=np.zeros(3), pins=[PIN], gradients=False, load_kind="displacement",
                         load=np.array([0, 1.0, 0]), ladder=ladder, radius=0.5)
    np.testing.assert_allclose(s.force, [0, 6.631325805019, 0], atol=1e-11)
    np.testing.assert_allclose(s.pin_forces[0], [0, -2.348126564822, 0], atol=1e-11)
    brush = wk.KelvinletGrab(center=(0, 0, 0), radius=0.5, displacement=(0, 1.0, 0), pins=(PIN,))
    u = wk.displacement(brush, [[0.3, 0.2, -0.1]], material=MATERIAL)[0]
    np.testing.assert_allclose(u, [0.073254673785, 0.587989037048, -0.014238053203], atol=1e-11)


def test_worked_example_gradient_pin():
    ladder = (np.array([0.5]), np.array([1.0]), MATERIAL.a, MATERIAL.b)
    s = pin_solver.solve(center=np.zeros(3), pins=[PIN], gradients=True, load_kind="displacement",
                         load=np.array([0, 1.0, 0]), ladder=ladder, radius=0.5)
    np.testing.assert_allclose(s.force, [0, 6.839291960637, 0], atol=1e-11)
    np.testing.assert_allclose(s.pin_forces[0], [0, -2.421766568186, 0], atol=1e-11)
    np.testing.assert_allclose(s.pin_matrices[0], [[0, 0.087863269533, 0], [-0.37524938032, 0, 0], [0, 0, 0]],
                               atol=1e-11)
    brush = wk.KelvinletGrab(center=(0, 0, 0), radius=0.5, displacement=(0, 1.0, 0), pins=(PIN,), pin_gradients=True)
    u = wk.displacement(brush, [[0.3, 0.2, -0.1]], material=MATERIAL)[0]
    np.testing.assert_allclose(u, [0.071485205255, 0.553998941817, -0.013410311879], atol=1e-11)


PINS = ((0.9, 0.1, 0.0), (-0.2, -0.8, 0.3), (0.1, 0.5, -0.9))
TABLES = [
    {"type": "kelvinlet.grab", "displacement": [0.1, 0.4, -0.2]},
    {"type": "kelvinlet.grab", "force": [0.2, 0.1, 0.3]},
    {"type": "kelvinlet.twist", "axis": [0.0, 0.6, 0.8], "angle": 0.7},
    {"type": "kelvinlet.scale", "factor": 0.2},
    {"type": "kelvinlet.pinch", "matrix": [[0.2, 0.1, 0], [0.1, -0.3, 0], [0, 0, 0.1]]},
    {"type": "kelvinlet.affine", "gradient": [[0.1, 0.5, -0.2], [0.0, 0.3, 0.4], [0.2, -0.1, -0.2]]},
    {"type": "kelvinlet.affine", "force_matrix": [[0.01, 0.0, 0.02], [0.0, -0.01, 0.0], [0.03, 0.0, 0.0]]},
]


def _id(t):
    return t["type"] + "-" + [k for k in t if k != "type"][0]


@pytest.mark.parametrize("gradients", [False, True], ids=["values", "gradients"])
@pytest.mark.parametrize("scales", [1, 2, 3])
@pytest.mark.parametrize("table", TABLES, ids=_id)
def test_pins_hold_and_calibration_stays_exact(table, scales, gradients):
    brush = wk.brush_from_dict({**table, "center": [0, 0, 0], "radius": 0.3, "scales": scales, "pins": PINS,
                                "pin_gradients": gradients})
    u_pins = wk.displacement(brush, PINS, material=MATERIAL)
    plain = wk.brush_from_dict({**table, "center": [0, 0, 0], "radius": 0.3, "scales": scales})
    scale = np.abs(wk.displacement(plain, np.array(PINS) * 0.3, material=MATERIAL)).max()
    assert np.abs(u_pins).max() <= 1e-9 * scale
    if gradients:
        for p in PINS:
            assert np.abs(gradient_at(brush, p)).max() < 1e-7 * scale / 0.3
    centre = wk.displacement(brush, [[0, 0, 0]], material=MATERIAL)[0]
    if "displacement" in table:
        np.testing.assert_allclose(centre, table["displacement"], atol=1e-12)
    elif "gradient" in table or "matrix" in table or "angle" in table or "factor" in table:
        np.testing.assert_allclose(centre, 0, atol=1e-12)
        np.testing.assert_allclose(gradient_at(brush, [0, 0, 0]), gradient_at(plain, [0, 0, 0]), atol=1e-7)


@pytest.mark.parametrize(("pins", "fragment"), [
    (((0.0, 0.0, 0.0),), "pin 0 is at the brush centre"),
    (((1.0, 0, 0), (0.5, 0.5, 0), (1.0, 0, 0)), "pins 0 and 2 coincide"),
])
def test_singular_pins_are_named(pins, fragment):
    brush = wk.KelvinletGrab(center=(0, 0, 0), radius=0.3, displacement=(0, 1.0, 0), pins=pins)
    with pytest.raises(wk.BrushError, match=fragment):
        wk.displacement(brush, [[0, 0, 0]], material=MATERIAL)


def test_singular_pins_are_an_input_error_in_a_scene():
    d = {"mesh": [{"primitive": "box"}], "brush": [{"type": "kelvinlet.grab", "name": "tug", "center": [0, 0, 0],
                                                    "radius": 0.3, "displacement": [0, 1, 0], "pins": [[0, 0, 0]]}]}
    with pytest.raises(wk.SceneError, match="brush 0 .'tug'.*pin 0 is at the brush centre"):
        wk.Scene.from_dict(d)


def bar_scene(brush, **extra):
    return {"scene": {"fps": 24.0, "frame_end": 13, "substeps": 2, **extra},
            "mesh": [{"name": "bar", "primitive": "box", "size": [2.0, 0.2, 0.2], "resolution": [20, 2, 2]}],
            "material": {"poisson_ratio": 0.4}, "brush": [brush]}


def test_pinned_drag_stroke_keeps_its_pins_still_through_a_bake():
    scene = wk.Scene.from_dict(bar_scene({}, precision="float64") | {"brush": []})
    rest = scene.rest_points()
    pinned = np.nonzero(rest[:, 0] > 0.85)[0][:6]
    brush = {"type": "kelvinlet.grab", "center": [-0.9, 0.0, 0.0], "radius": 0.4, "scales": 2,
             "displacement": [0.0, 0.5, 0.2], "duration": 0.5, "pins": rest[pinned].tolist()}
    scene = wk.Scene.from_dict(bar_scene(brush, precision="float64"))
    frames = list(wk.simulate(scene))
    for _, _, points in frames:
        assert np.abs(points[pinned] - rest[pinned]).max() < 1e-12
    tip = np.argmin(np.linalg.norm(rest - [-0.9, 0, 0], axis=1))
    assert np.linalg.norm(frames[-1][2][tip] - rest[tip]) > 0.3  # the stroke itself moved


def test_pins_from_a_box_hold_the_region(tmp_path):
    brush = {"type": "kelvinlet.grab", "name": "lift", "center": [-0.9, 0.0, 0.0], "radius": 0.3,
             "displacement": [0.0, 0.4, 0.0], "duration": 0.5,
             "pins_from": {"mesh": "bar", "box": [[0.6, -1, -1], [1.1, 1, 1]]}}
    scene = wk.Scene.from_dict(bar_scene(brush, precision="float64"))
    region = scene.pin_regions[0]
    assert len(region) == 41
    summary = wk.bake(scene, tmp_path / "b.usdc")
    reported = summary["pin_residuals"]["lift"]
    # Thinned to half the radius: the vertices between pins move a little, and the report says how much.
    moved = np.linalg.norm(stage_points(open_stage(tmp_path / "b.usdc"), "/World/bar", 13) - scene.rest_points(),
                           axis=1)[region].max()
    assert reported < 1e-2
    assert moved / 0.4 == pytest.approx(reported, rel=0.3)


def test_pins_from_needs_a_known_mesh_and_a_nonempty_region():
    brush = {"type": "kelvinlet.grab", "center": [0, 0, 0], "radius": 0.3, "displacement": [0, 1, 0],
             "pins_from": {"mesh": "bar", "box": [[5, 5, 5], [6, 6, 6]]}}
    with pytest.raises(wk.SceneError, match="pins_from.box.*no vertex"):
        wk.Scene.from_dict(bar_scene(brush))
    brush["pins_from"] = {"mesh": "nose", "box": [[0, 0, 0], [1, 1, 1]]}
    with pytest.raises(wk.SceneError, match="pins_from.mesh"):
        wk.Scene.from_dict(bar_scene(brush))


# ν = ½: every Kelvinlet is divergence-free, the trace rows of the gradient pins are redundant.
INCOMPRESSIBLE = wk.Material(shear_modulus=1.0, poisson_ratio=0.5)
HALF_TABLES = [
    pytest.param({"type": "kelvinlet.grab", "displacement": [0.1, 0.4, -0.2]}, None, id="grab"),
    pytest.param({"type": "kelvinlet.twist", "axis": [0.0, 0.6, 0.8], "angle": 0.7},
                 0.7 * np.array([[0, -0.8, 0.6], [0.8, 0, 0], [-0.6, 0, 0]]), id="twist"),
    pytest.param({"type": "kelvinlet.pinch", "matrix": [[0.2, 0.1, 0], [0.1, -0.3, 0], [0, 0, 0.1]]},
                 np.array([[0.2, 0.1, 0], [0.1, -0.3, 0], [0, 0, 0.1]]), id="pinch"),
]


def _reference_field(solution, x, center, pins, eps, weights, a, b):
    """u at x (N, 3), real or complex, from tests/reference.py's formulas (float64 NumPy)."""
    u = reference.compound(reference.grab, x - center, solution.force, eps, weights, a, b)
    u = u + reference.compound(reference.affine, x - center, solution.force_matrix, eps, weights, a, b)
    for i, p in enumerate(pins):
        u = u + reference.compound(reference.grab, x - p, solution.pin_forces[i], eps, weights, a, b)
        if solution.pin_matrices is not None:
            u = u + reference.compound(reference.affine, x - p, solution.pin_matrices[i], eps, weights, a, b)
    return u


def _reference_gradient(solution, x, *args):
    """∇u (3, 3) at one point by complex-step differentiation of the reference field."""
    columns = []
    for j in range(3):
        xc = np.asarray(x, np.complex128).copy()
        xc[j] += 1e-30j
        columns.append(_reference_field(solution, xc[None], *args)[0].imag / 1e-30)
    return np.stack(columns, axis=1)


@pytest.mark.parametrize("scales", [1, 3])
@pytest.mark.parametrize(("table", "target"), HALF_TABLES)
def test_gradient_pins_hold_exactly_at_poisson_one_half(table, target, scales):
    center = np.array([0.05, -0.1, 0.02])
    brush = wk.brush_from_dict({**table, "center": center.tolist(), "radius": 0.3, "scales": scales, "pins": PINS,
                                "pin_gradients": True})
    _, solution, _ = brush._solve_pins(INCOMPRESSIBLE, center=center, time=0.0)
    a, b = reference.coefficients(1.0, 0.5)
    eps, weights = reference.ladder(0.3, scales, 1.1)
    args = (center, np.array(PINS), eps, weights, a, b)
    pins = np.array(PINS)
    assert np.abs(_reference_field(solution, pins, *args)).max() < 1e-9
    for p in pins:
        assert np.abs(_reference_gradient(solution, p, *args)).max() < 1e-9
    tip = _reference_field(solution, center[None], *args)[0]
    if target is None:  # grab: the tip moves by Δ
        np.testing.assert_allclose(tip, table["displacement"], atol=1e-12)
    else:  # affine: the centre stays, its gradient is the brush's G
        np.testing.assert_allclose(tip, 0.0, atol=1e-12)
        np.testing.assert_allclose(_reference_gradient(solution, center, *args), target, atol=1e-9)
    # The Warp evaluation of the packed records agrees.
    assert np.abs(wk.displacement(brush, PINS, material=INCOMPRESSIBLE)).max() < 1e-9


def test_a_volume_change_at_poisson_one_half_is_named():
    brush = wk.brush_from_dict({"type": "kelvinlet.affine", "gradient": [[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]],
                                "center": [0, 0, 0], "radius": 0.3, "pins": PINS, "pin_gradients": True})
    with pytest.raises(wk.BrushError, match="incompressible"):
        wk.displacement(brush, [[0, 0, 0]], material=INCOMPRESSIBLE)


def test_singular_pin_system_names_the_closest_pins():
    brush = wk.KelvinletGrab(center=(0, 0, 0), radius=0.3, displacement=(0, 1.0, 0), pin_gradients=True,
                             pins=((0.5, 0, 0), (0.9, 0.2, 0), (0.5 + 3e-5, 0, 0)))
    with pytest.raises(wk.BrushError, match=r"singular.*pins 0 and 2 are 0\.0001 radii apart"):
        wk.displacement(brush, [[0, 0, 0]], material=MATERIAL)


def _with_singular_values(sigma, seed=0):
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(len(sigma), len(sigma))))
    v, _ = np.linalg.qr(rng.normal(size=(len(sigma), len(sigma))))
    return (u * sigma) @ v.T


@pytest.mark.parametrize("spread", [1e3, 1e10, 1e14])
@pytest.mark.parametrize("top", ["spread", "clustered"])
def test_large_systems_condition_number_is_estimated_within_a_few_per_cent(spread, top):
    size = pin_solver.EXACT_CONDITION_UP_TO + 50
    sigma = np.geomspace(1.0, 1.0 / spread, size)
    if top == "clustered":
        sigma[:5] = 1.0  # nearly equal largest and smallest singular values: power iteration's worst case
        sigma[-5:] = 1.0 / spread
    estimate, inverse = pin_solver.condition_number(_with_singular_values(sigma))
    assert inverse is not None
    # a lower bound by power iteration, but for the inverse's own rounding, about cond · 1e-16
    assert 0.9 * spread <= estimate <= spread * (1.0001 + 1e-15 * spread)


def test_a_large_exactly_singular_system_has_no_finite_condition():
    m = _with_singular_values(np.geomspace(1.0, 1e-3, pin_solver.EXACT_CONDITION_UP_TO + 10))
    m[:, 3] = m[:, 7]
    estimate, _ = pin_solver.condition_number(m)
    assert not estimate <= pin_solver.MAX_CONDITION


def _grid_pins(count, spacing):
    side = int(np.ceil(count ** (1 / 3)))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:count]
    return grid * spacing + 0.5


def test_a_large_pin_system_matches_the_exact_path(monkeypatch):
    # 210 pins: 633 unknowns, the estimated condition number and the solve from the inverse
    ladder = (np.array([0.2]), np.array([1.0]), MATERIAL.a, MATERIAL.b)
    pins = _grid_pins(210, 0.3)
    args = dict(center=np.zeros(3), pins=pins, gradients=False, load_kind="displacement",
                load=np.array([0.1, -0.05, 0.02]), ladder=ladder, radius=0.2)
    large = pin_solver.solve(**args)
    monkeypatch.setattr(pin_solver, "EXACT_CONDITION_UP_TO", 10_000)
    exact = pin_solver.solve(**args)
    scale = np.abs(exact.pin_forces).max()
    np.testing.assert_allclose(large.pin_forces, exact.pin_forces, atol=1e-12 * scale)
    np.testing.assert_allclose(large.force, exact.force, atol=1e-12 * np.abs(exact.force).max())
    assert large.residual < 1e-13


def test_a_large_pin_system_with_two_pins_too_close_is_refused_naming_them():
    ladder = (np.array([0.2]), np.array([1.0]), MATERIAL.a, MATERIAL.b)
    pins = _grid_pins(210, 0.3)
    pins[7] = pins[3] + [2e-5, 0, 0]  # 1e-4 radii: past the geometry check, singular with gradient rows
    with pytest.raises(wk.BrushError, match=r"singular.*pins 3 and 7 are 0\.0001 radii apart"):
        pin_solver.solve(center=np.zeros(3), pins=pins, gradients=True, load_kind="displacement",
                         load=np.array([0.1, 0, 0]), ladder=ladder, radius=0.2)


@pytest.mark.parametrize(("count", "gradients"), [(4_001, False), (1_001, True)])
def test_too_many_pins_are_refused_before_anything_is_built(count, gradients, monkeypatch):
    def no_geometry(*args, **kwargs):
        raise AssertionError("the pins were looked at")
    monkeypatch.setattr(pin_solver, "check_pin_geometry", no_geometry)
    ladder = (np.array([0.2]), np.array([1.0]), MATERIAL.a, MATERIAL.b)
    limit = "1,000" if gradients else "4,000"
    with pytest.raises(wk.BrushError, match=rf"{count:,} pins are too many: more than {limit} pins") as err:
        pin_solver.solve(center=np.zeros(3), pins=np.ones((count, 3)), gradients=gradients, load_kind="displacement",
                         load=np.array([0.1, 0, 0]), ladder=ladder, radius=0.2)
    assert err.value.key == "pins"


def test_a_pin_system_larger_than_the_memory_is_refused(monkeypatch):
    monkeypatch.setattr(pin_solver, "available_memory", lambda: 10**9)  # 1 GB: about 4,000 unknowns
    ladder = (np.array([0.2]), np.array([1.0]), MATERIAL.a, MATERIAL.b)
    with pytest.raises(wk.BrushError, match=r"1,500 pins are too many: about 1.22 GB to solve, 1 GB available.*"
                                            r"allowed: at most 1,360 pins"):
        pin_solver.solve(center=np.zeros(3), pins=_grid_pins(1_500, 0.3), gradients=False, load_kind="displacement",
                         load=np.array([0.1, 0, 0]), ladder=ladder, radius=0.2)
    pin_solver.check_pin_count(1_000, gradients=False)  # 0.54 GB: solved


def test_too_many_pins_in_a_scene_name_the_brush():
    pins = [[1.0 + 0.01 * i, 0.0, 0.0] for i in range(4_001)]
    d = {"mesh": [{"primitive": "box"}], "brush": [{"type": "kelvinlet.grab", "name": "tug", "center": [0, 0, 0],
                                                    "radius": 0.3, "displacement": [0, 1, 0], "pins": pins}]}
    with pytest.raises(wk.SceneError, match=r"brush 0 .'tug'.*4,001 pins are too many"):
        wk.Scene.from_dict(d)


def test_a_pins_from_region_with_too_many_pins_names_the_region(tmp_path):
    # 10,201 vertices 0.01 apart, thinned to 0.002 (half the radius): all pinned, past the 4,000 limit
    d = {"scene": {"frame_end": 3}, "mesh": [{"name": "sheet", "primitive": "plane", "resolution": [100, 100]}],
         "brush": [{"type": "kelvinlet.grab", "name": "tug", "center": [0, 0.5, 0], "radius": 0.004,
                    "displacement": [0, 0.001, 0], "pins_from": {"mesh": "sheet", "box": [[-1, -1, -1], [1, 1, 1]]}}]}
    scene = wk.Scene.from_dict(d)
    with pytest.raises(wk.SceneError, match=r"brush 0 .'tug'.*key 'pins_from'.*10,201 pins are too many.*thinned from "
                                            r"the region") as err:
        wk.bake(scene, writer=wk.WriterNull())
    assert "pins[" not in str(err.value)
