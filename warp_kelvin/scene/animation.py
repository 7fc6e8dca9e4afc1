"""Animated input: the pose A(t) of a mesh at any scene frame, from USD time samples, UsdSkel
skinning or transform keys in the scene file.

Every animation is evaluated at a scene frame f (a float: substeps fall between frames) and gives
world-space points in the scene's space. A USD source is posed by USD itself at the frame's time
code — its points and transforms interpolated as USD interpolates them, a skeleton skinned by
UsdSkel at that code (as ``UsdSkel.BakeSkinning`` poses it) — and held before the first and after
the last sample. Transform keys are interpolated per channel by a monotone cubic (``smooth``: it
never overshoots a key, so a hold stays still and a scale stays positive; flat at the first and
last key, so the motion eases in and out) or linearly (``linear``).

A USD source's time code for scene frame f is ``(f − time_offset) · time_scale · tcps / fps``
(tcps: the source's timeCodesPerSecond; fps: the scene's).
"""

import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import SceneError
from .meshes import FLOAT32_MAX, rotation_xyz

INTERPOLATIONS = ("smooth", "linear")


def hermite(knots: np.ndarray, values: np.ndarray, frame: float, *, flat_ends: bool = False,
            linear: bool = False) -> np.ndarray:
    """The monotone cubic through ``values`` (k, …) at ``knots`` (k,) evaluated at ``frame``
    (Fritsch–Carlson tangents per component: no overshoot between keys); held outside."""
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
    """Fritsch–Carlson: the harmonic mean of the neighbouring slopes where they agree in sign,
    zero where they do not (a key that is a peak or a hold stays still); one-sided at the ends."""
    k = len(knots)
    if j == 0 or j == k - 1:
        if flat_ends:
            return np.zeros_like(values[j])
        a, b = (0, 1) if j == 0 else (k - 2, k - 1)
        return (values[b] - values[a]) / float(knots[b] - knots[a])
    h0, h1 = float(knots[j] - knots[j - 1]), float(knots[j + 1] - knots[j])
    d0, d1 = (values[j] - values[j - 1]) / h0, (values[j + 1] - values[j]) / h1
    w0, w1 = 2 * h1 + h0, h1 + 2 * h0
    same = d0 * d1 > 0
    safe0, safe1 = np.where(same, d0, 1.0), np.where(same, d1, 1.0)
    return np.where(same, (w0 + w1) / (w0 / safe0 + w1 / safe1), 0.0)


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

    def region_motion(self, frames: np.ndarray, region: np.ndarray,
                      centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((J, 3) centre of the vertices ``centre``, (J, 3, 3) rotation (column vectors) of the
        vertices ``region`` from rest, by Kabsch) at each of ``frames``; O(J) memory."""
        reference = self.rest[region]
        centres = np.empty((len(frames), 3))
        rotations = np.empty((len(frames), 3, 3))
        for j, f in enumerate(frames):
            posed = self.points(float(f), region)
            rotations[j] = kabsch(reference, posed)[0]
            centres[j] = self.points(float(f), centre).mean(axis=0)
        return centres, rotations


class SampledAnimation(Animation):
    """A pose function of the source's time code, evaluated at each frame's code (held outside the
    sampled range); the region motion a ``dynamic.follow`` needs is taken at the samples.

    Args:
        rest: the rest pose.
        codes: (k,) the source's sample time codes, increasing (one or more).
        pose: time code -> (n, 3) world points (called lazily; the last few are kept).
        code_of: scene frame -> source time code.
        kind: ``cache`` or ``skel``.
    """

    def __init__(self, rest: np.ndarray, codes: np.ndarray, pose: Callable[[float], np.ndarray],
                 code_of: Callable[[float], float], *, kind: str) -> None:
        super().__init__(rest)
        self.codes = np.asarray(codes, dtype=np.float64)
        self._pose = pose
        self._code_of = code_of
        self._kept: OrderedDict[float, np.ndarray] = OrderedDict()
        self.kind = kind
        self.stage: Any = None

    @property
    def frames(self) -> np.ndarray:
        """The scene frames of the samples."""
        lo, hi = self._code_of(0.0), self._code_of(1.0)
        return (self.codes - lo) / (hi - lo)

    def pose_at(self, code: float) -> np.ndarray:
        code = float(min(max(code, self.codes[0]), self.codes[-1]))
        if code not in self._kept:
            self._kept[code] = np.asarray(self._pose(code), dtype=np.float64)
            if len(self._kept) > 4:
                self._kept.popitem(last=False)
        self._kept.move_to_end(code)
        return self._kept[code]

    def points(self, frame: float, indices: np.ndarray | None = None) -> np.ndarray:
        pose = self.pose_at(self._code_of(frame))
        return pose if indices is None else pose[indices]

    def region_motion(self, frames: np.ndarray, region: np.ndarray,
                      centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The region's centre (monotone cubic through its centre at the samples) and rotation (slerp
        between its Kabsch rotations at the samples) at each of ``frames``: one pose read per sample."""
        reference = self.rest[region]
        centres, rotations = [], []
        for code in self.codes:
            pose = self.pose_at(float(code))
            centres.append(pose[centre].mean(axis=0))
            rotations.append(kabsch(reference, pose[region])[0])
        sample_frames = self.frames
        c = np.asarray(centres)
        out_c = np.stack([hermite(sample_frames, c, float(f)) for f in frames])
        quats = _quaternions(np.asarray(rotations))
        out_q = np.stack([_slerp_at(sample_frames, quats, float(f)) for f in frames])
        return out_c, _matrices(out_q)


def _quaternions(R: np.ndarray) -> np.ndarray:
    """(k, 4) unit quaternions (w, x, y, z) of rotations (k, 3, 3), signs made continuous."""
    q = np.empty((len(R), 4))
    for i, m in enumerate(R):
        K = np.array([[m[0, 0] - m[1, 1] - m[2, 2], m[1, 0] + m[0, 1], m[2, 0] + m[0, 2], m[2, 1] - m[1, 2]],
                      [m[1, 0] + m[0, 1], m[1, 1] - m[0, 0] - m[2, 2], m[2, 1] + m[1, 2], m[0, 2] - m[2, 0]],
                      [m[2, 0] + m[0, 2], m[2, 1] + m[1, 2], m[2, 2] - m[0, 0] - m[1, 1], m[1, 0] - m[0, 1]],
                      [m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], m[0, 0] + m[1, 1] + m[2, 2]]]) / 3.0
        w, v = np.linalg.eigh(K)
        x, y, z, s = v[:, -1]
        q[i] = (s, x, y, z)
        if i and np.dot(q[i], q[i - 1]) < 0.0:
            q[i] = -q[i]
    return q


def _slerp_at(knots: np.ndarray, q: np.ndarray, frame: float) -> np.ndarray:
    if len(knots) == 1 or frame <= knots[0]:
        return q[0]
    if frame >= knots[-1]:
        return q[-1]
    i = int(np.searchsorted(knots, frame, side="right")) - 1
    s = (frame - knots[i]) / (knots[i + 1] - knots[i])
    a, b = q[i], q[i + 1]
    cos = float(np.clip(np.dot(a, b), -1.0, 1.0))
    if cos > 1.0 - 1e-12:
        out = a + s * (b - a)
    else:
        angle = math.acos(cos)
        out = (math.sin((1 - s) * angle) * a + math.sin(s * angle) * b) / math.sin(angle)
    return out / np.linalg.norm(out)


def _matrices(q: np.ndarray) -> np.ndarray:
    """(k, 3, 3) rotations (column vectors) of unit quaternions (w, x, y, z)."""
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)],
                    axis=1)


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

    def region_motion(self, frames: np.ndarray, region: np.ndarray,
                      centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.base is None:
            return super().region_motion(frames, region, centre)
        centres, rotations = self.base.region_motion(frames, region, centre)
        for j, f in enumerate(frames):
            M, t = self.transform(float(f))
            centres[j] = (centres[j] - self.pivot) @ M + self.pivot + t
            rotations[j] = self.rotation(float(f)) @ rotations[j]
        return centres, rotations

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
    animation = KeyedAnimation(rest, translate=_keys(keys.get("translate"), 3, f"{key}.translate"),
                               rotate=_keys(keys.get("rotate"), 3, f"{key}.rotate"), scale=scale,
                               interpolation=keys.get("interpolation", "smooth"), pivot=keys.get("pivot"), base=base)
    if all(channel is None for channel in animation.channels.values()):
        raise SceneError("the keys table keys nothing", key=key, value=sorted(keys),
                         allowed="at least one of translate, rotate, scale")
    if base is None:  # poses beyond float32's range refused now, not mid-bake: |x| ≤ s·max|X − pivot| + |pivot| + |T|
        reach = float(np.linalg.norm(rest - animation.pivot, axis=1).max(initial=0.0))
        channels = animation.channels
        largest_scale = float(np.abs(channels["scale"][1]).max()) if channels["scale"] is not None else 1.0
        largest_move = (float(np.linalg.norm(channels["translate"][1], axis=1).max())
                        if channels["translate"] is not None else 0.0)
        with np.errstate(over="ignore"):
            bound = largest_scale * reach + float(np.linalg.norm(animation.pivot)) + largest_move
        if not bound <= FLOAT32_MAX:
            raise SceneError(f"the keys can place a vertex beyond float32's range (|coordinates| up to {bound:.3g}: "
                             f"scale {largest_scale:g} of a mesh reaching {reach:.3g} from its pivot, moved by "
                             f"{largest_move:.3g})", key=key, allowed=f"poses with |coordinates| ≤ {FLOAT32_MAX:.4g}")
    return animation


# -- from USD ----------------------------------------------------------------------------------------


def usd_animation(stage: Any, prim: Any, rest: np.ndarray, to_scene: np.ndarray, *, fps: float, time_offset: float,
                  time_scale: float, key: str) -> Animation | None:
    """The animation of a UsdGeomMesh (time-sampled points or transforms, or UsdSkel skinning), or
    None for a still mesh. Every sample of a cache is read once here (its point count and values
    checked, so a bad sample is refused when the scene loads); a skinned mesh's joint indices are
    checked against its skeleton.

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

    where = f"{stage.GetRootLayer().realPath or stage.GetRootLayer().identifier}:{prim.GetPath()}"
    tcps = stage.GetTimeCodesPerSecond()
    if not (math.isfinite(tcps) and tcps > 0.0):
        raise SceneError(f"the source's timeCodesPerSecond is {tcps:g}; time codes cannot be mapped to frames",
                         key=f"{key}.path", value=where, allowed="a source with timeCodesPerSecond > 0")
    per_frame = time_scale * tcps / fps  # source time codes per scene frame

    def code_of(frame: float) -> float:
        return (frame - time_offset) * per_frame

    mesh = UsdGeom.Mesh(prim)
    for attr in (mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr()):
        first = topology_value(attr)
        for code in attr.GetTimeSamples():
            if not np.array_equal(np.asarray(attr.Get(code), dtype=np.int64), first):
                raise SceneError(f"the topology changes over time ({attr.GetName()} at time code {code:g}); "
                                 "an animated mesh must keep its faces", key=f"{key}.path", value=where)
    n = len(rest)

    def to_world(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused by _checked
            m = matrix @ to_scene
            return points @ m[:3, :3] + m[3, :3]

    cache = UsdSkel.Cache()
    skel_root = UsdSkel.Root.Find(prim)
    skinning = None
    if skel_root:
        cache.Populate(skel_root, Usd.PrimDefaultPredicate)
        skinning = cache.GetSkinningQuery(prim)
    # blend shapes are posed by a skeleton's animation: without a skeleton they never move the mesh
    if skinning and (skinning.HasJointInfluences()
                     or (skinning.HasBlendShapes() and UsdSkel.BindingAPI(prim).GetInheritedSkeleton())):
        return _skinned(stage, prim, mesh, cache, skinning, rest, to_world, code_of, key=key, where=where)
    points_attr = mesh.GetPointsAttr()
    codes = sorted(set(points_attr.GetTimeSamples()) | set(_xform_codes(prim)))
    if len(codes) == 0:
        return None
    xformable = UsdGeom.Xformable(prim)

    def sampled(code: float) -> np.ndarray:
        time = Usd.TimeCode(code)
        value = points_attr.Get(time)
        points = np.asarray(value if value is not None else [], dtype=np.float64).reshape(-1, 3)
        matrix = np.asarray(xformable.ComputeLocalToWorldTransform(time), dtype=np.float64)
        return _checked(to_world(points, matrix), n, key, code, where)

    for code in codes:  # every sample read once now: a bad one is refused when the scene loads
        sampled(float(code))
    animation = SampledAnimation(rest, np.array(codes), sampled, code_of, kind="cache")
    animation.stage = stage  # the stage must outlive the prims the poses read
    return animation


def topology_value(attr: Any) -> np.ndarray:
    """A topology attribute's value: its default, else its earliest time sample."""
    from pxr import Usd

    value = attr.Get(Usd.TimeCode.Default())
    if value is None and attr.GetNumTimeSamples() > 0:
        value = attr.Get(Usd.TimeCode.EarliestTime())
    return np.asarray(value if value is not None else [], dtype=np.int64)


def _skinned(stage: Any, prim: Any, mesh: Any, cache: Any, skinning: Any, rest: np.ndarray,
             to_world: Callable[[np.ndarray, np.ndarray], np.ndarray], code_of: Callable[[float], float], *,
             key: str, where: str) -> SampledAnimation:
    """A skinned mesh posed by UsdSkel at each time code (its animation's samples; its rest
    transforms when it has no animation), blend shapes first."""
    from pxr import Usd, UsdGeom, UsdSkel

    skeleton = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
    skel_query = cache.GetSkelQuery(skeleton)
    if not skel_query:
        raise SceneError("the skinned mesh's skeleton cannot be read", key=f"{key}.path", value=where,
                         allowed="a mesh bound to a valid UsdSkelSkeleton")
    joints = len(skinning.GetJointOrder() or skel_query.GetJointOrder() or [])
    if skinning.HasJointInfluences():
        primvar = skinning.GetJointIndicesPrimvar()
        indices = np.asarray(primvar.Get() if primvar else [], dtype=np.int64)
        if joints == 0 or (len(indices) and (indices.min() < 0 or indices.max() >= joints)):
            bad = int(indices[(indices < 0) | (indices >= joints)][0]) if len(indices) and joints else None
            raise SceneError(f"a joint index is out of range ({bad} of a skeleton with {joints} joints)"
                             if joints else "the skeleton has no joints", key=f"{key}.path", value=where,
                             allowed=f"joint indices 0 … {joints - 1}" if joints else "a skeleton with joints")
    anim_query = skel_query.GetAnimQuery()
    codes: set[float] = set()
    if anim_query:
        codes.update(anim_query.GetJointTransformTimeSamples())
        codes.update(anim_query.GetBlendShapeWeightTimeSamples())
    codes.update(_xform_codes(skeleton.GetPrim()))
    blend = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(prim)) if skinning.HasBlendShapes() else None
    skel_xform = UsdGeom.Xformable(skeleton.GetPrim())
    n = len(rest)

    def skinned(code: float) -> np.ndarray:
        time = Usd.TimeCode(code) if codes else Usd.TimeCode.Default()
        points = mesh.GetPointsAttr().Get(time)
        if blend is not None and anim_query:
            weights = anim_query.ComputeBlendShapeWeights(time)
            mapper = skinning.GetBlendShapeMapper()
            weights = mapper.Remap(weights) if mapper is not None and not mapper.IsNull() else weights
            sub_weights, shape_indices, sub_indices = blend.ComputeSubShapeWeights(weights)
            blend.ComputeDeformedPoints(sub_weights, shape_indices, sub_indices, blend.ComputeBlendShapePointIndices(),
                                        blend.ComputeSubShapePointOffsets(), points)
        if skinning.HasJointInfluences():
            skinning.ComputeSkinnedPoints(skel_query.ComputeSkinningTransforms(time), points, time)
            matrix = np.asarray(skel_xform.ComputeLocalToWorldTransform(time), dtype=np.float64)
        else:
            matrix = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time), dtype=np.float64)
        return _checked(to_world(np.asarray(points, dtype=np.float64).reshape(-1, 3), matrix), n, key, code, where)

    animation = SampledAnimation(rest, np.array(sorted(codes) or [0.0]), skinned, code_of, kind="skel")
    animation.pose_at(float(animation.codes[0]))  # a skeleton that cannot pose is refused now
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


def _checked(points: np.ndarray, n: int, key: str, code: float, where: str) -> np.ndarray:
    if len(points) != n:
        raise SceneError(f"the point count changes over time ({len(points)} at time code {code:g}, {n} at rest); "
                         "an animated mesh must keep its vertices", key=f"{key}.path", value=where)
    if not np.isfinite(points).all():
        raise SceneError(f"a point is not finite at time code {code:g}", key=f"{key}.path", value=where,
                         allowed="finite coordinates")
    if not (np.abs(points) <= FLOAT32_MAX).all():
        raise SceneError(f"a point lies beyond float32's range in the scene at time code {code:g}, which the "
                         "output's points cannot hold", key=f"{key}.path", value=where,
                         allowed=f"|coordinates| ≤ {FLOAT32_MAX:.4g} after the transforms")
    return points


def grid_frames(frame_start: int, fps: float, substeps: int, t_end: float, start: float) -> tuple[np.ndarray, float]:
    """(times, h): the load grid t_j = j·h, h = 1/(fps·substeps), for t_j ≥ start and t_j ≤ t_end
    (j ≥ 1); the grid is anchored at t = 0 so a frame's loads never depend on which frames are baked."""
    h = 1.0 / (fps * substeps)
    first = max(1, math.ceil(start / h - 1e-9))
    last = math.floor(t_end / h + 1e-9)
    return np.arange(first, last + 1, dtype=np.float64) * h, h


def _one_rings_of(mesh: Any, vertices: np.ndarray) -> np.ndarray:
    """The vertices and their neighbours (the vertices of every face holding one of them)."""
    starts = np.concatenate([[0], np.cumsum(mesh.face_vertex_counts)])
    faces = np.repeat(np.arange(len(mesh.face_vertex_counts)), mesh.face_vertex_counts)
    holding = np.unique(faces[np.isin(mesh.face_vertex_indices, vertices)])
    ring = [mesh.face_vertex_indices[starts[f]:starts[f + 1]] for f in holding]
    others = np.setdiff1d(np.concatenate(ring), vertices) if ring else np.zeros(0, np.int64)
    return np.concatenate([np.asarray(vertices, dtype=np.int64), others]).astype(np.int64)


def follow_impulses(mesh: Any, local: np.ndarray, *, mass: float, start: float, t_end: float, frame_start: int,
                    fps: float, substeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rest centre, impulse times, rest-frame momenta) of a ``dynamic.follow`` on ``mesh``'s region ``local``.

    On the load grid t_j (``grid_frames``), p_j = −m (c(t_j + h) − 2c(t_j) + c(t_j − h))/h with c the
    region's centre in the animation, turned back to the rest frame by the region's rotation at t_j
    (Kabsch; a region of fewer than three vertices takes its one-rings'). Impulses below 1e-12 of
    the motion's scale per grid step are left out (the rounding of a uniform motion). Memory is
    O(grid steps): the region's motion is reduced to its centre and rotation as it is read.
    """
    rest = mesh.rest_points
    center = rest[local].mean(axis=0)
    times, h = grid_frames(frame_start, fps, substeps, t_end, start)
    if mesh.animation is None or len(times) == 0:
        return center, np.zeros(0), np.zeros((0, 3))
    local = np.asarray(local, dtype=np.int64)
    frame_region = _one_rings_of(mesh, local) if len(local) < 3 else local
    grid = np.concatenate([[times[0] - h], times, [times[-1] + h]])
    centres, rotations = mesh.animation.region_motion(frame_start + grid * fps, frame_region, local)
    second = centres[2:] - 2.0 * centres[1:-1] + centres[:-2]
    Q = rotations[1:-1]
    momenta = -mass / h * np.einsum("jki,jk->ji", Q, second)  # Qᵀ p
    scale = max(float(np.ptp(rest, axis=0).max(initial=0.0)), float(np.abs(centres).max(initial=0.0)), 1e-30)
    keep = np.linalg.norm(second, axis=1) > 1e-12 * scale
    return center, times[keep], momenta[keep]
