"""Domain errors. Every input error is a ``ValueError`` that names where it was found."""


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

    def __init__(self, message, *, file=None, brush=None, key=None, value=_UNSET, allowed=None):
        self.reason = message
        self.file = file
        self.brush = brush
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(self._compose())

    def _compose(self):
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
                where += f" = {self.value!r}"
            parts.append(where)
        text = ": ".join(parts + [self.reason])
        if self.allowed:
            text += f" (allowed: {self.allowed})"
        return text

    def located(self, *, file=None, brush=None, prefix=None):
        """The same error with the file, the brush and a key prefix (``"brush"``, ``"mesh.0"``) filled in."""
        key = self.key
        if prefix and key is not None:
            key = f"{prefix}.{key}"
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
