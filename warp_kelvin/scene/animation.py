"""Animated input: the pose A(t) of a mesh at any scene frame, from USD time samples, UsdSkel
skinning or transform keys in the scene file.

Every animation is evaluated at a scene frame f (a float: substeps fall between frames) and gives
world-space points in the scene's space. Poses known at sample frames (a mesh cache's time
samples, a skeleton's animation samples) are interpolated between samples by a cubic Hermite
curve with finite-difference tangents (Catmull-Rom; one-sided at the ends) — smooth, and exact at
every sample — and held before the first and after the last sample. Transform keys are
interpolated per channel the same way (``smooth``, with flat tangents at the first and last key, so
a keyed motion eases in and out) or linearly (``linear``).

A USD source's time code for scene frame f is ``(f − time_offset) · time_scale · tcps / fps``
(tcps: the source's timeCodesPerSecond; fps: the scene's).
"""

import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import SceneError
from .meshes import rotation_xyz

INTERPOLATIONS = ("smooth", "linear")


def hermite(knots: np.ndarray, values: np.ndarray, frame: float, *, flat_ends: bool = False,
            linear: bool = False) -> np.ndarray:
    """The curve through ``values`` (k, …) at ``knots`` (k,) evaluated at ``frame``; held outside."""
    k = len(knots)
    if k == 1 or frame <= knots[0]:
        return values[0]
    if frame >= knots[-1]:
        return values[-1]
    i = int(np.searchsorted(knots, frame, side="right")) - 1
    t0, t1 = float(knots[i]), float(knots[i + 1])
    dt = t1 - t0
    s = (frame - t0) / dt
    p0, p1 = values[i], values[i + 1]
    if linear:
        return p0 + s * (p1 - p0)
    m0, m1 = (_tangent(knots, values, j, flat_ends=flat_ends) for j in (i, i + 1))
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * dt * m0 + (-2 * s3 + 3 * s2) * p1
            + (s3 - s2) * dt * m1)


def _tangent(knots: np.ndarray, values: np.ndarray, j: int, *, flat_ends: bool) -> np.ndarray:
    k = len(knots)
    if j == 0 or j == k - 1:
        if flat_ends:
            return np.zeros_like(values[j])
        a, b = (0, 1) if j == 0 else (k - 2, k - 1)
    else:
        a, b = j - 1, j + 1
    return (values[b] - values[a]) / float(knots[b] - knots[a])


def kabsch(reference: np.ndarray, posed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation Q (column vectors), centroid) of the rigid motion that best takes ``reference``
    points onto ``posed``; Q = I for fewer than three points."""
    c_ref, c = reference.mean(axis=0), posed.mean(axis=0)
    if len(reference) < 3:
        return np.eye(3), c
    H = (posed - c).T @ (reference - c_ref)
    U, _, Vt = np.linalg.svd(H)
    d = 1.0 if np.linalg.det(U @ Vt) >= 0.0 else -1.0
    U[:, 2] *= d
    return U @ Vt, c


class Animation:
    """The pose of one mesh over time (world-space points at a scene frame).

    Attributes:
        rest: (n, 3) the rest pose (where brushes are authored).
        kind: ``cache`` (USD time samples), ``skel`` (UsdSkel skinning) or ``keys`` (scene keys).
    """

    kind = ""

    def __init__(self, rest: np.ndarray) -> None:
        self.rest = np.asarray(rest, dtype=np.float64)

    def points(self, frame: float, indices: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) float64 world-space points at scene frame ``frame`` (only ``indices`` when given)."""
        raise NotImplementedError

    def track(self, frames: np.ndarray, indices: np.ndarray) -> np.ndarray:
        """(len(frames), m, 3) the points ``indices`` at each of ``frames``."""
        return np.stack([self.points(float(f), indices) for f in frames])


class SampledAnimation(Animation):
    """Poses known at sample frames (scene frames, increasing), Hermite-interpolated between them.

    Args:
        rest: the rest pose.
        frames: (k,) the scene frames of the samples.
        pose: sample index -> (n, 3) world points (called lazily; the last few are kept).
        kind: ``cache`` or ``skel``.
    """

    def __init__(self, rest: np.ndarray, frames: np.ndarray, pose: Callable[[int], np.ndarray], *, kind: str) -> None:
        super().__init__(rest)
        self.frames = np.asarray(frames, dtype=np.float64)
        self._pose = pose
        self._kept: OrderedDict[int, np.ndarray] = OrderedDict()
        self._tracks: dict[bytes, np.ndarray] = {}
        self.kind = kind
        self.stage: Any = None

    def sample(self, k: int) -> np.ndarray:
        if k not in self._kept:
            self._kept[k] = np.asarray(self._pose(k), dtype=np.float64)
            if len(self._kept) > 6:
                self._kept.popitem(last=False)
        self._kept.move_to_end(k)
        return self._kept[k]

    def _window(self, frame: float) -> range:
        """The samples the curve at ``frame`` depends on."""
        k = len(self.frames)
        i = int(np.searchsorted(self.frames, frame, side="right")) - 1
        return range(max(i - 1, 0), min(i + 3, k))

    def points(self, frame: float, indices: np.ndarray | None = None) -> np.ndarray:
        window = self._window(frame)
        if indices is None:
            values = np.stack([self.sample(k) for k in window])
        else:
            values = self._region(indices)[window.start:window.stop]
        return hermite(self.frames[window.start:window.stop], values, frame)

    def _region(self, indices: np.ndarray) -> np.ndarray:
        """(k, m, 3) every sample's points ``indices`` (read once per region)."""
        key = np.asarray(indices, dtype=np.int64).tobytes()
        if key not in self._tracks:
            self._tracks[key] = np.stack([self.sample(k)[indices] for k in range(len(self.frames))])
        return self._tracks[key]


class KeyedAnimation(Animation):
    """Transform keys over a base pose (the rest pose, or an animated source).

    The pose at frame f is ((B(f) − pivot)·s(f)) rotated by rotateXYZ(r(f)) + pivot + T(f), B being
    the base pose; keys move the rest pose, they do not replace its placement.

    Args:
        rest: the rest pose.
        translate, rotate, scale: (frames (k,), values (k, 3) / (k, 3) degrees / (k,)) or None.
        interpolation: ``smooth`` or ``linear``.
        pivot: (3,) the rotation and scale pivot (default: the centre of the rest pose's bounds).
        base: an animation of the source, or None.
    """

    kind = "keys"

    def __init__(self, rest: np.ndarray, *, translate: tuple[np.ndarray, np.ndarray] | None = None,
                 rotate: tuple[np.ndarray, np.ndarray] | None = None,
                 scale: tuple[np.ndarray, np.ndarray] | None = None, interpolation: str = "smooth",
                 pivot: Sequence[float] | None = None, base: Animation | None = None) -> None:
        super().__init__(rest)
        self.channels = {"translate": translate, "rotate": rotate, "scale": scale}
        self.linear = interpolation == "linear"
        lo, hi = self.rest.min(axis=0), self.rest.max(axis=0)
        self.pivot = np.asarray(pivot, dtype=np.float64) if pivot is not None else 0.5 * (lo + hi)
        self.base = base

    def _channel(self, name: str, frame: float, default: np.ndarray) -> np.ndarray:
        keys = self.channels[name]
        if keys is None:
            return default
        return hermite(keys[0], keys[1], frame, flat_ends=True, linear=self.linear)

    def transform(self, frame: float) -> tuple[np.ndarray, np.ndarray]:
        """(M, offset): row-vector matrix s·rotateXYZ and translation, pose = (B − pivot) M + pivot + offset."""
        t = self._channel("translate", frame, np.zeros(3))
        r = self._channel("rotate", frame, np.zeros(3))
        s = float(self._channel("scale", frame, np.ones(1)).reshape(-1)[0])
        return s * rotation_xyz(r), t

    def rotation(self, frame: float) -> np.ndarray:
        """The keyed rotation at ``frame`` (column vectors: x′ = Q x)."""
        return rotation_xyz(self._channel("rotate", frame, np.zeros(3))).T

    def points(self, frame: float, indices: np.ndarray | None = None) -> np.ndarray:
        if self.base is not None:
            base = self.base.points(frame, indices)
        else:
            base = self.rest if indices is None else self.rest[indices]
        M, t = self.transform(frame)
        return (base - self.pivot) @ M + self.pivot + t


# -- from the scene file -----------------------------------------------------------------------------


def _keys(rows: Sequence[Sequence[float]] | None, width: int, key: str) -> tuple[np.ndarray, np.ndarray] | None:
    """[[frame, v…], …] -> (frames, values), frames strictly increasing."""
    if rows is None:
        return None
    if len(rows) == 0:
        raise SceneError("needs at least one key", key=key, value=[], allowed=f"[[frame, {'v, ' * width}…], …]")
    frames = np.array([r[0] for r in rows], dtype=np.float64)
    for i in range(1, len(frames)):
        if frames[i] <= frames[i - 1]:
            raise SceneError("key frames must increase", key=f"{key}[{i}][0]", value=float(frames[i]),
                             allowed=f"a frame > {frames[i - 1]:g}")
    values = np.array([r[1:] for r in rows], dtype=np.float64).reshape(len(rows), width)
    return frames, values


def keyed(rest: np.ndarray, keys: dict[str, Any], *, key: str, base: Animation | None) -> KeyedAnimation:
    """The ``[mesh.keys]`` table (validated shapes) as a KeyedAnimation."""
    scale = _keys(keys.get("scale"), 1, f"{key}.scale")
    if scale is not None and np.any(scale[1] <= 0.0):
        bad = int(np.nonzero(scale[1][:, 0] <= 0.0)[0][0])
        raise SceneError("a scale key must be > 0", key=f"{key}.scale[{bad}][1]", value=float(scale[1][bad, 0]),
                         allowed="a number > 0")
    return KeyedAnimation(rest, translate=_keys(keys.get("translate"), 3, f"{key}.translate"),
                          rotate=_keys(keys.get("rotate"), 3, f"{key}.rotate"), scale=scale,
                          interpolation=keys.get("interpolation", "smooth"), pivot=keys.get("pivot"), base=base)


# -- from USD ----------------------------------------------------------------------------------------


def usd_animation(stage: Any, prim: Any, rest: np.ndarray, to_scene: np.ndarray, *, fps: float, time_offset: float,
                  time_scale: float, key: str) -> Animation | None:
    """The animation of a UsdGeomMesh (time-sampled points or transforms, or UsdSkel skinning), or
    None for a still mesh.

    Args:
        stage, prim: the open source stage and the mesh prim.
        rest: the rest pose (scene world space).
        to_scene: 4×4 row-vector matrix from the stage's world space to the scene's (units, up
            axis, the mesh table's own transform).
        fps: the scene's frames per second.
        time_offset, time_scale: the time mapping (see the module doc).
        key: the mesh table's key, for errors.
    """
    from pxr import Usd, UsdGeom, UsdSkel

    tcps = stage.GetTimeCodesPerSecond()
    per_frame = time_scale * tcps / fps  # source time codes per scene frame

    def scene_frame(code: float) -> float:
        return code / per_frame + time_offset

    mesh = UsdGeom.Mesh(prim)
    counts, indices = (np.asarray(a.Get() or [], dtype=np.int64) for a in (mesh.GetFaceVertexCountsAttr(),
                                                                            mesh.GetFaceVertexIndicesAttr()))
    for attr in (mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr()):
        for code in attr.GetTimeSamples():
            if not np.array_equal(np.asarray(attr.Get(code), dtype=np.int64),
                                  counts if attr.GetName() == "faceVertexCounts" else indices):
                raise SceneError(f"the topology changes over time ({attr.GetName()} at time code {code:g}); "
                                 "an animated mesh must keep its faces", key=f"{key}.path", value=str(prim.GetPath()))
    n = len(rest)

    def to_world(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
        m = matrix @ to_scene
        return points @ m[:3, :3] + m[3, :3]

    cache = UsdSkel.Cache()
    skel_root = UsdSkel.Root.Find(prim)
    skinning = None
    if skel_root:
        cache.Populate(skel_root, Usd.PrimDefaultPredicate)
        skinning = cache.GetSkinningQuery(prim)
    if skinning and (skinning.HasJointInfluences() or skinning.HasBlendShapes()):
        skeleton = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
        skel_query = cache.GetSkelQuery(skeleton)
        anim_query = skel_query.GetAnimQuery()
        codes: set[float] = set()
        if anim_query:
            codes.update(anim_query.GetJointTransformTimeSamples())
            codes.update(anim_query.GetBlendShapeWeightTimeSamples())
        codes.update(_xform_codes(skeleton.GetPrim()))
        if not codes:
            return None
        blend = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(prim)) if skinning.HasBlendShapes() else None
        skel_xform = UsdGeom.Xformable(skeleton.GetPrim())
        sample_codes = np.array(sorted(codes), dtype=np.float64)

        def skinned(k: int) -> np.ndarray:
            code = Usd.TimeCode(float(sample_codes[k]))
            points = mesh.GetPointsAttr().Get(code)
            if blend is not None and anim_query:
                weights = anim_query.ComputeBlendShapeWeights(code)
                mapper = skinning.GetBlendShapeMapper()
                weights = mapper.Remap(weights) if mapper is not None and not mapper.IsNull() else weights
                sub_weights, shape_indices, sub_indices = blend.ComputeSubShapeWeights(weights)
                blend.ComputeDeformedPoints(sub_weights, shape_indices, sub_indices,
                                            blend.ComputeBlendShapePointIndices(),
                                            blend.ComputeSubShapePointOffsets(), points)
            if skinning.HasJointInfluences():
                skinning.ComputeSkinnedPoints(skel_query.ComputeSkinningTransforms(code), points, code)
                matrix = np.asarray(skel_xform.ComputeLocalToWorldTransform(code), dtype=np.float64)
            else:
                matrix = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(code), dtype=np.float64)
            return _checked(to_world(np.asarray(points, dtype=np.float64).reshape(-1, 3), matrix), n, key,
                            float(sample_codes[k]))

        animation = SampledAnimation(rest, np.array([scene_frame(c) for c in sample_codes]), skinned, kind="skel")
        animation.stage = stage  # the stage must outlive the prims the poses read
        return animation
    points_attr = mesh.GetPointsAttr()
    codes = set(points_attr.GetTimeSamples()) | set(_xform_codes(prim))
    if len(codes) == 0:
        return None
    sample_codes = np.array(sorted(codes), dtype=np.float64)
    xformable = UsdGeom.Xformable(prim)

    def sampled(k: int) -> np.ndarray:
        code = Usd.TimeCode(float(sample_codes[k]))
        points = np.asarray(points_attr.Get(code), dtype=np.float64).reshape(-1, 3)
        matrix = np.asarray(xformable.ComputeLocalToWorldTransform(code), dtype=np.float64)
        return _checked(to_world(points, matrix), n, key, float(sample_codes[k]))

    animation = SampledAnimation(rest, np.array([scene_frame(c) for c in sample_codes]), sampled, kind="cache")
    animation.stage = stage  # the stage must outlive the prims the poses read
    return animation


def _xform_codes(prim: Any) -> list[float]:
    """Time codes of the transforms of ``prim`` and its ancestors."""
    from pxr import UsdGeom

    codes: list[float] = []
    while prim and not prim.IsPseudoRoot():
        xformable = UsdGeom.Xformable(prim)
        if xformable:
            codes += list(xformable.GetTimeSamples())
        prim = prim.GetParent()
    return codes


def _checked(points: np.ndarray, n: int, key: str, code: float) -> np.ndarray:
    if len(points) != n:
        raise SceneError(f"the point count changes over time ({len(points)} at time code {code:g}, {n} at rest); "
                         "an animated mesh must keep its vertices", key=f"{key}.path")
    if not np.isfinite(points).all():
        raise SceneError(f"a point is not finite at time code {code:g}", key=f"{key}.path",
                         allowed="finite coordinates")
    return points


def grid_frames(frame_start: int, fps: float, substeps: int, t_end: float, start: float) -> tuple[np.ndarray, float]:
    """(times, h): the load grid t_j = j·h, h = 1/(fps·substeps), for t_j ≥ start and t_j ≤ t_end
    (j ≥ 1); the grid is anchored at t = 0 so a frame's loads never depend on which frames are baked."""
    h = 1.0 / (fps * substeps)
    first = max(1, math.ceil(start / h - 1e-9))
    last = math.floor(t_end / h + 1e-9)
    return np.arange(first, last + 1, dtype=np.float64) * h, h


def _kabsch_batch(reference: np.ndarray, posed: np.ndarray) -> np.ndarray:
    """(k, 3, 3) rotations (column vectors) best taking ``reference`` (m, 3) onto each ``posed[j]`` (m, 3)."""
    if len(reference) < 3:
        return np.broadcast_to(np.eye(3), (len(posed), 3, 3)).copy()
    r = reference - reference.mean(axis=0)
    p = posed - posed.mean(axis=1, keepdims=True)
    H = np.einsum("jmi,mk->jik", p, r)
    U, _, Vt = np.linalg.svd(H)
    d = np.where(np.linalg.det(U @ Vt) < 0.0, -1.0, 1.0)
    U[:, :, 2] *= d[:, None]
    return U @ Vt


def _one_ring_of(mesh: Any, vertex: int) -> np.ndarray:
    """The vertex and its neighbours (the vertices of every face holding it)."""
    starts = np.concatenate([[0], np.cumsum(mesh.face_vertex_counts)])
    faces = np.repeat(np.arange(len(mesh.face_vertex_counts)), mesh.face_vertex_counts)
    holding = np.unique(faces[mesh.face_vertex_indices == vertex])
    ring = [mesh.face_vertex_indices[starts[f]:starts[f + 1]] for f in holding]
    others = np.setdiff1d(np.concatenate(ring), [vertex]) if ring else np.zeros(0, np.int64)
    return np.concatenate([[vertex], others]).astype(np.int64)


def follow_impulses(mesh: Any, local: np.ndarray, *, mass: float, start: float, t_end: float, frame_start: int,
                    fps: float, substeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rest centre, impulse times, rest-frame momenta) of a ``dynamic.follow`` on ``mesh``'s region ``local``.

    On the load grid t_j (``grid_frames``), p_j = −m (c(t_j + h) − 2c(t_j) + c(t_j − h))/h with c the
    region's centre in the animation, turned back to the rest frame by the region's rotation at t_j
    (Kabsch; a single vertex takes its one-ring's). Impulses of a relative size below 1e-12 of the
    mesh's size per grid step are left out (the rounding of a uniform motion).
    """
    rest = mesh.rest_points
    center = rest[local].mean(axis=0)
    times, h = grid_frames(frame_start, fps, substeps, t_end, start)
    if mesh.animation is None or len(times) == 0:
        return center, np.zeros(0), np.zeros((0, 3))
    frame_region = _one_ring_of(mesh, int(local[0])) if len(local) == 1 else np.asarray(local, dtype=np.int64)
    grid = np.concatenate([[times[0] - h], times, [times[-1] + h]])
    track = mesh.animation.track(frame_start + grid * fps, frame_region)  # (J + 2, m, 3)
    centres = track[:, 0] if len(local) == 1 else track.mean(axis=1)
    second = centres[2:] - 2.0 * centres[1:-1] + centres[:-2]
    Q = _kabsch_batch(rest[frame_region], track[1:-1])
    momenta = -mass / h * np.einsum("jki,jk->ji", Q, second)  # Qᵀ p
    size = float(np.ptp(rest, axis=0).max(initial=0.0)) or 1.0
    keep = np.linalg.norm(second, axis=1) > 1e-12 * size
    return center, times[keep], momenta[keep]
