"""Polygon mesh files read as authored: Wavefront OBJ and PLY (ascii and binary).

trimesh triangulates OBJ and PLY faces on load; these readers keep every polygon (triangles,
quads and n-gons mixed), the face order and the vertex order, so the baked USD has the topology
of the source. Only positions and faces are read: OBJ texture coordinates, normals, groups,
objects, smoothing groups and materials are ignored (the USD output recomputes normals), and so
are PLY's other properties and elements.
"""

from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import SceneError

POLYGON_SUFFIXES = (".obj", ".ply")

MeshArrays = tuple[np.ndarray, np.ndarray, np.ndarray]  # points, face_vertex_counts, face_vertex_indices
PlyProperty = tuple[str, str, str | None]  # name, dtype, count dtype of a list (None: a scalar)


class MeshFileError(ValueError):
    """A malformed OBJ or PLY file; the message names the file and the line or element."""


def read_mesh_file(path: str | Path, key: str) -> MeshArrays:
    """(points (N, 3) float64, face_vertex_counts (F,) int32, face_vertex_indices int32) of an OBJ or PLY file.

    Raises SceneError (at ``key``, the file as the value) for an unreadable or empty file.
    """
    path = Path(path)
    try:
        reader = read_obj if path.suffix.lower() == ".obj" else read_ply
        points, counts, indices = reader(path)
    except MeshFileError as err:
        raise SceneError(f"cannot read mesh file: {err}", key=key, value=str(path)) from None
    except OSError as err:
        raise SceneError(f"cannot read mesh file: {err.strerror or err}", key=key, value=str(path)) from None
    if len(points) == 0 or len(counts) == 0:
        raise SceneError("the file holds no mesh (no vertices or faces)", key=key, value=str(path))
    return points, counts, indices


# -- OBJ ------------------------------------------------------------------------------------


def _obj_lines(text: str) -> Iterator[tuple[int, str, list[str]]]:
    """(line number, keyword, arguments) of the statements, comments stripped, ``\\`` continuations joined."""
    pending, first = "", None
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0]
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            first = first or number
            continue
        line, start = pending + line, first or number
        pending, first = "", None
        words = line.split()
        if words:
            yield start, words[0], words[1:]


def _obj_index(token: str, vertex_count: int, name: str, number: int) -> int:
    """A face corner ``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn`` as a 0-based vertex index."""
    try:
        i = int(token.split("/", 1)[0])
    except ValueError:
        raise MeshFileError(f"{name} line {number}: face corner {token!r} is not an integer index") from None
    if i > 0 and i <= vertex_count:
        return i - 1
    if i < 0 and -i <= vertex_count:  # relative: -1 is the last vertex defined so far
        return vertex_count + i
    raise MeshFileError(f"{name} line {number}: face index {i} is out of range "
                        f"({vertex_count} vertices defined before this line)")


def read_obj(path: str | Path) -> MeshArrays:
    """Positions (``v``) and polygons (``f``) of a Wavefront OBJ file, in file order."""
    path = Path(path)
    text = path.read_bytes().decode("utf-8-sig", errors="replace")  # a byte-order mark (Windows tools) is not text
    points: list[list[float]] = []
    counts: list[int] = []
    indices: list[int] = []
    for number, keyword, args in _obj_lines(text):
        if keyword == "v":
            try:
                xyz = [float(a) for a in args[:3]]
            except ValueError:
                raise MeshFileError(f"{path.name} line {number}: vertex coordinates {' '.join(args[:3])!r} "
                                    "are not numbers") from None
            if len(xyz) < 3:
                raise MeshFileError(f"{path.name} line {number}: a vertex needs x y z, got {len(xyz)} values")
            points.append(xyz)
        elif keyword == "f":
            if len(args) < 3:
                raise MeshFileError(f"{path.name} line {number}: a face needs at least 3 corners, got {len(args)}")
            indices.extend(_obj_index(a, len(points), path.name, number) for a in args)
            counts.append(len(args))
        # vt, vn, vp, g, o, s, usemtl, mtllib, l, p and free-form statements carry no polygons: ignored.
    return (np.asarray(points, dtype=np.float64).reshape(-1, 3), np.asarray(counts, dtype=np.int32),
            np.asarray(indices, dtype=np.int32))


# -- PLY ------------------------------------------------------------------------------------

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
FACE_LISTS = ("vertex_indices", "vertex_index")


def _ply_type(name: str, where: str) -> str:
    if name not in PLY_TYPES:
        raise MeshFileError(f"{where}: unknown property type {name!r} (allowed: {', '.join(PLY_TYPES)})")
    return PLY_TYPES[name]


def _ply_header(data: bytes, name: str) -> tuple[str, list[tuple[str, int, list[PlyProperty]]], int]:
    """(format, [(element, count, [(property, dtype, count dtype or None)])], body offset)."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshFileError(f"{name}: not a PLY file (no 'ply' magic line or no 'end_header')")
    newline = data.find(b"\n", end)
    body = len(data) if newline < 0 else newline + 1
    fmt: str | None = None
    elements: list[tuple[str, int, list[PlyProperty]]] = []
    for number, line in enumerate(data[:end].decode("ascii", errors="replace").splitlines(), start=1):
        words = line.split()
        where = f"{name} header line {number}"
        if not words or words[0] in ("ply", "comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise MeshFileError(f"{where}: unknown format {' '.join(words[1:])!r} "
                                    "(allowed: ascii, binary_little_endian, binary_big_endian)")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise MeshFileError(f"{where}: expected 'element <name> <count>', got {line.strip()!r}")
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            if not elements:
                raise MeshFileError(f"{where}: a property before any element")
            if len(words) == 5 and words[1] == "list":
                elements[-1][2].append((words[4], _ply_type(words[3], where), _ply_type(words[2], where)))
            elif len(words) == 3:
                elements[-1][2].append((words[2], _ply_type(words[1], where), None))
            else:
                raise MeshFileError(f"{where}: expected 'property <type> <name>' or "
                                    f"'property list <count type> <item type> <name>', got {line.strip()!r}")
        else:
            raise MeshFileError(f"{where}: unknown header keyword {words[0]!r}")
    if fmt is None:
        raise MeshFileError(f"{name}: the header has no 'format' line")
    return fmt, elements, body


class _AsciiBody:
    """Element rows of an ascii PLY body: one line per element, tokens parsed per property."""

    def __init__(self, data: bytes, offset: int, name: str) -> None:
        self.lines = data[offset:].decode("ascii", errors="replace").splitlines()
        self.line = 0
        self.name = name

    def rows(self, element: str, count: int, props: list[PlyProperty]) -> Iterator[list[Any]]:
        for k in range(count):
            while self.line < len(self.lines) and not self.lines[self.line].strip():
                self.line += 1
            if self.line >= len(self.lines):
                raise MeshFileError(f"{self.name}: the file ends in {element} {k} of {count}")
            tokens, t = self.lines[self.line].split(), 0
            row: list[Any] = []
            self.line += 1
            try:
                for _, dtype, count_dtype in props:
                    if count_dtype is None:
                        row.append(float(tokens[t]) if dtype[0] == "f" else int(tokens[t]))
                        t += 1
                    else:
                        n = int(tokens[t])
                        row.append([int(v) for v in tokens[t + 1:t + 1 + n]])
                        if len(row[-1]) != n:
                            raise IndexError
                        t += 1 + n
            except (IndexError, ValueError):
                raise MeshFileError(f"{self.name}: {element} {k} (body line {self.line}) does not match "
                                    "the header's properties") from None
            yield row


class _BinaryBody:
    """Element rows of a binary PLY body; all-scalar elements and uniform lists read in one piece."""

    def __init__(self, data: bytes, offset: int, name: str, byteorder: Literal["<", ">"]) -> None:
        self.data, self.offset, self.name, self.order = data, offset, name, byteorder

    def _take(self, dtype: str, count: int, element: str, k: int) -> np.ndarray:
        typed = np.dtype(dtype).newbyteorder(self.order)
        size = typed.itemsize * count
        if self.offset + size > len(self.data):
            raise MeshFileError(f"{self.name}: the file ends in {element} {k}")
        out = np.frombuffer(self.data, dtype=typed, count=count, offset=self.offset)
        self.offset += size
        return out

    def table(self, element: str, count: int, props: list[PlyProperty]) -> np.ndarray | None:
        """A structured array of the element when every row has the same byte layout, else None."""
        fields: list[Any] = []
        for prop, dtype, count_dtype in props:
            if count_dtype is None:
                fields.append((prop, np.dtype(dtype).newbyteorder(self.order)))
                continue
            if count == 0:
                return None
            head = np.dtype(fields)
            start = self.offset + head.itemsize
            if start + np.dtype(count_dtype).itemsize > len(self.data):
                return None
            n = int(np.frombuffer(self.data, np.dtype(count_dtype).newbyteorder(self.order), 1, start)[0])
            fields.append((prop + ".count", np.dtype(count_dtype).newbyteorder(self.order)))
            fields.append((prop, np.dtype(dtype).newbyteorder(self.order), (n,)))
        layout = np.dtype(fields)
        if self.offset + layout.itemsize * count > len(self.data):
            return None
        rows = np.frombuffer(self.data, dtype=layout, count=count, offset=self.offset)
        for prop, _, count_dtype in props:
            if count_dtype is not None and not np.all(rows[prop + ".count"] == layout[prop].shape[0]):
                return None  # lists of several lengths: read row by row
        self.offset += layout.itemsize * count
        return rows

    def rows(self, element: str, count: int, props: list[PlyProperty]) -> Iterator[list[Any]]:
        for k in range(count):
            row = []
            for _, dtype, count_dtype in props:
                if count_dtype is None:
                    row.append(self._take(dtype, 1, element, k)[0])
                else:
                    n = int(self._take(count_dtype, 1, element, k)[0])
                    row.append(self._take(dtype, n, element, k))
            yield row


def _element_columns(body: _AsciiBody | _BinaryBody, element: str, count: int, props: list[PlyProperty],
                     name: str) -> dict[str, Any]:
    """{property: values} of one element: scalars as arrays, lists as (counts, flat items)."""
    rows = body.table(element, count, props) if isinstance(body, _BinaryBody) else None
    out: dict[str, Any] = {}
    if rows is not None:
        for prop, _, count_dtype in props:
            if count_dtype is None:
                out[prop] = np.asarray(rows[prop])
            else:
                items = np.asarray(rows[prop]).reshape(count, -1)
                out[prop] = (np.full(count, items.shape[1], dtype=np.int64), items.ravel().astype(np.int64))
        return out
    columns: list[list[Any]] = [[] for _ in props]
    for row in body.rows(element, count, props):
        for c, value in zip(columns, row):
            c.append(value)
    for (prop, _, count_dtype), values in zip(props, columns):
        if count_dtype is None:
            out[prop] = np.asarray(values, dtype=np.float64)
        else:
            lengths = np.array([len(v) for v in values], dtype=np.int64)
            flat = np.concatenate([np.asarray(v, dtype=np.int64) for v in values]) if values else np.zeros(0, np.int64)
            out[prop] = (lengths, flat)
    return out


def read_ply(path: str | Path) -> MeshArrays:

    """Vertex positions (x, y, z) and face polygons (``vertex_indices``) of a PLY file, in file order."""
    path = Path(path)
    data = path.read_bytes()
    fmt, elements, offset = _ply_header(data, path.name)
    body: _AsciiBody | _BinaryBody
    if fmt == "ascii":
        body = _AsciiBody(data, offset, path.name)
    else:
        body = _BinaryBody(data, offset, path.name, "<" if fmt == "binary_little_endian" else ">")
    points: np.ndarray | None = None
    counts: np.ndarray | None = None
    indices: np.ndarray | None = None
    for element, count, props in elements:
        names = [p[0] for p in props]
        columns = _element_columns(body, element, count, props, path.name)
        if element == "vertex":
            missing = [c for c in "xyz" if c not in names]
            if missing:
                raise MeshFileError(f"{path.name}: the vertex element has no {', '.join(missing)} property")
            points = np.stack([np.asarray(columns[c], dtype=np.float64) for c in "xyz"], axis=1)
        elif element == "face":
            prop = next((p for p in FACE_LISTS if p in names), None)
            if prop is None or not isinstance(columns[prop], tuple):
                raise MeshFileError(f"{path.name}: the face element has no vertex_indices list property")
            counts, indices = columns[prop]
    if points is None:
        raise MeshFileError(f"{path.name}: no vertex element")
    if counts is None or indices is None:  # no face element (both are set together)
        counts, indices = np.zeros(0, np.int64), np.zeros(0, np.int64)
    problem = topology_problem(len(points), counts, indices)
    if problem is not None:
        raise MeshFileError(f"{path.name}: {problem[0]} (allowed: {problem[1]})")
    return points, counts.astype(np.int32), indices.astype(np.int32)


def topology_problem(vertex_count: int, counts: np.ndarray, indices: np.ndarray) -> tuple[str, str] | None:
    """(what is wrong, what is allowed) of faces that would be indexed out of bounds downstream (by
    the kernels' one-rings, the renderer, any USD reader of the output): a face of fewer than 3
    corners, face vertex counts that do not add up to the indices, an index outside the points;
    None if there is nothing wrong."""
    small = np.nonzero(counts < 3)[0]
    if len(small):
        return f"face {small[0]} has {counts[small[0]]} vertices", "faces of at least 3 vertices"
    total = int(np.asarray(counts, np.int64).sum())
    if total != len(indices):
        return (f"the face vertex counts add up to {total} but there are {len(indices)} face vertex indices",
                "as many indices as the counts add up to")
    bad = np.nonzero((indices < 0) | (indices >= vertex_count))[0]
    if len(bad):
        face = int(np.searchsorted(np.cumsum(counts), bad[0], side="right"))
        return (f"face {face} has vertex index {indices[bad[0]]}, out of range",
                f"0 … {vertex_count - 1} ({vertex_count} points)")
    return None
