"""Loading the objects of a scene: files (trimesh, pxr) and primitives, taken to world space."""

import functools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SceneError
from .mesh_files import POLYGON_SUFFIXES, read_mesh_file, topology_problem

TRIMESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb")
USD_SUFFIXES = (".usd", ".usda", ".usdc")


@dataclass
class MeshData:
    """One object of a scene.

    Attributes:
        name: unique name; the output prim is ``/World/<name>``.
        rest_points: (N, 3) float64, scene world space (object transform and unit/up-axis
            conversion applied).
        face_vertex_counts, face_vertex_indices: topology as authored (n-gons kept).
        to_world: 4×4 float64 row-vector matrix taking source-local points to scene world space
            (``world = [p, 1] @ to_world``), for the overlay's inverse.
        subdivision_scheme: ``none`` unless a USD source says otherwise.
        has_normals: the source had normals (the output recomputes them per frame).
        source: the USD file and prim path the mesh came from, or None.
        file: the mesh file it was read from (absolute, symlinks resolved), or None for a primitive.
        dependencies: every other file a USD source reads (its sublayers, references, payloads;
            absolute, symlinks resolved): a bake must not replace any of them either.
        animation: the mesh's pose over time (``warp_kelvin.scene.animation``), or None for a
            still mesh: USD time samples, UsdSkel skinning, or transform keys in the scene.
        units: how a USD source's points were scaled into the scene's units, in words, or None
            where they were not (the scene's ``check`` notes it).
    """

    name: str
    rest_points: np.ndarray
    face_vertex_counts: np.ndarray
    face_vertex_indices: np.ndarray
    to_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    subdivision_scheme: str = "none"
    has_normals: bool = False
    source: tuple | None = None
    file: str | None = None
    dependencies: tuple[str, ...] = ()
    animation: Any = None
    units: str | None = None
    _triangles: np.ndarray | None = field(default=None, repr=False)

    @property
    def vertex_count(self) -> int:
        return len(self.rest_points)

    @property
    def triangles(self) -> np.ndarray:
        """(T, 3) fan triangulation of the faces (computed once)."""
        if self._triangles is None:
            self._triangles = fan_triangles(self.face_vertex_counts, self.face_vertex_indices)
        return self._triangles


def rotation_xyz(degrees: Sequence[float] | np.ndarray) -> np.ndarray:
    """USD rotateXYZ as a row-vector matrix: about X, then Y, then Z."""
    rx, ry, rz = (math.radians(d) for d in degrees)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    X = np.array([[1, 0, 0], [0, cx, sx], [0, -sx, cx]])
    Y = np.array([[cy, 0, -sy], [0, 1, 0], [sy, 0, cy]])
    Z = np.array([[cz, sz, 0], [-sz, cz, 0], [0, 0, 1]])
    return X @ Y @ Z


def object_transform(translate: Sequence[float], rotate: Sequence[float], scale: float) -> np.ndarray:
    """4×4 row-vector matrix scale, then rotateXYZ, then translate (USD's xformOp order)."""
    m = np.eye(4)
    m[:3, :3] = scale * rotation_xyz(rotate)
    m[3, :3] = translate
    return m


def apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:3, :3] + matrix[3, :3]


def _read_trimesh(path: Path, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import trimesh

    try:
        loaded = trimesh.load(str(path), process=False, maintain_order=True, force="mesh")
    except Exception as err:  # trimesh raises many types for unreadable files
        raise SceneError(f"cannot read mesh file: {err}", key=key, value=str(path)) from None
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))))
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if len(vertices) == 0 or len(faces) == 0:
        raise SceneError("the file holds no mesh (no vertices or faces)", key=key, value=str(path))
    if path.suffix.lower() == ".stl":
        vertices, faces = _welded(vertices, faces)
    counts = np.full(len(faces), faces.shape[1], dtype=np.int32)
    return vertices, counts, faces.ravel().astype(np.int32)


def _welded(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An STL file stores each triangle's own three corners: corners at exactly the same position
    become one vertex (in the order of their first corner), so the surface is connected again."""
    unique, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # first-seen order
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)][faces]


def _up_axis_matrix(source_up: str, scene_up: str) -> np.ndarray:
    """Row-vector rotation from the source stage's up axis to the scene's."""
    m = np.eye(4)
    if source_up == scene_up:
        return m
    if source_up == "Z":  # Z-up to Y-up: (x, y, z) -> (x, z, -y)
        m[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    else:  # Y-up to Z-up: (x, y, z) -> (x, -z, y)
        m[:3, :3] = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    return m


def _read_usd(path: Path, prim_path: str | None, key: str, *, up_axis: str,
              meters_per_unit: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str, bool, Any]:
    from pxr import Usd, UsdGeom

    try:
        stage = Usd.Stage.Open(str(path)) if path.exists() else None
    except Exception as err:  # pxr.Tf.ErrorException: a corrupt or foreign file
        reasons = re.findall(r": '([^']*)'", str(err))
        raise SceneError(f"cannot open USD file ({reasons[0] if reasons else 'not a USD file'})", key=key,
                         value=str(path)) from None
    if stage is None:
        raise SceneError("cannot open USD file", key=key, value=str(path))
    if prim_path is None:
        prim = next((p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)), None)
        if prim is None:
            raise SceneError("the USD file holds no UsdGeomMesh", key=key, value=str(path))
    else:
        prim = stage.GetPrimAtPath(prim_path) if prim_path.startswith("/") else Usd.Prim()
        if not prim or not prim.IsA(UsdGeom.Mesh):
            meshes = [str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
            raise SceneError(f"no UsdGeomMesh at this path in {path.name}", key=key.rsplit(".", 1)[0] + ".prim",
                             value=prim_path, allowed=", ".join(meshes[:10]) or "no meshes in the file")
    mesh = UsdGeom.Mesh(prim)
    points_attr = mesh.GetPointsAttr()
    # A mesh cache (a bake's own output among them) has only time samples: its rest pose is the first.
    value = points_attr.Get(Usd.TimeCode.Default())
    if value is None and points_attr.GetNumTimeSamples() > 0:
        value = points_attr.Get(Usd.TimeCode.EarliestTime())
    where = f"{path}:{prim.GetPath()}"
    try:
        points = np.asarray(value if value is not None else [], dtype=np.float64).reshape(-1, 3)
    except (TypeError, ValueError):
        raise SceneError(f"the USD mesh's points are not 3-vectors (a {points_attr.GetTypeName()})", key=key,
                         value=where, allowed="point3f[] (or float3[], double3[])") from None
    from .animation import topology_value

    try:
        counts = topology_value(mesh.GetFaceVertexCountsAttr()).astype(np.int32)  # default, else earliest sample
        indices = topology_value(mesh.GetFaceVertexIndicesAttr()).astype(np.int32)
    except (TypeError, ValueError, OverflowError):
        raise SceneError("the USD mesh's faceVertexCounts or faceVertexIndices are not integer arrays", key=key,
                         value=where) from None
    if len(points) == 0 or len(counts) == 0:
        raise SceneError("the USD mesh has no points or faces", key=key, value=where)
    check_topology(len(points), counts, indices, key=key, where=where)
    for primvar in UsdGeom.PrimvarsAPI(prim).GetPrimvarsWithValues():  # carried into the output as authored
        if not UsdGeom.Primvar.IsValidInterpolation(primvar.GetInterpolation()):
            raise SceneError(f"primvar {primvar.GetPrimvarName()!r} has interpolation "
                             f"{primvar.GetInterpolation()!r}", key=key, value=where,
                             allowed="constant, uniform, varying, vertex, faceVarying")
    meters = UsdGeom.GetStageMetersPerUnit(stage)
    if not (math.isfinite(meters) and meters > 0):
        raise SceneError(f"the USD file's metersPerUnit is {meters}", key=key, value=str(path), allowed="> 0")
    local_to_world = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default()),
                                dtype=np.float64)
    units = np.eye(4) * (meters / meters_per_unit)
    units[3, 3] = 1.0
    to_scene = _up_axis_matrix(UsdGeom.GetStageUpAxis(stage), up_axis) @ units
    to_world = local_to_world @ to_scene
    normals = mesh.GetNormalsAttr().HasAuthoredValue() or UsdGeom.PrimvarsAPI(prim).HasPrimvar("normals")
    scheme = mesh.GetSubdivisionSchemeAttr().Get() if mesh.GetSubdivisionSchemeAttr().HasAuthoredValue() else "none"
    return points, counts, indices, to_world, scheme, normals, (stage, prim, to_scene)


def _unit_note(stage: Any, meters_per_unit: float) -> str | None:
    """The scale a USD stage's metersPerUnit puts on its points, in words (None for 1)."""
    from pxr import UsdGeom

    meters = UsdGeom.GetStageMetersPerUnit(stage)
    scale = meters / meters_per_unit
    if scale == 1.0:
        return None
    unset = not stage.HasAuthoredMetadata(UsdGeom.Tokens.metersPerUnit)
    return (f"the USD file's metersPerUnit is {meters:g}"
            + (" (not set in the file: USD's default, centimetres)" if unset else "")
            + f", so its points are scaled by {scale:g} into the scene's units (scene.meters_per_unit = "
            f"{meters_per_unit:g})")


PACKAGE_PATH = re.compile(r"([A-Za-z_][\w.]+):(.+)")


@functools.lru_cache(maxsize=1)
def _packages_distributions() -> Mapping[str, list[str]]:
    """Top-level names -> installed distributions (read once: it scans every distribution's files)."""
    from importlib import metadata

    return metadata.packages_distributions()


def package_folder(name: str) -> Path | None:
    """The folder of an installed distribution's package ``name`` (dotted: a subpackage), or None.

    Nothing is imported: the top-level name must be listed by an installed distribution's metadata
    (``importlib.metadata``), so a module that is merely importable (``this``, an ``evilmod.py`` in
    the working folder) is never a package here. The folder is the distribution's own, or (an
    editable install) where the import system would find the top-level package, located without
    running it; subpackages are folders below it.
    """
    from importlib import metadata
    from importlib.util import find_spec

    parts = name.split(".")
    if not all(part.isidentifier() for part in parts):
        return None
    distributions = _packages_distributions().get(parts[0])
    if not distributions:
        return None
    tops = [Path(str(metadata.distribution(d).locate_file(parts[0]))).absolute() for d in dict.fromkeys(distributions)]
    spec = find_spec(parts[0])  # a top-level name: finders run, the module does not
    tops += [Path(p) for p in (spec.submodule_search_locations or ())] if spec is not None else []
    for top in tops:
        folder = top.joinpath(*parts[1:])
        if folder.is_dir():
            return folder
    return None


def resolve_path(text: str, base_dir: str | Path) -> Path:
    """A mesh path: relative to the scene file, or ``package:inner/path`` inside an installed package.

    ``warp:examples/assets/bunny.usd`` is the Stanford bunny shipped in the warp-lang wheel.
    """
    match = PACKAGE_PATH.fullmatch(text)
    if match:
        folder = package_folder(match.group(1))
        if folder is not None:
            return folder / match.group(2)
    path = Path(text).expanduser()
    return path if path.is_absolute() else Path(base_dir) / path


def check_topology(vertex_count: int, counts: np.ndarray, indices: np.ndarray, *, key: str, where: str) -> None:
    """Refuse (SceneError at ``key``, ``where`` as the value) faces that ``topology_problem`` finds wrong."""
    problem = topology_problem(vertex_count, counts, indices)
    if problem is not None:
        raise SceneError(problem[0], key=key, value=where, allowed=problem[1])


# the largest coordinate the output's float32 points hold
FLOAT32_MAX = float(np.finfo(np.float32).max)


def check_placed(points: np.ndarray, spec: dict[str, Any], key: str) -> None:
    """Refuse a mesh whose vertices, placed in the scene (after its transforms), are not finite or
    lie beyond float32's range, which the USD output's points cannot hold."""
    bad = np.nonzero(~(np.abs(points) <= FLOAT32_MAX).all(axis=1))[0]
    if len(bad):
        count = "1 vertex is" if len(bad) == 1 else f"{len(bad)} vertices are"
        raise SceneError(f"mesh {spec['name']!r}: {count} beyond float32's range in the scene, after the mesh's "
                         f"transforms (vertex {bad[0]} = {[float(c) for c in points[bad[0]]]})",
                         key=f"{key}.{'path' if 'path' in spec else 'primitive'}",
                         value=spec.get("path", spec.get("primitive")), allowed=f"|coordinates| ≤ {FLOAT32_MAX:.4g}")


def check_finite(points: np.ndarray, spec: dict[str, Any], key: str) -> None:
    """Refuse a mesh file with a NaN or infinite vertex, naming the file and the mesh."""
    bad = np.nonzero(~np.isfinite(points).all(axis=1))[0]
    if len(bad):
        count = "1 vertex is" if len(bad) == 1 else f"{len(bad)} vertices are"
        raise SceneError(f"mesh {spec['name']!r}: {count} not finite (vertex {bad[0]} = "
                         f"{[float(c) for c in points[bad[0]]]})", key=f"{key}.path", value=spec["path"],
                         allowed="finite coordinates")


def load_mesh(spec: dict[str, Any], *, base_dir: str | Path, key: str, up_axis: str = "Y",
              meters_per_unit: float = 1.0, fps: float = 24.0) -> MeshData:
    """Build a MeshData from a validated ``[[mesh]]`` table (dict), with its animation (``fps``: the
    scene's, for a USD source's time mapping)."""

    if Path(str(spec.get("path", ""))).suffix.lower() not in USD_SUFFIXES:
        for k in ("time_offset", "time_scale"):
            if spec.get(k) is not None:
                raise SceneError(f"{k} is for USD input only (a time mapping of its samples)", key=f"{key}.{k}",
                                 value=spec[k])
    mesh = _load_still(spec, base_dir=base_dir, key=key, up_axis=up_axis, meters_per_unit=meters_per_unit, fps=fps)
    if spec.get("keys") is not None:
        from .animation import keyed

        mesh.animation = keyed(mesh.rest_points, spec["keys"], key=f"{key}.keys", base=mesh.animation)
    return mesh


def _load_still(spec: dict[str, Any], *, base_dir: str | Path, key: str, up_axis: str, meters_per_unit: float,
                fps: float) -> MeshData:
    from .primitives import PRIMITIVES

    transform = object_transform(spec.get("translate", (0, 0, 0)), spec.get("rotate", (0, 0, 0)),
                                 spec.get("scale", 1.0))
    if "primitive" in spec:
        builder, params = PRIMITIVES[spec["primitive"]]
        points, counts, indices = builder(**{k: spec[k] for k in params if k in spec})
        placed = apply(transform, points)
        check_placed(placed, spec, key)
        return MeshData(spec["name"], placed, counts, indices, to_world=transform)
    path = resolve_path(spec["path"], base_dir)
    suffix = path.suffix.lower()
    try:
        regular = path.is_file()
        if not regular and path.exists():
            raise SceneError("the mesh path is not a regular file (a folder, a pipe or a device)", key=f"{key}.path",
                             value=str(spec["path"]))
    except OSError as err:  # a name too long, a folder that cannot be read
        raise SceneError(f"cannot read the mesh file: {err.strerror or err}", key=f"{key}.path",
                         value=str(spec["path"])) from None
    except RuntimeError:  # Python 3.11-3.12: a symlink loop
        raise SceneError("the mesh path is a symlink loop", key=f"{key}.path", value=str(spec["path"])) from None
    if not regular:
        match = PACKAGE_PATH.fullmatch(spec["path"])
        hint = ("" if match is None or package_folder(match.group(1))
                else f" ({match.group(1)!r} is not an installed package)")
        raise SceneError(f"mesh file not found{hint}", key=f"{key}.path", value=str(spec["path"]))
    if suffix in USD_SUFFIXES:
        points, counts, indices, to_world, scheme, normals, (stage, prim, to_scene) = _read_usd(
            path, spec.get("prim"), f"{key}.path", up_axis=up_axis, meters_per_unit=meters_per_unit)
        check_finite(points, spec, key)
        to_world = to_world @ transform
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused just below
            rest = apply(to_world, points)
        check_placed(rest, spec, key)
        from .animation import usd_animation

        animation = usd_animation(stage, prim, rest, to_scene @ transform, fps=fps,
                                  time_offset=spec.get("time_offset", 0.0), time_scale=spec.get("time_scale", 1.0),
                                  key=key)
        return MeshData(spec["name"], rest, counts, indices, to_world=to_world, subdivision_scheme=scheme,
                        has_normals=normals, source=(str(path.resolve()), str(prim.GetPath())),
                        file=str(path.resolve()), dependencies=usd_dependencies(path), animation=animation,
                        units=_unit_note(stage, meters_per_unit))
    if spec.get("prim") is not None:
        raise SceneError("prim is for USD input only", key=f"{key}.prim", value=spec["prim"])
    reader = read_mesh_file if suffix in POLYGON_SUFFIXES else _read_trimesh  # OBJ/PLY keep their polygons
    points, counts, indices = reader(path, f"{key}.path")
    check_finite(points, spec, key)
    if reader is _read_trimesh:
        check_topology(len(points), counts, indices, key=f"{key}.path", where=str(path))
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused just below
        placed = apply(transform, points)
    check_placed(placed, spec, key)
    return MeshData(spec["name"], placed, counts, indices, to_world=transform, file=str(path.resolve()))


def usd_dependencies(path: Path) -> tuple[str, ...]:
    """The files (absolute, symlinks resolved) of every layer the USD stage at ``path`` uses, but the
    root layer itself: sublayers, references and payloads, recursively."""
    from pxr import Usd

    root = str(Path(path).resolve())
    found = set()
    stage = Usd.Stage.Open(str(path))  # held: its layers expire with it
    for layer in stage.GetUsedLayers():
        if not layer or layer.anonymous:
            continue
        real = layer.realPath
        if real:
            resolved = str(Path(real).resolve())
            if resolved != root:
                found.add(resolved)
    return tuple(sorted(found))


def fan_triangles(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(T, 3) triangle fan of every polygon (for normals and volumes)."""
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    tris = []
    for k in range(1, int(counts.max()) - 1):
        first = starts[counts > k + 1]
        tris.append(np.stack([indices[first], indices[first + k], indices[first + k + 1]], axis=1))
    return np.concatenate(tris)


def vertex_normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (N, 3) float32 from a triangle fan."""
    p = points[triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    normals = np.stack([sum(np.bincount(triangles[:, k], weights=n[:, c], minlength=len(points)) for k in range(3))
                        for c in range(3)], axis=1)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(length > 0, length, 1.0)).astype(np.float32)


def enclosed_volume(points: np.ndarray, triangles: np.ndarray) -> float:

    """Signed volume enclosed by a closed, outward-wound triangle fan (divergence theorem)."""
    p = points[triangles]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)
