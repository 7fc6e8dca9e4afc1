"""Where the USD output puts things: ``--keep-paths`` (meshes at their source prim paths) and
``--overlay-source`` (how an overlay sublayers its source: relative, absolute or a copy), read back with pxr."""

import filecmp
import os
import shutil

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade

import warp_kelvin as wk
from warp_kelvin.apps.cli import main

from .helpers import open_stage, stage_points, write_scene
from .test_bad_input import assert_refused, listing
from .test_pipeline_options import make_source, usd_scene

GRAB = {"type": "kelvinlet.grab", "center": [1.1, 0.1, 0.0], "radius": 0.3, "displacement": [0.0, 0.0, 0.05],
        "duration": 0.1}
BAR = {"name": "bar", "primitive": "box", "size": [0.4, 0.2, 0.2], "resolution": [2, 1, 1]}
BODY = {"name": "body", "path": "asset.usda", "prim": "/Root/Geo/body"}


def make_asset(path, *, material=False, extra=None):
    """/Root (translated by +1 in x) / Geo (a Scope) / body: a 3×3 grid of quads; optionally a bound
    material at /Root/Looks/red, and another mesh at ``extra``."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Root")
    root.AddTranslateOp().Set(Gf.Vec3d(1.0, 0.0, 0.0))
    stage.SetDefaultPrim(root.GetPrim())
    UsdGeom.Scope.Define(stage, "/Root/Geo")
    for prim_path in ["/Root/Geo/body", *([extra] if extra else [])]:
        mesh = UsdGeom.Mesh.Define(stage, prim_path)
        mesh.CreatePointsAttr([(x * 0.1, y * 0.1, 0.0) for y in range(3) for x in range(3)])
        mesh.CreateFaceVertexCountsAttr([4] * 4)
        mesh.CreateFaceVertexIndicesAttr([0, 1, 4, 3, 1, 2, 5, 4, 3, 4, 7, 6, 4, 5, 8, 7])
    if material:
        red = UsdShade.Material.Define(stage, "/Root/Looks/red")
        UsdShade.MaterialBindingAPI.Apply(stage.GetPrimAtPath("/Root/Geo/body")).Bind(red)
    stage.Save()
    return path


def asset_scene(tmp_path, meshes=(BODY, BAR), frame_end=3, **asset):
    if not (tmp_path / "asset.usda").exists():
        make_asset(tmp_path / "asset.usda", **asset)
    data = {"scene": {"name": "shot", "fps": 24.0, "frame_start": 1, "frame_end": frame_end, "substeps": 1},
            "mesh": [dict(m) for m in meshes], "material": {"poisson_ratio": 0.4}, "brush": [dict(GRAB)]}
    return write_scene(tmp_path / "shot.toml", data)


def world_points(file, prim_path):
    """A USD prim's points in world space, as pxr composes them."""
    stage = Usd.Stage.Open(str(file))
    prim = stage.GetPrimAtPath(prim_path)
    matrix = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
    points = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), np.float64)
    return points @ matrix[:3, :3] + matrix[3, :3]


# -- --keep-paths -----------------------------------------------------------------------------------------------


def test_keep_paths_writes_a_usd_mesh_at_its_source_prim_path_in_world_space(tmp_path):
    path = asset_scene(tmp_path)
    assert main(["bake", str(path), "-o", str(tmp_path / "world.usda"), "--quiet"]) == 0
    assert main(["bake", str(path), "-o", str(tmp_path / "kept.usda"), "--keep-paths", "--quiet"]) == 0
    kept, world = open_stage(tmp_path / "kept.usda"), open_stage(tmp_path / "world.usda")
    assert kept.GetDefaultPrim().GetPath() == "/Root"  # the first mesh's root prim
    assert {str(p.GetPath()): p.GetTypeName() for p in kept.Traverse()} == {
        "/Root": "Xform", "/Root/Geo": "Xform", "/Root/Geo/body": "Mesh", "/World": "Xform", "/World/bar": "Mesh"}
    for ancestor in ("/Root", "/Root/Geo"):  # plain Xforms: no transform carried over
        assert UsdGeom.Xformable(kept.GetPrimAtPath(ancestor)).GetOrderedXformOps() == []
    for frame in (1, 2, 3):
        np.testing.assert_array_equal(stage_points(kept, "/Root/Geo/body", frame),
                                      stage_points(world, "/World/body", frame))
        np.testing.assert_array_equal(stage_points(kept, "/World/bar", frame), stage_points(world, "/World/bar", frame))
    rest = UsdGeom.PrimvarsAPI(kept.GetPrimAtPath("/Root/Geo/body")).GetPrimvar("rest").Get()
    np.testing.assert_allclose(np.asarray(rest), world_points(tmp_path / "asset.usda", "/Root/Geo/body"), atol=1e-6)
    assert stage_points(kept, "/Root/Geo/body", 3)[4, 2] > 0.01  # the grab moved it


def test_keep_paths_default_prim_is_the_first_meshs_root(tmp_path):
    scene = wk.load_scene(asset_scene(tmp_path, meshes=(BAR, BODY)))
    wk.bake(scene, tmp_path / "kept.usdc", keep_paths=True)
    stage = open_stage(tmp_path / "kept.usdc")
    assert stage.GetDefaultPrim().GetPath() == "/World"
    assert stage.GetPrimAtPath("/Root/Geo/body").IsA(UsdGeom.Mesh)
    wk.bake(wk.load_scene(asset_scene(tmp_path, meshes=(BAR,))), tmp_path / "bar.usdc", keep_paths=True)
    bar = open_stage(tmp_path / "bar.usdc")  # held: a prim expires with its stage
    assert [str(p.GetPath()) for p in bar.Traverse()] == ["/World", "/World/bar"]


def test_keep_paths_copies_a_bound_material_under_the_kept_root(tmp_path):
    scene = wk.load_scene(asset_scene(tmp_path, meshes=(BODY,), material=True))
    wk.bake(scene, tmp_path / "kept.usda", keep_paths=True)
    wk.bake(scene, tmp_path / "world.usda")
    for file, mesh_path, looks in ((tmp_path / "kept.usda", "/Root/Geo/body", "/Root/Looks/red"),
                                   (tmp_path / "world.usda", "/World/body", "/World/Looks/red")):
        stage = open_stage(file)
        bound, _ = UsdShade.MaterialBindingAPI(stage.GetPrimAtPath(mesh_path)).ComputeBoundMaterial()
        assert bound and str(bound.GetPath()) == looks
    kept = open_stage(tmp_path / "kept.usda")
    assert not kept.GetPrimAtPath("/World")  # nothing lands there


def test_keep_paths_with_clips(tmp_path):
    scene = wk.load_scene(asset_scene(tmp_path, frame_end=5))
    wk.bake(scene, tmp_path / "kept.usdc", keep_paths=True)
    wk.bake(scene, tmp_path / "clips.usdc", keep_paths=True, clips=2)
    stage, one = Usd.Stage.Open(str(tmp_path / "clips.usdc")), open_stage(tmp_path / "kept.usdc")
    for prim_path in ("/Root/Geo/body", "/World/bar"):
        assert Usd.ClipsAPI(stage.GetPrimAtPath(prim_path)).GetClipPrimPath() == prim_path
        for frame in range(1, 6):
            np.testing.assert_array_equal(stage_points(stage, prim_path, frame), stage_points(one, prim_path, frame))


SAME = dict(BODY, name="twin")
NESTED = {"name": "inner", "path": "asset.usda", "prim": "/Root/Geo/body/inner"}
AT_WORLD = {"name": "kept", "path": "asset.usda", "prim": "/World/bar"}


@pytest.mark.parametrize(("meshes", "extra", "fragments"), [
    ((BODY, SAME), None, ["--keep-paths", "= '/Root/Geo/body'", "meshes 'body' and 'twin' would both be written"]),
    ((BODY, NESTED), "/Root/Geo/body/inner", ["--keep-paths", "mesh 'inner'", "inside mesh 'body'"]),
    ((AT_WORLD, BAR), "/World/bar", ["--keep-paths", "meshes 'kept' and 'bar' would both be written at /World/bar"]),
])
def test_meshes_landing_on_one_path_are_refused(tmp_path, capsys, meshes, extra, fragments):
    path = asset_scene(tmp_path, meshes=meshes, extra=extra)
    (tmp_path / "out.usdc").write_bytes(b"earlier")
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc", "--keep-paths"], fragments)
    with pytest.raises(wk.SceneError, match="--keep-paths"):
        wk.bake(wk.load_scene(path), tmp_path / "api.usdc", keep_paths=True)
    assert not (tmp_path / "api.usdc").exists()
    assert main(["bake", str(path), "-o", str(tmp_path / "plain.usdc"), "--quiet"]) == 0  # fine without


# -- --overlay-source ---------------------------------------------------------------------------------------------


@pytest.fixture()
def overlay_setup(tmp_path):
    """The source in assets/, the scene beside it, the outputs in out/; the relative overlay baked."""
    (tmp_path / "assets").mkdir()
    (tmp_path / "out").mkdir()
    source, _ = make_source(tmp_path / "assets" / "src.usda")
    scene_path = write_scene(tmp_path / "assets" / "shot.toml", usd_scene("src.usda"))
    assert main(["bake", str(scene_path), "-o", str(tmp_path / "out" / "rel.usda"), "--overlay", "--quiet"]) == 0
    stage = open_stage(tmp_path / "out" / "rel.usda")
    expected = {frame: stage_points(stage, "/Asset/Thing", frame) for frame in (1, 2, 3, 4)}
    return tmp_path, scene_path, expected


def sublayers(file):
    layer = Sdf.Layer.OpenAsAnonymous(str(file))  # held while its list is read
    return list(layer.subLayerPaths)


def assert_composes(file, expected):
    stage = open_stage(file)
    for frame, points in expected.items():
        np.testing.assert_array_equal(stage_points(stage, "/Asset/Thing", frame), points)
    assert not np.array_equal(expected[1], expected[4])  # the grab moved it


def test_overlay_source_relative_is_the_default_for_a_file(overlay_setup):
    tmp_path, scene_path, expected = overlay_setup
    assert sublayers(tmp_path / "out" / "rel.usda") == ["../assets/src.usda"]
    assert main(["bake", str(scene_path), "-o", str(tmp_path / "out" / "rel2.usda"), "--overlay",
                 "--overlay-source", "relative", "--quiet"]) == 0
    assert sublayers(tmp_path / "out" / "rel2.usda") == ["../assets/src.usda"]
    assert_composes(tmp_path / "out" / "rel2.usda", expected)


def test_overlay_source_absolute_survives_moving_the_output(overlay_setup):
    tmp_path, scene_path, expected = overlay_setup
    assert main(["bake", str(scene_path), "-o", str(tmp_path / "out" / "abs.usda"), "--overlay",
                 "--overlay-source", "absolute", "--quiet"]) == 0
    assert sublayers(tmp_path / "out" / "abs.usda") == [str((tmp_path / "assets" / "src.usda").resolve())]
    shutil.move(tmp_path / "out", tmp_path / "elsewhere")
    assert_composes(tmp_path / "elsewhere" / "abs.usda", expected)


def test_overlay_source_copy_puts_the_source_beside_the_output(overlay_setup):
    tmp_path, scene_path, expected = overlay_setup
    assert main(["bake", str(scene_path), "-o", str(tmp_path / "out" / "copy.usda"), "--overlay",
                 "--overlay-source", "copy", "--quiet"]) == 0
    assert sublayers(tmp_path / "out" / "copy.usda") == ["src.usda"]
    assert filecmp.cmp(tmp_path / "out" / "src.usda", tmp_path / "assets" / "src.usda", shallow=False)
    assert sorted(os.listdir(tmp_path / "out")) == ["copy.usda", "rel.usda", "src.usda"]  # no temporary file
    shutil.move(tmp_path / "out", tmp_path / "elsewhere")
    shutil.rmtree(tmp_path / "assets")  # the original is gone: the copy is what composes
    assert_composes(tmp_path / "elsewhere" / "copy.usda", expected)


def test_overlay_source_copy_reuses_an_identical_file_and_refuses_a_different_one(overlay_setup, capsys):
    tmp_path, scene_path, expected = overlay_setup
    shutil.copyfile(tmp_path / "assets" / "src.usda", tmp_path / "out" / "src.usda")
    assert main(["bake", str(scene_path), "-o", str(tmp_path / "out" / "copy.usda"), "--overlay",
                 "--overlay-source", "copy", "--quiet"]) == 0
    assert_composes(tmp_path / "out" / "copy.usda", expected)
    (tmp_path / "out" / "src.usda").write_text("#usda 1.0\n")  # someone else's src.usda
    assert_refused(tmp_path, capsys, ["bake", scene_path, "-o", tmp_path / "out" / "copy.usda", "--overlay",
                                      "--overlay-source", "copy"],
                   ["--overlay-source", "'copy'", "a different src.usda", "never replaces"])


def test_overlay_source_copy_refuses_a_source_that_reads_other_files(tmp_path, capsys):
    make_source(tmp_path / "base.usda")
    top = Sdf.Layer.CreateNew(str(tmp_path / "top.usda"))
    top.subLayerPaths.append("base.usda")
    top.Save()
    data = usd_scene("top.usda")
    scene_path = write_scene(tmp_path / "shot.toml", data)
    (tmp_path / "out").mkdir()
    assert_refused(tmp_path, capsys, ["bake", scene_path, "-o", tmp_path / "out" / "o.usda", "--overlay",
                                      "--overlay-source", "copy"],
                   ["--overlay-source", "top.usda reads other files (base.usda", "relative or absolute"])
    assert main(["bake", str(scene_path), "-o", str(tmp_path / "out" / "o.usda"), "--overlay", "--quiet"]) == 0


def test_overlay_source_copy_refuses_an_output_named_like_the_source(overlay_setup, capsys):
    tmp_path, scene_path, _ = overlay_setup
    assert_refused(tmp_path, capsys, ["bake", scene_path, "-o", tmp_path / "out" / "src.usda", "--overlay",
                                      "--overlay-source", "copy"], ["--overlay-source", "the output itself"])


def test_a_failed_copy_overlay_bake_leaves_no_copy(overlay_setup):
    tmp_path, scene_path, _ = overlay_setup
    before = listing(tmp_path)

    def stop(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        wk.bake(wk.load_scene(scene_path), tmp_path / "out" / "copy.usda", overlay=True, overlay_source="copy",
                progress=stop)
    assert listing(tmp_path) == before


def test_a_package_source_is_copied_by_default(tmp_path):
    grab = {"type": "kelvinlet.grab", "center": [0.0, 0.1, 0.0], "radius": 0.05, "displacement": [0.0, 0.01, 0.0],
            "duration": 0.05}
    data = {"scene": {"fps": 24.0, "frame_start": 1, "frame_end": 2, "substeps": 1},
            "mesh": [{"name": "bunny", "path": "warp:examples/assets/bunny.usd"}], "brush": [grab]}
    scene = wk.Scene.from_dict(data)
    wk.bake(scene, tmp_path / "bunny_overlay.usdc", overlay=True)
    assert sublayers(tmp_path / "bunny_overlay.usdc") == ["bunny.usd"]
    assert filecmp.cmp(tmp_path / "bunny.usd", scene.meshes[0].source[0], shallow=False)
    wk.bake(scene, tmp_path / "rel.usdc", overlay=True, overlay_source="relative")
    relative = sublayers(tmp_path / "rel.usdc")[0]
    assert relative != "bunny.usd" and relative.endswith("site-packages/warp/examples/assets/bunny.usd")
    shutil.move(tmp_path, tmp_path.with_name(tmp_path.name + "_moved"))
    moved = tmp_path.with_name(tmp_path.name + "_moved")
    stage = Usd.Stage.Open(str(moved / "bunny_overlay.usdc"))
    points = stage_points(stage, "/root/bunny", 2)
    assert len(points) == scene.vertex_count and np.isfinite(points).all()


@pytest.mark.parametrize(("args", "fragments"), [
    (["--overlay-source", "copy"], ["--overlay-source", "option of the overlay"]),
    (["--overlay", "--overlay-source", "linked"], ["--overlay-source", "invalid choice: 'linked'"]),
])
def test_bad_overlay_sources_exit_2(overlay_setup, capsys, args, fragments):
    tmp_path, scene_path, _ = overlay_setup
    assert_refused(tmp_path, capsys, ["bake", scene_path, "-o", tmp_path / "out" / "o.usda", *args], fragments)


def test_bad_overlay_sources_in_the_api_are_scene_errors(overlay_setup):
    tmp_path, scene_path, _ = overlay_setup
    scene = wk.load_scene(scene_path)
    with pytest.raises(wk.SceneError, match="--overlay-source.*'linked'.*relative, absolute, copy"):
        wk.bake(scene, tmp_path / "out" / "o.usda", overlay=True, overlay_source="linked")
    with pytest.raises(wk.SceneError, match="give them to the writer"):
        wk.bake(scene, writer=wk.WriterNull(), keep_paths=True)
    assert not (tmp_path / "out" / "o.usda").exists()
