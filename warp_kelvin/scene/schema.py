"""Pydantic v2 models of the scene file's ``[scene]``, ``[[mesh]]`` and ``[material]`` sections.

Brush tables are validated once, by the brush dataclasses themselves (``brush_from_dict``); the
pydantic models of the brushes are generated from those dataclasses and serve only the JSON
Schema (``json_schema()``), so the schema and the validation cannot drift apart.
"""

import dataclasses
import types
import typing
from typing import Annotated, Any, Literal, Union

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
from ..brushes.validation import MAX_MAGNITUDE
from ..sim.arguments import MAX_SUBSTEPS
from .limits import MAX_FRAME
from .primitives import PRIMITIVES


def _number(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("a number")
    return value


Number = Annotated[float, BeforeValidator(_number), Field(ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE, allow_inf_nan=False)]
Positive = Annotated[float, BeforeValidator(_number), Field(gt=0, le=MAX_MAGNITUDE, allow_inf_nan=False)]
Frame = Annotated[StrictInt, Field(ge=-MAX_FRAME, le=MAX_FRAME)]  # exact as a USD time code (a double)
Vec3 = tuple[Number, Number, Number]
STRICT = ConfigDict(extra="forbid")


def _field_type(annotation):
    """The pydantic type for a brush dataclass annotation."""
    if dataclasses.is_dataclass(annotation):
        hints = typing.get_type_hints(annotation)
        return create_model(annotation.__name__, __config__=STRICT,
                            **{f.name: (_field_type(hints[f.name]), ... if f.default is dataclasses.MISSING else f.default)
                               for f in dataclasses.fields(annotation)})
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        (inner,) = [a for a in args if a is not type(None)]
        return _field_type(inner) | None
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple[_field_type(args[0]), ...]
        return tuple[tuple(_field_type(a) for a in args)]
    return {float: Number, int: StrictInt, str: StrictStr, bool: StrictBool}[annotation]


def _brush_model(cls):
    hints = typing.get_type_hints(cls)
    fields = {"type": (Literal[cls.type], ...)}
    for f in dataclasses.fields(cls):
        required = f.default is dataclasses.MISSING
        fields[f.name] = (_field_type(hints[f.name]), ... if required else f.default)
    name = "".join(part.capitalize() for part in cls.type.replace(".", "_").split("_"))
    return create_model(name, __config__=STRICT, __doc__=(cls.__doc__ or "").strip(), **fields)


BRUSH_MODELS = {kind: _brush_model(cls) for kind, cls in BRUSH_TYPES.items()}
BrushModel = Annotated[Union[tuple(BRUSH_MODELS.values())], Field(discriminator="type")]


class SceneSection(BaseModel):
    """``[scene]``: timing, integration and output settings."""

    model_config = STRICT
    format: Literal[1] = 1
    name: StrictStr | None = None
    fps: Positive = 24.0
    frame_start: Frame = 1
    frame_end: Frame = 48
    substeps: Annotated[StrictInt, Field(ge=1, le=MAX_SUBSTEPS)] = 4
    integrator: Literal["euler", "rk4", "implicit-euler"] = "rk4"
    precision: Literal["float32", "float64"] = "float32"
    device: Annotated[StrictStr, Field(pattern=r"^(cpu|cuda|cuda:\d+|auto)$")] = "cpu"
    up_axis: Literal["Y", "Z"] = "Y"
    meters_per_unit: Positive = 1.0


class MeshSection(BaseModel):
    """``[[mesh]]``: one object, from a file (``path``) or a ``primitive`` with its size keys."""

    model_config = STRICT
    name: StrictStr | None = None
    path: StrictStr | None = None
    prim: StrictStr | None = None
    primitive: Literal[tuple(PRIMITIVES)] | None = None
    size: Positive | tuple[Positive, Positive] | tuple[Positive, Positive, Positive] | None = None
    radius: Positive | None = None
    height: Positive | None = None
    major_radius: Positive | None = None
    minor_radius: Positive | None = None
    resolution: (Annotated[StrictInt, Field(ge=1)] | tuple[Annotated[StrictInt, Field(ge=1)], ...] | None) = None
    subdivisions: Annotated[StrictInt, Field(ge=0, le=7)] | None = None
    translate: Vec3 = (0.0, 0.0, 0.0)
    rotate: Vec3 = (0.0, 0.0, 0.0)
    scale: Positive = 1.0


class MaterialSection(BaseModel):
    """``[material]``: μ > 0, ν ∈ [0, 0.5], ρ > 0."""

    model_config = STRICT
    shear_modulus: Positive = 1.0
    poisson_ratio: Annotated[float, BeforeValidator(_number), Field(ge=0.0, le=0.5, allow_inf_nan=False)] = 0.45
    density: Positive = 1.0


class SceneFile(BaseModel):
    """A warp-kelvin scene file (TOML); each ``[[brush]]`` table is checked by ``brush_from_dict``."""

    model_config = STRICT
    scene: SceneSection = SceneSection()
    mesh: list[MeshSection] | MeshSection
    material: MaterialSection = MaterialSection()
    brush: list[dict[str, Any]] = []


class SceneFileSchema(SceneFile):
    """A warp-kelvin scene file (TOML)."""

    brush: list[BrushModel] = []  # type: ignore[assignment]  # the schema's view of the same tables


def json_schema():
    """JSON Schema (draft 2020-12) of the scene format."""
    schema = SceneFileSchema.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "warp-kelvin scene"
    return schema
