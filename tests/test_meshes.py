"""Mesh input: file formats keep their vertex order, transforms follow USD, primitives are closed."""

import numpy as np
import pytest
import trimesh
from pxr import Gf

import warp_kelvin as wk
from warp_kelvin.scene.meshes import enclosed_volume, fan_triangles, rotation_xyz
from warp_kelvin.scene.primitives import PRIMITIVES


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


def test_stl_keeps_its_per_face_corners(tmp_path):
    vertices, faces = shuffled_tetrahedra(np.random.default_rng(1))
    path = tmp_path / "tets.stl"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    scene = wk.Scene.from_dict(scene_with_mesh({"path": str(path)}))
    np.testing.assert_allclose(scene.rest_points()[scene.meshes[0].face_vertex_indices], vertices[faces.ravel()],
                               atol=1e-6)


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
