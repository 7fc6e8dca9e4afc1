"""Baked USD read back: metadata, rest pose, exact flows, extents, overlay, targets, provenance, atomicity."""

import errno
import json

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom

import warp_kelvin as wk
from warp_kelvin.io.writers import WriterUSD

from .helpers import open_stage, stage_points
from .reference import twist_flow

BOX = {"name": "bar", "primitive": "box", "size": [1.0, 0.3, 0.3], "resolution": [10, 3, 3]}


def scene_dict(brushes, **settings):
    return {"scene": {"fps": 24.0, "frame_start": 1, "frame_end": 6, "substeps": 2, **settings},
            "mesh": [dict(BOX)], "material": {"poisson_ratio": 0.4}, "brush": brushes}


TWIST = {"type": "kelvinlet.twist", "center": [0.2, 0.0, 0.0], "radius": 0.2, "axis": [1.0, 0.0, 0.0],
         "angle": 1.0, "start": 0.0, "duration": 0.125}


def bake(tmp_path, d, name="out.usdc", **kwargs):
    scene = wk.Scene.from_dict(d, base_dir=tmp_path)
    out = tmp_path / name
    summary = wk.bake(scene, out, **kwargs)
    return scene, open_stage(out), summary


def test_stage_metadata(tmp_path):
    d = scene_dict([TWIST], fps=30.0, frame_start=5, frame_end=12, up_axis="Z", meters_per_unit=0.01)
    scene, stage, _ = bake(tmp_path, d)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (5, 12)
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetFramesPerSecond() == 30
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert stage.GetDefaultPrim().GetPath() == "/World" and stage.GetDefaultPrim().IsA(UsdGeom.Xform)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/bar"))
    assert mesh.GetSubdivisionSchemeAttr().Get() == "none"
    assert mesh.GetFaceVertexCountsAttr().GetNumTimeSamples() == 0
    assert mesh.GetFaceVertexIndicesAttr().GetNumTimeSamples() == 0
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == list(scene.meshes[0].face_vertex_counts)
    assert mesh.GetPointsAttr().GetTimeSamples() == list(range(5, 13))
    assert mesh.GetExtentAttr().GetTimeSamples() == list(range(5, 13))


def test_rest_pose_at_frame_start(tmp_path):
    scene, stage, _ = bake(tmp_path, scene_dict([TWIST]))
    np.testing.assert_array_equal(stage_points(stage, "/World/bar", 1), scene.rest_points().astype(np.float32))


def test_one_euler_step_is_x_plus_u(tmp_path):
    """Raw-force grab, Euler, one substep, one frame spanning the event: X + u(X)."""
    grab = {"type": "kelvinlet.grab", "center": [0.3, 0.1, 0.0], "radius": 0.3, "force": [0.0, 0.2, 0.1],
            "start": 0.0, "duration": 0.5}
    d = scene_dict([grab], fps=2.0, frame_end=2, substeps=1, integrator="euler", precision="float64")
    scene, stage, _ = bake(tmp_path, d)
    X = scene.rest_points()
    expected = X + wk.displacement(scene.brushes, X, material=scene.material)
    np.testing.assert_allclose(stage_points(stage, "/World/bar", 2), expected, rtol=0, atol=1e-6)


def test_calibrated_twist_follows_the_exact_rotation(tmp_path):
    d = scene_dict([TWIST], frame_end=4, substeps=8, precision="float64")
    scene, stage, _ = bake(tmp_path, d)
    exact = twist_flow(TWIST, scene.rest_points(), 1.0, 0.4)
    np.testing.assert_allclose(stage_points(stage, "/World/bar", 4), exact, rtol=0, atol=2e-6)


def test_drag_stroke_puts_the_grabbed_vertex_on_the_stroke_end(tmp_path):
    vertex = 5
    grab = {"type": "kelvinlet.grab", "anchor": {"mesh": "bar", "vertex": vertex}, "radius": 0.15, "scales": 3,
            "displacement": [0.1, 0.25, -0.05], "start": 1 / 24, "duration": 3 / 24}
    scene, stage, _ = bake(tmp_path, scene_dict([grab]))
    rest = scene.rest_points()[vertex]
    np.testing.assert_allclose(stage_points(stage, "/World/bar", 6)[vertex], rest + grab["displacement"], atol=1e-5)


def test_extent_equals_bounds_every_frame(tmp_path):
    _, stage, _ = bake(tmp_path, scene_dict([TWIST]))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/bar"))
    for frame in range(1, 7):
        pts = np.asarray(mesh.GetPointsAttr().Get(frame))
        extent = np.asarray(mesh.GetExtentAttr().Get(frame))
        np.testing.assert_array_equal(extent, [pts.min(0), pts.max(0)])


def test_velocities_are_units_per_second(tmp_path):
    grab = {"type": "kelvinlet.grab", "anchor": {"mesh": "bar", "vertex": 0}, "radius": 0.2,
            "displacement": [0.0, 0.24, 0.0], "start": 0.0, "duration": 0.5}
    _, stage, _ = bake(tmp_path, scene_dict([grab]), velocities=True)
    v = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath("/World/bar")).GetVelocitiesAttr().Get(3))
    np.testing.assert_allclose(v[0], [0.0, 0.48, 0.0], atol=1e-6)  # the stroke's speed: 0.24 / 0.5 s


def test_frame_range_writes_only_those_frames(tmp_path):
    d = scene_dict([TWIST])
    _, full, _ = bake(tmp_path, d, name="full.usdc")
    scene = wk.Scene.from_dict(d)
    wk.bake(scene, tmp_path / "part.usdc", frames=range(3, 5))
    part = open_stage(tmp_path / "part.usdc")
    assert (part.GetStartTimeCode(), part.GetEndTimeCode()) == (3, 4)
    mesh = UsdGeom.Mesh(part.GetPrimAtPath("/World/bar"))
    assert mesh.GetPointsAttr().GetTimeSamples() == [3, 4]
    np.testing.assert_array_equal(stage_points(part, "/World/bar", 4), stage_points(full, "/World/bar", 4))


def test_two_meshes_get_their_prims_and_only_their_brushes(tmp_path):
    d = scene_dict([{"type": "classic.grab", "center": [0, 0, 0], "radius": 5.0, "falloff": "constant",
                     "displacement": [0, 0.1, 0], "targets": ["left"], "duration": 0.2}])
    d["mesh"] = [{**BOX, "name": "left", "translate": [-1, 0, 0]}, {**BOX, "name": "right", "translate": [1, 0, 0]}]
    scene, stage, _ = bake(tmp_path, d)
    left, right = (stage_points(stage, f"/World/{n}", 6) for n in ("left", "right"))
    np.testing.assert_allclose(left, scene.rest_points()[scene.vertex_slices["left"]] + [0, 0.1, 0], atol=1e-6)
    np.testing.assert_array_equal(right, scene.rest_points()[scene.vertex_slices["right"]].astype(np.float32))


def provenance(stage):
    return stage.GetRootLayer().customLayerData["warp_kelvin"]


def test_provenance_hash_is_stable_and_tracks_the_scene(tmp_path):
    d = scene_dict([TWIST])
    _, first, _ = bake(tmp_path, d, name="a.usdc")
    _, second, _ = bake(tmp_path, d, name="b.usdc")
    changed = scene_dict([{**TWIST, "radius": 0.25}])
    _, third, _ = bake(tmp_path, changed, name="c.usdc")
    assert provenance(first)["scene_hash"] == provenance(second)["scene_hash"] != provenance(third)["scene_hash"]
    record = provenance(first)
    assert record["version"] == wk.__version__ and record["precision"] == "float32" and record["device"] == "cpu"
    assert json.loads(record["scene"])["brush"][0]["radius"] == 0.2


def test_reruns_are_bit_identical(tmp_path):
    d = scene_dict([TWIST, {"type": "kelvinlet.grab", "center": [-0.3, 0, 0], "radius": 0.2,
                            "displacement": [0, 0.1, 0], "start": 0.05, "duration": 0.1}])
    _, a, _ = bake(tmp_path, d, name="a.usdc")
    _, b, _ = bake(tmp_path, d, name="b.usdc")
    for frame in range(1, 7):
        assert np.array_equal(stage_points(a, "/World/bar", frame), stage_points(b, "/World/bar", frame))


def test_simulate_yields_copies_over_all_meshes():
    d = scene_dict([TWIST])
    d["mesh"] = [{**BOX, "name": "a"}, {**BOX, "name": "b", "translate": [0, 1, 0]}]
    scene = wk.Scene.from_dict(d)
    frames = list(wk.simulate(scene))
    assert [f for f, _, _ in frames] == list(range(1, 7))
    assert frames[0][1] == 0.0 and frames[-1][1] == pytest.approx(5 / 24)
    assert frames[0][2].shape == (scene.vertex_count, 3)
    assert not np.shares_memory(frames[0][2], frames[1][2])
    np.testing.assert_array_equal(frames[0][2][scene.vertex_slices["b"]],
                                  scene.meshes[1].rest_points.astype(np.float32))


# -- failures never leave a partial file ----------------------------------------------------------------


@pytest.mark.parametrize("failure", [OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt(),
                                     RuntimeError("boom")], ids=["enospc", "ctrl-c", "exception"])
def test_failed_bake_leaves_existing_output_untouched(tmp_path, monkeypatch, failure):
    out = tmp_path / "out.usdc"
    out.write_bytes(b"previous bake")
    calls = []

    def failing_end_frame(self):
        calls.append(1)
        if len(calls) == 3:
            raise failure

    monkeypatch.setattr(WriterUSD, "end_frame", failing_end_frame)
    scene = wk.Scene.from_dict(scene_dict([TWIST]))
    with pytest.raises(type(failure)):
        wk.bake(scene, out)
    assert out.read_bytes() == b"previous bake"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.usdc"]


def test_failed_first_bake_creates_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(WriterUSD, "close", lambda self: (_ for _ in ()).throw(OSError(errno.ENOSPC, "full")))
    with pytest.raises(OSError):
        wk.bake(wk.Scene.from_dict(scene_dict([TWIST])), tmp_path / "new.usdc")
    assert list(tmp_path.iterdir()) == []


# -- USD sources: overlay, carried data, transforms ---------------------------------------------------


def make_source(path, *, up_axis="Y", meters_per_unit=1.0, translate=(0.0, 0.0, 0.0)):
    """A USD file with one quad-and-pentagon mesh under a translated Xform, UVs, a subset and a material."""
    from pxr import Sdf, UsdShade, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up_axis)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    root = UsdGeom.Xform.Define(stage, "/Asset")
    root.AddTranslateOp().Set(Gf.Vec3d(*translate))
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Asset/Thing")
    pts = [(0, 0, 0), (0.2, 0, 0), (0.2, 0.2, 0), (0, 0.2, 0), (0.3, 0.1, 0), (0.25, 0.3, 0), (0.1, 0.35, 0)]
    mesh.CreatePointsAttr(pts)
    mesh.CreateFaceVertexCountsAttr([4, 5])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 1, 4, 5, 6, 2])
    mesh.CreateSubdivisionSchemeAttr("catmullClark")
    mesh.CreateNormalsAttr([(0, 0, 1)] * 7)
    mesh.SetNormalsInterpolation("vertex")
    st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    st.Set(Vt.Vec2fArray([(0, 0), (1, 0), (1, 1), (0, 1)]))
    st.SetIndices(Vt.IntArray([0, 1, 2, 3, 1, 0, 3, 2, 1]))
    material = UsdShade.Material.Define(stage, "/Asset/Looks/Red")
    shader = UsdShade.Shader.Define(stage, "/Asset/Looks/Red/Surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set((1, 0, 0))
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    subset = UsdGeom.Subset.CreateGeomSubset(mesh, "front", UsdGeom.Tokens.face, [1], "materialBind")
    UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(material)
    stage.Save()
    return path


def usd_scene(source, brushes, **mesh_keys):
    return {"scene": {"fps": 24.0, "frame_start": 1, "frame_end": 4, "substeps": 2},
            "mesh": [{"name": "thing", "path": str(source), **mesh_keys}], "material": {"poisson_ratio": 0.4},
            "brush": brushes}


GRAB = {"type": "kelvinlet.grab", "center": [0.1, 0.1, 0.0], "radius": 0.2, "displacement": [0.0, 0.0, 0.1],
        "duration": 0.1}


def test_usd_input_world_space_units_and_up_axis(tmp_path):
    source = make_source(tmp_path / "src.usda", up_axis="Z", meters_per_unit=0.01, translate=(1.0, 2.0, 3.0))
    scene = wk.Scene.from_dict(usd_scene(source, [], prim="/Asset/Thing"))
    local = np.array([(0, 0, 0), (0.2, 0, 0)])
    world_z_up_cm = local + [1.0, 2.0, 3.0]
    expected = np.stack([world_z_up_cm[:, 0], world_z_up_cm[:, 2], -world_z_up_cm[:, 1]], axis=1) * 0.01
    np.testing.assert_allclose(scene.rest_points()[:2], expected, atol=1e-12)


def test_usd_topology_primvars_subsets_materials_are_carried(tmp_path):
    source = make_source(tmp_path / "src.usda")
    _, stage, _ = bake(tmp_path, usd_scene(source, [GRAB]))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/thing"))
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == [4, 5]  # n-gons kept
    assert list(mesh.GetFaceVertexIndicesAttr().Get()) == [0, 1, 2, 3, 1, 4, 5, 6, 2]
    assert mesh.GetSubdivisionSchemeAttr().Get() == "catmullClark"
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == "faceVarying" and list(st.GetIndices()) == [0, 1, 2, 3, 1, 0, 3, 2, 1]
    (subset,) = UsdGeom.Subset.GetAllGeomSubsets(mesh)
    assert list(subset.GetIndicesAttr().Get()) == [1] and subset.GetFamilyNameAttr().Get() == "materialBind"
    from pxr import UsdShade

    bound, _ = UsdShade.MaterialBindingAPI(subset.GetPrim()).ComputeBoundMaterial()
    assert bound and bound.GetPath() == "/World/Looks/Red"
    assert stage.GetPrimAtPath("/World/Looks/Red/Surface").IsValid()
    assert mesh.GetNormalsAttr().GetNumTimeSamples() == 4  # recomputed per frame


def test_overlay_composes_over_its_source(tmp_path):
    source = make_source(tmp_path / "src.usda", translate=(0.5, 0.0, 0.0))
    d = usd_scene(source, [{**GRAB, "center": [0.6, 0.1, 0.0]}])
    scene, standalone, _ = bake(tmp_path, d, name="world.usdc")
    wk.bake(scene, tmp_path / "overlay.usda", overlay=True)
    layer_text = (tmp_path / "overlay.usda").read_text()
    assert "src.usda" in layer_text and "faceVertexIndices" not in layer_text  # only the animated attributes
    composed = open_stage(tmp_path / "overlay.usda")
    prim = composed.GetPrimAtPath("/Asset/Thing")
    to_world = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(3))
    local = stage_points(composed, "/Asset/Thing", 3)
    world = local @ to_world[:3, :3] + to_world[3, :3]
    np.testing.assert_allclose(world, stage_points(standalone, "/World/thing", 3), atol=1e-6)
    assert list(UsdGeom.Mesh(prim).GetFaceVertexCountsAttr().Get()) == [4, 5]  # from the source


def test_bunny_loads_from_the_warp_wheel(tmp_path):
    scene = wk.Scene.from_dict(usd_scene("warp:examples/assets/bunny.usd", []))
    assert scene.vertex_count == 6102 and scene.meshes[0].has_normals


def test_long_bakes_are_saved_periodically(tmp_path):
    """With save_every = 2 the temporary file already holds samples mid-bake (memory stays bounded)."""
    sizes = []

    def progress(done, total):
        sizes.append(sum(p.stat().st_size for p in tmp_path.glob(".out.*.tmp.usdc")))

    wk.bake(wk.Scene.from_dict(scene_dict([TWIST])), tmp_path / "out.usdc", progress=progress, save_every=2)
    assert sizes[1] > 0 and sizes[3] > sizes[1]
    assert [p.name for p in tmp_path.iterdir()] == ["out.usdc"]


class RecordingWriter:
    """A writer of our own (the protocol only): keeps every frame's points per mesh."""

    def __init__(self):
        self.frames, self.closed = {}, False

    def begin_frame(self, frame, time):
        self.current = self.frames.setdefault(frame, {})

    def log_mesh(self, mesh, points, *, velocities=None, volume=None):
        self.current[mesh.name] = np.array(points)

    def end_frame(self):
        pass

    def close(self):
        self.closed = True


def test_bake_drives_any_writer_frame_by_frame(tmp_path):
    scene = wk.Scene.from_dict(scene_dict([TWIST]))
    recorder = RecordingWriter()
    assert isinstance(recorder, wk.Writer)
    summary = wk.bake(scene, writer=recorder)
    assert summary["output"] is None and not recorder.closed  # a caller's writer is left open
    frames = {frame: points for frame, _, points in wk.simulate(scene)}
    assert sorted(recorder.frames) == sorted(frames)
    for frame, meshes in recorder.frames.items():
        np.testing.assert_array_equal(meshes["bar"], frames[frame][scene.vertex_slices["bar"]])
    null = wk.WriterNull()
    wk.bake(scene, writer=null, frames=range(2, 4))
    assert null.frames == 2
    assert list(tmp_path.iterdir()) == []


def test_bake_takes_exactly_one_of_output_and_writer(tmp_path):
    scene = wk.Scene.from_dict(scene_dict([TWIST]))
    with pytest.raises(wk.SceneError, match="exactly one of output and writer"):
        wk.bake(scene)
    with pytest.raises(wk.SceneError, match="exactly one of output and writer"):
        wk.bake(scene, tmp_path / "out.usdc", writer=wk.WriterNull())
    with pytest.raises(wk.SceneError, match="not a writer"):
        wk.bake(scene, writer=object())
    assert list(tmp_path.iterdir()) == []


def test_the_preview_window_is_a_writer(tmp_path):
    pytest.importorskip("pyvista")
    import os

    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    from warp_kelvin.io.preview import PreviewPyVista

    scene = wk.Scene.from_dict(scene_dict([TWIST]))
    meshes = [(m.name, m.rest_points, m.face_vertex_counts, m.face_vertex_indices) for m in scene.meshes]
    window = PreviewPyVista(meshes, off_screen=True, window_size=(160, 128))
    assert isinstance(window, wk.Writer)
    wk.bake(scene, writer=window)
    *_, (_, _, last) = wk.simulate(scene)
    np.testing.assert_allclose(window.meshes["bar"].points, last, rtol=0, atol=1e-6)
    window.close()


def test_a_baked_file_is_a_mesh_input_whose_rest_pose_is_its_first_frame(tmp_path):
    """A mesh cache has only time samples of its points: its first sample is the rest pose."""
    scene, _, _ = bake(tmp_path, scene_dict([TWIST]), name="first.usdc")
    again = wk.Scene.from_dict({"mesh": [{"name": "bar", "path": "first.usdc"}]}, base_dir=tmp_path)
    np.testing.assert_allclose(again.rest_points(), scene.rest_points(), rtol=0, atol=1e-6)
    assert again.meshes[0].face_vertex_counts.tolist() == scene.meshes[0].face_vertex_counts.tolist()


def test_bake_takes_a_scene_file_path_or_a_scene_table(tmp_path):
    from .helpers import write_scene

    table = {"scene": {"frame_end": 3}, "mesh": [{"primitive": "box"}],
             "brush": [{"type": "kelvinlet.grab", "center": [0, 0, 0], "radius": 0.3, "displacement": [0, 0.1, 0]}]}
    write_scene(tmp_path / "s.toml", table)
    a = wk.bake(str(tmp_path / "s.toml"), tmp_path / "a.usdc")
    b = wk.bake(table, tmp_path / "b.usdc")
    c = wk.bake(wk.Scene.from_dict(table), tmp_path / "c.usdc")
    assert a["frames"] == b["frames"] == c["frames"]
    assert (tmp_path / "a.usdc").stat().st_size > 0 and b["scene_hash"] == c["scene_hash"]
