"""Writers: where simulated frames go. One protocol, ``Writer``: begin_frame, log_mesh, end_frame, close.

``WriterUSD`` writes USD time samples, ``WriterNull`` discards the frames, and the preview window
(``warp_kelvin.io.preview.PreviewPyVista``) draws them; ``wk.bake(scene, writer=w)`` drives any of
them.
"""

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from ..scene.meshes import MeshData, apply, vertex_normals

if TYPE_CHECKING:
    from ..scene.scene import Scene

# A save of a .usdc rewrites every sampled attribute's time-sample index (about 16 bytes per sample
# written so far) after the data it appends: saving only once the unsaved samples are this many
# times that index keeps the rewrites under 1/4 of the file, where saving every k frames grows the
# file with the square of the frame count (74 vertices, 16k frames: 106 MiB instead of 14.5).
SAVE_INDEX_RATIO = 4
INDEX_BYTES_PER_SAMPLE = 16


@runtime_checkable
class Writer(Protocol):
    """Where a simulation's frames go, frame by frame: ``begin_frame``, one ``log_mesh`` per mesh,
    ``end_frame``; ``close`` when the last frame is in.

    ``log_mesh`` takes the mesh (a scene's ``MeshData``; the preview also takes a mesh name), its
    (n, 3) world-space points, and optionally its (n, 3) velocities in units per second and its
    (n,) local volume ratio det ∂x/∂X. A writer uses what it can show and ignores the rest.
    """

    def begin_frame(self, frame: int, time: float) -> None: ...

    def log_mesh(self, mesh: "MeshData", points: np.ndarray, *, velocities: np.ndarray | None = None,
                 volume: np.ndarray | None = None) -> None: ...

    def end_frame(self) -> None: ...

    def close(self) -> None: ...


class WriterNull:
    """Discards every frame (benchmarks, dry runs); counts them in ``frames``."""

    def __init__(self) -> None:
        self.frames = 0

    def begin_frame(self, frame: int, time: float) -> None:
        pass

    def log_mesh(self, mesh: "MeshData", points: np.ndarray, *, velocities: np.ndarray | None = None,
                 volume: np.ndarray | None = None) -> None:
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

    Args:
        path: file to create (must not exist; ``.usd``, ``.usda`` or ``.usdc``).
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
            in the output's space, at every frame.
        normals: write the recomputed normals where the source had normals; False writes none
            (an overlay then also blocks the source's own, which the deformed points would not
            match).
    """

    def __init__(self, path: str | Path, scene: "Scene", *, frames: range, provenance: dict[str, Any],
                 overlay: bool = False, save_every: int = 32, rest: bool = True, displacement: bool = False,
                 normals: bool = True) -> None:
        from pxr import Sdf, Usd, UsdGeom

        self._Usd, self._UsdGeom, self._Sdf = Usd, UsdGeom, Sdf
        self.scene = scene
        self.overlay = overlay
        self.save_every = save_every
        self.rest, self.displacement, self.normals = rest, displacement, normals
        self.stage = Usd.Stage.CreateNew(str(path))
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
            self._open_overlay(path)
        else:
            UsdGeom.SetStageUpAxis(self.stage, UsdGeom.Tokens.y if scene.settings.up_axis == "Y" else UsdGeom.Tokens.z)
            UsdGeom.SetStageMetersPerUnit(self.stage, scene.settings.meters_per_unit)
            world = UsdGeom.Xform.Define(self.stage, "/World")
            self.stage.SetDefaultPrim(world.GetPrim())
            for mesh in scene.meshes:
                self._define_mesh(mesh)

    # -- set-up ------------------------------------------------------------------------------------

    def _define_mesh(self, mesh: MeshData) -> None:
        from pxr import Vt

        UsdGeom = self._UsdGeom
        usd_mesh = UsdGeom.Mesh.Define(self.stage, f"/World/{mesh.name}")
        usd_mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(mesh.face_vertex_counts.astype(np.int32)))
        usd_mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.face_vertex_indices.astype(np.int32)))
        usd_mesh.CreateSubdivisionSchemeAttr(mesh.subdivision_scheme)
        if mesh.source is not None:
            from .usd_attributes import carry_from_source

            carry_from_source(mesh.source, usd_mesh, self.stage, exclude=self._authored_primvars())
        self._meshes[mesh.name] = (usd_mesh, None)
        self._author_rest(mesh, usd_mesh, np.asarray(mesh.rest_points, dtype=np.float64))

    def _authored_primvars(self) -> tuple[str, ...]:
        """The primvars this writer authors itself (a source's own are not carried over them)."""
        return ("normals",) + ("rest",) * self.rest + ("displacement",) * self.displacement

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

    def _open_overlay(self, path: str | Path) -> None:
        import os

        from pxr import Usd, UsdGeom

        (mesh,) = self.scene.meshes
        source_file, prim_path = mesh.source
        relative = os.path.relpath(source_file, os.path.dirname(os.path.abspath(path)))
        self.stage.GetRootLayer().subLayerPaths.append(relative)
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

    def log_mesh(self, mesh: MeshData, points: np.ndarray, *, velocities: np.ndarray | None = None,
                 volume: np.ndarray | None = None) -> None:
        """Sample one mesh at the current frame.

        Args:
            mesh: its ``MeshData``.
            points: (n, 3) world-space positions of its vertices.
            velocities: optional (n, 3) velocities, units per second.
            volume: ignored (the USD output holds no volume ratio).
        """
        from pxr import Vt

        usd_mesh, to_local = self._meshes[mesh.name]
        pts = np.asarray(points, dtype=np.float64)
        if to_local is not None:
            pts = apply(to_local, pts)
            if velocities is not None:
                velocities = np.asarray(velocities, np.float64) @ to_local[:3, :3]
        points32 = np.ascontiguousarray(pts, dtype=np.float32)
        vt_points = Vt.Vec3fArray.FromNumpy(points32)
        extent = self._UsdGeom.PointBased.ComputeExtent(vt_points)
        usd_mesh.GetPointsAttr().Set(vt_points, self._time)
        usd_mesh.GetExtentAttr().Set(extent, self._time)
        self._digest.update(points32.tobytes())
        self._digest.update(np.asarray(extent, dtype=np.float32).tobytes())
        write_normals = mesh.has_normals and self.normals
        self._samples += 2 + write_normals + (velocities is not None) + self.displacement
        self._unsaved_bytes += (12 + 12 * write_normals + 12 * (velocities is not None)
                                + 4 * self.displacement) * len(pts) + 24
        if write_normals:
            normals = vertex_normals(pts, mesh.triangles)
            self._digest.update(normals.tobytes())
            attr = usd_mesh.GetNormalsAttr()
            attr.Set(Vt.Vec3fArray.FromNumpy(normals), self._time)
            usd_mesh.SetNormalsInterpolation(self._UsdGeom.Tokens.vertex)
        if velocities is not None:
            velocities32 = np.ascontiguousarray(velocities, dtype=np.float32)
            usd_mesh.GetVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(velocities32), self._time)
            self._digest.update(velocities32.tobytes())
        if self.displacement:
            magnitude = np.ascontiguousarray(np.linalg.norm(pts - self._rest[mesh.name], axis=1), dtype=np.float32)
            primvar = self._UsdGeom.PrimvarsAPI(usd_mesh.GetPrim()).CreatePrimvar(
                "displacement", self._Sdf.ValueTypeNames.FloatArray, self._UsdGeom.Tokens.vertex)
            primvar.Set(Vt.FloatArray.FromNumpy(magnitude), self._time)
            self._digest.update(magnitude.tobytes())

    def end_frame(self) -> None:
        self._frames_since_save += 1
        index_bytes = INDEX_BYTES_PER_SAMPLE * self._samples
        if self._frames_since_save >= self.save_every and self._unsaved_bytes >= SAVE_INDEX_RATIO * index_bytes:
            self.stage.Save()
            self._frames_since_save = 0
            self._unsaved_bytes = 0

    def close(self) -> None:
        layer = self.stage.GetRootLayer()
        data = dict(layer.customLayerData)
        data["warp_kelvin"] = {**data["warp_kelvin"], "samples_sha256": self._digest.hexdigest()}
        layer.customLayerData = data
        self.stage.Save()
