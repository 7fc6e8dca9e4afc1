"""Pipeline options of the USD output, read back with pxr: the rest primvar, the displacement primvar,
``--no-normals`` and the frame step of ``--frames A:B:S`` (the stage's range, the estimate, the farm)."""

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

import warp_kelvin as wk
from warp_kelvin.apps.cli import main
from warp_kelvin.apps.farm import Shot, bake_shot, up_to_date
from warp_kelvin.io.bake import parse_frames
from warp_kelvin.scene.limits import estimate

from .helpers import open_stage, stage_points, write_scene
from .test_bad_input import assert_refused, base_scene, prepare

TWIST = {"type": "kelvinlet.twist", "center": [0.2, 0.0, 0.0], "radius": 0.2, "axis": [1.0, 0.0, 0.0],
         "angle": 1.0, "start": 0.0, "duration": 0.2}


def box_scene(frame_end=6, name="bar"):
    return {"scene": {"name": name, "fps": 24.0, "frame_start": 1, "frame_end": frame_end, "substeps": 2},
            "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.3, 0.3], "resolution": [8, 2, 2]}],
            "material": {"poisson_ratio": 0.4}, "brush": [dict(TWIST)]}


def make_source(path):
    """A USD mesh with authored vertex normals under a translated, scaled and rotated Xform."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Y")
    root = UsdGeom.Xform.Define(stage, "/Asset")
    root.AddTranslateOp().Set(Gf.Vec3d(0.5, 0.1, 0.0))
    root.AddRotateZOp().Set(30.0)
    root.AddScaleOp().Set(Gf.Vec3f(2.0, 2.0, 2.0))
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Asset/Thing")
    pts = [(0, 0, 0), (0.2, 0, 0), (0.2, 0.2, 0), (0, 0.2, 0), (0.3, 0.1, 0), (0.25, 0.3, 0), (0.1, 0.35, 0.05)]
    mesh.CreatePointsAttr(pts)
    mesh.CreateFaceVertexCountsAttr([4, 5])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 1, 4, 5, 6, 2])
    mesh.CreateNormalsAttr([(0, 0, 1)] * 7)
    mesh.SetNormalsInterpolation("vertex")
    stage.Save()
    return path, np.array(pts, dtype=np.float64)


def usd_scene(source):
    grab = {"type": "kelvinlet.grab", "center": [0.7, 0.4, 0.0], "radius": 0.4, "displacement": [0.0, 0.0, 0.1],
            "duration": 0.1}
    return {"scene": {"fps": 24.0, "frame_start": 1, "frame_end": 4, "substeps": 2},
            "mesh": [{"name": "thing", "path": str(source), "prim": "/Asset/Thing"}],
            "material": {"poisson_ratio": 0.4}, "brush": [grab]}


def opened(file, prim_path):
    """(stage, UsdGeom.Mesh at prim_path): keep the stage, a prim is invalid once its stage is gone."""
    stage = open_stage(file)
    return stage, UsdGeom.Mesh(stage.GetPrimAtPath(prim_path))


# -- (a) primvars:rest ----------------------------------------------------------------------------------------


def test_rest_primvar_is_written_by_default_once_in_world_space(tmp_path):
    scene = wk.Scene.from_dict(box_scene())
    wk.bake(scene, tmp_path / "out.usdc")
    _stage, mesh = opened(tmp_path / "out.usdc", "/World/bar")
    primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("rest")
    assert primvar and primvar.GetInterpolation() == UsdGeom.Tokens.vertex
    assert primvar.GetTypeName() == Sdf.ValueTypeNames.Point3fArray
    assert primvar.GetAttr().GetNumTimeSamples() == 0 and primvar.GetAttr().HasAuthoredValue()  # a default value
    np.testing.assert_array_equal(np.asarray(primvar.Get()), scene.rest_points().astype(np.float32))


def test_no_rest_writes_none(tmp_path):
    path = write_scene(tmp_path / "s.toml", box_scene())
    assert main(["bake", str(path), "-o", str(tmp_path / "out.usdc"), "--no-rest", "--quiet"]) == 0
    _stage, mesh = opened(tmp_path / "out.usdc", "/World/bar")
    assert mesh.GetPrim().IsValid() and not mesh.GetPrim().HasAttribute("primvars:rest")


def test_rest_primvar_of_an_overlay_is_in_the_prims_local_space(tmp_path):
    source, local = make_source(tmp_path / "src.usda")
    scene = wk.Scene.from_dict(usd_scene(source))
    wk.bake(scene, tmp_path / "world.usdc")
    wk.bake(scene, tmp_path / "overlay.usda", overlay=True)
    _stage, mesh = opened(tmp_path / "world.usdc", "/World/thing")
    world = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("rest")
    np.testing.assert_allclose(np.asarray(world.Get()), scene.rest_points(), atol=1e-6)
    _composed, mesh = opened(tmp_path / "overlay.usda", "/Asset/Thing")
    rest = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("rest")
    assert rest.GetInterpolation() == UsdGeom.Tokens.vertex and rest.GetAttr().GetNumTimeSamples() == 0
    np.testing.assert_allclose(np.asarray(rest.Get()), local, atol=1e-6)  # the source's own points
    assert not np.allclose(local, scene.rest_points(), atol=1e-2)  # the transform is not the identity


# -- (b) primvars:displacement --------------------------------------------------------------------------------


def test_displacement_primvar_is_the_magnitude_of_x_minus_X_every_frame(tmp_path):
    scene = wk.Scene.from_dict(box_scene())
    path = write_scene(tmp_path / "s.toml", box_scene())
    assert main(["bake", str(path), "-o", str(tmp_path / "out.usdc"), "--displacement-primvar", "--quiet"]) == 0
    _stage, mesh = opened(tmp_path / "out.usdc", "/World/bar")
    primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displacement")
    assert primvar.GetInterpolation() == UsdGeom.Tokens.vertex
    assert primvar.GetTypeName() == Sdf.ValueTypeNames.FloatArray
    assert primvar.GetAttr().GetTimeSamples() == list(range(1, 7))
    rest = scene.rest_points()
    largest = 0.0
    for frame, _, points in wk.simulate(scene):
        expected = np.linalg.norm(points - rest, axis=1)
        np.testing.assert_allclose(np.asarray(primvar.Get(frame)), expected, rtol=0, atol=1e-6)
        largest = max(largest, expected.max())
    assert largest > 0.01  # the twist moves the bar


def test_displacement_primvar_is_off_by_default_and_in_local_space_for_an_overlay(tmp_path):
    source, local = make_source(tmp_path / "src.usda")
    scene = wk.Scene.from_dict(usd_scene(source))
    wk.bake(scene, tmp_path / "plain.usdc")
    _plain, mesh = opened(tmp_path / "plain.usdc", "/World/thing")
    assert mesh.GetPrim().IsValid() and not mesh.GetPrim().HasAttribute("primvars:displacement")
    wk.bake(scene, tmp_path / "overlay.usda", overlay=True, displacement_primvar=True)
    composed, mesh = opened(tmp_path / "overlay.usda", "/Asset/Thing")
    primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displacement")
    for frame in (1, 4):
        expected = np.linalg.norm(stage_points(composed, "/Asset/Thing", frame) - local, axis=1)
        np.testing.assert_allclose(np.asarray(primvar.Get(frame)), expected, atol=1e-6)
    assert np.asarray(primvar.Get(4)).max() > 0.01


# -- (c) --no-normals ---------------------------------------------------------------------------------------------


def test_no_normals_writes_none_even_where_the_source_had_them(tmp_path):
    source, _ = make_source(tmp_path / "src.usda")
    scene = wk.Scene.from_dict(usd_scene(source))
    assert scene.meshes[0].has_normals
    wk.bake(scene, tmp_path / "with.usdc")
    _with, mesh = opened(tmp_path / "with.usdc", "/World/thing")
    assert mesh.GetNormalsAttr().GetNumTimeSamples() == 4
    path = write_scene(tmp_path / "s.toml", usd_scene(source))
    assert main(["bake", str(path), "-o", str(tmp_path / "without.usdc"), "--no-normals", "--quiet"]) == 0
    _without, mesh = opened(tmp_path / "without.usdc", "/World/thing")
    prim = mesh.GetPrim()
    assert prim.IsValid() and not mesh.GetNormalsAttr().HasAuthoredValue()  # a schema attribute, never authored
    assert not prim.HasAttribute("primvars:normals")


def test_no_normals_overlay_blocks_the_sources_normals(tmp_path):
    source, _ = make_source(tmp_path / "src.usda")
    wk.bake(wk.Scene.from_dict(usd_scene(source)), tmp_path / "overlay.usda", overlay=True, normals=False)
    _stage, mesh = opened(tmp_path / "overlay.usda", "/Asset/Thing")
    normals = mesh.GetNormalsAttr()
    assert normals.GetNumTimeSamples() == 0 and normals.Get(2) is None  # the rest pose's normals don't show


# -- (d) the frame step -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "written"), [("1:6:2", [1, 3, 5]), ("2:6:3", [2, 5]), ("1:6:5", [1, 6]),
                                               ("3:3:4", [3]), ("1:6:1", [1, 2, 3, 4, 5, 6])])
def test_a_stepped_bake_writes_every_sth_frame_of_the_full_simulation(tmp_path, text, written):
    path = write_scene(tmp_path / "s.toml", box_scene())
    assert main(["bake", str(path), "-o", str(tmp_path / "full.usdc"), "--quiet", "--displacement-primvar"]) == 0
    assert main(["bake", str(path), "-o", str(tmp_path / "step.usdc"), "--frames", text, "--quiet",
                 "--displacement-primvar", "--velocities"]) == 0
    stage, mesh = opened(tmp_path / "step.usdc", "/World/bar")
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (written[0], written[-1])
    for attr in (mesh.GetPointsAttr(), mesh.GetExtentAttr(), mesh.GetVelocitiesAttr(),
                 UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displacement").GetAttr()):
        assert attr.GetTimeSamples() == written, attr.GetName()
    full = open_stage(tmp_path / "full.usdc")
    for frame in written:  # the simulation ran every frame from frame_start: the same points, bit for bit
        np.testing.assert_array_equal(stage_points(stage, "/World/bar", frame), stage_points(full, "/World/bar", frame))


def test_the_api_takes_a_stepped_range_and_reports_its_step(tmp_path, capsys):
    scene = wk.Scene.from_dict(box_scene())
    summary = wk.bake(scene, tmp_path / "out.usdc", frames=range(2, 7, 2))
    assert summary["frames"] == [2, 6] and summary["step"] == 2
    _stage, mesh = opened(tmp_path / "out.usdc", "/World/bar")
    assert mesh.GetPointsAttr().GetTimeSamples() == [2, 4, 6]
    assert parse_frames("1:6:2", scene) == range(1, 6, 2) and parse_frames("2:5", scene) == range(2, 6)
    path = write_scene(tmp_path / "s.toml", box_scene())
    assert main(["bake", str(path), "-o", str(tmp_path / "cli.usdc"), "--frames", "1:6:2"]) == 0
    assert "frames 1–5 every 2" in capsys.readouterr().out


def test_a_stepped_estimate_simulates_to_the_last_written_frame_and_writes_only_those():
    scene = wk.Scene.from_dict(box_scene(frame_end=100))
    full, stepped = estimate(scene, range(1, 101)), estimate(scene, range(1, 98, 4))  # 1, 5, …, 97: 25 frames
    assert (full["frames"], stepped["frames"]) == (100, 97)
    assert stepped["steps"] == 96 * 2
    topology = estimate(scene, range(1, 1))["output_bytes"]  # nothing written but the topology and rest
    assert stepped["output_bytes"] - topology == pytest.approx((full["output_bytes"] - topology) / 4, rel=1e-9)
    assert (estimate(scene, range(1, 101), displacement=True)["output_bytes"] > full["output_bytes"]
            > estimate(scene, range(1, 101), rest=False)["output_bytes"])


def test_the_farm_rebakes_a_stepped_bake_even_with_the_scenes_first_and_last_frames(tmp_path):
    path = write_scene(tmp_path / "shot.toml", box_scene(frame_end=7, name="shot"))
    scene = wk.load_scene(path)
    out = tmp_path / "farm"
    out.mkdir()
    wk.bake(scene, out / "shot.usdc", frames=parse_frames("1:7:2", scene))  # frames 1, 3, 5, 7
    stage = open_stage(out / "shot.usdc")
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1, 7)  # the time range alone would pass
    assert not up_to_date(out / "shot.usdc", scene)
    shot = Shot("shot", str(path))
    assert bake_shot(shot, out, force=False)["status"] == "baked"
    assert up_to_date(out / "shot.usdc", scene)
    assert bake_shot(shot, out, force=False)["status"] == "skipped"


@pytest.mark.parametrize(("options", "current"), [({}, True), ({"displacement_primvar": True}, True),
                                                   ({"velocities": True}, True), ({"rest": False}, False)])
def test_the_farm_checks_the_rest_primvar_and_the_optional_samples(tmp_path, options, current):
    scene = wk.load_scene(write_scene(tmp_path / "shot.toml", box_scene(name="shot")))
    wk.bake(scene, tmp_path / "shot.usdc", **options)
    assert up_to_date(tmp_path / "shot.usdc", scene) is current
    if current:  # the extra samples are in the digest too: a changed value is caught
        layer = Sdf.Layer.FindOrOpen(str(tmp_path / "shot.usdc"))
        name = "primvars:displacement" if "displacement_primvar" in options else "primvars:rest"
        attr = layer.GetAttributeAtPath(f"/World/bar.{name}")
        if name == "primvars:rest":
            attr.default = Vt.Vec3fArray.FromNumpy(np.asarray(attr.default, np.float32) + np.float32(1e-3))
        else:
            layer.SetTimeSample(attr.path, 3, Vt.FloatArray.FromNumpy(
                np.asarray(layer.QueryTimeSample(attr.path, 3), np.float32) + np.float32(1e-3)))
        layer.Save()
        assert not up_to_date(tmp_path / "shot.usdc", scene)


def test_the_farm_rebakes_a_no_normals_bake_of_a_source_with_normals(tmp_path):
    source, _ = make_source(tmp_path / "src.usda")
    scene = wk.Scene.from_dict(usd_scene(source))
    wk.bake(scene, tmp_path / "with.usdc")
    wk.bake(scene, tmp_path / "without.usdc", normals=False)
    assert up_to_date(tmp_path / "with.usdc", scene) and not up_to_date(tmp_path / "without.usdc", scene)


# -- bad values -------------------------------------------------------------------------------------------------

BAD_STEPS = {
    "step 0": ("1:3:0", ["--frames", "step must be at least 1"]),
    "negative step": ("1:3:-2", ["--frames", "step must be at least 1"]),
    "float step": ("1:3:1.5", ["--frames", "integer", "'1:3:1.5'"]),
    "word step": ("1:3:two", ["--frames", "integer"]),
    "empty step": ("1:3:", ["--frames", "integer"]),
    "four parts": ("1:2:3:4", ["--frames", "A:B:S"]),
    "stepped outside": ("1:9:2", ["--frames", "outside", "1 ≤ A ≤ B ≤ 3"]),
}


@pytest.mark.parametrize("case", list(BAD_STEPS))
def test_bad_frame_steps_exit_2_with_one_message(case, tmp_path, capsys):
    text, fragments = BAD_STEPS[case]
    path = prepare(tmp_path, base_scene())
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc", "--frames", text], fragments)


@pytest.mark.parametrize("frames", [range(1, 3, -1), range(2, 2), range(0, 3), range(1, 9, 2), [1, 2]])
def test_bad_frame_ranges_in_the_api_are_scene_errors(tmp_path, frames):
    scene = wk.Scene.from_dict(base_scene())
    with pytest.raises(wk.SceneError, match="frames"):
        wk.bake(scene, tmp_path / "out.usdc", frames=frames)
    assert not (tmp_path / "out.usdc").exists()


def test_usd_options_with_a_writer_are_refused(tmp_path):
    scene = wk.Scene.from_dict(base_scene())
    with pytest.raises(wk.SceneError, match="give them to the writer"):
        wk.bake(scene, writer=wk.WriterNull(), normals=False)
