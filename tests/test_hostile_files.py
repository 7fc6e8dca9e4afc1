"""Hostile mesh files, paths and numbers that once got past the loaders: each is refused with exit
status 2 and one message naming the file and the key (nothing written, an earlier output
unchanged), or, for the API, a ValueError subclass; and what a real tool writes (an OBJ with a
byte-order mark) is read as written."""

import os
import sys

import numpy as np
import pytest

import warp_kelvin as wk

from .helpers import open_stage
from .test_bad_input import EARLIER, GRAB, assert_refused, base_scene, prepare, run

USD_MESH = """#usda 1.0
(
    metersPerUnit = {meters}
)
def Mesh "M" {{
    {points}
    int[] faceVertexCounts = {counts}
    int[] faceVertexIndices = {indices}
    {extra}
}}
"""
SQUARE = "point3f[] points = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]"


def usd(tmp_path, *, meters=1, points=SQUARE, counts="[3, 3]", indices="[0, 1, 2, 0, 2, 3]", extra=""):
    """A scene whose one mesh is this USD file (and an earlier output beside it) -> the scene's path."""
    (tmp_path / "m.usda").write_text(USD_MESH.format(meters=meters, points=points, counts=counts, indices=indices,
                                                     extra=extra))
    scene = base_scene()
    scene["mesh"] = [{"name": "m", "path": "m.usda"}]
    return prepare(tmp_path, scene)


USD_CASES = {
    "face index past the points": ({"indices": "[0, 1, 7, 0, 2, 3]"}, ["vertex index 7", "out of range", "0 … 3"]),
    "negative face index": ({"indices": "[0, 1, -1, 0, 2, 3]"}, ["vertex index -1"]),
    "index at int32's largest": ({"indices": "[0, 1, 2147483647, 0, 2, 3]"}, ["2147483647"]),
    "counts past the indices": ({"counts": "[3, 4]"}, ["add up to 7", "6 face vertex indices"]),
    "a face of two corners": ({"counts": "[2, 4]"}, ["face 0 has 2 vertices", "at least 3"]),
    "a negative face count": ({"counts": "[-3, 9]"}, ["face 0 has -3 vertices"]),
    "metersPerUnit 0": ({"meters": 0}, ["metersPerUnit is 0", "> 0"]),
    "metersPerUnit negative": ({"meters": -1}, ["metersPerUnit is -1", "> 0"]),
    "points a string": ({"points": 'string points = "abc"'}, ["not 3-vectors", "point3f[]"]),
    "primvar interpolation unknown": ({"extra": 'float[] primvars:foo = [1, 2, 3, 4] (interpolation = "bogus")'},
                                      ["primvar 'foo'", "'bogus'", "faceVarying"]),
    "a scale beyond float32": ({"extra": 'double3 xformOp:scale = (1e300, 1, 1)\n    uniform token[] xformOpOrder = '
                                         '["xformOp:scale"]'}, ["beyond float32's range", "vertex 1"]),
}


@pytest.mark.parametrize("case", list(USD_CASES))
def test_a_hostile_usd_mesh_is_refused_naming_the_file(case, tmp_path, capsys):
    change, fragments = USD_CASES[case]
    scene = usd(tmp_path, **change)
    for command in (["check", scene], ["bake", scene, "-o", tmp_path / "out.usdc"]):
        assert_refused(tmp_path, capsys, command, ["'mesh[0].path'", "m.usda", *fragments])


def test_an_obj_vertex_beyond_float32_is_refused_in_float64_too(tmp_path, capsys):
    """The USD output's points are float32: a vertex float64 holds but float32 does not would be written
    as inf (a float64 scene once did so with exit 0)."""
    (tmp_path / "m.obj").write_text("v 1e39 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    scene = base_scene()
    scene["scene"]["precision"] = "float64"
    scene["mesh"] = [{"name": "m", "path": "m.obj"}]
    path = prepare(tmp_path, scene)
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc"],
                   ["'mesh[0].path'", "beyond float32's range", "vertex 0", "1e+39"])


@pytest.mark.parametrize(("primitive", "resolution", "least"),
                         [("uv-sphere", [8, 1], "[3, 2]"), ("cylinder", [2, 4], "[3, 1]"), ("torus", [8, 2], "[3, 3]")])
def test_a_primitive_with_too_few_cells_is_refused(primitive, resolution, least, tmp_path, capsys):
    scene = base_scene()
    scene["mesh"] = [{"name": "p", "primitive": primitive, "resolution": resolution}]
    path = prepare(tmp_path, scene)
    assert_refused(tmp_path, capsys, ["check", path], ["'mesh[0].resolution'", str(resolution), least])


@pytest.mark.parametrize("least", [[3, 2], [3, 1], [3, 3]])
def test_the_fewest_cells_allowed_build_closed_primitives(least, tmp_path, capsys):
    primitive = {(3, 2): "uv-sphere", (3, 1): "cylinder", (3, 3): "torus"}[tuple(least)]
    scene = base_scene()
    scene["mesh"] = [{"name": "p", "primitive": primitive, "resolution": least}]
    path = prepare(tmp_path, scene)
    code, _, err = run(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc", "--quiet"])
    assert code == 0, err


def test_a_number_no_float_holds_is_refused_naming_its_key(tmp_path, capsys):
    path = prepare(tmp_path, base_scene())
    path.write_text(path.read_text().replace("radius = 0.2", "radius = 1" + "0" * 400))
    assert_refused(tmp_path, capsys, ["check", path], ["'brush[0].radius'", "401 digits", "beyond any float"])


def test_the_api_refuses_a_brush_type_that_is_not_a_name_and_a_number_no_float_holds():
    with pytest.raises(wk.BrushError, match="unknown brush type"):
        wk.brush_from_dict({"type": ["kelvinlet.grab"]})
    with pytest.raises(wk.BrushError, match="'radius'.*beyond any float"):
        wk.brush_from_dict({"type": "kelvinlet.grab", "center": [0, 0, 0], "radius": 10**400,
                            "displacement": [0, 1, 0]})


def test_an_output_that_is_a_symlink_loop_or_too_long_a_name_is_refused_first(tmp_path, capsys):
    path = prepare(tmp_path, base_scene())
    (tmp_path / "loop.usdc").symlink_to("loop.usdc")
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "loop.usdc"], ["'output'", "symlink loop"])
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / ("a" * 240 + ".usdc")],
                   ["'output'", "name is too long", "at most"])
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / ("a" * 300 + ".usdc")], ["'output'"])


@pytest.mark.skipif(sys.platform == "win32", reason="named pipes are POSIX")
def test_a_pipe_for_the_scene_or_a_mesh_is_refused_without_waiting_for_a_writer(tmp_path, capsys):
    os.mkfifo(tmp_path / "shot_pipe.toml")
    assert_refused(tmp_path, capsys, ["check", tmp_path / "shot_pipe.toml"], ["shot_pipe.toml", "not a regular file"])
    os.mkfifo(tmp_path / "m.obj")
    scene = base_scene()
    scene["mesh"] = [{"name": "m", "path": "m.obj"}]
    path = prepare(tmp_path, scene)
    assert_refused(tmp_path, capsys, ["check", path], ["'mesh[0].path'", "not a regular file"])


def test_an_obj_with_a_byte_order_mark_keeps_its_first_vertex(tmp_path, capsys):
    (tmp_path / "m.obj").write_bytes(b"\xef\xbb\xbfv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    scene = base_scene()
    scene["mesh"] = [{"name": "m", "path": "m.obj"}]
    scene["brush"] = []
    path = prepare(tmp_path, scene)
    code, _, err = run(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc", "--quiet"])
    assert code == 0, err
    from pxr import UsdGeom

    stage = open_stage(tmp_path / "out.usdc")  # held: its prims are valid while it lives
    points = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath("/World/m")).GetPointsAttr().Get(1))
    np.testing.assert_array_equal(points, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert (tmp_path / "out.usdc").read_bytes() != EARLIER


def test_the_preview_of_a_usd_file_refuses_faces_outside_its_points(tmp_path):
    """The renderer reads a file's faces unchecked (an index past the points crashed it): the preview's
    reader of a USD file refuses them first, naming the prim."""
    from warp_kelvin.io.preview import USDFrames

    usd(tmp_path, indices="[0, 1, 7, 0, 2, 3]")
    with pytest.raises(wk.SceneError, match="m.usda:/M.*vertex index 7"):
        USDFrames(tmp_path / "m.usda").meshes()
    usd(tmp_path)
    frames = USDFrames(tmp_path / "m.usda")
    (name, rest, counts, indices), = frames.meshes()
    assert name == "M" and rest.shape == (4, 3) and counts.tolist() == [3, 3]


def test_an_error_shows_a_long_list_by_its_first_items_and_its_length():
    """A message about 2,000 pins shows the first few and the count, not 60 kB of numbers; short
    values are shown whole."""
    pins = [[1.0 + 0.01 * i, 0.0, 0.0] for i in range(2000)]
    text = str(wk.BrushError("the pins make a singular system", key="pins", value=pins))
    assert len(text) < 400 and "[1.0, 0.0, 0.0], [1.01, 0.0, 0.0]" in text and "(2000 items)" in text
    assert str(wk.SceneError("bad", key="center", value=[1.0, 2.0])) == "key 'center' = [1.0, 2.0]: bad"


def test_a_pin_region_found_bad_while_baking_names_the_scene_and_the_brush(tmp_path, capsys):
    """pins_from's pins are placed when the brush starts, during the bake: a pin at the centre is
    refused then, naming the scene file and the brush as a load-time error does."""
    scene = base_scene()
    scene["mesh"][0]["resolution"] = [4, 2, 2]
    scene["brush"] = [GRAB | {"name": "hold", "center": [0.0, 0.1, 0.1],  # a vertex of the box's surface
                              "pins_from": {"mesh": "bar", "box": [[-0.05, 0.05, 0.05], [0.05, 0.15, 0.15]]}}]
    path = prepare(tmp_path, scene)
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc", "--quiet"],
                   [str(path), "brush 0 ('hold')", "at the brush centre"])


def test_an_empty_output_path_is_refused_not_taken_as_the_default(tmp_path, capsys):
    path = prepare(tmp_path, base_scene())
    assert_refused(tmp_path, capsys, ["bake", path, "-o", ""], ["'output'"])
