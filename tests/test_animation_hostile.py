"""Hostile and odd input for animated input (issue 19): mesh caches, UsdSkel, [mesh.keys] and
dynamic.follow. Each test is one defect found in review; the project's standard is one clear
SceneError (exit 2) naming the file, the key, the value and what is allowed, raised when the scene
loads (so `check` and `bake` agree), never a traceback and never a silently wrong result.

Every source is made here with pxr; the references are pxr itself (UsdSkel.BakeSkinning), finite
differences of the baked points, or exact geometry (a uniform scale has no rotation).
"""

import math

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

import warp_kelvin as wk
from warp_kelvin.scene.meshes import enclosed_volume
from warp_kelvin.scene.timeline import Run

from .helpers import write_scene

# -- sources -------------------------------------------------------------------------------------------


def plane(n=5):
    xs = np.linspace(-0.5, 0.5, n)
    pts = np.array([[x, 0.0, z] for z in xs for x in xs])
    quads = np.array([[j * n + i, j * n + i + 1, (j + 1) * n + i + 1, (j + 1) * n + i]
                      for j in range(n - 1) for i in range(n - 1)])
    return pts, quads


def vec3f(a):
    return Vt.Vec3fArray.FromNumpy(np.asarray(a, dtype=np.float32))


def make_cache(path, codes=range(1, 11), *, tcps=24.0, motion=None, topology=None, topology_default=True,
               subsets=()):
    """A 5×5 plane whose points are time-sampled; ``topology``: {code: face indices} time samples."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(tcps)
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    mesh = UsdGeom.Mesh.Define(stage, "/Root/body")
    pts, quads = plane()
    counts, indices = mesh.CreateFaceVertexCountsAttr(), mesh.CreateFaceVertexIndicesAttr()
    if topology_default:
        counts.Set([4] * len(quads))
        indices.Set(quads.ravel().tolist())
    for code, faces in (topology or {}).items():
        counts.Set([4] * len(quads), code)
        indices.Set([int(i) for i in faces], code)
    attr = mesh.CreatePointsAttr(vec3f(pts))
    for code in codes:
        attr.Set(vec3f(motion(pts, code) if motion else pts + [0.05 * code, 0.0, 0.0]), code)
    for name, element, members in subsets:
        UsdGeom.Subset.CreateGeomSubset(UsdGeom.Imageable(mesh), name, element, Vt.IntArray(list(members)))
    stage.GetRootLayer().Save()
    return pts, quads


def cache_scene(path, *, frame_end=10, brushes=(), **mesh_keys):
    return {"scene": {"name": "hostile", "fps": 24.0, "frame_start": 1, "frame_end": frame_end, "substeps": 2},
            "mesh": [{"name": "body", "path": str(path), **mesh_keys}], "material": {"poisson_ratio": 0.3},
            "brush": list(brushes)}


def make_skel(path, *, times=range(1, 11), animated=True, rest_bend=0.0, joint_indices=None, degrees_per_code=6.0):
    """A two-joint skinned bar (the test suite's own construction), optionally without an animation, with
    rest transforms that differ from the bind transforms, or with joint indices of our choosing."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(24)
    stage.SetStartTimeCode(1)  # as a DCC export authors them: BakeSkinning then bakes every code in the range
    stage.SetEndTimeCode(10)
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdSkel.Root.Define(stage, "/Char")
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    joints = ["hip", "hip/knee"]
    skel.CreateJointsAttr(joints)
    skel.CreateBindTransformsAttr([Gf.Matrix4d(1), Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 1, 0))])
    bend = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(0, 0, 1), rest_bend))
    skel.CreateRestTransformsAttr([Gf.Matrix4d(1), bend * Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 1, 0))])
    if animated:
        anim = UsdSkel.Animation.Define(stage, "/Char/Skel/Anim")
        anim.CreateJointsAttr(joints)
        for t in times:
            anim.CreateTranslationsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(0.05 * t, 0, 0), Gf.Vec3f(0, 1, 0)]), t)
            q = Gf.Rotation(Gf.Vec3d(0, 0, 1), degrees_per_code * t).GetQuat()
            anim.CreateRotationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1), Gf.Quatf(q)]), t)
            anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1), Gf.Vec3h(1, 1, 1)]), t)
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    mesh = UsdGeom.Mesh.Define(stage, "/Char/Body")
    pts = np.array([[x, y, z] for y in (0.0, 0.5, 1.0, 1.5, 2.0) for z in (-0.2, 0.2) for x in (-0.2, 0.2)])
    mesh.CreatePointsAttr(vec3f(pts))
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
    binding.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray(joint_indices or [0, 1] * len(pts)))
    binding.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray.FromNumpy(
        np.stack([1 - w, w], axis=1).ravel().astype(np.float32)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1))
    stage.GetRootLayer().Save()


def bake_skinning(path, frames):
    """{frame: world points} of /Char/Body posed by UsdSkel.BakeSkinning (in a session layer)."""
    stage = Usd.Stage.Open(str(path))
    stage.SetEditTarget(stage.GetSessionLayer())
    assert UsdSkel.BakeSkinning(stage.Traverse(), Gf.Interval(min(frames), max(frames)))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Char/Body"))
    out = {}
    for f in frames:
        local = np.asarray(mesh.GetPointsAttr().Get(f), dtype=np.float64)
        m = np.asarray(mesh.ComputeLocalToWorldTransform(f))
        out[f] = local @ m[:3, :3] + m[3, :3]
    return out


def frames_of(scene, frames=None):
    return {f: p.numpy().reshape(-1, 3).astype(np.float64).copy() for f, _, p in Run(scene).frames(frames)}


def keyed_ball(keys, brushes=(), *, frame_end=12, subdivisions=2, **scene):
    mesh = {"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": subdivisions, "keys": keys}
    return {"scene": {"name": "hostile", "frame_end": frame_end, "substeps": 2, **scene}, "mesh": [mesh],
            "material": {"poisson_ratio": 0.3}, "brush": list(brushes)}


def follow(region=None, **extra):
    return {"type": "dynamic.follow", "radius": 0.15,
            "region": region or {"mesh": "ball", "box": [[-1, -1, -1], [1, 1, 1]]}, **extra}


MOVE = {"translate": [[1, 0, 0, 0], [4, 0.3, 0, 0], [8, 0.3, 0.2, 0]]}


# -- the command line ----------------------------------------------------------------------------------


def test_check_reports_a_scene_with_dynamic_follow(tmp_path, capsys):
    """`warp-kelvin check` on any scene with a dynamic.follow (scenes/bunny_hop.toml among them) dies with
    AttributeError: 'DynamicFollow' object has no attribute 'profile' (cli._check formats b.profile for every
    dynamic brush). It must print the brush and the estimate and exit 0."""
    from warp_kelvin.apps.cli import main

    write_scene(tmp_path / "s.toml", keyed_ball(MOVE, [follow()]))
    assert main(["check", str(tmp_path / "s.toml")]) == 0
    out = capsys.readouterr().out
    assert "dynamic.follow" in out and "estimate:" in out


# -- mesh caches ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", ["point_count", "nan", "beyond float32", "beyond float32 outside the frames"])
def test_a_bad_time_sample_is_refused_when_the_scene_loads(tmp_path, bad):
    """A cache whose point count changes at time code 7, or holds a NaN at time code 6, loads without
    complaint: the samples are read lazily, so `check` says the scene is fine and `bake` refuses it only
    when it reaches that frame, with a message that names neither the scene file nor the USD file. It
    must be refused at load, naming the source."""
    def motion(pts, code):
        moved = pts + [0.05 * code, 0.0, 0.0]
        if bad == "point_count" and code == 7:
            return moved[:-1]
        if bad == "nan" and code == 6:
            moved[3, 1] = np.nan
        return moved

    make_cache(tmp_path / "cache.usda", motion=motion)
    if bad.startswith("beyond float32"):  # a transform sample that throws the points past float32's range
        stage = Usd.Stage.Open(str(tmp_path / "cache.usda"))
        op = UsdGeom.Xform.Define(stage, "/Root").AddTranslateOp()
        op.Set(Gf.Vec3d(0, 0, 0), 1)
        op.Set(Gf.Vec3d(1e42, 0, 0), 500 if bad.endswith("frames") else 5)  # baked: points not finite, exit 1
        stage.GetRootLayer().Save()
    write_scene(tmp_path / "s.toml", cache_scene("cache.usda"))
    with pytest.raises(wk.SceneError) as err:
        wk.load_scene(tmp_path / "s.toml")
    assert err.value.key == "mesh[0].path"
    assert "s.toml" in str(err.value) and "cache.usda" in str(err.value)


@pytest.mark.parametrize("tcps", [0.0, -24.0, float("nan")])
def test_a_source_with_a_meaningless_time_codes_per_second_is_refused(tmp_path, tcps):
    """timeCodesPerSecond 0 divides by zero (a RuntimeWarning, then every frame shows the first sample and
    the bake exits 0); −24 reverses the sample frames (searchsorted on a decreasing array: every frame
    shows the last sample); NaN makes every point NaN (exit 1 blaming brush 0). Each is bad input."""
    make_cache(tmp_path / "cache.usda", tcps=tcps)
    with pytest.raises(wk.SceneError, match="timeCodesPerSecond") as err:
        wk.Scene.from_dict(cache_scene(tmp_path / "cache.usda"))
    assert err.value.key == "mesh[0].path"


@pytest.mark.parametrize("turn", [180.0, 360.0])
def test_a_sparsely_sampled_transform_is_posed_as_usd_poses_it(tmp_path, turn):
    """The parent Xform's rotateY is sampled at codes 1 and 10 only (0° → 180° or 360°). USD interpolates
    the op's angle; warp-kelvin poses the points at the two samples and interpolates the *points* (two
    samples: a straight chord). 180°: the plane shrinks through the axis (its extent at frame 5 is 0.11 of
    the rest 1.0, |P − USD| up to 1.5); 360°: both samples are the same pose, so it never turns (3.1 off)."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "spin.usda"))
    stage.SetTimeCodesPerSecond(24)
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    op = UsdGeom.Xform.Define(stage, "/Root").AddRotateYOp()
    op.Set(0.0, 1)
    op.Set(turn, 10)
    mesh = UsdGeom.Mesh.Define(stage, "/Root/body")
    pts, quads = plane()
    mesh.CreateFaceVertexCountsAttr([4] * len(quads))
    mesh.CreateFaceVertexIndicesAttr(quads.ravel().tolist())
    mesh.CreatePointsAttr(vec3f(pts + [1.0, 0.0, 0.0]))
    stage.GetRootLayer().Save()
    scene = wk.Scene.from_dict(cache_scene(tmp_path / "spin.usda"))
    got = frames_of(scene)
    local = np.asarray(mesh.GetPointsAttr().Get(), dtype=np.float64)
    for f in range(1, 11):
        m = np.asarray(mesh.ComputeLocalToWorldTransform(f))
        assert np.abs(got[f] - (local @ m[:3, :3] + m[3, :3])).max() <= 1e-5, f


def test_constant_topology_authored_as_time_samples_is_read(tmp_path):
    """faceVertexCounts/faceVertexIndices authored only as time samples (as some cache exporters write
    them), the same at every code: refused with 'the USD mesh has no points or faces' (it reads only the
    default value). The topology is there and constant, so the cache should bake as its samples."""
    _, quads = plane()
    make_cache(tmp_path / "cache.usda", topology={1: quads.ravel(), 5: quads.ravel()}, topology_default=False)
    scene = wk.Scene.from_dict(cache_scene(tmp_path / "cache.usda"))
    pts, _ = plane()
    got = frames_of(scene)
    assert np.abs(got[4] - (pts + [0.2, 0.0, 0.0])).max() <= 1e-6


def test_changing_topology_authored_only_as_time_samples_names_the_change(tmp_path):
    """The same, with the face order changing at code 5: the message should be the topology check's
    ('the topology changes … at time code 5'), not 'no points or faces'."""
    _, quads = plane()
    make_cache(tmp_path / "cache.usda", topology={1: quads.ravel(), 5: quads[:, ::-1].ravel()},
               topology_default=False)
    with pytest.raises(wk.SceneError, match="topology changes"):
        wk.Scene.from_dict(cache_scene(tmp_path / "cache.usda"))


# -- UsdSkel -------------------------------------------------------------------------------------------


def test_usdskel_between_sparse_samples_matches_bake_skinning(tmp_path):
    """Joint samples at codes 1 and 10 only (a 10°/code knee bend): UsdSkel interpolates the joint
    transforms (slerp) and skins, and BakeSkinning writes that at every code of the stage's time range;
    warp-kelvin skins at the two samples only and draws a Hermite curve (here a straight chord) between
    the skinned points, 0.27 units off at the middle frames (the motion is 1.3). The README says
    'exactly as UsdSkel.BakeSkinning poses it'."""
    make_skel(tmp_path / "char.usda", times=[1, 10], degrees_per_code=10.0)
    scene = wk.Scene.from_dict(cache_scene(tmp_path / "char.usda"))
    reference = bake_skinning(tmp_path / "char.usda", range(1, 11))
    got = frames_of(scene)
    for f in range(1, 11):
        assert np.abs(got[f] - reference[f]).max() <= 1e-5, f


def test_usdskel_without_an_animation_is_posed_at_its_rest_transforms(tmp_path):
    """A skeleton with no animation source (or one whose target is missing) is posed by UsdSkel at its
    restTransforms; warp-kelvin treats the mesh as still and writes the bind pose (0.53 units off here,
    a 30° rest bend of the knee)."""
    make_skel(tmp_path / "char.usda", animated=False, rest_bend=30.0)
    scene = wk.Scene.from_dict(cache_scene(tmp_path / "char.usda", frame_end=3))
    reference = bake_skinning(tmp_path / "char.usda", range(1, 4))
    got = frames_of(scene)
    assert np.abs(got[2] - reference[2]).max() <= 1e-5


def test_an_out_of_range_joint_index_is_refused(tmp_path):
    """jointIndices naming joint 5 of a two-joint skeleton: loaded without complaint, the mesh silently
    left unskinned, and pxr prints 'Out of range joint index 5 …' twice per frame on stderr. It is bad
    input: one SceneError naming the mesh and the index."""
    make_skel(tmp_path / "char.usda", joint_indices=[0, 5] * 20)
    with pytest.raises(wk.SceneError, match="joint"):
        wk.Scene.from_dict(cache_scene(tmp_path / "char.usda"))


# -- [mesh.keys] ---------------------------------------------------------------------------------------


def test_smooth_scale_keys_never_turn_the_mesh_inside_out():
    """Every scale key is > 0 (validated), but the smooth (Catmull-Rom) curve through 1, 1, 0.01, 0.01 dips
    to −0.116 between frames 3 and 9: the mesh is mirrored through the pivot (negative enclosed volume),
    and the one-ring polar factors of −|s|·I are arbitrary half-turns. Refuse such keys or keep the curve
    positive (monotone tangents, or interpolating log s)."""
    keys = {"scale": [[1, 1.0], [2, 1.0], [3, 0.01], [9, 0.01]]}
    try:
        scene = wk.Scene.from_dict(keyed_ball(keys, frame_end=10))
    except wk.SceneError:
        return  # refused: fine
    triangles = scene.meshes[0].triangles
    for f, p in frames_of(scene).items():
        assert enclosed_volume(p, triangles) > 0.0, f


def test_a_uniform_scale_key_does_not_rotate_the_sculpt(tmp_path):
    """A uniform scale has no rotation, so R = I and P − A is the still sculpt's D. The one-ring gradient
    adds the vertex normal scaled by the *rest* mean edge length on both sides (C = Σe′eᵀ + n′nᵀ), which is
    not scaled with the mesh: on an irregular mesh F = (sE + N)(E + N)⁻¹ is not symmetric and its polar
    factor turns up to 2.5° (the warp bunny: 2.2°), rotating the sculpt."""
    from warp_kelvin.scene.primitives import PRIMITIVES

    builder, _ = PRIMITIVES["icosphere"]
    pts, counts, indices = builder(radius=0.5, subdivisions=2)
    pts = pts + np.random.default_rng(1).normal(scale=0.02, size=pts.shape)
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in pts]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    lines += ["f " + " ".join(str(i + 1) for i in indices[s:s + c]) for s, c in zip(starts, counts)]
    (tmp_path / "blob.obj").write_text("\n".join(lines) + "\n")
    grab = {"type": "kelvinlet.grab", "center": [0.3, 0.3, 0.0], "radius": 0.3, "displacement": [0.0, 0.1, 0.0],
            "duration": 0.1}

    def scene(keys):
        return wk.Scene.from_dict({"scene": {"name": "blob", "frame_end": 6, "substeps": 2, "precision": "float64"},
                                   "mesh": [{"name": "blob", "path": "blob.obj", "keys": keys}],
                                   "material": {"poisson_ratio": 0.3}, "brush": [grab]}, base_dir=tmp_path)

    scaled = scene({"scale": [[1, 1.0], [3, 2.0]], "interpolation": "linear"})
    still = scene({"translate": [[1, 0, 0, 0]]})
    rest = still.rest_points()
    d_still = frames_of(still)[6] - rest
    d = frames_of(scaled)[6] - scaled.meshes[0].animation.points(6)
    assert np.abs(d_still).max() > 0.05
    assert np.abs(d - d_still).max() <= 1e-6 * np.abs(d_still).max()


# -- dynamic.follow ------------------------------------------------------------------------------------


def test_a_follow_region_from_a_geom_subset_is_found(tmp_path):
    """region = {mesh, group} is always refused: 'mesh … has no GeomSubset of that name (allowed: no
    subsets (USD sources only))'. _subset_vertices opens the source in a temporary stage
    (Usd.Stage.Open(…).GetPrimAtPath(…)), which expires before the subsets are read (pins_from.group the
    same)."""
    _, quads = plane()
    make_cache(tmp_path / "cache.usda", motion=lambda p, c: p + [0.02 * c * c, 0.0, 0.0],
               subsets=[("corner", UsdGeom.Tokens.face, [0, 1])])
    brush = {"type": "dynamic.follow", "radius": 0.2, "mass": 0.01, "region": {"mesh": "body", "group": "corner"}}
    scene = wk.Scene.from_dict(cache_scene(tmp_path / "cache.usda", brushes=[brush]))
    times, _ = scene.brushes[0].impulses
    assert len(times) > 0


@pytest.mark.parametrize("element, members", [
    ("face", [999]), ("point", [0, 999]), ("face", []), ("point", []), ("point", [-3]),
])
def test_a_geom_subset_with_bad_indices_is_refused(tmp_path, element, members):
    """Once the subset is found (see above), an out-of-range face is an IndexError traceback, an empty face
    subset a NumPy 'need at least one array to concatenate' ValueError, an out-of-range point an IndexError
    in follow_impulses, an empty point subset a NaN rest centre with 'Mean of empty slice' warnings and no
    load, and a negative index silently wraps to the last vertices. Each must be a SceneError naming
    region.group and the problem."""
    tokens = {"face": UsdGeom.Tokens.face, "point": UsdGeom.Tokens.point}
    make_cache(tmp_path / "cache.usda", subsets=[("bad", tokens[element], members)])
    brush = {"type": "dynamic.follow", "radius": 0.2, "region": {"mesh": "body", "group": "bad"}}
    with pytest.raises(wk.SceneError) as err:
        wk.Scene.from_dict(cache_scene(tmp_path / "cache.usda", brushes=[brush]))
    assert err.value.key == "region.group"
    assert "has no GeomSubset" not in str(err.value)


def test_a_two_vertex_region_turns_its_load_into_the_body_frame():
    """A ball spinning at a constant rate about Y: the region's centripetal load is constant in the body
    frame (outward, +x at rest). With 7 region vertices the rest-frame momenta all point along +x; with a box
    holding exactly two vertices _kabsch_batch returns the identity (fewer than three points, and no
    one-ring fallback as for one vertex), so the 'rest-frame' load turns with the world instead."""
    keys = {"rotate": [[-100, 0, -1500, 0], [400, 0, 6000, 0]], "interpolation": "linear"}
    ball = wk.Scene.from_dict(keyed_ball({"translate": [[1, 0, 0, 0]]}, subdivisions=3))
    X = ball.rest_points()
    i = int(np.argmax(X[:, 0]))
    j = int(np.argsort(np.linalg.norm(X - X[i], axis=1))[1])
    lo, hi = np.minimum(X[i], X[j]) - 1e-6, np.maximum(X[i], X[j]) + 1e-6
    region = {"mesh": "ball", "box": [lo.tolist(), hi.tolist()]}
    scene = wk.Scene.from_dict(keyed_ball(keys, [follow(region=region, mass=0.001)], frame_end=30, subdivisions=3,
                                          substeps=4, precision="float64"))
    _, momenta = scene.brushes[0].impulses
    directions = momenta / np.linalg.norm(momenta, axis=1, keepdims=True)
    outward = (X[i] + X[j]) / np.linalg.norm(X[i] + X[j])
    assert len(directions) > 30
    assert np.abs(directions - outward).max() <= 1e-3


def test_velocities_of_a_soft_limited_follow_are_the_rate_of_what_is_written(tmp_path):
    """With `limit`, the points carry L·tanh(|u|/L)·û but `velocities` carry the unlimited rate ∂u/∂t
    (ClosedFormDynamics.field skips the limit when velocity=True): 2.9× the true speed here, against a 0.5 %
    finite-difference error without the limit."""
    keys = {"translate": [[1, 0, 0, 0], [30, 0.5, 0, 0], [50, 0.5, 0, 0]], "interpolation": "linear"}
    d = keyed_ball(keys, [follow(mass=0.05, limit=0.01)], frame_end=200, subdivisions=1, fps=240.0, substeps=1,
                   precision="float64")
    scene = wk.Scene.from_dict(d)
    out = tmp_path / "v.usdc"
    wk.bake(scene, out, velocities=True)
    stage = Usd.Stage.Open(str(out))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/ball"))
    points, velocities = mesh.GetPointsAttr(), mesh.GetVelocitiesAttr()
    worst = scale = 0.0
    for f in range(60, 199):  # the animation holds still from frame 50: only the waves move
        fd = (np.asarray(points.Get(f + 1), float) - np.asarray(points.Get(f - 1), float)) * 240.0 / 2
        worst = max(worst, float(np.abs(np.asarray(velocities.Get(f), float) - fd).max()))
        scale = max(scale, float(np.abs(fd).max()))
    assert scale > 0.1
    assert worst <= 0.05 * scale


def test_follow_load_memory_does_not_grow_with_the_shot():
    """follow_impulses built the region's whole track, (grid steps + 2) × region vertices × 3 float64, at
    load, plus copies: 2 GB at 20,000 frames for a 642-vertex region. Now the region's motion is reduced
    to its centre and rotation as it is read: at most ~1 kB per grid step, whatever the region's size."""
    import tracemalloc

    def peak(frames):
        keys = {"translate": [[f, 0.05 * ((f // 24) % 2), 0, 0] for f in range(1, frames + 1, 6)],
                "interpolation": "linear"}
        d = keyed_ball(keys, [follow()], frame_end=frames, subdivisions=3)
        tracemalloc.start()
        try:
            wk.Scene.from_dict(d)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    # the loads themselves are a few numbers per grid step (two steps a frame here); nothing scales
    # with the region's vertices times the grid steps
    assert peak(20000) <= 1000 * 2 * 20000
    assert peak(2000) <= 1000 * 2 * 2000 + peak(200)


def test_the_estimate_of_a_closed_form_scene_counts_its_evaluations():
    """A closed-form-only scene evaluates each written frame once (no substeps, no RK4 stages), but the
    estimate multiplies by steps × stages (here 4 × 4): an upper bound on the real work is vertices ×
    impulses × frames. (At 10,242 vertices, 5,000 frames and 16 substeps the estimate is 1.26e13, so bake
    refuses without --no-limits, against ~2.9e10 evaluations done.)"""
    from warp_kelvin.scene.limits import estimate

    scene = wk.Scene.from_dict(keyed_ball(MOVE, [follow()], frame_end=100, substeps=4))
    impulses = len(scene.brushes[0].impulses[0])
    assert impulses > 0
    bound = scene.vertex_count * impulses * len(scene.frames)
    assert estimate(scene, scene.frames)["evaluations"] <= bound


def test_the_estimate_counts_every_ringing_impulse_of_a_slow_material():
    """The estimate caps a follow's terms at 10 s of impulses, but an impulse rings until its shear front is
    24 radii past the farthest vertex: (reach + 24ε)/β = 46 s at μ = 0.01 (β = 0.1). With Euler and one
    substep (no over-count), the estimate is then 3× below the terms really summed."""
    from warp_kelvin.scene.limits import estimate

    keys = {"translate": [[f, 0.05 * math.sin(f / 7.0), 0, 0] for f in range(1, 1501, 10)]}
    d = keyed_ball(keys, [follow(region={"mesh": "ball", "vertex": 0}, shear_modulus=0.01)], frame_end=1500,
                   subdivisions=1, substeps=1, integrator="euler")
    scene = wk.Scene.from_dict(d)
    run = Run(scene)
    summed = sum(len(run.dynamics.active(scene.time_of(f))) for f in scene.frames[1:])
    assert estimate(scene, scene.frames)["evaluations"] >= scene.vertex_count * summed


def test_follow_errors_print_the_value_as_written():
    """'key 'region.vertex' = None' for a region with both box and vertex, and
    'key 'anchor' = Anchor(mesh='ball', vertex=0)' (a Python repr) for an anchor: the value must be what
    the user wrote."""
    with pytest.raises(wk.SceneError) as err:
        wk.Scene.from_dict(keyed_ball(MOVE, [follow(region={"mesh": "ball", "vertex": 1,
                                                             "box": [[-1, -1, -1], [1, 1, 1]]})]))
    assert "= None" not in str(err.value)
    with pytest.raises(wk.SceneError) as err:
        wk.Scene.from_dict(keyed_ball(MOVE, [follow(anchor={"mesh": "ball", "vertex": 0})]))
    assert "Anchor(" not in str(err.value)


@pytest.mark.parametrize(("keys", "fragment"), [
    ({"interpolation": "linear"}, "the keys table keys nothing"),
    ({"scale": [[1, 1], [8, 1e15]]}, "beyond float32's range"),  # 1e45 with the mesh's own 1e30
])
def test_keys_that_key_nothing_or_leave_float32_are_refused_when_the_scene_loads(keys, fragment):
    d = keyed_ball(keys)
    d["mesh"][0] |= {"radius": 1e15, "scale": 1e15}
    with pytest.raises(wk.SceneError, match=fragment) as err:
        wk.Scene.from_dict(d)
    assert err.value.key == "mesh[0].keys"
