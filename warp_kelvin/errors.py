"""Domain errors. Every input error is a ``ValueError`` that names where it was found."""

import difflib
import math
import os
import socket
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


LONGEST_VALUE = 300  # characters of a value an error message shows (a list of 2,000 pins is not read)


def _abridged(value: Any) -> str:
    """``repr(value)``, or for a long list its first items and how many there are in all."""
    text = repr(value)
    if len(text) <= LONGEST_VALUE or not isinstance(value, list):
        return text
    head, shown_items = "[", 0
    for item in value:
        piece = repr(item)
        if len(head) + len(piece) > LONGEST_VALUE - 40:
            break
        head += piece + ", "
        shown_items += 1
    return f"{head}… ({len(value)} items)]"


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
                where += f" = {_abridged(shown(self.value))}"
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


def plain(value: Any) -> Any:
    """A TOML-shaped value with NumPy scalars and arrays made Python numbers and lists (as a TOML
    file gives them), so a table built with NumPy validates like the file would."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain(v) for v in value)
    kind = type(value).__module__
    if kind == "numpy" and hasattr(value, "tolist"):  # np.float32(0.3), np.int64(4), np.array([2, 2, 2])
        return plain(value.tolist())
    return value


def huge_integer(value: Any, key: str = "") -> tuple[str, int] | None:
    """(key, value) of the first integer in a TOML-shaped value (tables, arrays, scalars) that no
    float holds (|n| > 1.8e308), which no key allows; None if there is none."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        try:
            float(value)
        except OverflowError:
            return key, value
        return None
    items: Iterable[tuple[str, Any]] = ()
    if isinstance(value, dict):
        items = ((f"{key}.{k}" if key else str(k), v) for k, v in value.items())
    elif isinstance(value, (list, tuple)):
        items = ((f"{key}[{i}]", v) for i, v in enumerate(value))
    for k, v in items:
        found = huge_integer(v, k)
        if found is not None:
            return found
    return None


def huge_integer_text(n: int) -> str:
    """A short rendering of an integer too large to print whole in a message."""
    digits = len(str(abs(n)))
    return f"{'-' if n < 0 else ''}an integer of {digits} digits"


def _probe_folder(folder: Path, *, key: str, what: str, path: str | Path) -> None:
    """Create and remove a uniquely named empty file in ``folder``, or a SceneError saying why not."""
    import tempfile

    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".warp-kelvin.", suffix=".probe.tmp")
    except OSError as err:
        raise SceneError(f"cannot write in the {what}'s folder: {err.strerror or err}", key=key,
                         value=str(path)) from None
    try:
        os.close(fd)
    finally:
        os.unlink(name)


def check_file_target(path: str | Path, *, key: str, what: str, renamed: bool = False) -> Path:
    """A file about to be written at ``path`` (the ``what``, e.g. "output"): its folder exists and
    it is not a folder itself, or a SceneError naming ``key`` and the path. ``renamed``: the file is
    written beside it and renamed into place, so its folder must take a new file (tried now)."""
    target = Path(path)
    try:
        if not target.absolute().parent.is_dir():
            raise SceneError(f"the {what}'s folder does not exist", key=key, value=str(path))
        if target.is_dir():
            raise SceneError(f"the {what} is a folder", key=key, value=str(path))
        target.resolve()  # a symlink loop raises here, before any work
        if target.is_symlink() and not target.exists():
            raise SceneError(f"the {what} is a symlink to a missing file ({os.readlink(target)})", key=key,
                             value=str(path), allowed="a file path, or a symlink to an existing file")
        if renamed:  # the folder must take a new file (a read-only or immutable one failed after the work)
            _probe_folder(target.absolute().parent, key=key, what=what, path=path)
        longest = os.fsencode(target.name)
        try:
            name_max = os.pathconf(target.absolute().parent, "PC_NAME_MAX")
        except (AttributeError, OSError, ValueError):  # no pathconf (Windows), or no limit known
            name_max = 255
        # the temporary file written beside it, .<stem>.<pid>@<host>.<12 hex>.tmp<suffix> (or .old.clips
        # for clips): the name's own bytes plus at most this many
        pid, host, random_part, ending = 10, min(len(socket.gethostname()), 64), 12, len(".tmp.old.clips")
        room = name_max - (len("." + "." + "@" + ".") + pid + host + random_part + ending)
        if len(longest) > room:
            raise SceneError(f"the {what}'s name is too long ({len(longest)} bytes, and a temporary file with a "
                             "longer name is written beside it)", key=key, value=str(path),
                             allowed=f"a name of at most {room} bytes")
    except RuntimeError:  # Python 3.11-3.12: a symlink loop
        raise SceneError(f"the {what} is a symlink loop", key=key, value=str(path)) from None
    except OSError as err:  # a name too long, a loop (3.13), a folder that cannot be read
        raise SceneError(f"cannot write the {what} there: {err.strerror or err}", key=key, value=str(path)) from None
    return target
