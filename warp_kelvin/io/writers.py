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

    Topology is authored once as default values; ``points`` and ``extent`` (and ``normals`` when
    the input had them, ``velocities`` in units/s when given) are sampled per frame. ``close``
    records the SHA-256 of every sample as written (float32 bytes, frame by frame, mesh by mesh,
    in that attribute order) as ``samples_sha256`` beside the provenance, so a reader can tell a
    complete file from a damaged one. With
    ``overlay`` the layer sublayers the single USD source and holds only the animated attributes
    over the source prim, in its local space.

    Args:
        path: file to create (must not exist; ``.usd``, ``.usda`` or ``.usdc``).
        scene: the ``Scene``.
        frames: the frames that will be written (``range``), for the stage's time range.
        provenance: dict stored in the root layer's ``customLayerData["warp_kelvin"]``.
        overlay: write an overlay over the source instead of a standalone stage.
        save_every: save the stage at most every this many frames, and only once the unsaved
            samples outweigh ``SAVE_INDEX_RATIO`` times the index a save rewrites (bounds memory on
            long bakes without growing the file quadratically).
    """

    def __init__(self, path: str | Path, scene: "Scene", *, frames: range, provenance: dict[str, Any],
                 overlay: bool = False, save_every: int = 32) -> None:
        from pxr import Sdf, Usd, UsdGeom

        self._Usd, self._UsdGeom, self._Sdf = Usd, UsdGeom, Sdf
        self.scene = scene
        self.overlay = overlay
        self.save_every = save_every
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
        self.stage.SetStartTimeCode(frames.start)
        self.stage.SetEndTimeCode(frames.stop - 1)
        self.stage.SetTimeCodesPerSecond(scene.settings.fps)
        self.stage.SetFramesPerSecond(scene.settings.fps)
        self._meshes: dict[str, tuple[Any, np.ndarray | None]] = {}  # name -> (UsdGeom.Mesh, to local)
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

            carry_from_source(mesh.source, usd_mesh, self.stage)
        self._meshes[mesh.name] = (usd_mesh, None)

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
        self._meshes[mesh.name] = (UsdGeom.Mesh(prim), np.linalg.inv(mesh.to_world))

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
        self._samples += 2 + mesh.has_normals + (velocities is not None)
        self._unsaved_bytes += (12 + 12 * mesh.has_normals + 12 * (velocities is not None)) * len(pts) + 24
        if mesh.has_normals:
            normals = vertex_normals(pts, mesh.triangles)
            self._digest.update(normals.tobytes())
            attr = usd_mesh.GetNormalsAttr()
            attr.Set(Vt.Vec3fArray.FromNumpy(normals), self._time)
            usd_mesh.SetNormalsInterpolation(self._UsdGeom.Tokens.vertex)
        if velocities is not None:
            velocities32 = np.ascontiguousarray(velocities, dtype=np.float32)
            usd_mesh.GetVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(velocities32), self._time)
            self._digest.update(velocities32.tobytes())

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
