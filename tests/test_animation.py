"""Animated input: USD mesh caches, UsdSkel skinning and transform keys, with the brushes' displacement
added (P = A + R·D), ``dynamic.follow`` loads from the motion, and frame independence.

References are independent of the code under test: pxr reading back the source's own samples,
``UsdSkel.BakeSkinning``, rigid transforms written out in NumPy, and the mpmath closed forms of the
dynamic Kelvinlet pulse (tests/dynamic_reference.py) convolved with a load computed here.
"""

import math
import re

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

import warp_kelvin as wk
from warp_kelvin.scene.timeline import Run, simulate

from . import dynamic_reference as ref
from .helpers import write_scene


def plane_points(n=5, size=1.0):
    xs = np.linspace(-size / 2, size / 2, n)
    pts = np.array([[x, 0.0, z] for z in xs for x in xs])
    quads = [[j * n + i, j * n + i + 1, (j + 1) * n + i + 1, (j + 1) * n + i]
             for j in range(n - 1) for i in range(n - 1)]
    return pts, np.array(quads)


def cache_motion(points, code):
    """The source's animation at time code ``code``: a translation and a bend (not rigid)."""
    out = points.copy()
    out[:, 0] += 0.05 * code
    out[:, 1] += 0.1 * np.sin(0.3 * code) * out[:, 0] ** 2
    return out


def make_cache(path, codes, *, tcps=24.0, topology_change=False, count_change=False):
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(tcps)
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    mesh = UsdGeom.Mesh.Define(stage, "/Root/Geo/body")
    pts, quads = plane_points()
    mesh.CreateFaceVertexCountsAttr([4] * len(quads))
    indices = mesh.CreateFaceVertexIndicesAttr(quads.ravel().tolist())
    attr = mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))  # the rest pose
    for code in codes:
        posed = cache_motion(pts, code)
        if count_change and code == codes[-1]:
            posed = posed[:-1]
        attr.Set(Vt.Vec3fArray.FromNumpy(posed.astype(np.float32)), code)
    if topology_change:
        indices.Set(quads[:, ::-1].ravel().tolist(), codes[-1])
    stage.GetRootLayer().Save()
    return pts


def scene_dict(mesh, *, frame_end=10, brushes=(), fps=24.0, substeps=2, precision="float32", material=None):
    return {"scene": {"name": "anim", "fps": fps, "frame_start": 1, "frame_end": frame_end, "substeps": substeps,
                      "precision": precision},
            "mesh": [mesh], "material": material or {"poisson_ratio": 0.3}, "brush": list(brushes)}


def frames_of(scene, frames=None):
    run = Run(scene)
    return {f: p.numpy().reshape(-1, 3).astype(np.float64).copy() for f, _, p in run.frames(frames)}


GRAB = {"type": "kelvinlet.grab", "center": [0.2, 0.0, 0.1], "radius": 0.2, "displacement": [0.0, 0.08, 0.0],
        "duration": 0.1}


# -- animated input ----------------------------------------------------------------------------------


def test_mesh_cache_without_brushes_is_the_input(tmp_path):
    make_cache(tmp_path / "cache.usda", range(1, 11))
    scene = wk.Scene.from_dict(scene_dict({"name": "body", "path": "cache.usda"}), base_dir=tmp_path)
    out = tmp_path / "out.usdc"
    wk.bake(scene, out)
    source_stage, baked_stage = Usd.Stage.Open(str(tmp_path / "cache.usda")), Usd.Stage.Open(str(out))
    source = UsdGeom.Mesh(source_stage.GetPrimAtPath("/Root/Geo/body"))
    baked = UsdGeom.Mesh(baked_stage.GetPrimAtPath("/World/body"))
    for f in range(1, 11):
        a = np.asarray(source.GetPointsAttr().Get(f), dtype=np.float64)
        b = np.asarray(baked.GetPointsAttr().Get(f), dtype=np.float64)
        assert np.abs(a - b).max() <= 1e-6


def test_mesh_cache_with_a_sculpt_adds_the_rotated_displacement(tmp_path):
    """P − A is the still sculpt's displacement rotated by each vertex's one-ring rotation: its
    length is the still displacement's length (rotations keep lengths)."""
    make_cache(tmp_path / "cache.usda", range(1, 11))
    mesh = {"name": "body", "path": "cache.usda"}
    scene = wk.Scene.from_dict(scene_dict(mesh, brushes=[GRAB]), base_dir=tmp_path)
    posed = frames_of(scene)
    pts, _ = plane_points()
    still = wk.Scene.from_dict(scene_dict({"name": "body", "primitive": "plane", "size": [1.0, 1.0],
                                           "resolution": [4, 4]}, brushes=[GRAB]))
    assert np.allclose(np.sort(still.rest_points(), axis=0), np.sort(pts, axis=0))  # the same grid
    order = np.lexsort((still.rest_points()[:, 0], still.rest_points()[:, 2]))
    still_d = {f: p[order] - still.rest_points()[order] for f, p in frames_of(still).items()}
    rest_order = np.lexsort((pts[:, 0], pts[:, 2]))
    for f in (4, 10):
        d = posed[f] - cache_motion(pts, f)
        assert np.max(np.abs(d)) > 0.01  # the sculpt is there
        assert np.allclose(np.linalg.norm(d[rest_order], axis=1), np.linalg.norm(still_d[f], axis=1), atol=2e-6)


def test_time_mapping_offset_scale_and_time_codes_per_second(tmp_path):
    """A 48 tcps source played in a 24 fps scene with time_offset 2, time_scale 0.5: frame f reads time
    code (f − 2)·0.5·48/24 = f − 2."""
    make_cache(tmp_path / "cache.usda", range(0, 13), tcps=48.0)
    mesh = {"name": "body", "path": "cache.usda", "time_offset": 2.0, "time_scale": 0.5}
    scene = wk.Scene.from_dict(scene_dict(mesh, frame_end=12), base_dir=tmp_path)
    pts, _ = plane_points()
    for f, p in frames_of(scene).items():
        code = min(max(f - 2, 0), 12)
        assert np.abs(p - cache_motion(pts, code)).max() <= 1e-6


def test_changing_topology_or_point_count_is_refused(tmp_path):
    make_cache(tmp_path / "faces.usda", range(1, 4), topology_change=True)
    with pytest.raises(wk.SceneError, match="topology changes") as err:
        wk.Scene.from_dict(scene_dict({"name": "body", "path": "faces.usda"}), base_dir=tmp_path)
    assert err.value.key == "mesh[0].path"
    make_cache(tmp_path / "count.usda", range(1, 4), count_change=True)
    with pytest.raises(wk.SceneError, match="point count changes") as err:  # when the scene loads
        wk.Scene.from_dict(scene_dict({"name": "body", "path": "count.usda"}), base_dir=tmp_path)
    assert err.value.key == "mesh[0].path" and "count.usda:/Root/Geo/body" in str(err.value)


def make_skel(path):
    """A two-joint skinned bar with a blend shape, under a translated SkelRoot."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(24)
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdSkel.Root.Define(stage, "/Char")
    UsdGeom.Xformable(root.GetPrim()).AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, 0.5))
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    joints = ["hip", "hip/knee"]
    skel.CreateJointsAttr(joints)
    skel.CreateBindTransformsAttr([Gf.Matrix4d(1), Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 1, 0))])
    skel.CreateRestTransformsAttr([Gf.Matrix4d(1), Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 1, 0))])
    anim = UsdSkel.Animation.Define(stage, "/Char/Skel/Anim")
    anim.CreateJointsAttr(joints)
    anim.CreateBlendShapesAttr(["bulge"])
    for t in range(1, 11):
        anim.CreateTranslationsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(0.05 * t, 0, 0), Gf.Vec3f(0, 1, 0)]), t)
        q = Gf.Rotation(Gf.Vec3d(0, 0, 1), 6.0 * t).GetQuat()
        anim.CreateRotationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1), Gf.Quatf(q)]), t)
        anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1), Gf.Vec3h(1, 1, 1)]), t)
        anim.CreateBlendShapeWeightsAttr().Set(Vt.FloatArray([0.1 * t]), t)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    mesh = UsdGeom.Mesh.Define(stage, "/Char/Body")
    pts = np.array([[x, y, z] for y in (0.0, 0.5, 1.0, 1.5, 2.0) for z in (-0.2, 0.2) for x in (-0.2, 0.2)])
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
    quads = []
    for k in range(4):
        a = 4 * k
        quads += [[a, a + 1, a + 5, a + 4], [a + 2, a + 6, a + 7, a + 3], [a, a + 4, a + 6, a + 2],
                  [a + 1, a + 3, a + 7, a + 5]]
    mesh.CreateFaceVertexCountsAttr([4] * len(quads))
    mesh.CreateFaceVertexIndicesAttr(np.ravel(quads).tolist())
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    w = np.clip(pts[:, 1] / 2.0, 0.0, 1.0)
    binding.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray([0, 1] * len(pts)))
    binding.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray.FromNumpy(
        np.stack([1 - w, w], axis=1).ravel().astype(np.float32)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1))
    shape = UsdSkel.BlendShape.Define(stage, "/Char/Body/bulge")
    shape.CreateOffsetsAttr(Vt.Vec3fArray([Gf.Vec3f(0.3, 0, 0)] * 4))
    shape.CreatePointIndicesAttr(Vt.IntArray([8, 9, 10, 11]))
    binding.CreateBlendShapesAttr(["bulge"])
    binding.CreateBlendShapeTargetsRel().SetTargets([shape.GetPath()])
    stage.GetRootLayer().Save()


def test_usdskel_without_brushes_matches_bake_skinning(tmp_path):
    make_skel(tmp_path / "char.usda")
    scene = wk.Scene.from_dict(scene_dict({"name": "body", "path": "char.usda"}), base_dir=tmp_path)
    assert scene.meshes[0].animation.kind == "skel"
    out = tmp_path / "out.usdc"
    wk.bake(scene, out)
    baked_stage = Usd.Stage.Open(str(out))
    baked = UsdGeom.Mesh(baked_stage.GetPrimAtPath("/World/body"))
    reference = Usd.Stage.Open(str(tmp_path / "char.usda"))
    reference.SetEditTarget(reference.GetSessionLayer())  # the source file is never written
    assert UsdSkel.BakeSkinning(reference.Traverse(), Gf.Interval(1, 10))
    mesh = UsdGeom.Mesh(reference.GetPrimAtPath("/Char/Body"))
    moved = 0.0
    for f in range(1, 11):
        local = np.asarray(mesh.GetPointsAttr().Get(f), dtype=np.float64)
        m = np.asarray(mesh.ComputeLocalToWorldTransform(f))
        world = local @ m[:3, :3] + m[3, :3]
        got = np.asarray(baked.GetPointsAttr().Get(f), dtype=np.float64)
        assert np.abs(got - world).max() <= 1e-6
        moved = max(moved, float(np.abs(world - scene.rest_points()).max()))
    assert moved > 0.3  # the skeleton and the blend shape really moved it


def test_usdskel_with_a_sculpt_adds_the_rotated_displacement(tmp_path):
    """On the skinned bar, P − A has the length of the still sculpt's displacement on the bind pose
    (the same mesh written without a skeleton), vertex by vertex."""
    make_skel(tmp_path / "char.usda")
    grab = {"type": "kelvinlet.grab", "center": [0.2, 1.5, 0.2], "radius": 0.3, "displacement": [0.05, 0.0, 0.05],
            "duration": 0.1}
    scene = wk.Scene.from_dict(scene_dict({"name": "body", "path": "char.usda"}, brushes=[grab]), base_dir=tmp_path)
    mesh = scene.meshes[0]
    still_stage = Usd.Stage.CreateNew(str(tmp_path / "still.usda"))
    UsdGeom.SetStageMetersPerUnit(still_stage, 1.0)
    still_mesh = UsdGeom.Mesh.Define(still_stage, "/body")
    still_mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(mesh.rest_points.astype(np.float32)))
    still_mesh.CreateFaceVertexCountsAttr(mesh.face_vertex_counts.tolist())
    still_mesh.CreateFaceVertexIndicesAttr(mesh.face_vertex_indices.tolist())
    still_stage.GetRootLayer().Save()
    still = wk.Scene.from_dict(scene_dict({"name": "body", "path": "still.usda"}, brushes=[grab]), base_dir=tmp_path)
    assert np.abs(still.rest_points() - scene.rest_points()).max() < 1e-6
    posed, flat = frames_of(scene), frames_of(still)
    for f in (5, 10):
        d = np.linalg.norm(posed[f] - mesh.animation.points(f), axis=1)
        d_still = np.linalg.norm(flat[f] - still.rest_points(), axis=1)
        assert d_still.max() > 0.02
        assert np.abs(d - d_still).max() <= 2e-6


# -- transform keys and sculpts that ride along --------------------------------------------------------


def keyed_sphere(keys, brushes=(), *, frame_end=12, precision="float32", substeps=2, fps=24.0):
    mesh = {"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2, "keys": keys}
    return wk.Scene.from_dict(scene_dict(mesh, frame_end=frame_end, brushes=brushes, precision=precision,
                                         substeps=substeps, fps=fps))


def rot_y(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # column vectors (USD rotateY)


def test_a_rigidly_rotating_input_carries_a_rest_pose_sculpt_rigidly():
    keys = {"rotate": [[1, 0, 0, 0], [12, 0, 150, 0]], "translate": [[1, 0, 0, 0], [12, 0.3, 0.5, 0]],
            "interpolation": "linear"}
    scene = keyed_sphere(keys, [GRAB])
    still = frames_of(keyed_sphere({"rotate": [[1, 0, 0, 0]]}, [GRAB]))
    rest = scene.rest_points()
    size = float(np.ptp(rest, axis=0).max())
    for f, p in frames_of(scene).items():
        s = (f - 1) / 11
        Q, T = rot_y(150 * s), np.array([0.3, 0.5, 0.0]) * s
        expected = still[f] @ Q.T + T  # pivot: the rest bounds' centre, the origin here
        assert np.abs(p - expected).max() <= 1e-6 * size
    assert np.abs(still[12] - rest).max() > 0.01


def test_keys_hold_outside_and_ease_at_the_ends():
    scene = keyed_sphere({"translate": [[3, 0, 0, 0], [9, 0, 1, 0]]})
    frames = frames_of(scene)
    rest = scene.rest_points()
    assert np.allclose(frames[1], rest, atol=1e-6) and np.allclose(frames[3], rest, atol=1e-6)
    assert np.allclose(frames[12] - rest, [0, 1, 0], atol=1e-6)
    assert np.allclose(frames[6] - rest, [0, 0.5, 0], atol=1e-6)  # the middle of a symmetric ease
    a = wk.scene.animation.hermite(np.array([3.0, 9.0]), np.array([[0.0], [1.0]]), 3.01, flat_ends=True)
    assert a[0] < 1e-4  # flat tangent: it starts slowly


def test_bad_keys_are_refused():
    with pytest.raises(wk.SceneError) as err:
        keyed_sphere({"translate": [[3, 0, 0, 0], [3, 0, 1, 0]]})
    assert err.value.key == "mesh[0].keys.translate[1][0]"
    with pytest.raises(wk.SceneError) as err:
        keyed_sphere({"scale": [[1, 1.0], [2, -1.0]]})
    assert err.value.key == "mesh[0].keys.scale[1][1]"
    with pytest.raises(wk.SceneError) as err:
        keyed_sphere({"spin": [[1, 0]]})
    assert err.value.key == "mesh[0].keys.spin"
    with pytest.raises(wk.SceneError) as err:
        wk.Scene.from_dict(scene_dict({"name": "b", "primitive": "box", "time_offset": 3.0}))
    assert err.value.key == "mesh[0].time_offset"


# -- dynamic.follow ------------------------------------------------------------------------------------


def follow(region_box=((-0.6, -0.6, -0.6), (0.6, 0.6, 0.6)), mesh="ball", **extra):
    return {"type": "dynamic.follow", "radius": 0.15, "region": {"mesh": mesh, "box": [list(region_box[0]),
                                                                                         list(region_box[1])]},
            **extra}


def test_uniform_motion_makes_no_secondary_motion():
    """Constant velocity (keys beyond the frame range, linear) and a constant spin about the region's
    centre: no acceleration of the centre, so D = P − A is zero to 1e-9 of the motion."""
    keys = {"translate": [[-100, -5, 0, 0], [200, 10, 0, 0]], "rotate": [[-100, 0, -200, 0], [200, 0, 400, 0]],
            "interpolation": "linear"}
    scene = keyed_sphere(keys, [follow()], precision="float64")
    animation = scene.meshes[0].animation
    for f, p in frames_of(scene).items():
        A = animation.points(f)
        motion = np.abs(A - scene.rest_points()).max()
        assert np.abs(p - A).max() <= 1e-9 * motion


def test_doubling_the_mass_doubles_the_displacement():
    keys = {"translate": [[1, 0, 0, 0], [4, 0.3, 0, 0], [6, 0.3, 0.2, 0]]}
    one = keyed_sphere(keys, [follow(mass=0.002)], precision="float64")
    two = keyed_sphere(keys, [follow(mass=0.004)], precision="float64")
    animation = one.meshes[0].animation
    a, b = frames_of(one), frames_of(two)
    for f in a:
        d1, d2 = a[f] - animation.points(f), b[f] - animation.points(f)
        assert np.abs(d2 - 2 * d1).max() <= 1e-9 * max(np.abs(d1).max(), 1e-12)
    assert np.abs(a[8] - animation.points(8)).max() > 1e-4


def line_scene(*, box_half=0.03, frame_end=240, mass=0.01, keys=None):
    """A plane in xz translated along x until a stop; the region is its centre."""
    mesh = {"name": "sheet", "primitive": "plane", "size": [3.0, 3.0], "resolution": [60, 60],
            "keys": keys or {"translate": [[1, 0, 0, 0], [11, 0.25, 0, 0], [100, 0.25, 0, 0]],
                             "interpolation": "linear"}}
    brush = {"type": "dynamic.follow", "radius": 0.05, "mass": mass,
             "region": {"mesh": "sheet", "box": [[-box_half, -1, -box_half], [box_half, 1, box_half]]}}
    return wk.Scene.from_dict(scene_dict(mesh, frame_end=frame_end, brushes=[brush], fps=240.0, substeps=1,
                                         precision="float64", material={"poisson_ratio": 0.25}))


def test_a_translation_that_stops_sends_waves_at_the_wave_speeds():
    """The stop at frame 11 (t = 10/240 s) is one impulse along x. Along x the pressure wave's pulse
    peaks at r/α after it, across (along z) the shear wave's at r/β: within one substep."""
    scene = line_scene()
    animation = scene.meshes[0].animation
    material = wk.Material(poisson_ratio=0.25)
    alpha, beta = math.sqrt(3.0), 1.0  # ν = 1/4: λ = μ, α = √(3μ/ρ)
    assert wk.brushes.dynamic.wave_speeds(material)[:2] == pytest.approx((alpha, beta))
    frames = frames_of(scene)
    rest = scene.rest_points()
    t_stop, h = 10 / 240, 1 / 240
    D = {f: p - animation.points(f) for f, p in frames.items()}
    checked = 0
    for axis, speed in ((0, alpha), (2, beta)):
        other = 2 - axis
        for r in (0.5, 0.8):
            i = int(np.argmin(np.abs(rest[:, axis] - r) + np.abs(rest[:, other]) * 10))
            assert abs(rest[i, axis] - r) < 0.03 and abs(rest[i, other]) < 1e-9
            r_i = float(rest[i, axis])
            series = np.array([np.linalg.norm(D[f][i]) for f in sorted(D)])
            times = (np.array(sorted(D)) - 1) / 240
            peak = times[int(np.argmax(series))]
            assert abs(peak - (t_stop + r_i / speed)) <= h, (axis, r, peak, t_stop + r_i / speed)
            checked += 1
    assert checked == 4


def test_follow_displacement_is_the_convolution_of_the_pulse_with_the_load():
    """D(x, t) = Σ_j G_pulse(x − c0, t − t_j)·p_j with p_j = −m Δ²c(t_j)/h, c the region centre's
    track (piecewise linear keys here, computed in this test), against the mpmath closed forms."""
    keys = {"translate": [[1, 0, 0, 0], [4, 0.05, 0.02, 0], [7, 0.05, 0.06, -0.03], [9, 0.0, 0.0, 0.0]],
            "interpolation": "linear"}
    mass, eps = 0.003, 0.15
    scene = keyed_sphere(keys, [follow(mass=mass)], frame_end=10, precision="float64", substeps=2)
    rest = scene.rest_points()
    c0 = rest.mean(axis=0)  # the box holds every vertex
    fps, substeps = 24.0, 2
    h = 1 / (fps * substeps)
    key_frames = np.array([k[0] for k in keys["translate"]], float)
    key_values = np.array([k[1:] for k in keys["translate"]], float)

    def centre(t):
        f = 1 + t * fps
        return c0 + np.array([np.interp(f, key_frames, key_values[:, c]) for c in range(3)])

    grid = np.arange(1, int(round(9 / 24 / h)) + 1) * h
    loads = [(t, -mass * (centre(t + h) - 2 * centre(t) + centre(t - h)) / h) for t in grid]
    loads = [(t, p) for t, p in loads if np.linalg.norm(p) > 1e-12]
    assert len(loads) == 3  # the kinks at frames 4, 7 and 9
    picked = [0, 5, 17, 40, 77]
    for f in (6, 10):
        t = (f - 1) / fps
        got = frames_of(scene, range(f, f + 1))[f]
        D = got - scene.meshes[0].animation.points(f)
        expected = np.zeros((len(picked), 3))
        for k, i in enumerate(picked):
            for t_j, p in loads:
                if t_j <= t:
                    expected[k] += ref.grab("pulse", rest[i] - c0, p, t - t_j, eps, 1.0, 0.3, 1.0)
        assert np.abs(D[picked] - expected).max() <= 1e-6 * np.abs(expected).max()


def test_waves_ride_with_a_body_that_moves_rigidly_after_an_impulse():
    """An impulse at t = 0.05 s, then a rigid rotation and translation from frame 4 on: Rᵀ(P − A) is
    the still body's displacement to 1e-9."""
    impulse = {"type": "dynamic.grab", "center": [0.5, 0.0, 0.0], "radius": 0.2, "profile": "impulse",
               "displacement": [0.0, 0.05, 0.0], "start": 0.05, "evaluation": "rest"}
    keys = {"rotate": [[4, 0, 0, 0], [12, 20, 90, 0]], "translate": [[4, 0, 0, 0], [12, 1.0, 0.5, 0.0]]}
    moving = keyed_sphere(keys, [impulse], precision="float64")
    still = keyed_sphere({"rotate": [[1, 0, 0, 0]]}, [impulse], precision="float64")
    rest = moving.rest_points()
    a, b = frames_of(moving), frames_of(still)
    animation = moving.meshes[0].animation
    for f in a:
        Q = animation.rotation(f)
        body = (a[f] - animation.points(f)) @ Q  # Qᵀ d for row vectors
        d_still = b[f] - rest
        assert np.abs(body - d_still).max() <= 1e-9 * max(np.abs(d_still).max(), 1e-12)
    assert np.abs(b[12] - rest).max() > 1e-3


def test_settled_impulses_retire_and_the_residual_is_below_the_stated_bound():
    """A long shot of many kicks: the active set stays small, and an impulse's field after its
    retirement time stays below 1e-7 of its peak (float64 kernel, sampled over vertices and times)."""
    keys = {"translate": [[f, 0.02 * (f % 3), 0, 0] for f in range(1, 1200, 4)], "interpolation": "linear"}
    scene = keyed_sphere(keys, [follow(mass=0.001)], frame_end=1200, precision="float64")
    run = Run(scene)
    dyn = run.dynamics
    times, _ = scene.brushes[0].impulses
    assert len(times) > 150
    counts = [len(dyn.active((f - 1) / 24.0)) for f in range(1, 1201, 10)]
    assert max(counts) < len(times) / 4
    # one impulse alone: its field at and after its retirement
    single = keyed_sphere({"translate": [[1, 0, 0, 0], [2, 0.02, 0, 0], [30, 0.02, 0, 0]],
                           "interpolation": "linear"}, [follow(mass=0.001)], frame_end=200, precision="float64")
    single_run = Run(single)
    first = single_run.dynamics.active(1 / 24.0)[0]
    retire = single_run.dynamics._retire(first)
    animation = single.meshes[0].animation
    eps = 0.15
    rest = single.rest_points()
    c0 = rest.mean(axis=0)
    t_j, p = first.onset, first.record.vector
    peak = max(np.linalg.norm(ref.grab("pulse", [1e-6, 0, 0], p, t, eps, 1.0, 0.3, 1.0))
               for t in np.linspace(0.005, 0.5, 100))
    frames = frames_of(single)
    after = [f for f in frames if (f - 1) / 24.0 >= retire]
    assert after and (after[0] - 1) / 24.0 < retire + 0.1
    for f in after[:3]:  # the residual the retired term would add (mpmath, without retirement)
        t = (f - 1) / 24.0
        worst = max(np.linalg.norm(ref.grab("pulse", rest[i] - c0, p, t - t_j, eps, 1.0, 0.3, 1.0))
                    for i in range(0, len(rest), 7))
        assert worst <= 1e-7 * peak
        assert np.abs(frames[f] - animation.points(f)).max() <= 1e-12  # and it is gone from the output


def test_frame_independence_bitwise(tmp_path):
    """Baking frames 500–510 alone gives the same points as baking 1–510, bit for bit (CPU)."""
    keys = {"translate": [[f, 0.1 * math.sin(f / 7.0), 0.05 * (f % 5), 0] for f in range(1, 521, 3)],
            "rotate": [[1, 0, 0, 0], [520, 0, 720, 0]]}
    impulse = {"type": "dynamic.grab", "center": [0.5, 0.0, 0.0], "radius": 0.2, "profile": "impulse",
               "displacement": [0.0, 0.05, 0.0], "start": 20.0}
    scene = keyed_sphere(keys, [follow(mass=0.002), impulse], frame_end=520)
    whole, part = tmp_path / "whole.usdc", tmp_path / "part.usdc"
    wk.bake(scene, whole, frames=range(1, 511))
    wk.bake(scene, part, frames=range(500, 511))
    stages = [Usd.Stage.Open(str(p)) for p in (whole, part)]
    a, b = (UsdGeom.Mesh(s.GetPrimAtPath("/World/ball")).GetPointsAttr() for s in stages)
    for f in range(500, 511):
        assert np.asarray(a.Get(f)).tobytes() == np.asarray(b.Get(f)).tobytes()
    assert np.abs(np.asarray(a.Get(505)) - np.asarray(a.Get(504))).max() > 0


def test_follow_region_errors():
    with pytest.raises(wk.SceneError) as err:
        keyed_sphere({"rotate": [[1, 0, 0, 0]]}, [follow(region_box=((5, 5, 5), (6, 6, 6)))])
    assert err.value.key == "region.box"
    with pytest.raises(wk.SceneError) as err:
        keyed_sphere({"rotate": [[1, 0, 0, 0]]}, [follow(mesh="nope")])
    assert err.value.key == "region.mesh"
    with pytest.raises(wk.SceneError) as err:
        keyed_sphere({"rotate": [[1, 0, 0, 0]]}, [{"type": "dynamic.follow", "radius": 0.1,
                                                   "center": [0, 0, 0]}])
    assert err.value.key == "center"
    with pytest.raises(wk.SceneError) as err:
        keyed_sphere({"rotate": [[1, 0, 0, 0]]}, [{"type": "dynamic.follow", "radius": 0.1,
                                                   "region": {"mesh": "ball", "vertex": 10_000}}])
    assert err.value.key == "region.vertex"


def test_a_soft_limit_bounds_the_displacement():
    keys = {"translate": [[1, 0, 0, 0], [3, 0.5, 0, 0], [5, 0.5, 0, 0]], "interpolation": "linear"}
    free = keyed_sphere(keys, [follow(mass=0.05)], precision="float64")
    bounded = keyed_sphere(keys, [follow(mass=0.05, limit=0.01)], precision="float64")
    animation = free.meshes[0].animation
    a, b = frames_of(free), frames_of(bounded)
    peak_free = max(np.linalg.norm(a[f] - animation.points(f), axis=1).max() for f in a)
    peak_bounded = max(np.linalg.norm(b[f] - animation.points(f), axis=1).max() for f in b)
    assert peak_free > 0.05 and peak_bounded <= 0.01 + 1e-12
    for f in a:  # L·tanh(|u|/L) along u
        u = a[f] - animation.points(f)
        n = np.linalg.norm(u, axis=1, keepdims=True)
        expected = np.where(n > 1e-8, u * 0.01 * np.tanh(n / 0.01) / np.where(n > 0, n, 1), u)
        assert np.abs((b[f] - animation.points(f)) - expected).max() <= 1e-9


def test_scene_file_with_keys_and_follow(tmp_path):
    d = scene_dict({"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2,
                    "keys": {"translate": [[1, 0, 0, 0], [6, 0, 0.5, 0], [12, 0, 0, 0]]}},
                   brushes=[follow()])
    write_scene(tmp_path / "s.toml", d)
    scene = wk.load_scene(tmp_path / "s.toml")
    points = [p for _, _, p in simulate(scene)]
    assert len(points) == 10 and np.isfinite(points[-1]).all()


# -- pipeline primvars on animated input ----------------------------------------------------------------


def test_displacement_and_volume_primvars(tmp_path):
    """primvars:displacement is |P − A| (the brushes' displacement, not the animation's motion);
    primvars:volumeRatio is det ∂x/∂X of the brushes' deformation: 1 for an incompressible twist
    riding on a rigid motion, and below 1 where a compressible pinch-free scale brush shrinks."""
    twist = {"type": "kelvinlet.twist", "center": [0.0, 0.0, 0.0], "radius": 0.4, "axis": [0.0, 1.0, 0.0],
             "angle": 0.6, "duration": 0.1}
    keys = {"rotate": [[1, 0, 0, 0], [12, 0, 90, 0]], "translate": [[1, 0, 0, 0], [12, 1.0, 0, 0]]}
    mesh = {"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2, "keys": keys}
    scene = wk.Scene.from_dict(scene_dict(mesh, frame_end=12, brushes=[twist], material={"poisson_ratio": 0.5}))
    out = tmp_path / "p.usdc"
    wk.bake(scene, out, displacement_primvar=True, volume_primvar=True)
    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath("/World/ball")
    api = UsdGeom.PrimvarsAPI(prim)
    disp, vol = api.GetPrimvar("displacement"), api.GetPrimvar("volumeRatio")
    assert disp.GetInterpolation() == vol.GetInterpolation() == UsdGeom.Tokens.vertex
    points = UsdGeom.Mesh(prim).GetPointsAttr()
    animation = scene.meshes[0].animation
    for f in (1, 6, 12):
        P = np.asarray(points.Get(f), np.float64)
        expected = np.linalg.norm(P - animation.points(f), axis=1)
        assert np.abs(np.asarray(disp.Get(f)) - expected).max() <= 2e-6
        assert np.abs(np.asarray(vol.Get(f)) - 1.0).max() <= 2e-3  # ν = ½: no volume change
    assert np.asarray(disp.Get(12)).max() > 0.03
    scale = {"type": "kelvinlet.scale", "center": [0.0, 0.0, 0.0], "radius": 0.5, "factor": -0.2, "duration": 0.1}
    shrunk = wk.Scene.from_dict(scene_dict(dict(mesh), frame_end=6, brushes=[scale], material={"poisson_ratio": 0.3}))
    out2 = tmp_path / "s.usdc"
    wk.bake(shrunk, out2, volume_primvar=True)
    stage2 = Usd.Stage.Open(str(out2))
    ratio = np.asarray(UsdGeom.PrimvarsAPI(stage2.GetPrimAtPath("/World/ball")).GetPrimvar("volumeRatio").Get(6))
    assert ratio.max() < 0.99


def test_volume_primvar_from_the_command_line(tmp_path):
    from warp_kelvin.apps.cli import main

    write_scene(tmp_path / "s.toml", scene_dict({"name": "ball", "primitive": "icosphere", "radius": 0.5,
                                                 "subdivisions": 1}, frame_end=3, brushes=[GRAB]))
    out = tmp_path / "s.usdc"
    assert main(["bake", str(tmp_path / "s.toml"), "-o", str(out), "--volume-primvar", "--quiet"]) == 0
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/World/ball")).HasPrimvar("volumeRatio")


def test_posing_kernels_match_the_numpy_one_rings(tmp_path):
    """The device path of P = A + R·D (kernels/posing.py) against the float64 NumPy construction
    (scene/one_ring.py), on a bending cache with probes, to 1e-12 of the motion."""
    make_cache(tmp_path / "cache.usda", range(1, 11))
    scene = wk.Scene.from_dict(scene_dict({"name": "body", "path": "cache.usda"}, brushes=[GRAB],
                                          precision="float64"), base_dir=tmp_path)
    run = Run(scene, probe_spacing=1e-3)
    for f, _, out in run.frames(range(1, 11)):
        unposed = run._output if run.dynamics is not None else run.state
        raw = unposed.numpy().reshape(-1, 3).astype(np.float64)
        rest = np.concatenate([scene.rest_points(), run._rest[scene.vertex_count:]])
        expected = run.posing.pose(f, raw, rest, probes=True)
        got = out.numpy().reshape(-1, 3)
        assert np.abs(got - expected).max() <= 1e-12 * max(1.0, np.abs(expected).max())


def test_check_describes_a_follow_scene(tmp_path, capsys):
    from warp_kelvin.apps.cli import main

    d = scene_dict({"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 1,
                    "keys": {"translate": [[1, 0, 0, 0], [6, 0, 0.5, 0], [12, 0, 0, 0]]}}, frame_end=12,
                   brushes=[follow()])
    write_scene(tmp_path / "s.toml", d)
    assert main(["check", str(tmp_path / "s.toml")]) == 0
    out = capsys.readouterr().out
    assert "dynamic.follow" in out and "impulses from the motion of 'ball'" in out
    assert "12 frames, 0 steps" in out  # closed form: only the frames are evaluated


def test_check_names_the_samples_and_a_unit_scale_the_file_did_not_set(tmp_path, capsys):
    from warp_kelvin.apps.cli import main

    make_cache(tmp_path / "cache.usda", range(1, 11))
    stage = Usd.Stage.Open(str(tmp_path / "cache.usda"))
    stage.ClearMetadata("metersPerUnit")  # unset: USD's default, centimetres
    stage.GetRootLayer().Save()
    write_scene(tmp_path / "s.toml", scene_dict({"name": "body", "path": "cache.usda"}, brushes=[GRAB]))
    assert main(["check", str(tmp_path / "s.toml")]) == 0
    out = capsys.readouterr().out
    assert "mesh 'body': " in out and "animated: 10 time samples at scene frames 1–10" in out
    assert ("note: mesh[0] ('body'): the USD file's metersPerUnit is 0.01 (not set in the file: USD's default, "
            "centimetres), so its points are scaled by 0.01 into the scene's units") in out
    scene = wk.load_scene(tmp_path / "s.toml")
    np.testing.assert_allclose(scene.rest_points(), plane_points()[0] * 0.01, atol=1e-9)


def test_a_region_box_that_misses_the_mesh_names_its_bounding_box(tmp_path):
    make_cache(tmp_path / "cache.usda", range(1, 11))
    brush = follow(region_box=((50, 50, 50), (60, 60, 60)), mesh="body")
    d = scene_dict({"name": "body", "path": "cache.usda"}, brushes=[brush])
    lo, hi = plane_points()[0].min(axis=0), plane_points()[0].max(axis=0)
    bounds = f"[[{', '.join(f'{v:.4g}' for v in lo)}], [{', '.join(f'{v:.4g}' for v in hi)}]]"
    with pytest.raises(wk.SceneError, match=r"holds no vertex.*rest bounding box of mesh 'body', "
                       + re.escape(bounds)):
        wk.Scene.from_dict(d, base_dir=tmp_path)
