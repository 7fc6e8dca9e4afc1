"""Pydantic v2 models of the scene file's ``[scene]``, ``[[mesh]]`` and ``[material]`` sections.

Brush tables are validated once, by the brush dataclasses themselves (``brush_from_dict``); the
pydantic models of the brushes are generated from those dataclasses and serve only the JSON
Schema (``json_schema()``), so the schema and the validation cannot drift apart.
"""

import dataclasses
import functools
import json
import types
import typing
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictBool,
    StrictInt,
    StrictStr,
    create_model,
)

from ..brushes import BRUSH_TYPES
from ..brushes.base import BrushBase
from ..brushes.docs import CHOICES, description
from ..brushes.validation import MAX_MAGNITUDE
from ..sim.arguments import MAX_SUBSTEPS
from ..sim.stepping import Integrator
from .limits import MAX_FRAME
from .primitives import PRIMITIVES


def _number(value: object) -> object:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("a number")
    return value


Number = Annotated[float, BeforeValidator(_number), Field(ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE, allow_inf_nan=False)]
Positive = Annotated[float, BeforeValidator(_number), Field(gt=0, le=MAX_MAGNITUDE, allow_inf_nan=False)]
# μ and ρ: within [1e-15, 1e15], as wk.Material holds them (the wave speeds √(μ/ρ) then stay finite)
Modulus = Annotated[float, BeforeValidator(_number), Field(ge=1 / MAX_MAGNITUDE, le=MAX_MAGNITUDE, allow_inf_nan=False)]
Frame = Annotated[StrictInt, Field(ge=-MAX_FRAME, le=MAX_FRAME)]  # exact as a USD time code (a double)
Vec3 = tuple[Number, Number, Number]
STRICT = ConfigDict(extra="forbid", use_attribute_docstrings=True)  # the docstrings describe the keys


def _field_type(annotation: Any, *, kind: str = "", key: str = "") -> Any:
    """The pydantic type for a brush dataclass annotation (``key``: a name with fixed choices gets an
    enum; nested tables get their keys' descriptions, looked up for brush type ``kind``)."""
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        return _nested_model(annotation, kind, key)
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        (inner,) = [a for a in args if a is not type(None)]
        return _field_type(inner, kind=kind, key=key) | None
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return types.GenericAlias(tuple, (_field_type(args[0]), ...))  # tuple[T, ...]
        return types.GenericAlias(tuple, tuple(_field_type(a) for a in args))
    if annotation is str and key in CHOICES:
        return Literal[CHOICES[key]]
    return {float: Number, int: StrictInt, str: StrictStr, bool: StrictBool}[annotation]


def _brush_field(cls: type, hints: dict[str, Any], f: dataclasses.Field, kind: str, key: str) -> tuple[Any, Any]:
    """(type, Field) of dataclass field ``f`` of ``cls``, described by brushes.docs."""
    default = ... if f.default is dataclasses.MISSING else f.default
    return _field_type(hints[f.name], kind=kind, key=key), Field(default, description=description(kind, key))


@functools.cache
def _nested_model(cls: type, kind: str, key: str) -> type[BaseModel]:
    """The model of a nested table (``anchor``, ``pins_from``): one per table and family."""
    hints = typing.get_type_hints(cls)
    fields: dict[str, Any] = {f.name: _brush_field(cls, hints, f, kind, f"{key}.{f.name}")
                              for f in dataclasses.fields(cls)}
    return create_model(cls.__name__, __config__=STRICT, __doc__=(cls.__doc__ or "").strip(), **fields)


def _brush_model(cls: type[BrushBase]) -> type[BaseModel]:
    hints = typing.get_type_hints(cls)
    kind = cls.type
    family = kind.split(".")[0]
    fields: dict[str, Any] = {"type": (Literal[kind], Field(..., description=f"The brush type: {kind}."))}
    for f in dataclasses.fields(cls):
        scope = family if f.name in ("anchor", "pins_from") else kind
        fields[f.name] = _brush_field(cls, hints, f, scope, f.name)
    name = "".join(part.capitalize() for part in kind.replace(".", "_").split("_"))
    return create_model(name, __config__=STRICT, __doc__=(cls.__doc__ or "").strip(), **fields)


BRUSH_MODELS = {kind: _brush_model(cls) for kind, cls in BRUSH_TYPES.items()}
if TYPE_CHECKING:  # the types below are built at run time from the brush classes and the enums
    BrushModel = Any
    IntegratorName = str
    PrimitiveName = str
else:
    BrushModel = Annotated[Union[tuple(BRUSH_MODELS.values())], Field(discriminator="type")]  # noqa: UP007
    IntegratorName = Literal[tuple(i.value for i in Integrator)]
    PrimitiveName = Literal[tuple(PRIMITIVES)]


class SceneSection(BaseModel):
    """``[scene]``: timing, integration and output settings."""

    model_config = STRICT
    format: Literal[1] = 1
    """Scene format version (1)."""
    name: StrictStr | None = None
    """Scene name (default: the scene file's stem); a plain file name."""
    fps: Positive = 24.0
    """Frames per second (also the USD timeCodesPerSecond). Units: frames/second; > 0."""
    frame_start: Frame = 1
    """First frame, at t = 0 (frame f is at t = (f − frame_start)/fps seconds); a still mesh's rest pose."""
    frame_end: Frame = 48
    """Last frame (inclusive); ≥ frame_start."""
    substeps: Annotated[StrictInt, Field(ge=1, le=MAX_SUBSTEPS)] = 4
    """Integration steps per frame, h = 1/(fps·substeps) seconds (steps are also split at every event start, end, path
    knot and key)."""
    integrator: IntegratorName = "rk4"
    """Time integrator of dx/dt = Σ v(x, t): explicit Euler, RK4 or implicit Euler."""
    precision: Literal["float32", "float64"] = "float32"
    """Floating-point precision of the simulation (float32: closed-form dynamic, tiny sharp Kelvinlets in float64)."""
    device: Annotated[StrictStr, Field(pattern=r"^(cpu|cuda|cuda:\d+|auto)$")] = "cpu"
    """`cpu`, `cuda`, `cuda:N` or `auto` (`cuda` without a GPU is an error; `auto` falls back to the CPU)."""
    up_axis: Literal["Y", "Z"] = "Y"
    """The scene's up axis (USD upAxis); USD meshes are converted to it."""
    meters_per_unit: Positive = 1.0
    """Length of one scene unit in meters (USD metersPerUnit); USD meshes are converted to it. > 0."""


FrameNumber = Annotated[float, BeforeValidator(_number), Field(ge=-MAX_FRAME, le=MAX_FRAME, allow_inf_nan=False)]


class KeysSection(BaseModel):
    """``[mesh.keys]``: transform keys that animate the mesh (the rest pose is where brushes are authored;
    the keys move it, about ``pivot``)."""

    model_config = STRICT
    translate: list[tuple[FrameNumber, Number, Number, Number]] | None = None
    """`[[frame, x, y, z], …]`: the translation added to the rest pose at each key frame (frames increasing).
    Units: scene units."""
    rotate: list[tuple[FrameNumber, Number, Number, Number]] | None = None
    """`[[frame, rx, ry, rz], …]`: rotation in degrees at each key frame, like USD rotateXYZ (about X, then Y, then
    Z), about the pivot; interpolated per angle."""
    scale: list[tuple[FrameNumber, Number]] | None = None
    """`[[frame, s], …]`: uniform scale (> 0) about the pivot at each key frame."""
    interpolation: Literal["smooth", "linear"] = "smooth"
    """`smooth`: a monotone cubic through the keys (no overshoot: a hold stays still, a scale stays positive; flat at
    the first and last key, so the motion eases in and out); `linear`: straight between keys. Before the first and
    after the last key the pose is held."""
    pivot: Vec3 | None = None
    """Rotation and scale pivot (default: the centre of the rest pose's bounding box). Units: scene units."""


class MeshSection(BaseModel):
    """``[[mesh]]``: one object, from a file (``path``) or a ``primitive`` with its size keys."""

    model_config = STRICT
    name: StrictStr | None = None
    """Object name, unique in the scene (default: the file's stem or the primitive's name); the prim is
    /World/<name>."""
    path: StrictStr | None = None
    """Mesh file, relative to the scene file (.obj .ply .stl .glb .usd .usda .usdc), or `package:path` inside an
    installed Python package. Exactly one of `path` and `primitive`."""
    prim: StrictStr | None = None
    """USD input only: the UsdGeomMesh prim path (default: the first mesh in the file)."""
    primitive: PrimitiveName | None = None
    """A built-in mesh, centred at the origin, Y up: box (size [x, y, z], resolution [nx, ny, nz]), plane (size [x, z],
    resolution [nx, nz]), cylinder (radius, height, resolution [around, along]), uv-sphere (radius, resolution
    [around, rings]), torus (major_radius, minor_radius, resolution [around, tube]), icosphere (radius,
    subdivisions)."""
    size: Positive | tuple[Positive, Positive] | tuple[Positive, Positive, Positive] | None = None
    """Primitive size: box [x, y, z] (default [1, 1, 1]), plane [x, z] (default [1, 1]); one number for every
    direction. Units: scene units; > 0."""
    radius: Positive | None = None
    """Primitive radius: cylinder, uv-sphere, icosphere (default 0.5). Units: scene units; > 0."""
    height: Positive | None = None
    """Cylinder height (default 1.0). Units: scene units; > 0."""
    major_radius: Positive | None = None
    """Torus: radius of the ring (default 0.5). Units: scene units; > 0."""
    minor_radius: Positive | None = None
    """Torus: radius of the tube (default 0.2). Units: scene units; > 0."""
    resolution: (Annotated[StrictInt, Field(ge=1)] | tuple[Annotated[StrictInt, Field(ge=1)], ...] | None) = None
    """Primitive cells per direction, ≥ 1 (one integer for every direction): box [nx, ny, nz] (default [8, 8, 8]),
    plane [nx, nz] (default [16, 16]), cylinder [around, along] (default [32, 16]), uv-sphere [around, rings]
    (default [32, 16]), torus [around, tube] (default [48, 16])."""
    subdivisions: Annotated[StrictInt, Field(ge=0, le=7)] | None = None
    """Icosphere subdivisions, 0 … 7 (default 3)."""
    translate: Vec3 = (0.0, 0.0, 0.0)
    """Object transform of the rest points: translation [x, y, z] (applied last). Units: scene units."""
    rotate: Vec3 = (0.0, 0.0, 0.0)
    """Object transform: rotation [x, y, z] in degrees, like USD rotateXYZ (about X, then Y, then Z)."""
    scale: Positive = 1.0
    """Object transform: uniform scale (applied first). > 0."""
    keys: KeysSection | None = None
    """`[mesh.keys]`: translate/rotate/scale keys that animate the mesh (over any animation of its USD source)."""
    time_offset: Number | None = None
    """USD input only: the scene frame where the source's time code 0 falls (default 0): time code =
    (frame − time_offset) · time_scale · timeCodesPerSecond / fps. Units: frames."""
    time_scale: Positive | None = None
    """USD input only: playback speed of the source's animation (default 1; 2 plays it twice as fast). > 0."""


class MaterialSection(BaseModel):
    """``[material]``: μ, ρ ∈ [1e-15, 1e15], ν ∈ [0, 0.5]."""

    model_config = STRICT
    shear_modulus: Modulus = 1.0
    """μ in [1e-15, 1e15] (Pa in consistent units; `wk.Material` holds the same range). Calibrated brushes do not
    depend on it; with density it sets the wave speeds of dynamic brushes."""
    poisson_ratio: Annotated[float, BeforeValidator(_number), Field(ge=0.0, le=0.5, allow_inf_nan=False)] = 0.45
    """ν in [0, 0.5]; 0.5 is incompressible (grab, twist and pinch are then divergence-free; a calibrated scale brush
    is refused)."""
    density: Modulus = 1.0
    """ρ in [1e-15, 1e15], used by dynamic brushes: wave speeds α = √((λ + 2μ)/ρ), β = √(μ/ρ). Units: mass per scene
    unit³ (consistent with μ)."""


class SceneFile(BaseModel):
    """A warp-kelvin scene file (TOML); each ``[[brush]]`` table is checked by ``brush_from_dict``."""

    model_config = STRICT
    scene: SceneSection = SceneSection()
    """`[scene]`: timing, integration and output settings."""
    mesh: list[MeshSection] | MeshSection
    """`[[mesh]]`: one or more objects (a single `[mesh]` table is accepted too)."""
    material: MaterialSection = MaterialSection()
    """`[material]`: the linear elastic material every Kelvinlet uses."""
    brush: list[dict[str, Any]] = []


class SceneFileSchema(SceneFile):
    """A warp-kelvin scene file (TOML)."""

    brush: list[BrushModel] = []  # the schema's view of the same tables
    """`[[brush]]`: any number of brush events on the timeline."""


def _describe_defaults(schema: dict[str, Any]) -> dict[str, Any]:
    """Append each key's default to its description (an editor shows the description on hover)."""
    for model in [schema, *schema.get("$defs", {}).values()]:
        for prop in model.get("properties", {}).values():
            default = prop.get("default")
            if "description" not in prop:
                continue
            prop["description"] = " ".join(prop["description"].split())  # docstrings wrap their lines
            if default not in (None, []) and not isinstance(default, dict):
                prop["description"] += f" Default: {json.dumps(default, ensure_ascii=False)}."
    return schema


def json_schema() -> dict[str, Any]:

    """JSON Schema (draft 2020-12) of the scene format: every key with its description (meaning,
    allowed values, units, default), the keys that take fixed names as enums."""
    schema = _describe_defaults(SceneFileSchema.model_json_schema())
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "warp-kelvin scene"
    return schema
