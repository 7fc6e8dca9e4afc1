"""Scene files written by the program (a sculpt session's strokes, a fit's brushes): TOML text, and
writing it without ever leaving a partial file."""

import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BrushError


def toml_value(v: Any) -> str:
    """One TOML value: booleans, strings, numbers (floats round-trip exactly), lists and inline tables."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return ("" if v > 0 else "-") + "inf" if v == v else "nan"
        return repr(v)  # round-trips exactly
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    raise BrushError(f"cannot write {type(v).__name__} to TOML", value=v)


def toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else toml_value(k)


def to_toml(data: Mapping[str, Any], *, header: Sequence[str] = ()) -> str:
    """A scene dict (tables, and arrays of tables as lists, of plain values) as TOML text, after
    ``header`` lines written as comments."""
    lines = [f"# {h}" for h in header] + ([""] if header else [])
    for section, value in data.items():
        tables = value if isinstance(value, list) else [value]
        head = f"[[{section}]]" if isinstance(value, list) else f"[{section}]"
        for table in tables:
            lines.append(head)
            lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in table.items()]
            lines.append("")
    return "\n".join(lines)


def write_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a fresh temporary file beside it (``tempfile.mkstemp``: never
    through a planted name or link) renamed into place: never a partial file."""
    path = Path(path)
    handle, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.resolve().parent)
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(name, path)
    except BaseException:
        Path(name).unlink(missing_ok=True)
        raise
    return path
