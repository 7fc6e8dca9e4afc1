"""Validation of brush fields: each value converted to its annotated type, once, at construction.

Every check raises :class:`BrushError` naming the key, the value and what is allowed.
"""

import dataclasses
import math
import types
import typing
from collections.abc import Sequence
from typing import Any, Literal, NoReturn, overload

import numpy as np

from ..errors import BrushError, did_you_mean
from ..material import MAX_MAGNITUDE


def fail(key: str, value: Any, allowed: str, reason: str = "wrong type") -> NoReturn:
    raise BrushError(reason, key=key, value=value, allowed=allowed)


def _to_float(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        fail(key, value, "a number")
    value = float(value)
    if not math.isfinite(value):
        fail(key, value, "a finite number", "not finite")
    if abs(value) > MAX_MAGNITUDE:
        fail(key, value, f"|value| ≤ {MAX_MAGNITUDE:g}", "out of range")
    return value


def _to_tuple(key: str, value: Any, element: Any, length: int | None = None) -> tuple:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        fail(key, value, f"a list of {length or 'any number of'} values")
    if length is not None and len(value) != length:
        fail(key, value, f"a list of {length} values", f"has {len(value)} values")
    return tuple(convert(f"{key}[{i}]", v, element) for i, v in enumerate(value))


def _to_dataclass(key: str, value: Any, cls: Any) -> Any:
    if not isinstance(value, dict):
        fail(key, value, f"a table with keys {', '.join(f.name for f in dataclasses.fields(cls))}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in value and f.default is dataclasses.MISSING]
    for k in value:
        if k not in names:
            raise BrushError(f"unknown key{did_you_mean(k, missing or names)}", key=f"{key}.{k}",
                             allowed=", ".join(names))
    for name in missing:
        raise BrushError("missing", key=f"{key}.{name}")
    return cls(**{k: convert(f"{key}.{k}", v, hints[k]) for k, v in value.items()})


def convert(key: str, value: Any, annotation: Any) -> Any:
    """Check ``value`` against ``annotation`` (float, int, str, bool, tuples, dataclasses, Optional)."""
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        return value if isinstance(value, annotation) else _to_dataclass(key, value, annotation)
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return convert(key, value, inner)
    if annotation is float:
        return _to_float(key, value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            fail(key, value, "an integer")
        return int(value)
    if annotation is bool:
        if not isinstance(value, bool):
            fail(key, value, "true or false")
        return value
    if annotation is str:
        if not isinstance(value, str):
            fail(key, value, "a string")
        return value
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _to_tuple(key, value, args[0])
        return _to_tuple(key, value, args[0], len(args))
    raise TypeError(f"unsupported annotation {annotation!r}")  # a programming error


@overload
def exactly_one(brush: object, keys: Sequence[str], *, required: Literal[True] = ...) -> str: ...
@overload
def exactly_one(brush: object, keys: Sequence[str], *, required: bool) -> str | None: ...


def exactly_one(brush: object, keys: Sequence[str], *, required: bool = True) -> str | None:

    given = [k for k in keys if getattr(brush, k) is not None]
    if len(given) > 1 or (required and not given):
        names = " or ".join(keys)
        reason = f"give exactly one of {names}" + (f" (got {', '.join(given)})" if given else "")
        raise BrushError(reason, key=given[-1] if given else keys[0], allowed=f"exactly one of {names}")
    return given[0] if given else None


def check(condition: object, key: str, value: Any, allowed: str, reason: str = "out of range") -> None:
    if not condition:
        raise BrushError(reason, key=key, value=value, allowed=allowed)


def unit_axis(key: str, axis: Sequence[float] | np.ndarray) -> np.ndarray:
    norm = math.sqrt(sum(c * c for c in axis))
    check(abs(norm - 1.0) <= 1e-6, key, list(axis), "a unit vector (|axis| = 1 within 1e-6)",
           "zero axis" if norm == 0.0 else f"not a unit vector (|axis| = {norm:.6g})")
    return np.asarray(axis, dtype=np.float64)


def skew(v: Sequence[float] | np.ndarray) -> np.ndarray:

    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
