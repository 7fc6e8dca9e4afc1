"""Mesh input: file formats keep their vertex order, transforms follow USD, primitives are closed."""

import re

import numpy as np
import pytest
import trimesh
from pxr import Gf

import warp_kelvin as wk
from warp_kelvin.scene.meshes import enclosed_volume, fan_triangles, rotation_xyz
from warp_kelvin.scene.primitives import PRIMITIVES

from .helpers import open_stage


def scene_with_mesh(mesh):
    return {"mesh": [mesh], "scene": {"frame_end": 2}}


def shuffled_tetrahedra(rng):
    """Two tetrahedra with their vertices in a scrambled order (a loader that reorders would show)."""
    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    vertices = np.vstack([base, base + 2.0])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    faces = np.vstack([faces, faces + 4])
    order = rng.permutation(8)
    inverse = np.argsort(order)
    return vertices[order], inverse[faces]


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_trimesh_formats_keep_the_vertex_order(suffix, tmp_path):
    vertices, faces = shuffled_tetrahedra(np.random.default_rng(0))
    path = tmp_path / f"tets{suffix}"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    scene = wk.Scene.from_dict(scene_with_mesh({"path": path.name}), base_dir=tmp_path)
    np.testing.assert_allclose(scene.rest_points(), vertices, atol=1e-6)
    np.testing.assert_array_equal(scene.meshes[0].face_vertex_indices.reshape(-1, 3), faces)
    assert scene.meshes[0].name == "tets"


def test_stl_keeps_its_corners_welded_into_shared_vertices(tmp_path):
    vertices, faces = shuffled_tetrahedra(np.random.default_rng(1))
    path = tmp_path / "tets.stl"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    scene = wk.Scene.from_dict(scene_with_mesh({"path": str(path)}))
    indices = scene.meshes[0].face_vertex_indices
    np.testing.assert_allclose(scene.rest_points()[indices], vertices[faces.ravel()], atol=1e-6)
    # the file's 3 corners a triangle, welded: one vertex per position the faces use, connected as before
    used = np.unique(faces)
    assert scene.vertex_count == len(used) < 3 * len(faces)
    first_use = [faces.ravel().tolist().index(v) for v in used]
    np.testing.assert_allclose(scene.rest_points(), vertices[faces.ravel()[np.sort(first_use)]], atol=1e-6)
    same = faces.ravel()[:, None] == faces.ravel()[None, :]
    np.testing.assert_array_equal(indices[:, None] == indices[None, :], same)


def test_object_transform_matches_usd_xform_ops():
    """translate, rotate (XYZ, degrees), scale compose like USD's [translate, rotateXYZ, scale] ops."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateInMemory()
    xf = UsdGeom.Xform.Define(stage, "/x")
    xf.AddTranslateOp().Set(Gf.Vec3d(0.5, -1.0, 2.0))
    xf.AddRotateXYZOp().Set(Gf.Vec3f(30.0, -45.0, 60.0))
    xf.AddScaleOp().Set(Gf.Vec3f(1.5, 1.5, 1.5))
    m = np.asarray(xf.ComputeLocalToWorldTransform(0))
    mesh = {"primitive": "box", "translate": [0.5, -1.0, 2.0], "rotate": [30.0, -45.0, 60.0], "scale": 1.5}
    scene = wk.Scene.from_dict(scene_with_mesh(mesh))
    rest, _, _ = PRIMITIVES["box"][0]()
    np.testing.assert_allclose(scene.rest_points(), rest @ m[:3, :3] + m[3, :3], atol=1e-12)
    np.testing.assert_allclose(rotation_xyz([90, 0, 0]) @ rotation_xyz([-90, 0, 0]), np.eye(3), atol=1e-15)


@pytest.mark.parametrize("name", [n for n in PRIMITIVES if n != "plane"])
def test_primitives_are_closed_and_outward(name):
    points, counts, indices = PRIMITIVES[name][0]()
    triangles = fan_triangles(counts, indices)
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    _, multiplicity = np.unique(edges, axis=0, return_counts=True)
    assert np.all(multiplicity == 2)  # every edge shared by exactly two triangles
    assert enclosed_volume(points, triangles) > 0


def test_primitive_size_keys():
    scene = wk.Scene.from_dict(scene_with_mesh({"primitive": "box", "size": [2.0, 1.0, 0.5], "resolution": 4}))
    np.testing.assert_allclose(np.ptp(scene.rest_points(), axis=0), [2.0, 1.0, 0.5])
    assert scene.meshes[0].vertex_count == 6 * 16 + 2  # a 4×4×4 box surface grid
    torus = wk.Scene.from_dict(scene_with_mesh({"primitive": "torus", "major_radius": 1.0, "minor_radius": 0.25}))
    np.testing.assert_allclose(np.ptp(torus.rest_points(), axis=0)[1], 0.5, atol=0.01)


def test_quads_stay_quads():
    scene = wk.Scene.from_dict(scene_with_mesh({"primitive": "cylinder", "resolution": [12, 3]}))
    counts = scene.meshes[0].face_vertex_counts
    assert sorted(set(counts)) == [4, 12] and (counts == 4).sum() == 36


def test_rocks_keep_their_ngons():
    scene = wk.Scene.from_dict(scene_with_mesh({"path": "warp:examples/assets/rocks.usd"}))
    assert max(scene.meshes[0].face_vertex_counts) > 10


def test_duplicate_mesh_names_are_an_error():
    with pytest.raises(wk.SceneError, match="unique"):
        wk.Scene.from_dict({"mesh": [{"primitive": "box"}, {"primitive": "box"}]})


# Polygon files (OBJ, PLY) keep their faces as authored: counts, order and vertex order.
QUAD_CUBE_POINTS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                             [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)[[5, 2, 7, 0, 3, 6, 1, 4]]
_CUBE = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 4, 7, 3]]
_REORDER = np.argsort([5, 2, 7, 0, 3, 6, 1, 4])
QUAD_CUBE_FACES = [[int(_REORDER[i]) for i in f] for f in _CUBE]
# A closed house: a floor of two triangles, two pentagon gables, two quad walls and a two-quad roof.
HOUSE_POINTS = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1], [0, 1, 0], [1, 1, 0], [1, 1, 1], [0, 1, 1],
                         [0.5, 1.5, 0], [0.5, 1.5, 1]], float)
HOUSE_FACES = [[0, 1, 2], [0, 2, 3], [0, 4, 8, 5, 1], [3, 2, 6, 9, 7], [1, 5, 6, 2], [0, 3, 7, 4],
               [4, 7, 9, 8], [5, 8, 9, 6]]


def baked_topology(tmp_path, mesh_file):
    """(points at rest, faceVertexCounts, faceVertexIndices) of /World/<name> after a short bake."""
    from pxr import UsdGeom

    scene = wk.Scene.from_dict({"mesh": [{"name": "m", "path": mesh_file.name}], "scene": {"frame_end": 2}},
                               base_dir=tmp_path)
    wk.bake(scene, tmp_path / "out.usda")
    stage = open_stage(tmp_path / "out.usda")
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/m"))
    return (np.asarray(mesh.GetPointsAttr().Get(1), float), list(mesh.GetFaceVertexCountsAttr().Get()),
            list(mesh.GetFaceVertexIndicesAttr().Get()))


def write_obj(path, points, faces, corner="{v}"):
    lines = ["# exported by a test", "mtllib house.mtl", "o thing"]
    lines += [f"v {x} {y} {z}" for x, y, z in points]
    lines += [f"vt {k / 10} 0.5" for k in range(len(points))] + ["vn 0 1 0", "g walls", "usemtl wood", "s off"]
    lines += ["f " + " ".join(corner.format(v=i + 1, t=i + 1, n=1, neg=i - len(points)) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("corner", ["{v}", "{v}/{t}", "{v}//{n}", "{v}/{t}/{n}", "{neg}/{t}/{n}"])
def test_quad_obj_bakes_to_quads(tmp_path, corner):
    path = write_obj(tmp_path / "cube.obj", QUAD_CUBE_POINTS, QUAD_CUBE_FACES, corner)
    points, counts, indices = baked_topology(tmp_path, path)
    assert counts == [4] * 6
    assert indices == sum(QUAD_CUBE_FACES, [])
    np.testing.assert_allclose(points, QUAD_CUBE_POINTS, atol=1e-7)


def test_mixed_triangle_quad_pentagon_obj_keeps_every_face(tmp_path):
    path = write_obj(tmp_path / "house.obj", HOUSE_POINTS, HOUSE_FACES)
    points, counts, indices = baked_topology(tmp_path, path)
    assert counts == [3, 3, 5, 5, 4, 4, 4, 4]
    assert indices == sum(HOUSE_FACES, [])
    np.testing.assert_allclose(points, HOUSE_POINTS, atol=1e-7)


def write_ply(path, points, faces, fmt, count_type="uchar", index_type="int"):
    """A PLY file written field by field (independent of the reader): extra vertex and face
    properties, and an extra element after the faces, that the reader must step over."""
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    codes = {"uchar": "u1", "char": "i1", "ushort": "u2", "short": "i2", "int": "i4", "uint": "u4"}
    header = ["ply", f"format {fmt} 1.0", "comment made by a test", f"element vertex {len(points)}",
              "property double x", "property double y", "property double z", "property uchar red",
              f"element face {len(faces)}", f"property list {count_type} {index_type} vertex_indices",
              "property float quality", "element edge 1", "property int vertex1", "property int vertex2",
              "end_header"]
    head = ("\n".join(header) + "\n").encode("ascii")
    if order is None:
        rows = [f"{float(x)!r} {float(y)!r} {float(z)!r} 200" for x, y, z in points]
        rows += [f"{len(f)} " + " ".join(map(str, f)) + " 0.5" for f in faces] + ["0 1"]
        path.write_bytes(head + ("\n".join(rows) + "\n").encode("ascii"))
        return path
    body = b"".join(np.array(p, order + "f8").tobytes() + bytes([200]) for p in points)
    for f in faces:
        body += np.array(len(f), order + codes[count_type]).tobytes() + np.array(f, order + codes[index_type]).tobytes()
        body += np.array(0.5, order + "f4").tobytes()
    body += np.array([0, 1], order + "i4").tobytes()
    path.write_bytes(head + body)
    return path


PLY_FORMATS = [("ascii", "uchar", "int"), ("binary_little_endian", "uchar", "int"),
               ("binary_little_endian", "ushort", "uint"), ("binary_big_endian", "int", "ushort"),
               ("binary_big_endian", "char", "short")]


@pytest.mark.parametrize(("fmt", "count_type", "index_type"), PLY_FORMATS)
def test_quad_ply_bakes_to_quads(tmp_path, fmt, count_type, index_type):
    path = write_ply(tmp_path / "cube.ply", QUAD_CUBE_POINTS, QUAD_CUBE_FACES, fmt, count_type, index_type)
    points, counts, indices = baked_topology(tmp_path, path)
    assert counts == [4] * 6
    assert indices == sum(QUAD_CUBE_FACES, [])
    np.testing.assert_allclose(points, QUAD_CUBE_POINTS, atol=1e-7)


@pytest.mark.parametrize(("fmt", "count_type", "index_type"), PLY_FORMATS[:3])
def test_mixed_polygon_ply_keeps_every_face(tmp_path, fmt, count_type, index_type):
    path = write_ply(tmp_path / "house.ply", HOUSE_POINTS, HOUSE_FACES, fmt, count_type, index_type)
    points, counts, indices = baked_topology(tmp_path, path)
    assert counts == [3, 3, 5, 5, 4, 4, 4, 4]
    assert indices == sum(HOUSE_FACES, [])
    np.testing.assert_allclose(points, HOUSE_POINTS, atol=1e-7)


@pytest.mark.parametrize(("name", "text", "fragment"), [
    ("bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n", r"bad\.obj line 5: face index 4 is out of range"),
    ("bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", r"bad\.obj line 4: face index -4 is out of range"),
    ("bad.obj", "v 0 0 0\nv 1 0 x\n", r"bad\.obj line 2: vertex coordinates"),
    ("bad.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n", r"bad\.obj line 3: a face needs at least 3 corners"),
    ("bad.obj", "v 0 0 0\n", "no mesh"),
    ("bad.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
     r"bad\.ply: face 0 has vertex index 7, out of range"),
    ("bad.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                "end_header\n0 0 0\n1 0 0\n", r"bad\.ply: the file ends in vertex 2 of 3"),
    ("bad.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                "property float z\nend_header\n" + "\0" * 20, r"bad\.ply: the file ends in vertex"),
    ("bad.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n",
     r"bad\.ply header line 4: unknown property type 'float128'"),
])
def test_malformed_polygon_files_name_the_file_and_the_line(tmp_path, name, text, fragment):
    (tmp_path / name).write_text(text)
    with pytest.raises(wk.SceneError, match=r"key 'mesh(\[0\]|\.0)\.path'") as info:
        wk.Scene.from_dict({"mesh": [{"name": "m", "path": name}]}, base_dir=tmp_path)
    assert re.search(fragment, str(info.value)), str(info.value)
