"""Scenes: a validated timeline of brush events over one or more meshes.

``load_scene(path)`` reads TOML; ``Scene.from_dict(d)`` validates a dict of the same shape. Every
input error is a :class:`SceneError` naming the file, the brush (index and name), the key, the
value and what is allowed.
"""

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from ..brushes import brush_from_dict
from ..brushes.base import BrushBase
from ..brushes.follow import DynamicFollow
from ..errors import BrushError, SceneError, did_you_mean, huge_integer, huge_integer_text, plain
from ..material import Material
from ..sim.packing import pack
from ..version import __version__
from .limits import check_primitive
from .meshes import MeshData, load_mesh, resolve_path
from .names import PRIM_NAME_RULE, prim_name_from, valid_prim_name
from .primitives import PRIMITIVES

if TYPE_CHECKING:
    import pydantic
    import warp as wp

    from ..brushes.kelvinlet import PinsFrom
    from .schema import MeshSection

SIZE_KEYS = ("size", "radius", "height", "major_radius", "minor_radius", "resolution", "subdivisions")


_TYPE_TAGS = {"int", "float", "str", "bool", "none", "SceneSection", "MeshSection", "MaterialSection", "KeysSection"}
_SHAPE_ERRORS = {"model_type", "list_type", "tuple_type", "dict_type"}
_BOUNDS = {"gt": "greater than", "ge": "greater than or equal to", "lt": "less than", "le": "less than or equal to"}


def _key_path(loc: Sequence[int | str]) -> tuple[str, list[int | str]]:
    """A pydantic location as the user's key path (``mesh[0].size``) and its parts, without pydantic's
    union and type tags."""
    parts = [p for p in loc if isinstance(p, int) or (p not in _TYPE_TAGS and not any(c in p for c in "[-("))]
    text = "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else p) for i, p in enumerate(parts))
    return text, parts


def _section_fields(names: Sequence[str]) -> list[str]:
    """The keys allowed where an unknown key was found (``names``: the string parts of its path)."""
    from .schema import KeysSection, MaterialSection, MeshSection, SceneFile, SceneSection

    if len(names) > 2 and names[0] == "mesh" and names[1] == "keys":
        return list(KeysSection.model_fields)
    sections: dict[str, type[pydantic.BaseModel]] = {"scene": SceneSection, "mesh": MeshSection,
                                                     "material": MaterialSection}
    model = sections.get(names[0]) if len(names) > 1 else SceneFile
    return list(model.model_fields) if model is not None else []


def _pydantic_error(err: "pydantic.ValidationError", raw: Any, file: str | None) -> SceneError:
    """The most telling pydantic error as a SceneError with the user's key path and value.

    An unknown key wins (with the allowed keys and a did-you-mean); a shape mismatch of one branch
    of a union (``mesh`` as a table or a list, ``size`` as a number or a list) gives way to the
    error inside the branch the value took.
    """
    errors = err.errors(include_url=False)
    unknown = [e for e in errors if e["type"] == "extra_forbidden"]
    if unknown:
        unknown_key, parts = _key_path(unknown[0]["loc"])
        names = [p for p in parts if isinstance(p, str)]
        fields = _section_fields(names)
        missing = [_key_path(e["loc"])[1][-1] for e in errors if e["type"] == "missing"]
        hint = did_you_mean(names[-1], missing or fields)
        return SceneError(f"unknown key{hint}", file=file, key=unknown_key, allowed=", ".join(fields))
    inner = [e for e in errors if e["type"] not in _SHAPE_ERRORS] or errors
    first = max(inner, key=lambda e: len(_key_path(e["loc"])[1]))  # the deepest: inside the branch taken
    text = _key_path(first["loc"])[0]
    key = text or None
    kind = first["type"]
    if kind == "missing":
        parts = _key_path(first["loc"])[1]
        if parts and isinstance(parts[-1], int):  # a short list: the key is the list
            return SceneError(f"too few values (no item {parts[-1]})", file=file, key=text[: text.rindex("[")])
        return SceneError("missing key", file=file, key=key)
    allowed = first["msg"].removeprefix("Value error, ").removeprefix("Input should be ")
    if kind in ("model_type", "dict_type", "model_attributes_type"):
        allowed = "a table"
    if kind in ("too_long", "too_short") and isinstance(first.get("input"), (list, tuple)):
        ctx = first.get("ctx", {})
        count = ctx.get("max_length") if kind == "too_long" else ctx.get("min_length")
        return SceneError(f"has {len(first['input'])} values", file=file, key=key, value=first["input"],
                          allowed=f"{'at most' if kind == 'too_long' else 'at least'} {count} values")
    ctx = first.get("ctx", {})
    if ctx.get("expected"):
        allowed = f"one of {ctx['expected']}"
    bounds = [f"{words} {ctx[op] if isinstance(ctx[op], int) else format(ctx[op], 'g')}"
              for op, words in _BOUNDS.items() if isinstance(ctx.get(op), (int, float))]
    if bounds:
        allowed = bounds[0]
    value = first.get("input")
    if isinstance(value, float) and not math.isfinite(value):  # NaN fails every bound: say what it is
        allowed = f"a finite number{' ' + allowed if bounds else ''}"
        return SceneError("not a finite number", file=file, key=key, value=value, allowed=allowed)
    return SceneError("invalid value", file=file, key=key, value=value, allowed=allowed)


@dataclass(frozen=True)
class SceneSettings:
    """The ``[scene]`` table, validated, with its defaults filled in.

    Attributes:
        format: the scene format version (1).
        name: the scene's name (default: the file's stem): the default output is ``<name>.usdc``.
        fps: frames per second; frame f is at t = (f − frame_start)/fps seconds.
        frame_start, frame_end: the frame range, inclusive; frame_start is the rest pose.
        substeps: integration steps per frame (also cut at every breakpoint).
        integrator: ``euler``, ``rk4`` or ``implicit-euler``.
        precision: ``float32`` or ``float64``.
        device: ``cpu``, ``cuda``, ``cuda:N`` or ``auto``.
        up_axis: ``Y`` or ``Z``.
        meters_per_unit: the stage's scale.
    """

    format: int = 1
    name: str = "scene"
    fps: float = 24.0
    frame_start: int = 1
    frame_end: int = 48
    substeps: int = 4
    integrator: str = "rk4"
    precision: str = "float32"
    device: str = "cpu"
    up_axis: str = "Y"
    meters_per_unit: float = 1.0


@dataclass
class Scene:
    """A validated scene.

    Attributes:
        settings: the ``[scene]`` table with defaults filled in (``SceneSettings``).
        material: ``wk.Material``.
        meshes: list of ``MeshData`` in scene order.
        brushes: the brush events, in file order.
        vertex_slices: mesh name -> slice of the scene's vertex array.
        resolved: the resolved scene (dict; JSON-serialisable), recorded as provenance.
        file: the scene file, or None.
        pin_regions: brush index -> global vertex indices of its ``pins_from`` region.
        notes: what loading changed that the user should know (names made valid), one line each.
    """

    settings: "SceneSettings"
    material: Material
    meshes: list
    brushes: list
    vertex_slices: dict
    resolved: dict
    file: Path | None = None
    pin_regions: dict | None = None
    notes: list | None = None

    # -- construction ------------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, d: Any, *, file: str | Path | None = None, base_dir: str | Path | None = None) -> Self:
        """Validate a dict shaped like the TOML file; raises SceneError."""
        from pydantic import ValidationError

        from .schema import SceneFile

        for key, value in (("file", file), ("base_dir", base_dir)):
            if value is not None and not isinstance(value, (str, os.PathLike)):
                raise SceneError("not a path", key=key, value=type(value).__name__,
                                 allowed="a str, a pathlib.Path, or None")
        where = str(file) if file is not None else None
        if not isinstance(d, dict):
            raise SceneError("a scene must be a table", file=where)
        d = plain(d)
        huge = huge_integer(d)
        if huge is not None:
            raise SceneError("a number beyond any float's range", file=where, key=huge[0],
                             value=huge_integer_text(huge[1]), allowed="|value| ≤ 1.8e308")
        try:
            model = SceneFile.model_validate(d)
        except ValidationError as err:
            raise _pydantic_error(err, d, where) from None
        values = model.scene.model_dump()
        if values["name"] is None:
            values["name"] = Path(file).stem if file is not None else "scene"
        settings = SceneSettings(**values)
        if not is_plain_name(settings.name):
            raise SceneError("the scene name names the output file, so it must be a plain file name", file=where,
                             key="scene.name", value=settings.name, allowed=PLAIN_NAME_RULE)
        if settings.frame_end < settings.frame_start:
            raise SceneError("frame_end is before frame_start", file=where, key="scene.frame_end",
                             value=settings.frame_end, allowed=f"≥ frame_start ({settings.frame_start})")
        from .timeline import resolve_device

        try:
            resolve_device(settings.device)
        except SceneError as err:
            raise err.located(file=where) from None
        try:
            material = Material(**model.material.model_dump())
        except SceneError as err:  # μ, ρ outside [1e-15, 1e15]
            raise err.located(file=where) from None
        base = Path(base_dir) if base_dir is not None else (Path(file).parent if file is not None else Path.cwd())
        mesh_tables = model.mesh if isinstance(model.mesh, list) else [model.mesh]
        notes: list[str] = []
        specs = _mesh_specs(mesh_tables, where, notes)
        meshes = []
        for i, spec in enumerate(specs):
            try:
                meshes.append(load_mesh(spec, base_dir=base, key=f"mesh[{i}]", up_axis=settings.up_axis,
                                        meters_per_unit=settings.meters_per_unit, fps=settings.fps))
            except SceneError as err:
                raise err.located(file=where) from None
            if meshes[-1].units is not None:
                notes.append(f"mesh[{i}] ({meshes[-1].name!r}): {meshes[-1].units}")
        slices, offset = {}, 0
        for m in meshes:
            slices[m.name] = slice(offset, offset + m.vertex_count)
            offset += m.vertex_count
        brushes, pin_regions = [], {}
        for i, table in enumerate(model.brush):
            try:
                brush = brush_from_dict(table)
                _check_references(brush, meshes)
                pins_from = getattr(brush, "pins_from", None)
                if pins_from is not None:
                    pin_regions[i] = _pin_region(pins_from, meshes, slices)
                if isinstance(brush, DynamicFollow):
                    brush = _resolve_follow(brush, meshes, settings, material)
                if brush.anchor is None:  # surface errors (a scale brush at ν = ½, singular pins) now
                    pack(brush, material, time=brush.start, velocity=False)
            except BrushError as err:
                raise err.located(file=where, brush=(i, table.get("name"))) from None
            brushes.append(brush)
        resolved = {
            "scene": dataclasses.asdict(settings),
            "material": model.material.model_dump(),
            "mesh": [_resolved_mesh(spec, base) for spec in specs],
            "brush": [_resolved_brush(brush, table) for brush, table in zip(brushes, model.brush)],
        }
        return cls(settings, material, meshes, brushes, slices, resolved, Path(file) if file is not None else None,
                   pin_regions, notes)

    # -- properties ----------------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self.settings.name

    @property
    def vertex_count(self) -> int:
        return sum(m.vertex_count for m in self.meshes)

    @property
    def frames(self) -> range:
        return range(self.settings.frame_start, self.settings.frame_end + 1)

    def time_of(self, frame: int) -> float:
        """t = (frame − frame_start)/fps, seconds."""
        return (frame - self.settings.frame_start) / self.settings.fps

    def rest_points(self) -> np.ndarray:
        """(N, 3) float64 rest positions of every mesh, in scene order."""
        return np.concatenate([m.rest_points for m in self.meshes])

    def mesh_index(self) -> np.ndarray:
        """(N,) int32: the mesh each vertex belongs to."""
        return np.concatenate([np.full(m.vertex_count, i, np.int32) for i, m in enumerate(self.meshes)])

    @property
    def hash(self) -> str:
        """SHA-256 of the canonical JSON of the resolved scene."""
        return hashlib.sha256(canonical_json(self.resolved).encode()).hexdigest()

    def provenance(self, *, device: "str | wp.Device", precision: str) -> dict[str, Any]:
        import warp

        return {"package": "warp-kelvin", "version": __version__, "warp": warp.config.version, "device": str(device),
                "precision": precision, "scene": canonical_json(self.resolved), "scene_hash": self.hash}


PLAIN_NAME_RULE = "a file name without a folder: no '/', '\\' or NUL, not empty, not starting with '.'"


def is_plain_name(name: object) -> bool:
    """A plain file stem: ``<name>.usdc`` stays in the folder it is put in."""
    return (isinstance(name, str) and name != "" and not name.startswith(".")  # hidden: a bake's temp names
            and not any(c in name for c in ("/", "\\", "\0")))


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def _resolved_brush(brush: BrushBase, table: dict[str, Any]) -> dict[str, Any]:
    """A brush table as recorded in provenance: the keys the user gave, with their validated values."""
    return {"type": brush.type} | {key: _jsonable(getattr(brush, key)) for key in table if key != "type"}


def _mesh_specs(tables: Sequence["MeshSection"], where: str | None, notes: list[str]) -> list[dict[str, Any]]:
    """Check the source and size keys of each ``[[mesh]]`` and give every mesh a unique, valid prim name.

    A name given in the file must be a valid USD prim name; a default name (the file's stem or the
    primitive's name) is made valid, and ``notes`` says so.
    """
    if not tables:
        raise SceneError("a scene needs at least one mesh", file=where, key="mesh",
                         allowed="[[mesh]] tables with path or primitive")
    specs: list[dict[str, Any]] = []
    names: set[str] = set()
    for i, mt in enumerate(tables):
        spec = {k: v for k, v in mt.model_dump().items() if v is not None}
        key = f"mesh[{i}]"
        sources = [k for k in ("path", "primitive") if k in spec]
        if len(sources) != 1:
            raise SceneError("give exactly one of path or primitive", file=where, key=key,
                             allowed="path = \"file.obj\" or primitive = \"box\"")
        if "primitive" in spec:
            if "prim" in spec:
                raise SceneError("prim is for USD input only", file=where, key=f"{key}.prim", value=spec["prim"])
            _, params = PRIMITIVES[spec["primitive"]]
            for k in SIZE_KEYS:
                if k in spec and k not in params:
                    raise SceneError(f"not a size key of {spec['primitive']}", file=where, key=f"{key}.{k}",
                                     value=spec[k], allowed=", ".join(params) or "none")
            for k, (_default, kind) in params.items():
                if k in spec:
                    spec[k] = _size_value(spec[k], kind, where, f"{key}.{k}")
            try:
                check_primitive(spec["primitive"], spec, key=key)
            except SceneError as err:
                raise err.located(file=where) from None
            default_name, source = spec["primitive"], f"primitive {spec['primitive']!r}"
        else:
            for k in SIZE_KEYS:
                if k in spec:
                    raise SceneError("size keys are for primitives only", file=where, key=f"{key}.{k}", value=spec[k])
            default_name, source = Path(spec["path"]).stem, f"file name {Path(spec['path']).name!r}"
        if "name" in spec:
            if not valid_prim_name(spec["name"]):
                raise SceneError("not a valid USD prim name", file=where, key=f"{key}.name", value=spec["name"],
                                 allowed=PRIM_NAME_RULE)
        else:
            spec["name"] = prim_name_from(default_name)
            if spec["name"] != default_name:
                notes.append(f"{key}: named {spec['name']!r} (from the {source}; {PRIM_NAME_RULE})")
        if spec["name"] in names:
            raise SceneError("mesh names must be unique", file=where, key=f"{key}.name", value=spec["name"],
                             allowed=f"a name other than {', '.join(repr(n) for n in sorted(names))}")
        names.add(spec["name"])
        specs.append(spec)
    return specs


def _size_value(value: Any, kind: str, where: str | None, key: str) -> Any:
    """Normalise a primitive size key to what the builder takes."""
    counts = {"vec2": 2, "vec3": 3, "res2": 2, "res3": 3}
    if kind in ("length", "count"):
        if isinstance(value, tuple):
            raise SceneError("must be a single number", file=where, key=key, value=list(value))
        return value
    n = counts[kind]
    if not isinstance(value, tuple):
        value = (value,) * n
    if len(value) != n:
        raise SceneError(f"must have {n} values", file=where, key=key, value=list(value))
    return value


def _resolved_mesh(spec: dict[str, Any], base: Path) -> dict[str, Any]:
    """The mesh table as recorded in provenance, with the file's SHA-256 for file sources."""
    out = _jsonable(dict(spec))
    if "path" in spec:
        path = resolve_path(spec["path"], base)
        out["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def _check_references(brush: BrushBase, meshes: Sequence[MeshData]) -> None:
    names = [m.name for m in meshes]
    for t in brush.targets or ():
        if t not in names:
            raise BrushError("no mesh of that name", key="targets", value=t, allowed=", ".join(names))
    pins_from = getattr(brush, "pins_from", None)
    if pins_from is not None and pins_from.mesh not in names:
        raise BrushError("no mesh of that name", key="pins_from.mesh", value=pins_from.mesh, allowed=", ".join(names))
    if brush.anchor is not None:
        if brush.anchor.mesh not in names:
            raise BrushError("no mesh of that name", key="anchor.mesh", value=brush.anchor.mesh,
                             allowed=", ".join(names))
        count = meshes[names.index(brush.anchor.mesh)].vertex_count
        if brush.anchor.vertex >= count:
            raise BrushError("vertex index out of range", key="anchor.vertex", value=brush.anchor.vertex,
                             allowed=f"0 … {count - 1}")


def _pin_region(spec: "PinsFrom", meshes: Sequence[MeshData], slices: dict[str, slice]) -> np.ndarray:
    """Global vertex indices of a ``pins_from`` region: rest points in a box, or a USD GeomSubset."""
    mesh = next(m for m in meshes if m.name == spec.mesh)
    offset = slices[mesh.name].start
    value: Any
    if spec.box is not None:
        lo, hi = np.asarray(spec.box)
        local = np.nonzero(np.all((mesh.rest_points >= lo) & (mesh.rest_points <= hi), axis=1))[0]
        key, value = "pins_from.box", [list(lo), list(hi)]
    else:
        local = _subset_vertices(mesh, spec.group)
        key, value = "pins_from.group", spec.group
    if len(local) == 0:
        raise BrushError("the region holds no vertex of the mesh", key=key, value=value,
                         allowed=_rest_bounds(mesh) if spec.box is not None else None)
    return offset + local


def _rest_bounds(mesh: MeshData) -> str:
    """Where a region box can find the mesh's vertices: its rest bounding box, in scene units."""
    lo, hi = mesh.rest_points.min(axis=0), mesh.rest_points.max(axis=0)
    return (f"a box overlapping the rest bounding box of mesh {mesh.name!r}, "
            f"[[{', '.join(f'{v:.4g}' for v in lo)}], [{', '.join(f'{v:.4g}' for v in hi)}]] in scene units")


def _resolve_follow(brush: DynamicFollow, meshes: Sequence[MeshData], settings: SceneSettings,
                    material: Material) -> DynamicFollow:
    """A ``dynamic.follow`` with its region, rest centre and impulses resolved from the animation."""
    from .animation import follow_impulses

    region = brush.region
    assert region is not None  # validated
    names = [m.name for m in meshes]
    if region.mesh not in names:
        raise BrushError("no mesh of that name", key="region.mesh", value=region.mesh, allowed=", ".join(names))
    for t in brush.targets or ():
        if t not in names:
            raise BrushError("no mesh of that name", key="targets", value=t, allowed=", ".join(names))
    mesh = meshes[names.index(region.mesh)]
    if region.vertex is not None:
        if region.vertex >= mesh.vertex_count:
            raise BrushError("vertex index out of range", key="region.vertex", value=region.vertex,
                             allowed=f"0 … {mesh.vertex_count - 1}")
        local = np.array([region.vertex])
    elif region.box is not None:
        lo, hi = np.asarray(region.box)
        local = np.nonzero(np.all((mesh.rest_points >= lo) & (mesh.rest_points <= hi), axis=1))[0]
        if len(local) == 0:
            raise BrushError("the region holds no vertex of the mesh", key="region.box", value=[list(lo), list(hi)],
                             allowed=_rest_bounds(mesh))
    else:
        local = _subset_vertices(mesh, region.group, key="region.group")
    if brush.targets is None:
        brush = dataclasses.replace(brush, targets=(mesh.name,))
    t_end = (settings.frame_end - settings.frame_start) / settings.fps
    center, times, momenta = follow_impulses(mesh, local, mass=brush.mass_in(material), start=brush.start,
                                             t_end=t_end, frame_start=settings.frame_start, fps=settings.fps,
                                             substeps=settings.substeps)
    return brush.with_loads(center, times, momenta)


def _subset_vertices(mesh: MeshData, group: str | None, *, key: str = "pins_from.group") -> np.ndarray:
    """Vertices of the GeomSubset ``group`` of a USD source (face subsets give their faces' vertices)."""
    from pxr import Usd, UsdGeom

    subsets = []
    stage = None
    if mesh.source is not None:
        stage = Usd.Stage.Open(mesh.source[0])  # held while its subsets are read
        prim = stage.GetPrimAtPath(mesh.source[1])
        subsets = UsdGeom.Subset.GetAllGeomSubsets(UsdGeom.Imageable(prim))
    names = [s.GetPrim().GetName() for s in subsets]
    if group not in names:
        raise BrushError(f"mesh {mesh.name!r} has no GeomSubset of that name", key=key, value=group,
                         allowed=", ".join(names) or "no subsets (USD sources only)")
    subset = subsets[names.index(group)]
    indices = np.asarray(subset.GetIndicesAttr().Get() or [], dtype=np.int64)
    points = subset.GetElementTypeAttr().Get() == UsdGeom.Tokens.point
    count = mesh.vertex_count if points else len(mesh.face_vertex_counts)
    what = "point" if points else "face"
    if len(indices) == 0:
        raise BrushError(f"the GeomSubset holds no {what}", key=key, value=group, allowed="a subset with members")
    bad = indices[(indices < 0) | (indices >= count)]
    if len(bad):
        raise BrushError(f"the GeomSubset names {what} {int(bad[0])}, and the mesh has {count} {what}s", key=key,
                         value=group, allowed=f"{what} indices 0 … {count - 1}")
    del stage
    if points:
        return np.unique(indices)
    starts = np.concatenate([[0], np.cumsum(mesh.face_vertex_counts)])
    return np.unique(np.concatenate([mesh.face_vertex_indices[starts[f]:starts[f + 1]] for f in indices]))


def load_scene(path: str | Path) -> Scene:

    """Read and validate a TOML scene file; raises SceneError (a ValueError)."""
    path = Path(path)
    try:
        if path.exists() and not path.is_file():  # reading a pipe would wait for a writer
            raise SceneError("the scene path is not a regular file (a folder, a pipe or a device)", file=str(path))
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise SceneError("scene file not found", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(f"cannot read the scene file: {err}", file=str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"not valid TOML: {err}", file=str(path)) from None
    return Scene.from_dict(data, file=path)
