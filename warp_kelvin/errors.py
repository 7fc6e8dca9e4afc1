"""Domain errors. Every input error is a ``ValueError`` that names where it was found."""

import difflib
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Self


def shown(value: Any) -> Any:
    """A value as the user wrote it: NumPy scalars and arrays as plain numbers and lists, tuples as lists."""
    if hasattr(value, "tolist") and type(value).__module__ == "numpy":
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [shown(v) for v in value]
    if isinstance(value, dict):
        return {k: shown(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return _Literal("nan" if value != value else ("inf" if value > 0 else "-inf"))
    return value


class _Literal(str):
    def __repr__(self) -> str:
        return str(self)


def did_you_mean(key: object, allowed: Iterable[object]) -> str:
    """``" (did you mean 'radius'?)"`` for a key close to one of ``allowed``, else ``""``."""
    close = difflib.get_close_matches(str(key), [str(a) for a in allowed], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class SceneError(ValueError):
    """Bad input: names the file, the brush (index and name), the key, the value and what is allowed.

    Attributes:
        file: the scene file, when known.
        brush: ``(index, name)`` of the brush, when the error is inside one.
        key: the offending key (dotted for nested keys).
        value: the offending value.
        allowed: what would have been accepted.
    """

    _UNSET = object()

    def __init__(self, message: str, *, file: str | Path | None = None,
                 brush: tuple[int | None, str | None] | None = None, key: str | None = None, value: Any = _UNSET,
                 allowed: str | None = None) -> None:
        self.reason = message
        self.file = file
        self.brush = brush
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(self._compose())

    def _compose(self) -> str:
        parts = []
        if self.file is not None:
            parts.append(str(self.file))
        if self.brush is not None:
            index, name = self.brush
            if index is None:
                parts.append(f"brush {name!r}")
            else:
                parts.append(f"brush {index}" + (f" ({name!r})" if name else ""))
        if self.key is not None:
            where = f"key {self.key!r}"
            if self.value is not SceneError._UNSET:
                where += f" = {shown(self.value)!r}"
            parts.append(where)
        text = ": ".join(parts + [self.reason])
        if self.allowed:
            text += f" (allowed: {self.allowed})"
        return text

    def located(self, *, file: str | Path | None = None, brush: tuple[int | None, str | None] | None = None,
                prefix: str | None = None) -> Self:
        """The same error with the file, the brush and a key prefix (``"brush"``, ``"mesh[0]"``) filled in."""
        key = self.key
        if prefix and key is not None:
            key = f"{prefix}{key}" if key.startswith("[") else f"{prefix}.{key}"
        return type(self)(
            self.reason,
            file=self.file if file is None else file,
            brush=self.brush if brush is None else brush,
            key=key,
            value=self.value,
            allowed=self.allowed,
        )


class BrushError(SceneError):
    """A brush table or constructor argument is invalid."""


class ConvergenceError(RuntimeError):
    """The implicit integrator hit its iteration cap: use more substeps or another integrator."""


class NonFiniteError(ConvergenceError):
    """A frame's points are not finite (NaN or infinite): nothing of the bake is written.

    Attributes:
        frame: the first frame whose points are not finite.
        brushes: ``(index, name)`` of the brushes active since the previous frame.
    """

    def __init__(self, message: str, *, frame: int, brushes: list[tuple[int, str | None]]) -> None:

        self.frame = frame
        self.brushes = brushes
        super().__init__(message)


def check_file_target(path: str | Path, *, key: str, what: str) -> Path:
    """A file about to be written at ``path`` (the ``what``, e.g. "output"): its folder exists and
    it is not a folder itself, or a SceneError naming ``key`` and the path."""
    target = Path(path)
    if not target.absolute().parent.is_dir():
        raise SceneError(f"the {what}'s folder does not exist", key=key, value=str(path))
    if target.is_dir():
        raise SceneError(f"the {what} is a folder", key=key, value=str(path))
    return target
