"""The sculpting window, driven headless through the interactor events a mouse and a keyboard send.

The reference is independent of the window: the scene it saves, loaded back and baked by
``wk.simulate`` and ``wk.bake``.
"""

import os
import tomllib

import numpy as np
import pytest

import warp_kelvin as wk

from .helpers import write_scene

pytest.importorskip("pyvista")
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

SCENE = {
    "scene": {"fps": 24.0, "frame_start": 1, "frame_end": 4, "substeps": 2},
    "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 3}],
    "material": {"poisson_ratio": 0.4},
    "brush": [{"type": "kelvinlet.twist", "name": "the scene's own", "center": [0.0, 0.0, 0.0], "radius": 0.3,
               "axis": [0.0, 1.0, 0.0], "angle": 0.3, "duration": 0.1}],
}
# (key, from, to): directions from the centre, on the side facing the camera.
STROKES = [
    ("1", (1.0, 0.7, 1.6), (1.5, 1.3, 1.6)),   # grab
    ("2", (1.4, 0.2, 1.2), (1.9, 0.2, 1.2)),   # twist
    ("3", (0.6, 1.0, 1.6), (0.6, 1.6, 1.6)),   # scale
    ("4", (1.2, -0.3, 1.4), (1.6, 0.0, 1.4)),  # pinch
    ("5", (0.4, 0.2, 1.8), (0.1, 0.6, 1.8)),   # classic grab
    ("8", (1.6, 0.9, 0.6), (1.9, 1.3, 0.6)),   # dynamic grab
]


def surface(direction):
    d = np.asarray(direction, np.float64)
    return 0.5 * d / np.linalg.norm(d)


def _drag(sculptor, key, a, b):
    sculptor.key(key)
    return sculptor.drag(sculptor.project(surface(a)), sculptor.project(surface(b)), steps=4)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A scripted session: a pin, then six strokes of different brushes, saved; then one undo, saved."""
    from warp_kelvin.io.sculpt import Sculptor

    folder = tmp_path_factory.mktemp("sculpt")
    path = write_scene(folder / "ball.toml", SCENE)
    sculptor = Sculptor(path, output=folder / "sculpted.toml", window_size=(320, 240), off_screen=True)
    sculptor.render()
    start = sculptor.points
    sculptor.key("p")  # pin mode: a click pins the point under the cursor
    pin = surface((1.0, -0.6, 1.4))
    sculptor.press(*sculptor.project(pin))
    sculptor.release(*sculptor.project(pin))
    sculptor.key("p")
    shapes = []
    for key, a, b in STROKES:
        _drag(sculptor, key, a, b)
        shapes.append(sculptor.points)
        if key == "1":
            sculptor.key("c")  # the pin holds the first stroke only
            sculptor.key("m")  # two scales from the twist on
    sculptor.key("s")
    saved = sculptor.output.read_text()
    sculptor.key("u")
    undone = sculptor.points
    undone_path = sculptor.save(folder / "undone.toml")
    sculptor.key("y")
    redone = sculptor.points
    sculptor.close()
    return {"start": start, "shapes": shapes, "saved": saved, "path": sculptor.output, "undone": undone,
            "undone_path": undone_path, "redone": redone, "size": sculptor.size, "pin": pin, "folder": folder}


def final_points(path):
    last = None
    for _, _, points in wk.simulate(wk.load_scene(path)):
        last = points
    return last


def test_every_stroke_changes_the_shape(session):
    previous = session["start"]
    for (key, _, _), shape in zip(STROKES, session["shapes"]):
        moved = np.linalg.norm(shape - previous, axis=1).max() / session["size"]
        assert moved > 1e-3, f"stroke of key {key} moved the mesh by {moved:.2g} of the bounding box"
        previous = shape


def test_saved_strokes_play_one_after_another(session):
    data = tomllib.loads(session["saved"])
    brushes = data["brush"]
    assert brushes[0]["name"] == "the scene's own"  # the scene's sections are kept
    assert data["material"] == SCENE["material"] and data["mesh"] == SCENE["mesh"]
    types = [b["type"] for b in brushes[1:]]
    assert types == ["kelvinlet.grab", "kelvinlet.twist", "kelvinlet.scale", "kelvinlet.pinch", "classic.grab",
                     "dynamic.grab"]
    fps, frame_start = 24.0, 1
    starts = [b["start"] for b in brushes[1:]]
    assert starts[0] >= (SCENE["scene"]["frame_end"] - frame_start) / fps  # after the scene's own frames
    for b, nxt in zip(brushes[1:-1], brushes[2:]):
        assert b["start"] + b["duration"] == pytest.approx(nxt["start"], abs=1e-12)
        assert (b["start"] * fps) == pytest.approx(round(b["start"] * fps), abs=1e-9)  # on frame boundaries
    frame_end = data["scene"]["frame_end"]
    assert (frame_end - frame_start) / fps >= starts[-1] + 6 / fps - 1e-12
    np.testing.assert_allclose(brushes[1]["pins"], [session["pin"]], atol=0.01)  # a pixel, a facet
    assert brushes[2]["scales"] == 2 and "pins" not in brushes[2]


def test_bake_of_the_saved_scene_matches_the_window(session):
    expected = session["shapes"][-1]
    simulated = final_points(session["path"])
    error = np.linalg.norm(simulated - expected, axis=1).max() / session["size"]
    assert error <= 1e-6, error
    from pxr import Usd, UsdGeom

    output = session["folder"] / "sculpted.usdc"
    wk.bake(wk.load_scene(session["path"]), output)
    stage = Usd.Stage.Open(str(output))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/ball"))
    baked = np.asarray(mesh.GetPointsAttr().Get(stage.GetEndTimeCode()), np.float64)
    assert np.linalg.norm(baked - expected, axis=1).max() / session["size"] <= 1e-6


def test_undo_removes_exactly_one_stroke(session):
    np.testing.assert_array_equal(session["undone"], session["shapes"][-2])
    data = tomllib.loads(session["undone_path"].read_text())
    assert [b["type"] for b in data["brush"][1:]] == ["kelvinlet.grab", "kelvinlet.twist", "kelvinlet.scale",
                                                       "kelvinlet.pinch", "classic.grab"]
    simulated = final_points(session["undone_path"])
    assert np.linalg.norm(simulated - session["shapes"][-2], axis=1).max() / session["size"] <= 1e-6
    np.testing.assert_array_equal(session["redone"], session["shapes"][-1])


def test_keys_and_the_wheel_set_the_brush(tmp_path):
    from warp_kelvin.io.sculpt import BRUSHES, Sculptor

    sculptor = Sculptor(write_scene(tmp_path / "ball.toml", SCENE), window_size=(160, 128), off_screen=True)
    r = sculptor.radius
    sculptor.key("bracketright")
    assert sculptor.radius == pytest.approx(1.15 * r)
    sculptor.wheel(forward=False, ctrl=True)
    assert sculptor.radius == pytest.approx(r)
    distance = sculptor.plotter.camera.distance
    sculptor.wheel(forward=True)  # without Ctrl the wheel zooms
    assert sculptor.radius == pytest.approx(r) and sculptor.plotter.camera.distance != distance
    sculptor.key("7")
    assert BRUSHES[sculptor.brush_index][1] == "field.rotate"
    sculptor.key("Tab")
    assert BRUSHES[sculptor.brush_index][1] == "dynamic.grab"
    sculptor.key("m")
    sculptor.key("m")
    assert sculptor.scales == 3
    assert "dynamic grab" in sculptor.status.GetInput() and "ν = 0.4" in sculptor.status.GetInput()
    sculptor.key("u")  # nothing to undo: nothing breaks
    assert sculptor.session.strokes == [] and "nothing to undo" in sculptor.status.GetInput()
    sculptor.close()


def test_the_live_preview_field_is_wk_displacement(tmp_path):
    """The window's preview keeps the committed points on the device between moves: the same numbers
    as wk.displacement in float32, for a grab (compact kernel), a twist and a dynamic grab (the general
    one), after a commit and after an undo."""
    from warp_kelvin.io.sculpt import PreviewField
    from warp_kelvin.io.sculpt_session import SculptSession

    s = SculptSession(write_scene(tmp_path / "ball.toml", SCENE))
    field = PreviewField(s)
    tables = [{"type": "kelvinlet.grab", "center": [0.2, 0.3, 0.35], "radius": 0.2, "displacement": [0.05, 0.0, 0.02]},
              {"type": "kelvinlet.twist", "center": [0.3, 0.1, 0.3], "radius": 0.2, "axis": [0.0, 0.0, 1.0],
               "angle": 0.4, "scales": 2},
              {"type": "dynamic.grab", "center": [0.0, 0.4, 0.3], "radius": 0.2, "displacement": [0.0, 0.05, 0.0],
               "evaluation": "advected"}]

    def check():
        for table in tables:
            brush = s.brush(table)
            time = brush.start + s.stroke_frames / s.fps if brush.dynamic else None
            expected = wk.displacement(brush, s.points, material=s.scene.material, time=time, precision="float32")
            np.testing.assert_array_equal(field(table), expected)
            np.testing.assert_array_equal(field.committed(), s.points.astype(np.float32))

    check()
    s.commit(tables[0])
    check()
    s.undo()
    check()


def test_the_drawn_mesh_is_the_full_shape_with_its_normals_and_colours(tmp_path):
    """While dragging, the VTK arrays themselves hold every vertex of the preview (float32), unit
    area-weighted vertex normals and |x − X|; on release, the committed points."""
    import vtk

    from warp_kelvin.io.sculpt import Sculptor
    from warp_kelvin.scene.meshes import fan_triangles, vertex_normals

    sculptor = Sculptor(write_scene(tmp_path / "ball.toml", SCENE), window_size=(320, 240), off_screen=True)
    sculptor.render()
    a, b = sculptor.project(surface((1.0, 0.7, 1.6))), sculptor.project(surface((1.5, 1.3, 1.6)))
    sculptor.press(*a)
    sculptor.move(*b)
    mesh = sculptor.mesh
    shown = np.asarray(mesh.GetPoints().GetData())
    committed = sculptor.session.points
    assert sculptor._preview is not None
    np.testing.assert_array_equal(shown, committed.astype(np.float32) + sculptor._preview)
    np.testing.assert_array_equal(sculptor.points, committed + sculptor._preview)
    assert np.linalg.norm(shown - committed, axis=1).max() > 1e-3  # the drag moved it
    normals = np.asarray(mesh.GetPointData().GetNormals())
    m = sculptor.session.scene.meshes[0]
    reference = vertex_normals(shown.astype(np.float64), fan_triangles(np.asarray(m.face_vertex_counts),
                                                                       np.asarray(m.face_vertex_indices)))
    np.testing.assert_allclose(normals, reference, atol=1e-5)
    colours = np.asarray(mesh.GetPointData().GetScalars())
    np.testing.assert_allclose(colours, np.linalg.norm(shown - sculptor.rest, axis=1), atol=1e-6)
    vtk_normals = vtk.vtkPolyDataNormals()  # what the window used to draw with: the same shading
    vtk_normals.SetInputData(mesh)
    vtk_normals.SplittingOff()
    vtk_normals.Update()
    cosine = np.einsum("ij,ij->i", normals, np.asarray(vtk_normals.GetOutput().GetPointData().GetNormals()))
    assert cosine.min() > np.cos(np.radians(2.0))
    sculptor.release(*b)
    assert sculptor._preview is None
    np.testing.assert_array_equal(sculptor.points, sculptor.session.points)
    np.testing.assert_array_equal(np.asarray(mesh.GetPoints().GetData()), sculptor.session.points.astype(np.float32))
    sculptor.close()


def test_back_faces_are_culled_only_where_none_can_be_seen(tmp_path):
    """Culling is on for a closed, outward-wound mesh seen from outside, and the picture is the same
    without it; off for an open sheet, an inward-wound mesh and a camera inside the bounds."""
    from warp_kelvin.io.sculpt import Sculptor, closed_outward

    tetra = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    outward = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert closed_outward(outward, [4], tetra)
    assert not closed_outward(outward[:, ::-1], [4], tetra)  # inward
    assert not closed_outward(outward[:3], [4], tetra)  # open
    assert not closed_outward(np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 3, 2]]), [4], tetra)  # one flipped
    sculptor = Sculptor(write_scene(tmp_path / "ball.toml", SCENE), window_size=(320, 240), off_screen=True)
    prop = sculptor.actor.GetProperty()
    culled = sculptor.screenshot()
    assert sculptor.surface.closed and prop.GetBackfaceCulling()
    sculptor.surface.closed = False
    drawn = sculptor.screenshot()
    assert not prop.GetBackfaceCulling()
    assert np.mean(np.any(culled != drawn, axis=2)) < 1e-3  # the same picture
    sculptor.surface.closed = True
    sculptor.plotter.camera.position = (0.05, 0.0, 0.1)  # inside the ball
    sculptor.render()
    assert not prop.GetBackfaceCulling()
    sculptor.close()
    sheet = dict(SCENE, mesh=[{"name": "sheet", "primitive": "plane", "resolution": [8, 8]}], brush=[])
    sculptor = Sculptor(write_scene(tmp_path / "sheet.toml", sheet), window_size=(160, 128), off_screen=True)
    sculptor.render()
    assert not sculptor.surface.closed and not sculptor.actor.GetProperty().GetBackfaceCulling()
    sculptor.close()


def test_a_mesh_file_is_sculpted_in_a_new_scene(tmp_path):
    from warp_kelvin.io.sculpt_session import SculptSession

    mesh = tmp_path / "tri.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    s = SculptSession(mesh)
    s.commit({"type": "kelvinlet.grab", "center": [0.0, 0.0, 0.0], "radius": 0.5, "displacement": [0.0, 0.1, 0.0]})
    (tmp_path / "out").mkdir()
    out = s.save(tmp_path / "out" / "shot.toml")
    assert tomllib.loads(out.read_text())["mesh"][0]["path"] == "../tri.obj"
    assert np.linalg.norm(final_points(out) - s.points, axis=1).max() <= 1e-6


def test_a_scene_with_a_closed_form_brush_is_sculpted_by_rerunning_it(tmp_path):
    """A closed-form dynamic brush keeps no state to continue from: each commit reruns the scene."""
    from warp_kelvin.io.sculpt_session import SculptSession

    jiggle = {"type": "dynamic.grab", "center": [0.0, 0.0, 0.0], "radius": 0.4, "displacement": [0.0, -0.05, 0.0],
              "profile": "hold", "hold": 0.05, "evaluation": "rest"}
    path = write_scene(tmp_path / "jiggle.toml", {**SCENE, "brush": [jiggle]})
    s = SculptSession(path)
    assert s.full_rerun
    s.commit({"type": "kelvinlet.grab", "center": [0.3, 0.3, 0.0], "radius": 0.3, "displacement": [0.0, 0.1, 0.0]})
    out = s.save(tmp_path / "shot.toml")
    assert np.linalg.norm(final_points(out) - s.points, axis=1).max() <= 1e-6


def test_saving_never_replaces_a_mesh_input_and_writes_toml_only(tmp_path):
    from warp_kelvin.io.sculpt_session import SculptSession

    mesh = tmp_path / "tri.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    before = mesh.read_bytes()
    s = SculptSession(mesh)
    (tmp_path / "link.toml").symlink_to(mesh)
    for target, match in ((mesh, "TOML"), (tmp_path / "link.toml", "never replaces an input")):
        with pytest.raises(wk.SceneError, match=match):
            s.save(target)
    assert mesh.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.toml", "tri.obj"]  # no temporary file left
    assert s.save(tmp_path / "shot.toml").is_file()


def test_sculpt_refuses_an_output_that_is_its_mesh_before_opening(tmp_path, capsys):
    from warp_kelvin.apps.cli import main

    mesh = tmp_path / "tri.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    before = mesh.read_bytes()
    assert main(["sculpt", str(mesh), "-o", str(mesh), "--screenshot", str(tmp_path / "s.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "TOML" in err
    assert mesh.read_bytes() == before and not (tmp_path / "s.png").exists()
