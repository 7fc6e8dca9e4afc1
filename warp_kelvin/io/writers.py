"""Writers: where simulated frames go. One protocol, ``Writer``: begin_frame, log_mesh, end_frame, close.

``WriterUSD`` writes USD time samples, ``WriterNull`` discards the frames, and the preview window
(``warp_kelvin.io.preview.PreviewPyVista``) draws them; ``wk.bake(scene, writer=w)`` drives any of
them.
"""

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from ..errors import SceneError, huge_integer_text
from ..scene.meshes import MeshData, apply, vertex_normals

if TYPE_CHECKING:
    from ..scene.scene import Scene

# A save of a .usdc rewrites every sampled attribute's time-sample index (about 16 bytes per sample
# written so far) after the data it appends: saving only once the unsaved samples are this many
# times that index keeps the rewrites under 1/4 of the file, where saving every k frames grows the
# file with the square of the frame count (74 vertices, 16k frames: 106 MiB instead of 14.5).
SAVE_INDEX_RATIO = 4
INDEX_BYTES_PER_SAMPLE = 16
# What a clip layer records of the bake's provenance, beside its own frames and samples_sha256.
CLIP_PROVENANCE = ("package", "version", "warp", "device", "precision", "scene_hash")


MAX_CLIP = 1_000_000  # frames a clip layer (a scene simulates at most this many; USD's clip metadata is int64)


def check_clips(clips: object) -> None:
    """``clips``: None (one file) or a whole number of written frames per clip layer, at least 1."""
    if clips is not None and (isinstance(clips, bool) or not isinstance(clips, int) or not 1 <= clips <= MAX_CLIP):
        raise SceneError("must be a whole number of frames, at least 1 and at most 1,000,000", key="--clips",
                         value=huge_integer_text(clips) if isinstance(clips, int) and abs(clips) > 10**18 else clips,
                         allowed="1, 2, … written frames per clip layer (or none: one file)")


def clip_folder(output: str | Path) -> Path:
    """``<stem>.clips`` beside ``output``: where a ``clips=N`` bake puts its clip layers."""
    output = Path(output)
    return output.with_name(f"{output.stem}.clips")


def clip_file_name(stem: str, frame: int, frames: range, suffix: str) -> str:
    """``<stem>.<first frame><suffix>``, the frame zero-padded to the widest frame of ``frames`` (at
    least 4 digits) so the names sort in frame order: ``shot.0001.usdc``, ``shot.-012.usdc``."""
    width = max(4, len(str(abs(frames[0]))), len(str(abs(frames[-1]))))
    return f"{stem}.{'-' if frame < 0 else ''}{abs(frame):0{width}d}{suffix}"


def sampled_attributes(mesh: MeshData, *, normals: bool = True, velocities: bool = False, displacement: bool = False,
                       volume: bool = False) -> list[str]:
    """The attributes a ``WriterUSD`` samples for ``mesh`` at every frame, in its order (the order
    ``samples_sha256`` hashes them in): points, extent, normals (where the source had normals),
    velocities, primvars:displacement, primvars:volumeRatio."""
    return (["points", "extent"] + ["normals"] * (mesh.has_normals and normals) + ["velocities"] * velocities
            + ["primvars:displacement"] * displacement + ["primvars:volumeRatio"] * volume)


def mesh_paths(scene: "Scene", *, keep_paths: bool = False) -> dict[str, str]:
    """The prim path of every mesh in a standalone output: ``/World/<name>``, or with ``keep_paths``
    the source prim path of a mesh read from USD (the others stay at ``/World/<name>``).

    Raises:
        SceneError: two meshes would land on the same path, or one inside another (``--keep-paths``).
    """
    from pxr import Sdf

    paths = {m.name: (m.source[1] if keep_paths and m.source is not None else f"/World/{m.name}")
             for m in scene.meshes}
    taken: dict[str, str] = {}
    for name, path in paths.items():
        for other_path, other in taken.items():
            if path == other_path:
                raise SceneError(f"meshes {other!r} and {name!r} would both be written at {path}",
                                 key="--keep-paths", value=path,
                                 allowed="meshes whose source prims have distinct paths, or no --keep-paths")
            inner, outer = sorted(((path, name), (other_path, other)), key=lambda p: -len(p[0]))
            if Sdf.Path(inner[0]).HasPrefix(Sdf.Path(outer[0])):
                raise SceneError(f"mesh {inner[1]!r} at {inner[0]} would be inside mesh {outer[1]!r} at {outer[0]} "
                                 "(a mesh cannot hold another)", key="--keep-paths", value=inner[0],
                                 allowed="meshes whose source prims are not nested, or no --keep-paths")
        taken[path] = name
    return paths


@runtime_checkable
class Writer(Protocol):
    """Where a simulation's frames go, frame by frame: ``begin_frame``, one ``log_mesh`` per mesh,
    ``end_frame``; ``close`` when the last frame is in.

    ``log_mesh`` takes the mesh (a scene's ``MeshData``; the preview also takes a mesh name), its
    (n, 3) world-space points, and optionally its (n, 3) velocities in units per second, its (n,)
    local volume ratio det ∂x/∂X (``volume``, given when it was asked for) and the (n, 3) input
    pose at this frame (``reference``, given on animated input: what the brushes' displacement is
    measured from). A writer uses what it can show and ignores the rest.
    """

    def begin_frame(self, frame: int, time: float) -> None: ...

    def log_mesh(self, mesh: "MeshData", points: np.ndarray, *, velocities: np.ndarray | None = None,
                 volume: np.ndarray | None = None, reference: np.ndarray | None = None) -> None: ...

    def end_frame(self) -> None: ...

    def close(self) -> None: ...


class WriterNull:
    """Discards every frame (benchmarks, dry runs); counts them in ``frames``."""

    def __init__(self) -> None:
        self.frames = 0

    def begin_frame(self, frame: int, time: float) -> None:
        pass

    def log_mesh(self, mesh: "MeshData", points: np.ndarray, *, velocities: np.ndarray | None = None,
                 volume: np.ndarray | None = None, reference: np.ndarray | None = None) -> None:
        pass

    def end_frame(self) -> None:
        self.frames += 1

    def close(self) -> None:
        pass


class WriterUSD:
    """Writes a scene's frames as USD time samples (time code = frame number).

    Topology and ``primvars:rest`` (the rest points, vertex interpolation) are authored once as
    default values; ``points`` and ``extent`` (and ``normals`` when the input had them,
    ``velocities`` in units/s when given, ``primvars:displacement`` = |x − X| when asked) are
    sampled per frame. ``close`` records the SHA-256 of everything sampled as written (float32
    bytes: first each mesh's rest points, then frame by frame, mesh by mesh, in that attribute
    order) as ``samples_sha256`` beside the provenance, so a reader can tell a complete file from a
    damaged one. With ``overlay`` the layer sublayers the single USD source and holds only the
    animated attributes (and the rest primvar) over the source prim, in its local space.

    With ``clips=N`` the stage at ``path`` is a manifest: everything but the sampled attributes
    (topology, the rest primvar, provenance, the time range, attribute metadata such as
    interpolation) is in it, and the samples go to value-clip layers of N written frames each,
    ``<stem>.clips/<stem>.<first frame><suffix>`` beside ``target``, with a clip manifest
    ``<stem>.clips/<stem>.manifest<suffix>`` declaring the sampled attributes; every mesh prim
    carries the ``Usd.ClipsAPI`` metadata (asset paths relative to ``target``, ``./<stem>.clips/…``).
    Every clip layer records its own provenance in its ``customLayerData["warp_kelvin"]``: the
    package and Warp versions, device, precision, ``scene_hash``, its ``frames`` (``"A:B"``, its
    first and last), the whole bake's ``bake_frames`` (``"A:B:S"``), ``frames_per_clip`` and its own
    ``samples_sha256`` (its samples in the writer's order and bytes, the rest points left out), so
    a layer baked apart can be checked and reused on its own.

    Two more ways to use ``clips`` serve a bake split into chunks (the farm's): with ``path=None``
    the writer writes clip layers only (no manifest stage: give it the frames of whole layers,
    ``close`` ends the last one; ``clip_layers`` lists what it wrote); and ``close_from_clips``
    writes the manifest of a writer given no frames from clip layers written that way.

    Args:
        path: file to create (must not exist; ``.usd``, ``.usda`` or ``.usdc``); None (with
            ``clips`` and ``target``): write the clip layers only.
        scene: the ``Scene``.
        frames: the frames that will be written (``range``, any step), for the stage's time range
            (its first and last frame).
        provenance: dict stored in the root layer's ``customLayerData["warp_kelvin"]``.
        overlay: write an overlay over the source instead of a standalone stage.
        save_every: save the stage at most every this many frames, and only once the unsaved
            samples outweigh ``SAVE_INDEX_RATIO`` times the index a save rewrites (bounds memory on
            long bakes without growing the file quadratically).
        rest: author ``primvars:rest`` (point3f[], vertex interpolation, the rest points in the
            output's space: world space, or the prim's local space for an overlay).
        displacement: sample ``primvars:displacement`` (float[], vertex interpolation) = |x − X|,
            in the output's space, at every frame (X: the input's pose at that frame for animated
            input, the rest pose otherwise).
        volume: sample ``primvars:volumeRatio`` (float[], vertex interpolation), the local volume
            ratio det ∂x/∂X that ``log_mesh`` is given, at every frame.
        normals: write the recomputed normals where the source had normals; False writes none
            (an overlay then also blocks the source's own, which the deformed points would not
            match).
        clips: write the samples to value-clip layers of this many written frames each (≥ 1);
            None writes them into ``path``.
        target: the path the manifest will have in the end (default ``path``): the clip layers are
            named after its stem and their asset paths are relative to its folder.
        clips_into: the folder the clip layers are written to now (default: ``<stem>.clips``
            beside ``target``, created); ``wk.bake`` writes them to a temporary folder it renames.
        keep_paths: write a mesh read from USD at its source prim path (ancestors as plain Xforms;
            points in world space, no ancestor transform) instead of ``/World/<name>``.
        sublayer: the overlay's sublayer path as written in the file (default: the source relative
            to ``path``'s folder). While writing, the stage composes the source by its own path; a
            different ``sublayer`` is put in by ``close``, so it need not resolve before then (the
            bake's ``overlay_source="copy"`` renames the copy into place afterwards), and ``stage``
            is None after that ``close``.
    """

    def __init__(self, path: str | Path | None, scene: "Scene", *, frames: range, provenance: dict[str, Any],
                 overlay: bool = False, save_every: int = 32, rest: bool = True, displacement: bool = False,
                 normals: bool = True, volume: bool = False, clips: int | None = None, target: str | Path | None = None,
                 clips_into: str | Path | None = None, keep_paths: bool = False, sublayer: str | None = None) -> None:
        from pxr import Sdf, Usd, UsdGeom

        check_clips(clips)
        if path is None and (clips is None or target is None or overlay):
            raise ValueError("a writer of clip layers only (path=None) needs clips and target, and no overlay")
        self._Usd, self._UsdGeom, self._Sdf = Usd, UsdGeom, Sdf
        self.scene = scene
        self.overlay = overlay
        self.save_every = save_every
        self.rest, self.displacement, self.normals, self.volume = rest, displacement, normals, volume
        self.clips = clips
        self._target = Path(target if target is not None else path)  # type: ignore[arg-type]  # one is given
        self._clips_into = Path(clips_into) if clips_into is not None else clip_folder(self._target)
        self._frames = frames
        self._clip_stage: Any = None  # the clip layer being written (a Usd.Stage), with clips
        self._clip_frames = 0  # frames in it so far
        self._clip_layers: list[tuple[int, str]] = []  # (first frame, file name) of every clip layer
        self.clip_layers: list[dict[str, Any]] = []  # path, frames, samples_sha256 of every clip layer saved
        self._clip_digest: Any = None  # the samples of the clip layer being written (hashlib)
        self._clip_last = 0  # the last frame in it so far
        self._provenance = provenance
        self._layers_only = path is None
        self._clip_attrs: dict[tuple[str, str], Any] = {}  # (prim path, attribute) -> Usd.Attribute in the clip
        self._sampled: dict[str, dict[str, Any]] = {}  # prim path -> attribute name -> Sdf value type
        self._final_sublayer: str | None = None  # the overlay's sublayer path, put in at close
        self.stage = Usd.Stage.CreateInMemory() if path is None else Usd.Stage.CreateNew(str(path))
        if self.stage is None:
            raise OSError(f"cannot create {path}")
        self._frames_since_save = 0
        self._unsaved_bytes = 0
        self._samples = 0
        self._digest = hashlib.sha256()
        self._time: Any = None  # the current frame's Usd.TimeCode
        layer = self.stage.GetRootLayer()
        data = dict(layer.customLayerData)
        data["warp_kelvin"] = provenance
        layer.customLayerData = data
        self.stage.SetStartTimeCode(frames[0])
        self.stage.SetEndTimeCode(frames[-1])
        self.stage.SetTimeCodesPerSecond(scene.settings.fps)
        self.stage.SetFramesPerSecond(scene.settings.fps)
        self._meshes: dict[str, tuple[Any, np.ndarray | None]] = {}  # name -> (UsdGeom.Mesh, to local)
        self._rest: dict[str, np.ndarray] = {}  # name -> rest points in the output's space (float64)
        if overlay:
            assert path is not None  # refused above
            self._open_overlay(path, sublayer)
        else:
            UsdGeom.SetStageUpAxis(self.stage, UsdGeom.Tokens.y if scene.settings.up_axis == "Y" else UsdGeom.Tokens.z)
            UsdGeom.SetStageMetersPerUnit(self.stage, scene.settings.meters_per_unit)
            paths = mesh_paths(scene, keep_paths=keep_paths)
            for mesh in scene.meshes:  # ancestors first, in order: /World (or the first path's root) leads
                for ancestor in Sdf.Path(paths[mesh.name]).GetParentPath().GetPrefixes():
                    if not self.stage.GetPrimAtPath(ancestor):
                        UsdGeom.Xform.Define(self.stage, ancestor)
            first = Sdf.Path(paths[scene.meshes[0].name]).GetPrefixes()[0]
            self.stage.SetDefaultPrim(self.stage.GetPrimAtPath(first))
            for mesh in scene.meshes:
                self._define_mesh(mesh, paths[mesh.name])

    # -- set-up ------------------------------------------------------------------------------------

    def _define_mesh(self, mesh: MeshData, prim_path: str) -> None:
        from pxr import Vt

        UsdGeom = self._UsdGeom
        usd_mesh = UsdGeom.Mesh.Define(self.stage, prim_path)
        usd_mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(mesh.face_vertex_counts.astype(np.int32)))
        usd_mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.face_vertex_indices.astype(np.int32)))
        usd_mesh.CreateSubdivisionSchemeAttr(mesh.subdivision_scheme)
        if mesh.source is not None and not self._layers_only:  # carried values are the manifest's, never sampled
            from .usd_attributes import carry_from_source

            looks = f"{self._Sdf.Path(prim_path).GetPrefixes()[0]}/Looks"  # /World/Looks unless kept elsewhere
            carry_from_source(mesh.source, usd_mesh, self.stage, exclude=self._authored_primvars(), looks=looks)
        self._meshes[mesh.name] = (usd_mesh, None)
        self._author_rest(mesh, usd_mesh, np.asarray(mesh.rest_points, dtype=np.float64))

    def _authored_primvars(self) -> tuple[str, ...]:
        """The primvars this writer authors itself (a source's own are not carried over them)."""
        return ("normals",) + ("rest",) * self.rest + ("displacement",) * self.displacement + \
            ("volumeRatio",) * self.volume

    def _author_rest(self, mesh: MeshData, usd_mesh: Any, rest: np.ndarray) -> None:
        """Keep ``rest`` (output space) for the displacement primvar; author ``primvars:rest`` once."""
        from pxr import Vt

        self._rest[mesh.name] = rest
        if not self.rest:
            return
        rest32 = np.ascontiguousarray(rest, dtype=np.float32)
        primvar = self._UsdGeom.PrimvarsAPI(usd_mesh.GetPrim()).CreatePrimvar(
            "rest", self._Sdf.ValueTypeNames.Point3fArray, self._UsdGeom.Tokens.vertex)
        primvar.Set(Vt.Vec3fArray.FromNumpy(rest32))
        self._digest.update(rest32.tobytes())

    def _open_overlay(self, path: str | Path, sublayer: str | None) -> None:
        import os

        from pxr import Usd, UsdGeom

        (mesh,) = self.scene.meshes
        source_file, prim_path = mesh.source
        relative = os.path.relpath(source_file, os.path.dirname(os.path.abspath(path)))
        final = relative if sublayer is None else sublayer
        self._final_sublayer = None if final in (relative, source_file) else final  # else composed by its own path
        self.stage.GetRootLayer().subLayerPaths.append(source_file if self._final_sublayer else final)
        source = Usd.Stage.Open(source_file)
        UsdGeom.SetStageUpAxis(self.stage, UsdGeom.GetStageUpAxis(source))
        UsdGeom.SetStageMetersPerUnit(self.stage, UsdGeom.GetStageMetersPerUnit(source))
        if source.GetDefaultPrim():
            self.stage.SetDefaultPrim(self.stage.GetPrimAtPath(source.GetDefaultPrim().GetPath()))
        prim = self.stage.OverridePrim(prim_path)
        if prim.HasAttribute("primvars:normals") and mesh.has_normals:
            prim.GetAttribute("primvars:normals").Block()  # would shadow the recomputed normals
        if prim.HasAttribute("normals") and mesh.has_normals and not self.normals:
            prim.GetAttribute("normals").Block()  # the rest pose's normals would not match the points
        to_local = np.linalg.inv(mesh.to_world)
        self._meshes[mesh.name] = (UsdGeom.Mesh(prim), to_local)
        self._author_rest(mesh, UsdGeom.Mesh(prim), apply(to_local, np.asarray(mesh.rest_points, np.float64)))

    # -- frames ------------------------------------------------------------------------------------

    def begin_frame(self, frame: int, time: float) -> None:
        self._time = self._Usd.TimeCode(frame)
        if self.clips is not None and self._clip_stage is None:
            self._start_clip(frame)
        self._clip_last = frame

    def _start_clip(self, frame: int) -> None:
        """Open the next clip layer, named after its first frame."""
        name = clip_file_name(self._target.stem, frame, self._frames, self._target.suffix)
        self._clips_into.mkdir(exist_ok=True)
        self._clip_stage = self._Usd.Stage.CreateNew(str(self._clips_into / name))
        if self._clip_stage is None:
            raise OSError(f"cannot create {self._clips_into / name}")
        self._clip_layers.append((frame, name))
        self._clip_frames = 0
        self._clip_attrs = {}
        self._clip_digest = hashlib.sha256()
        self._samples = self._unsaved_bytes = self._frames_since_save = 0  # a new layer, a new index

    def _end_clip(self) -> None:
        """Record the clip layer's own provenance in it, save it and let it go."""
        first, name = self._clip_layers[-1]
        record = {key: self._provenance[key] for key in CLIP_PROVENANCE if key in self._provenance}
        record |= {"frames": f"{first}:{self._clip_last}",  # inclusive, as --frames A:B:S writes them
                   "bake_frames": f"{self._frames[0]}:{self._frames[-1]}:{self._frames.step}",
                   "frames_per_clip": self.clips, "samples_sha256": self._clip_digest.hexdigest()}
        layer = self._clip_stage.GetRootLayer()
        data = dict(layer.customLayerData)
        data["warp_kelvin"] = record
        layer.customLayerData = data
        self._clip_stage.Save()
        self._clip_stage = None
        self._clip_attrs = {}
        self._clip_digest = None
        self.clip_layers.append({"path": str(self._clips_into / name), "frames": [first, self._clip_last],
                                 "samples_sha256": record["samples_sha256"]})

    def _hash(self, data: memoryview) -> None:
        """Add sampled bytes to the bake's digest and to the current clip layer's."""
        self._digest.update(data)
        if self._clip_digest is not None:
            self._clip_digest.update(data)

    def _declare(self, mesh: MeshData, usd_mesh: Any, *, velocities: bool) -> list[str]:
        """The attributes sampled for ``mesh`` each frame, in the writer's (and ``samples_sha256``'s)
        order; authors the stage's part of them (the interpolation of the normals and primvars)."""
        UsdGeom, Sdf = self._UsdGeom, self._Sdf
        names = sampled_attributes(mesh, normals=self.normals, velocities=velocities, displacement=self.displacement,
                                   volume=self.volume)
        if "normals" in names:
            usd_mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)  # metadata: on the stage itself
        for name in names:
            if name.startswith("primvars:"):
                UsdGeom.PrimvarsAPI(usd_mesh.GetPrim()).CreatePrimvar(
                    name.removeprefix("primvars:"), Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        return names

    def _sample_attr(self, usd_mesh: Any, name: str) -> Any:
        """The attribute that takes the current frame's sample of ``name``: the stage's own, or (with
        clips) the same attribute over the same prim path in the current clip layer."""
        attr = usd_mesh.GetPrim().GetAttribute(name)
        if self._clip_stage is None:
            return attr
        prim_path = str(usd_mesh.GetPath())
        clip_attr = self._clip_attrs.get((prim_path, name))
        if clip_attr is None:
            clip_attr = self._clip_stage.OverridePrim(prim_path).CreateAttribute(name, attr.GetTypeName())
            self._clip_attrs[(prim_path, name)] = clip_attr
            self._sampled.setdefault(prim_path, {})[name] = attr.GetTypeName()
        return clip_attr

    def log_mesh(self, mesh: MeshData, points: np.ndarray, *, velocities: np.ndarray | None = None,
                 volume: np.ndarray | None = None, reference: np.ndarray | None = None) -> None:
        """Sample one mesh at the current frame.

        Args:
            mesh: its ``MeshData``.
            points: (n, 3) world-space positions of its vertices.
            velocities: optional (n, 3) velocities, units per second.
            volume: (n,) local volume ratio det ∂x/∂X, sampled as ``primvars:volumeRatio`` when the
                writer was made with ``volume=True`` (then required).
            reference: (n, 3) world-space input pose at this frame (animated input), which the
                displacement primvar is measured from; default the rest pose.
        """
        from pxr import Vt

        usd_mesh, to_local = self._meshes[mesh.name]
        if self.volume and volume is None:
            raise ValueError("a writer made with volume=True needs the volume ratio of every mesh")
        points = np.asarray(points)
        pts: np.ndarray | None = None  # float64, in the output's space: made where it is needed
        if to_local is not None:
            pts = apply(to_local, np.asarray(points, dtype=np.float64))
            if velocities is not None:
                velocities = np.asarray(velocities, np.float64) @ to_local[:3, :3]
        elif points.dtype not in (np.float32, np.float64):
            pts = np.asarray(points, dtype=np.float64)
        # float32 or float64 input straight to float32: the values a float64 round trip gives, without its copies
        points32 = np.ascontiguousarray(points if pts is None else pts, dtype=np.float32)
        vt_points = Vt.Vec3fArray.FromNumpy(points32)
        values: dict[str, Any] = {"points": vt_points,  # attribute -> its value (hashed as its buffer)
                                  "extent": self._UsdGeom.PointBased.ComputeExtent(vt_points)}
        names = self._declare(mesh, usd_mesh, velocities=velocities is not None)
        if "normals" in names or self.displacement:  # from the float64 points
            full = np.asarray(points, dtype=np.float64) if pts is None else pts
            if "normals" in names:
                values["normals"] = Vt.Vec3fArray.FromNumpy(vertex_normals(full, mesh.triangles))
            if self.displacement:
                base = self._rest[mesh.name]
                if reference is not None:
                    base = np.asarray(reference, np.float64) if to_local is None else apply(to_local, reference)
                magnitude = np.ascontiguousarray(np.linalg.norm(full - base, axis=1), dtype=np.float32)
                values["primvars:displacement"] = Vt.FloatArray.FromNumpy(magnitude)
        if velocities is not None:
            values["velocities"] = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(velocities, dtype=np.float32))
        if self.volume:
            values["primvars:volumeRatio"] = Vt.FloatArray.FromNumpy(np.ascontiguousarray(volume, dtype=np.float32))
        for name in names:  # the writer's order, which samples_sha256 follows
            value = values[name]
            self._sample_attr(usd_mesh, name).Set(value, self._time)
            self._hash(memoryview(value))  # the float32 bytes as written, without a copy (Vt arrays are buffers)
        self._samples += len(names)
        self._unsaved_bytes += (12 + 12 * ("normals" in names) + 12 * (velocities is not None)
                                + 4 * self.displacement + 4 * self.volume) * len(points32) + 24

    def end_frame(self) -> None:
        self._frames_since_save += 1
        index_bytes = INDEX_BYTES_PER_SAMPLE * self._samples
        if self._clip_stage is not None:
            self._clip_frames += 1
            if self._clip_frames == self.clips:
                self._end_clip()
                return
        if self._frames_since_save >= self.save_every and self._unsaved_bytes >= SAVE_INDEX_RATIO * index_bytes:
            (self._clip_stage or self.stage).Save()
            self._frames_since_save = 0
            self._unsaved_bytes = 0

    def close(self) -> None:
        if self._layers_only:
            if self._clip_stage is not None:
                self._end_clip()
            self.stage = None
            return
        self._finish({"samples_sha256": self._digest.hexdigest()})

    def close_from_clips(self, layers: Sequence[dict[str, Any]], *, velocities: bool = False) -> None:
        """Close a writer given no frames as the manifest of clip layers written apart (by writers
        made with ``path=None`` and this writer's scene, frames, clips and options): ``layers`` are
        their ``clip_layers`` entries (``frames`` and ``samples_sha256``), every layer of the bake
        in frame order. The manifest is the one a writer given every frame would write, except
        ``samples_sha256``: the SHA-256 of the rest points (as the writer hashes them) followed by
        each layer's ``samples_sha256`` (64 hex digits, in frame order), recorded with
        ``samples_sha256_of = "clip layers"``. ``velocities``: the layers hold velocities.

        Raises:
            ValueError: frames were written, or ``layers`` are not the bake's layers in order.
        """
        if self.clips is None or self._layers_only or self._clip_layers:
            raise ValueError("close_from_clips needs a manifest writer with clips, given no frames")
        firsts = list(self._frames[:: self.clips])
        if [layer["frames"][0] for layer in layers] != firsts:
            raise ValueError(f"the clip layers must start at frames {firsts}, one each, in order")
        for mesh in self.scene.meshes:
            usd_mesh, _ = self._meshes[mesh.name]
            for name in self._declare(mesh, usd_mesh, velocities=velocities):
                self._sampled.setdefault(str(usd_mesh.GetPath()), {})[name] = \
                    usd_mesh.GetPrim().GetAttribute(name).GetTypeName()
        self._clip_layers = [(first, clip_file_name(self._target.stem, first, self._frames, self._target.suffix))
                             for first in firsts]
        for layer in layers:
            self._digest.update(str(layer["samples_sha256"]).encode("ascii"))
        self._finish({"samples_sha256": self._digest.hexdigest(), "samples_sha256_of": "clip layers"})

    def _finish(self, digest: dict[str, str]) -> None:
        """End the last clip and author the clips (with ``clips``), record ``digest`` beside the
        provenance and save."""
        layer = self.stage.GetRootLayer()
        data = dict(layer.customLayerData)
        record = {**data["warp_kelvin"], **digest}
        if self.clips is not None:
            if self._clip_stage is not None:
                self._end_clip()
            self._author_clips()
            record["frames_per_clip"] = self.clips
        data["warp_kelvin"] = record
        layer.customLayerData = data
        self.stage.Save()
        if self._final_sublayer is not None:  # with the stage gone: it would try to compose the new path now
            held = self._Sdf.Layer.FindOrOpen(layer.identifier)  # a strong reference (the stage's is weak)
            self.stage = None
            held.subLayerPaths[0] = self._final_sublayer
            held.Save()

    def _author_clips(self) -> None:
        """Write the clip manifest (every sampled attribute, typed, no value) and the value-clip
        metadata of every sampled prim: its clip layers, each active from its first frame, identity
        times over the frames written."""
        Sdf, Usd = self._Sdf, self._Usd
        folder = f"./{clip_folder(self._target).name}"  # the final folder, wherever the layers are now
        manifest_name = f"{self._target.stem}.manifest{self._target.suffix}"
        manifest = Sdf.Layer.CreateNew(str(self._clips_into / manifest_name))
        if manifest is None:
            raise OSError(f"cannot create {self._clips_into / manifest_name}")
        for prim_path, attributes in self._sampled.items():
            spec = Sdf.CreatePrimInLayer(manifest, prim_path)
            for name, type_name in attributes.items():
                Sdf.AttributeSpec(spec, name, type_name)
        manifest.Save()
        assets = [Sdf.AssetPath(f"{folder}/{name}") for _, name in self._clip_layers]
        active = [(float(first), float(k)) for k, (first, _) in enumerate(self._clip_layers)]
        times = sorted({(float(first), float(first)) for first, _ in self._clip_layers}
                       | {(float(self._frames[-1]), float(self._frames[-1]))})
        for prim_path in self._sampled:  # the manifest first: without one the stage would open every clip
            clips = Usd.ClipsAPI(self.stage.GetPrimAtPath(prim_path))
            clips.SetClipManifestAssetPath(Sdf.AssetPath(f"{folder}/{manifest_name}"))
            clips.SetClipPrimPath(prim_path)
            clips.SetClipActive(active)
            clips.SetClipTimes(times)
            clips.SetClipAssetPaths(assets)
