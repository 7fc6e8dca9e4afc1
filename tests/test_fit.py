"""Fitting brushes to a target: the differentiable kernels' gradients against central finite differences,
recovery of known brushes, markers, blend shapes, the ``fit`` subcommand and its round trip through ``bake``.

Targets are baked by ``wk.integrate`` (the production kernels, which share no code with
kernels/differentiable.py); gradients are checked against central differences in float64.
"""

import numpy as np
import pytest

import warp_kelvin as wk
from warp_kelvin.apps.cli import main
from warp_kelvin.kernels.differentiable import FitFamily
from warp_kelvin.sim.fitting import Layout, Model, _load_vector, _set_load
from warp_kelvin.sim.gradients import BrushArrays, BrushGeometry, DifferentiableBake

from .helpers import seed

MATERIAL = wk.Material(poisson_ratio=0.4)
LOAD_ARRAY = {FitFamily.GRAB: "vector", FitFamily.TWIST: "vector", FitFamily.SCALE: "scalar",
              FitFamily.PINCH: "matrix", FitFamily.AFFINE: "matrix"}


def _brush(family, rng, *, center, radius, scales=1, size=1.0):
    """A raw-load brush of ``family`` with a random load of about ``size`` × a tenth of the radius in effect."""
    common = dict(center=tuple(center), radius=radius, scales=scales, scale_ratio=1.3)
    load = rng.normal(size=(3, 3)) * 0.02 * size
    if family is FitFamily.GRAB:
        return wk.KelvinletGrab(force=tuple(rng.normal(size=3) * 0.05 * size), **common)
    if family is FitFamily.TWIST:
        return wk.KelvinletTwist(torque=tuple(rng.normal(size=3) * 0.02 * size), **common)
    if family is FitFamily.SCALE:
        return wk.KelvinletScale(strength=float(rng.normal() * 0.01 * size), **common)
    if family is FitFamily.PINCH:
        P = 0.5 * (load + load.T) - np.trace(load) / 3 * np.eye(3)
        return wk.KelvinletPinch(force_matrix=tuple(map(tuple, P)), **common)
    return wk.KelvinletAffine(force_matrix=tuple(map(tuple, load)), **common)


def _points(rng, n=40):
    return rng.uniform(-0.5, 0.5, size=(n, 3))


def _loss(bake, weights):
    return float(np.sum(weights * bake.forward().numpy()))


# -- the forward model is the bake ----------------------------------------------------------------------


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_differentiable_bake_matches_the_production_integrator(integrator):
    rng = np.random.default_rng(seed("forward", integrator))
    brushes = [_brush(f, rng, center=rng.uniform(-0.2, 0.2, 3), radius=0.3, scales=1 + k % 3, size=3.0)
               for k, f in enumerate(FitFamily)]
    pts = _points(rng, 100)
    geometry = [BrushGeometry.from_brush(b, MATERIAL) for b in brushes]
    for steps in (1, 8):
        bake = DifferentiableBake(BrushArrays(geometry, MATERIAL), pts, integrator=integrator, steps=steps)
        ref = wk.integrate(brushes, pts, material=MATERIAL, t0=0.0, t1=1.0, steps=steps, integrator=integrator)
        assert np.abs(ref - pts).max() > 0.02  # a real deformation
        np.testing.assert_allclose(bake.forward().numpy(), ref, rtol=0, atol=1e-14)
    field = DifferentiableBake(BrushArrays(geometry, MATERIAL), pts).field().numpy()
    np.testing.assert_allclose(field, wk.displacement(brushes, pts, material=MATERIAL), rtol=0, atol=1e-14)


def test_calibrated_affine_brushes_convert_to_their_raw_loads():
    rng = np.random.default_rng(seed("calibrated"))
    pts = _points(rng, 60)
    brushes = [wk.KelvinletTwist(center=(0.1, 0, 0), radius=0.3, axis=(0, 0, 1), angle=0.4, scales=2),
               wk.KelvinletScale(center=(0, 0.1, 0), radius=0.3, factor=0.1),
               wk.KelvinletPinch(center=(0, 0, 0.1), radius=0.3, matrix=((0.1, 0, 0), (0, -0.1, 0), (0, 0, 0)))]
    geometry = [BrushGeometry.from_brush(b, MATERIAL) for b in brushes]
    bake = DifferentiableBake(BrushArrays(geometry, MATERIAL), pts, steps=4)
    ref = wk.integrate(brushes, pts, material=MATERIAL, t0=0.0, t1=1.0, steps=4)
    np.testing.assert_allclose(bake.forward().numpy(), ref, rtol=0, atol=1e-14)


# -- gradients against central differences -----------------------------------------------------------------


def _central_differences(bake, array, weights):
    view = array.numpy().reshape(-1)
    out = np.zeros(view.size)
    for j in range(view.size):
        v0 = view[j]
        h = 1e-6 * max(1.0, abs(v0))
        view[j] = v0 + h
        plus = _loss(bake, weights)
        view[j] = v0 - h
        minus = _loss(bake, weights)
        view[j] = v0
        out[j] = (plus - minus) / (2 * h)
    return out


@pytest.mark.parametrize("steps", [1, 8])
@pytest.mark.parametrize("scales", [1, 2, 3])
@pytest.mark.parametrize("family", list(FitFamily), ids=lambda f: f.name.lower())
def test_gradient_matches_central_differences(family, scales, steps):
    """Every parameter of two brushes of ``family`` (centre, radius, raw load, a and b) through RK4."""
    rng = np.random.default_rng(seed("gradient", int(family), scales, steps))
    size = 4.0 * (1.0, 4.0, 15.0)[scales - 1]  # compounds cancel: stronger loads for a comparable deformation
    brushes = [_brush(family, rng, center=rng.uniform(-0.2, 0.2, 3), radius=r, scales=scales, size=size)
               for r in (0.25, 0.35)]
    pts = _points(rng)
    weights = rng.normal(size=pts.shape)
    params = BrushArrays([BrushGeometry.from_brush(b, MATERIAL) for b in brushes], MATERIAL)
    bake = DifferentiableBake(params, pts, integrator="rk4", steps=steps, checkpoint_every=3)
    assert np.abs(bake.forward().numpy() - pts).max() > 1e-3
    bake.backward(weights)
    grads = params.gradients()
    for name in ("center", "radius", LOAD_ARRAY[family], "a", "b"):
        fd = _central_differences(bake, params.differentiable()[name], weights)
        g = grads[name].reshape(-1)
        if family is FitFamily.TWIST and name == "b":  # t(r) = −a(…)(q × r) does not involve b
            assert not g.any() and not fd.any()
            continue
        assert np.abs(fd).max() > 0, name
        assert np.abs(g - fd).max() / np.abs(fd).max() <= 1e-5, name


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_poisson_ratio_gradient_through_a_and_b(integrator):
    rng = np.random.default_rng(seed("nu", integrator))
    brushes = [_brush(f, rng, center=rng.uniform(-0.2, 0.2, 3), radius=0.3, size=4.0) for f in FitFamily]
    pts = _points(rng)
    weights = rng.normal(size=pts.shape)

    def loss(nu, *, backward=False):
        material = wk.Material(poisson_ratio=nu)
        params = BrushArrays([BrushGeometry.from_brush(b, material) for b in brushes], material)
        bake = DifferentiableBake(params, pts, integrator=integrator, steps=8)
        value = _loss(bake, weights)
        if backward:
            bake.backward(weights)
            return params.gradients()["b"][0] * material.a / (4 * (1 - nu) ** 2)  # db/dν; a does not depend on ν
        return value

    nu, h = 0.3, 1e-6
    fd = (loss(nu + h) - loss(nu - h)) / (2 * h)
    assert abs(loss(nu, backward=True) - fd) <= 1e-5 * abs(fd)


def test_checkpoints_do_not_change_the_gradient():
    rng = np.random.default_rng(seed("checkpoints"))
    brushes = [_brush(f, rng, center=rng.uniform(-0.2, 0.2, 3), radius=0.3, size=4.0) for f in FitFamily]
    pts = _points(rng)
    weights = rng.normal(size=pts.shape)
    results = []
    for every in (1, 3, 8):
        params = BrushArrays([BrushGeometry.from_brush(b, MATERIAL) for b in brushes], MATERIAL)
        bake = DifferentiableBake(params, pts, steps=8, checkpoint_every=every)
        bake.forward()
        assert len(bake.checkpoints) == -(-8 // every)
        at_rest = bake.backward(weights)
        results.append((at_rest, params.gradients()))
    for at_rest, grads in results[1:]:
        np.testing.assert_array_equal(at_rest, results[0][0])
        for name, g in grads.items():
            np.testing.assert_array_equal(g, results[0][1][name])


def test_jacobian_of_the_fit_parameters_matches_central_differences():
    """The Jacobian from per-vertex parameter replicas (three backward passes), in the fit's θ."""
    rng = np.random.default_rng(seed("jacobian"))
    brushes = [_brush(f, rng, center=rng.uniform(-0.2, 0.2, 3), radius=0.3, scales=2, size=4.0) for f in FitFamily]
    pts = _points(rng, 30)
    weights = rng.normal(size=pts.shape)
    geometry = [BrushGeometry.from_brush(b, MATERIAL) for b in brushes]
    layout = Layout(geometry)
    x, J = Model(pts, material=MATERIAL, integrator="rk4", steps=4).jacobian(geometry, layout)
    theta = layout.pack(geometry)
    model = Model(pts, material=MATERIAL, integrator="rk4", steps=4)
    for j in rng.choice(layout.size, 12, replace=False):
        e = np.zeros(layout.size)
        e[j] = 1e-6
        fd = (model.evaluate(layout.unpack(theta + e)) - model.evaluate(layout.unpack(theta - e))) / 2e-6
        np.testing.assert_allclose(weights.reshape(-1) @ J[:, j], np.sum(weights * fd), rtol=1e-6, atol=1e-9)


# -- recovery of known brushes -------------------------------------------------------------------------------


def _perturbed(brush, rng):
    g = BrushGeometry.from_brush(brush, MATERIAL)
    g.center = g.center + rng.normal(0, 0.02, 3)
    g.radius *= 1 + 0.05 * rng.normal()
    load = _load_vector(g)
    _set_load(g, load * (1 + 0.1 * rng.normal(size=load.shape)))
    return g.to_brush()


def _parameter_error(fitted, truth):
    g, t = BrushGeometry.from_brush(fitted, MATERIAL), BrushGeometry.from_brush(truth, MATERIAL)
    load = np.abs(_load_vector(g) - _load_vector(t)).max() / np.abs(_load_vector(t)).max()
    return max(np.abs(g.center - t.center).max() / t.radius, abs(g.radius - t.radius) / t.radius, load)


@pytest.mark.parametrize("count", [2, 5, 8])
def test_recovers_known_brushes_from_perturbed_guesses(count):
    rng = np.random.default_rng(seed("recovery", count))
    families = [list(FitFamily)[k % 5] for k in rng.permutation(count)]
    truth = [_brush(f, rng, center=rng.uniform(-0.35, 0.35, 3), radius=rng.uniform(0.25, 0.4),
                    scales=1 + k % 3, size=2.0) for k, f in enumerate(families)]
    pts = rng.uniform(-0.6, 0.6, size=(400, 3))
    target = wk.integrate(truth, pts, material=MATERIAL, t0=0.0, t1=1.0, steps=4)
    start = [_perturbed(b, rng) for b in truth]
    result = wk.fit(pts, target, brushes=start, count=count, material=MATERIAL, steps=4, max_iterations=60)
    assert result.max_error <= 1e-8
    for fitted, known in zip(result.brushes, truth):
        assert type(fitted) is type(known) and fitted.scales == known.scales
        assert _parameter_error(fitted, known) <= 1e-6
    assert result.history[0] > 1e3 * result.history[-1]


def test_greedy_placement_finds_two_brushes():
    rng = np.random.default_rng(seed("greedy"))
    truth = [wk.KelvinletTwist(center=(0.3, 0.2, 0.0), radius=0.35, torque=(0.02, 0.05, 0.0)),
             wk.KelvinletGrab(center=(-0.3, 0.0, 0.2), radius=0.3, force=(0.0, 0.06, 0.02))]
    pts = rng.uniform(-0.6, 0.6, size=(500, 3))
    target = wk.integrate(truth, pts, material=MATERIAL, t0=0.0, t1=1.0, steps=2)
    result = wk.fit(pts, target, count=2, types=("grab", "twist"), material=MATERIAL, steps=2, max_iterations=40)
    assert result.max_error <= 1e-8
    found = sorted(result.brushes, key=lambda b: b.type)
    for fitted, known in zip(found, sorted(truth, key=lambda b: b.type)):
        assert _parameter_error(fitted, known) <= 1e-6


def test_markers_fit_the_whole_shape():
    """A target known only at 80 vertices: the fitted brush moves every vertex like the true one."""
    rng = np.random.default_rng(seed("markers"))
    truth = [wk.KelvinletPinch(center=(0.0, 0.1, 0.0), radius=0.4,
                               force_matrix=((0.03, 0.01, 0.0), (0.01, -0.02, 0.0), (0.0, 0.0, -0.01)))]
    pts = rng.uniform(-0.6, 0.6, size=(600, 3))
    target = wk.integrate(truth, pts, material=MATERIAL, t0=0.0, t1=1.0, steps=2)
    markers = rng.choice(len(pts), 80, replace=False)
    start = [_perturbed(truth[0], rng)]
    result = wk.fit(pts, target[markers], markers=markers, brushes=start, material=MATERIAL, steps=2,
                    max_iterations=40)
    assert result.points.shape == (80, 3) and result.max_error <= 1e-8
    everywhere = wk.integrate(result.brushes, pts, material=MATERIAL, t0=0.0, t1=1.0, steps=2)
    assert np.abs(everywhere - target).max() <= 1e-8 * np.linalg.norm(np.ptp(target, axis=0))


# -- bad inputs -------------------------------------------------------------------------------------------------


def _bad_inputs():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, size=(50, 3))
    nan = pts.copy()
    nan[7, 1] = np.nan
    return pts, {
        "vertex count": (dict(target=pts[:40]), "vertex count differs"),
        "NaN target": (dict(target=nan), "NaN"),
        "no overlap": (dict(target=pts + 10.0), "does not overlap"),
        "marker out of range": (dict(target=pts[:2], markers=np.array([3, 50])), "out of range"),
        "duplicate marker": (dict(target=pts[:2], markers=np.array([3, 3])), "twice"),
        "unknown type": (dict(target=pts, types=("grab", "smudge")), "unknown brush type"),
    }


@pytest.mark.parametrize("case", list(_bad_inputs()[1]))
def test_bad_inputs_are_scene_errors(case):
    pts, cases = _bad_inputs()
    kwargs, message = cases[case]
    with pytest.raises(wk.SceneError, match=message):
        wk.fit(pts, **kwargs)


# -- the command line ----------------------------------------------------------------------------------------


def _write_obj(path, points, faces):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(points, dtype=float).tolist()]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")


def _sphere():
    from warp_kelvin.scene.primitives import PRIMITIVES

    builder, _ = PRIMITIVES["icosphere"]
    points, counts, indices = builder(radius=0.5, subdivisions=2)
    return np.asarray(points, np.float64), np.asarray(indices).reshape(-1, 3)


TRUTH = [wk.KelvinletTwist(center=(0.2, 0.3, 0.0), radius=0.3, torque=(0.02, 0.06, 0.0)),
         wk.KelvinletGrab(center=(-0.3, 0.0, 0.3), radius=0.3, force=(0.0, 0.12, 0.06))]


def _baked_points(usd, prim, frame):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(usd))
    return np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath(prim)).GetPointsAttr().Get(frame),
                      dtype=np.float64)


def test_fit_command_writes_a_scene_that_bakes_to_the_target(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    points, faces = _sphere()
    target = wk.integrate(TRUTH, points, material=wk.Material(), t0=0.0, t1=1.0, steps=4)
    _write_obj(tmp_path / "rest.obj", points, faces)
    _write_obj(tmp_path / "target.obj", target, faces)
    assert main(["fit", "rest.obj", "target.obj", "-o", "out/fitted.toml", "--count", "2"]) == 2  # no folder
    assert "the output's folder does not exist" in capsys.readouterr().err and not (tmp_path / "out").exists()
    (tmp_path / "out").mkdir()
    assert main(["fit", "rest.obj", "target.obj", "-o", "out/fitted.toml", "--count", "2",
                 "--types", "grab,twist"]) == 0
    captured = capsys.readouterr()
    assert "residual max" in captured.out and "RMS" in captured.out
    lines = [line for line in captured.err.splitlines() if line.startswith("iteration ")]
    assert lines and lines[-1].split()[1].split("/")[0] == lines[-1].split("/")[1]  # plain lines in a pipe
    scene = wk.load_scene(tmp_path / "out" / "fitted.toml")
    assert len(scene.brushes) == 2
    assert main(["bake", "out/fitted.toml", "-o", "fitted.usdc", "--quiet"]) == 0
    baked = _baked_points(tmp_path / "fitted.usdc", "/World/rest", 1)
    scale = np.linalg.norm(np.ptp(target, axis=0))
    assert np.abs(baked - target).max() <= 1e-6 * scale  # float32 USD points
    assert np.abs(points - target).max() > 0.02 * scale


def _write_blend_shape(path, points, faces, offsets, indices):
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    mesh = UsdGeom.Mesh.Define(stage, "/Head")
    mesh.CreatePointsAttr(points.tolist())
    mesh.CreateFaceVertexCountsAttr([3] * len(faces))
    mesh.CreateFaceVertexIndicesAttr(faces.reshape(-1).tolist())
    shape = UsdSkel.BlendShape.Define(stage, "/Head/smile")
    shape.CreateOffsetsAttr(offsets.tolist())
    shape.CreatePointIndicesAttr(indices.tolist())
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateBlendShapesAttr(["smile"])
    binding.CreateBlendShapeTargetsRel().SetTargets(["/Head/smile"])
    stage.Save()


def test_fit_command_reads_a_usd_blend_shape(tmp_path, capsys, monkeypatch):
    pytest.importorskip("pxr")
    monkeypatch.chdir(tmp_path)
    points, faces = _sphere()
    target = wk.integrate(TRUTH[:1], points, material=wk.Material(), t0=0.0, t1=1.0, steps=4)
    moved = np.flatnonzero(np.linalg.norm(target - points, axis=1) > 1e-12)
    assert 0 < len(moved) <= len(points)
    _write_blend_shape(tmp_path / "head.usda", points, faces, (target - points)[moved], moved)
    assert main(["fit", "head.usda", "--count", "1", "--types", "twist", "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    assert main(["bake", "fitted.toml", "-o", "fitted.usdc", "--quiet"]) == 0
    baked = _baked_points(tmp_path / "fitted.usdc", "/World/head", 1)
    assert np.abs(baked - target).max() <= 1e-6 * np.linalg.norm(np.ptp(target, axis=0))


REASONS = {"vertex count": "vertex count differs", "NaN target": "NaN", "no overlap": "does not overlap",
           "marker out of range": "out of range", "far target": "moves a vertex by", "huge marker": "'--markers'",
           "count": "'--count' = 100000", "steps": "'--steps' = 10000000", "blend shape of an OBJ": "'--blend-shape'"}


@pytest.mark.parametrize("case", list(REASONS))
def test_fit_command_bad_input_exits_2_with_one_message(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    points, faces = _sphere()
    _write_obj(tmp_path / "rest.obj", points, faces)
    argv = ["fit", "rest.obj", "target.obj"]
    if case == "vertex count":
        _write_obj(tmp_path / "target.obj", points[:-1], [f for f in faces if f.max() < len(points) - 1])
    elif case == "no overlap":
        _write_obj(tmp_path / "target.obj", points + 5.0, faces)
    else:
        _write_obj(tmp_path / "target.obj", points, faces)
    if case == "NaN target":
        (tmp_path / "markers.txt").write_text("0 nan 0 0\n1 0 0 0\n")
        argv = ["fit", "rest.obj", "--markers", "markers.txt"]
    if case == "marker out of range":
        (tmp_path / "markers.txt").write_text(f"3\n{len(points)}\n")
        argv += ["--markers", "markers.txt"]
    if case == "far target":  # overlapping the rest's box, but scaled 1e10: LAPACK hung on it, deaf to signals
        _write_obj(tmp_path / "target.obj", (points + 0.01) * 1e10, faces)
    if case == "huge marker":
        (tmp_path / "markers.txt").write_text("99999999999999999999999999 0 0 0\n")
        argv = ["fit", "rest.obj", "--markers", "markers.txt"]
    if case == "count":
        argv += ["--count", "100000"]
    if case == "steps":
        argv += ["--steps", "10000000"]
    if case == "blend shape of an OBJ":
        argv += ["--blend-shape", "smile"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("warp-kelvin: error:"), err
    assert REASONS[case] in err, err
    assert not (tmp_path / "fitted.toml").exists()


def test_fit_command_reads_an_animated_target_at_the_frame_asked(tmp_path, capsys, monkeypatch):
    # a bake as the target: its points are time samples, the first of them the rest shape
    pytest.importorskip("pxr")
    monkeypatch.chdir(tmp_path)
    points, faces = _sphere()
    _write_obj(tmp_path / "rest.obj", points, faces)
    (tmp_path / "shot.toml").write_text(
        '[scene]\nframe_end = 6\n[[mesh]]\npath = "rest.obj"\n'
        '[[brush]]\ntype = "kelvinlet.grab"\ncenter = [0.3, 0.2, 0.0]\nradius = 0.3\ndisplacement = [0, 0.1, 0]\n')
    assert main(["bake", "shot.toml", "-o", "shot.usdc", "--quiet"]) == 0
    assert main(["fit", "rest.obj", "shot.usdc", "--count", "1", "--types", "grab"]) == 2
    err = capsys.readouterr().err
    assert "TARGET's points are animated (6 time samples, time codes 1–6): choose the pose to fit with --frame" in err
    assert main(["fit", "rest.obj", "shot.usdc", "--frame", "1"]) == 2  # the rest pose
    assert "TARGET is the rest shape itself: there is nothing to fit" in capsys.readouterr().err
    assert main(["fit", "rest.obj", "shot.usdc", "--frame", "7"]) == 2
    assert "--frame" in capsys.readouterr().err and not (tmp_path / "fitted.toml").exists()
    assert main(["fit", "rest.obj", "shot.usdc", "--frame", "6", "--count", "1", "--types", "grab", "--quiet"]) == 0
    assert main(["bake", "fitted.toml", "-o", "fitted.usdc", "--quiet"]) == 0
    target = _baked_points(tmp_path / "shot.usdc", "/World/rest", 6)
    baked = _baked_points(tmp_path / "fitted.usdc", "/World/rest", 1)
    scale = np.linalg.norm(np.ptp(target, axis=0))
    assert np.abs(baked - target).max() <= 0.05 * np.abs(target - points).max()  # one grab fitted to one grab
    assert np.abs(target - points).max() > 0.01 * scale


def test_fit_command_refuses_a_target_that_is_the_rest_shape(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    points, faces = _sphere()
    _write_obj(tmp_path / "rest.obj", points, faces)
    _write_obj(tmp_path / "target.obj", points, faces)
    assert main(["fit", "rest.obj", "target.obj"]) == 2
    assert "TARGET is the rest shape itself" in capsys.readouterr().err
    assert main(["fit", "rest.obj", "target.obj", "--frame", "3"]) == 2  # a still target has no frames
    assert "TARGET's points are not animated" in capsys.readouterr().err
    assert not (tmp_path / "fitted.toml").exists()


def test_fit_command_with_a_non_usd_rest_and_no_target_says_what_to_give(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    points, faces = _sphere()
    _write_obj(tmp_path / "rest.obj", points, faces)
    assert main(["fit", "rest.obj"]) == 2
    err = capsys.readouterr().err
    assert "not a USD file, so it holds no blend shape to fit" in err and "a TARGET mesh, --markers FILE" in err
    assert "the USD file" not in err


def test_fit_command_reads_a_blend_shape_under_a_skel_root_without_a_skeleton(tmp_path, monkeypatch):
    from pxr import Sdf, Usd, UsdSkel

    monkeypatch.chdir(tmp_path)
    points, faces = _sphere()
    target = wk.integrate(TRUTH[:1], points, material=wk.Material(), t0=0.0, t1=1.0, steps=4)
    _write_blend_shape(tmp_path / "head.usda", points, faces, target - points, np.arange(len(points)))
    stage = Usd.Stage.Open(str(tmp_path / "head.usda"))  # the mesh under a SkelRoot, and no Skeleton
    UsdSkel.Root.Define(stage, "/Rig")
    edit = Sdf.BatchNamespaceEdit()
    edit.Add("/Head", "/Rig/Head")
    assert stage.GetRootLayer().Apply(edit)
    UsdSkel.BindingAPI(stage.GetPrimAtPath("/Rig/Head")).GetBlendShapeTargetsRel().SetTargets(["/Rig/Head/smile"])
    stage.GetRootLayer().Save()
    assert main(["fit", "head.usda", "--count", "1", "--types", "twist", "--quiet"]) == 0
    assert main(["bake", "fitted.toml", "-o", "fitted.usdc", "--quiet"]) == 0
    baked = _baked_points(tmp_path / "fitted.usdc", "/World/head", 1)
    assert np.abs(baked - target).max() <= 1e-6 * np.linalg.norm(np.ptp(target, axis=0))


def test_a_brush_at_the_minimum_radius_packs_finite(recwarn):
    from warp_kelvin.sim.fitting import BrushGeometry, Layout

    g = BrushGeometry.from_brush(wk.KelvinletGrab(center=(0, 0, 0), radius=0.1, force=(0, 1, 0)), wk.Material())
    theta = Layout([g], min_radius=0.1).pack([g])
    assert np.isfinite(theta).all() and not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_fit_command_fits_a_single_marker(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    points, faces = _sphere()
    _write_obj(tmp_path / "rest.obj", points, faces)
    tip = (points[3] + [0.0, 0.05, 0.0]).tolist()  # pulled out of the rest's box: fine for a marker
    (tmp_path / "m1.txt").write_text(f"3 {tip[0]!r} {tip[1]!r} {tip[2]!r}\n")
    assert main(["fit", "rest.obj", "--markers", "m1.txt", "--count", "1", "--types", "grab"]) == 0
    out = capsys.readouterr().out
    residual = float(out.split("residual max ")[1].split(" %")[0])
    assert residual < 1.0  # per cent of the rest shape's diagonal (a single marker's box has none)
