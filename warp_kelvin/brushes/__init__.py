"""Brushes: every brush type, and ``brush_from_dict`` for one ``[[brush]]`` table."""

import dataclasses
from typing import Any

from warp_kelvin.kernels.constants import Falloff

from ..errors import BrushError, did_you_mean, huge_integer, huge_integer_text, plain
from .base import Anchor, Brush, BrushBase
from .classic import ClassicGrab, ClassicScale, ClassicShear, ClassicTwist
from .dynamic import (
    DynamicAffine,
    DynamicGrab,
    DynamicPinch,
    DynamicScale,
    DynamicTwist,
)
from .follow import DynamicFollow, FollowRegion
from .kelvinlet import (
    KelvinletAffine,
    KelvinletGrab,
    KelvinletPinch,
    KelvinletScale,
    KelvinletTwist,
    PinsFrom,
)
from .vector_field import FieldRotate, FieldTranslate

__all__ = ["Anchor", "BRUSH_TYPES", "Brush", "DynamicAffine", "DynamicFollow", "DynamicGrab", "DynamicPinch",
           "DynamicScale", "DynamicTwist", "FollowRegion", "ClassicGrab", "ClassicScale", "ClassicShear",
           "ClassicTwist", "Falloff",
           "FieldRotate", "FieldTranslate", "KelvinletAffine", "KelvinletGrab", "KelvinletPinch", "KelvinletScale",
           "KelvinletTwist", "PinsFrom", "brush_from_dict"]

BRUSH_TYPES: dict[str, type[BrushBase]] = {
    cls.type: cls
    for cls in (KelvinletGrab, KelvinletTwist, KelvinletScale, KelvinletPinch, KelvinletAffine,
                ClassicGrab, ClassicTwist, ClassicScale, ClassicShear, FieldTranslate, FieldRotate,
                DynamicGrab, DynamicTwist, DynamicScale, DynamicPinch, DynamicAffine, DynamicFollow)
}


def brush_from_dict(d: dict[str, Any]) -> BrushBase:
    """Build one brush from a ``[[brush]]`` table (a dict shaped like the TOML).

    Raises:
        BrushError: unknown type or key, missing key, wrong type, out-of-range value or
            contradictory group; the message names the key, the value and what is allowed.
    """
    if not isinstance(d, dict):
        raise BrushError("a brush must be a table", value=d, allowed="a table of keys")
    d = plain(d)
    name = d.get("name") if isinstance(d.get("name"), str) else None
    try:
        kind = d.get("type")
        if not isinstance(kind, str) or kind not in BRUSH_TYPES:
            if "type" not in d:
                raise BrushError("missing key", key="type", allowed=", ".join(BRUSH_TYPES))
            hint = did_you_mean(kind, BRUSH_TYPES) if isinstance(kind, str) else ""
            raise BrushError(f"unknown brush type{hint}", key="type", value=kind, allowed=", ".join(BRUSH_TYPES))
        huge = huge_integer({k: v for k, v in d.items() if k != "type"})
        if huge is not None:
            raise BrushError("a number beyond any float's range", key=huge[0], value=huge_integer_text(huge[1]),
                             allowed="|value| ≤ 1.8e308")
        cls = BRUSH_TYPES[kind]
        fields = {f.name: f for f in dataclasses.fields(cls)}
        missing = [f.name for f in fields.values()
                   if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and f.name not in d]
        for key in d:
            if key != "type" and key not in fields:
                raise BrushError(f"unknown key for {kind}{did_you_mean(key, missing or fields)}", key=key,
                                 allowed=", ".join(fields))
        for name in missing:
            raise BrushError(f"missing key for {kind}", key=name)
        return cls(**{k: v for k, v in d.items() if k != "type"})
    except BrushError as err:
        raise err.located(brush=(None, name) if name else None) from None
