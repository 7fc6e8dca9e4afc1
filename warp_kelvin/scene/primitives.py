"""Procedural meshes (``primitive = …`` in a ``[[mesh]]`` table), quads where the shape allows.

Each builder returns (points (N, 3) float64, face_vertex_counts (F,) int, face_vertex_indices
(Σ counts,) int), centred at the origin, Y up.
"""

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

MeshArrays = tuple[np.ndarray, np.ndarray, np.ndarray]  # points, face_vertex_counts, face_vertex_indices


def _quads(index: np.ndarray) -> np.ndarray:
    """Quads of a structured (nu+1, nv+1) index grid, counter-clockwise."""
    a = index[:-1, :-1].ravel()
    b = index[1:, :-1].ravel()
    c = index[1:, 1:].ravel()
    d = index[:-1, 1:].ravel()
    return np.stack([a, b, c, d], axis=1)


def _mesh(points: Any, faces: Sequence[Any]) -> MeshArrays:
    counts = np.array([len(f) for f in faces], dtype=np.int32)
    indices = np.concatenate([np.asarray(f, dtype=np.int32) for f in faces]) if faces else np.zeros(0, np.int32)
    return np.asarray(points, dtype=np.float64), counts, indices


def _from_rows(points: np.ndarray, rows: Sequence[np.ndarray]) -> MeshArrays:
    faces = [row for block in rows for row in block]
    return _mesh(points, faces)


def box(size: Sequence[float] = (1.0, 1.0, 1.0), resolution: Sequence[int] = (8, 8, 8)) -> MeshArrays:
    """Closed box surface of quads: ``resolution`` cells along x, y, z."""
    nx, ny, nz = resolution
    grid = np.stack(np.meshgrid(*(np.linspace(-s / 2, s / 2, n + 1) for s, n in zip(size, resolution)),
                                indexing="ij"), axis=-1)
    ix, iy, iz = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), np.arange(nz + 1), indexing="ij")
    surface = (ix == 0) | (ix == nx) | (iy == 0) | (iy == ny) | (iz == 0) | (iz == nz)
    index = -np.ones(surface.shape, dtype=np.int64)
    index[surface] = np.arange(surface.sum())
    points = grid[surface]
    faces = [
        _quads(index[0, :, :].T), _quads(index[nx, :, :]),  # −x, +x
        _quads(index[:, 0, :]), _quads(index[:, ny, :].T),  # −y, +y
        _quads(index[:, :, 0].T), _quads(index[:, :, nz]),  # −z, +z
    ]
    return _from_rows(points, faces)


def plane(size: Sequence[float] = (1.0, 1.0), resolution: Sequence[int] = (16, 16)) -> MeshArrays:
    """Open quad grid in the XZ plane, facing +Y."""
    nx, nz = resolution
    x, z = np.meshgrid(np.linspace(-size[0] / 2, size[0] / 2, nx + 1), np.linspace(-size[1] / 2, size[1] / 2, nz + 1),
                       indexing="ij")
    points = np.stack([x, np.zeros_like(x), z], axis=-1).reshape(-1, 3)
    index = np.arange(len(points)).reshape(nx + 1, nz + 1)
    return _from_rows(points, [_quads(index.T)])


def _revolve(rings: Sequence[tuple[float, float]], sections: int, *,
             closed_profile: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Points and quads of (radius, y) ``rings`` revolved about Y in ``sections`` segments.

    The surface wraps around the axis; with ``closed_profile`` it also wraps from the last ring
    back to the first (a torus).
    """
    phi = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    points = np.array([[r * np.cos(p), y, -r * np.sin(p)] for r, y in rings for p in phi])
    index = np.arange(len(points)).reshape(len(rings), sections)
    index = np.pad(index, ((0, 1 if closed_profile else 0), (0, 1)), mode="wrap")
    return points, _quads(index)


def cylinder(radius: float = 0.5, height: float = 1.0, resolution: Sequence[int] = (32, 16)) -> MeshArrays:
    """Closed cylinder along Y: ``resolution`` = (sections around, segments along); n-gon caps."""
    sections, segments = resolution
    rings = [(radius, y) for y in np.linspace(height / 2, -height / 2, segments + 1)]  # top to bottom: outward
    points, quads = _revolve(rings, sections)
    top = list(range(sections))
    bottom = list(range((segments + 1) * sections - 1, segments * sections - 1, -1))
    return _mesh(points, [*quads, bottom, top])


def uv_sphere(radius: float = 0.5, resolution: Sequence[int] = (32, 16)) -> MeshArrays:
    """UV sphere: ``resolution`` = (segments around, rings pole to pole); triangle fans at the poles."""
    sections, stacks = resolution
    theta = np.linspace(0, np.pi, stacks + 1)[1:-1]
    rings = [(radius * np.sin(t), radius * np.cos(t)) for t in theta]
    points, quads = _revolve(rings, sections)
    south, north = len(points), len(points) + 1
    points = np.vstack([points, [[0, -radius, 0], [0, radius, 0]]])
    last = (len(rings) - 1) * sections
    fans = [[north, j, (j + 1) % sections] for j in range(sections)]
    fans += [[south, last + (j + 1) % sections, last + j] for j in range(sections)]
    return _mesh(points, [*quads, *fans])


def torus(major_radius: float = 0.5, minor_radius: float = 0.2, resolution: Sequence[int] = (48, 16)) -> MeshArrays:
    """Torus about Y: ``resolution`` = (segments around the axis, around the tube)."""
    sections, tube = resolution
    psi = -np.linspace(0, 2 * np.pi, tube, endpoint=False)  # this winding faces outward
    rings = [(major_radius + minor_radius * np.cos(p), minor_radius * np.sin(p)) for p in psi]
    points, quads = _revolve(rings, sections, closed_profile=True)
    return _mesh(points, list(quads))


def icosphere(radius: float = 0.5, subdivisions: int = 3) -> MeshArrays:
    """Geodesic triangle sphere (trimesh)."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    faces = np.asarray(sphere.faces)
    return (np.asarray(sphere.vertices, dtype=np.float64), np.full(len(faces), 3, np.int32),
            faces.ravel().astype(np.int32))


# primitive -> (builder, {key: (default, kind)}); kind is "length", "vec2", "vec3", "res2", "res3", "count"
PRIMITIVES: dict[str, tuple[Callable[..., MeshArrays], dict[str, tuple[Any, str]]]] = {
    "box": (box, {"size": ((1.0, 1.0, 1.0), "vec3"), "resolution": ((8, 8, 8), "res3")}),
    "plane": (plane, {"size": ((1.0, 1.0), "vec2"), "resolution": ((16, 16), "res2")}),
    "cylinder": (cylinder, {"radius": (0.5, "length"), "height": (1.0, "length"), "resolution": ((32, 16), "res2")}),
    "uv-sphere": (uv_sphere, {"radius": (0.5, "length"), "resolution": ((32, 16), "res2")}),
    "torus": (torus, {"major_radius": (0.5, "length"), "minor_radius": (0.2, "length"),
                      "resolution": ((48, 16), "res2")}),

    "icosphere": (icosphere, {"radius": (0.5, "length"), "subdivisions": (3, "count")}),
}
