"""Checks of the arguments of ``wk.displacement`` and ``wk.integrate``, made before any Warp call.

Each raises a :class:`SceneError` (a ``ValueError``; :class:`BrushError` for the brushes) naming
the argument, the value and what is allowed, and returns the value in the form the caller uses.
"""

import math
import numbers
import re
from collections.abc import Iterable
from typing import Any, Literal, overload

import numpy as np
import warp as wp

from ..brushes.base import BrushBase
from ..errors import BrushError, SceneError
from ..material import Material
from .packing import PRECISIONS

MAX_SUBSTEPS = 1_000_000  # steps of one integrate() call or one frame: each is planned as a host-side list
DEVICE_PATTERN = re.compile(r"cpu|cuda|cuda:\d+|auto")


def _kind(value: object) -> str:
    return "None" if value is None else f"a {type(value).__name__}"


def check_brushes(brushes: object) -> list[Any]:
    """A brush or a sequence of brushes -> list of brushes.

    The items are ``BrushBase`` instances; typed ``Any`` because the simulation reads the timing methods
    (``breakpoints``, ``end``, ``center_at``) that the static and dynamic families define separately.
    """
    # a sequence or any other iterable of brushes (a generator, dict.values()); a lone brush is one
    many = not isinstance(brushes, (BrushBase, str, bytes, dict)) and isinstance(brushes, Iterable)
    items = list(brushes) if many else [brushes]  # type: ignore[call-overload]
    for i, b in enumerate(items):
        if not isinstance(b, BrushBase):
            key = f"brushes[{i}]" if many else "brushes"
            raise BrushError(f"not a brush (got {_kind(b)})", key=key,
                             allowed="a brush: wk.brush_from_dict(table) or a class such as wk.KelvinletGrab")
    return items


def check_material(material: object) -> Material:
    """A ``wk.Material``."""
    if not isinstance(material, Material):
        raise SceneError(f"not a material (got {_kind(material)})", key="material",
                         allowed="wk.Material(shear_modulus=…, poisson_ratio=…, density=…)")
    return material


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise SceneError("unknown precision", key="precision", value=precision, allowed="float32, float64")
    return precision


def check_points(points: object, *, key: str = "points") -> np.ndarray:
    """(N, 3) real, finite numbers -> float64 array."""
    try:
        pts = np.asarray(points)
    except ValueError:  # ragged nested sequences
        raise SceneError("not an (N, 3) array (rows of different lengths)", key=key,
                         allowed="an (N, 3) array of real numbers") from None
    if pts.dtype == bool or not (np.issubdtype(pts.dtype, np.floating) or np.issubdtype(pts.dtype, np.integer)):
        raise SceneError(f"must be real numbers (got {pts.dtype} values)", key=key,
                         allowed="an (N, 3) array of real numbers")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise SceneError(f"must have shape (N, 3) (got {pts.shape})", key=key, allowed="(N, 3)")
    pts = pts.astype(np.float64)
    bad = np.nonzero(~np.isfinite(pts).all(axis=1))[0]
    if len(bad):
        raise SceneError(f"must be finite (row {bad[0]} is {pts[bad[0]].tolist()})", key=key,
                         allowed="finite numbers")
    return pts


@overload
def check_time(value: object, *, key: str, optional: Literal[False] = ...) -> float: ...


@overload
def check_time(value: object, *, key: str, optional: bool) -> float | None: ...


def check_time(value: object, *, key: str, optional: bool = False) -> float | None:
    """A finite real number of seconds -> float (None passes when ``optional``)."""
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise SceneError(f"must be a number of seconds (got {_kind(value)})", key=key, value=value,
                         allowed="a finite number")
    if not math.isfinite(value):
        raise SceneError("must be finite", key=key, value=float(value), allowed="a finite number")
    return float(value)


def check_count(value: object, *, key: str, low: int = 1, high: int | None = None) -> int:
    """An integer in [low, high] -> int."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise SceneError(f"must be an integer (got {_kind(value)})", key=key, value=value,
                         allowed=f"an integer ≥ {low}")
    number = int(value)
    if number < low or (high is not None and number > high):
        allowed = f"an integer ≥ {low}" if high is None else f"an integer in [{low}, {high:,}]"
        raise SceneError("out of range", key=key, value=number, allowed=allowed)
    return number


def check_steps(steps: object, *, key: str = "steps") -> int:
    return check_count(steps, key=key, high=MAX_SUBSTEPS)


def check_device(device: object, *, key: str = "device") -> wp.Device:
    """``cpu``, ``cuda``, ``cuda:N``, ``auto`` (CUDA if present, else CPU) or a Warp device -> wp.Device."""
    if isinstance(device, type(wp.get_device("cpu"))):  # a wp.Device (its class is not public)
        return device
    if not isinstance(device, str) or DEVICE_PATTERN.fullmatch(device) is None:
        raise SceneError("unknown device", key=key, value=device, allowed="cpu, cuda, cuda:N, auto")
    if device == "auto":
        return wp.get_device("cuda:0" if wp.is_cuda_available() else "cpu")
    if device == "cpu":
        return wp.get_device("cpu")
    if not wp.is_cuda_available():
        raise SceneError("no CUDA device is available on this machine", key=key, value=device,
                         allowed="cpu or auto")
    ordinal = 0 if device == "cuda" else int(device.split(":")[1])
    count = wp.get_cuda_device_count()
    if ordinal >= count:
        raise SceneError("no such CUDA device", key=key, value=device, allowed=f"cuda:0 … cuda:{count - 1}")
    return wp.get_device(f"cuda:{ordinal}")
