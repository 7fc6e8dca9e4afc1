"""Local frames of a mesh from its one-rings: each vertex's deformation gradient between two poses,
its rotation (polar decomposition) and its volume ratio (determinant).

The deformation gradient of vertex i is the least-squares F_i = C_i G_i⁻¹ that takes the rest
one-ring edges e = X_j − X_i to the posed ones: C_i = Σ e′ eᵀ, G_i = Σ e eᵀ over the neighbours j,
plus the vertex normal as one more edge (n ℓ ↦ n′ ℓ′, each scaled by the pose's mean edge length
at the vertex), so that a flat one-ring still has a full-rank G_i. A rigid motion gives F_i = R
and a uniform scale s gives F_i = s R exactly; the rotation is the polar factor of F_i (SVD,
reflections removed). Everything is float64 NumPy.
"""

from typing import Any

import numpy as np


def _normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, float64 (zero where a vertex has no face)."""
    p = points[triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    out = np.zeros_like(points)
    for k in range(3):
        for c in range(3):
            out[:, c] += np.bincount(triangles[:, k], weights=n[:, c], minlength=len(points))
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(length > 0.0, length, 1.0)


def polar_rotations(F: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations R of the polar decompositions F = R S (det R = +1)."""
    U, _, Vt = np.linalg.svd(F)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0.0] = 1.0
    U[:, :, 2] *= d[:, None]
    return U @ Vt


class OneRings:
    """The one-ring structure of one mesh at its rest pose.

    Args:
        rest: (n, 3) rest points.
        counts, indices: the polygon topology (face vertex counts and indices).
        triangles: (T, 3) a triangulation of the faces (for the normals).
    """

    def __init__(self, rest: np.ndarray, counts: np.ndarray, indices: np.ndarray, triangles: np.ndarray) -> None:
        self.rest = np.asarray(rest, dtype=np.float64)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        n = len(self.rest)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        counts = np.asarray(counts, dtype=np.int64)
        indices = np.asarray(indices, dtype=np.int64)
        following = np.arange(len(indices)) + 1
        ends = np.repeat(starts + counts, counts)
        following[following == ends] = np.repeat(starts, counts)[following == ends]
        edges = np.stack([indices, indices[following]], axis=1)
        edges = np.unique(np.sort(edges, axis=1), axis=0)
        edges = edges[edges[:, 0] != edges[:, 1]]
        self.source = np.concatenate([edges[:, 0], edges[:, 1]])  # directed: i -> j both ways
        self.target = np.concatenate([edges[:, 1], edges[:, 0]])
        self.count = n
        e = self.rest[self.target] - self.rest[self.source]
        degree = np.bincount(self.source, minlength=n)
        mean = np.bincount(self.source, weights=np.linalg.norm(e, axis=1), minlength=n) / np.maximum(degree, 1)
        self.scale = np.where(degree > 0, mean, 1.0)
        self.isolated = degree == 0
        normals = _normals(self.rest, self.triangles) * self.scale[:, None]
        self._rest_normals = normals
        G = self._outer_sum(e, e) + normals[:, :, None] * normals[:, None, :]
        G[self.isolated] = np.eye(3)
        self._G_inverse = np.linalg.pinv(G)

    def device_topology(self, device: Any) -> tuple:
        """What ``warp_kelvin.kernels.posing.launch_pose`` reads, on ``device`` (uploaded once):
        the one-rings as CSR (offsets, neighbours), the rest pose, scales, scaled rest normals, G⁻¹,
        the triangles, and scratch arrays for the posed normals and the rotations."""
        import warp as wp

        order = np.lexsort((self.target, self.source))
        offsets = np.concatenate([[0], np.cumsum(np.bincount(self.source, minlength=self.count))]).astype(np.int32)
        return (wp.array(offsets, dtype=wp.int32, device=device),
                wp.array(self.target[order].astype(np.int32), dtype=wp.int32, device=device),
                wp.array(self.rest, dtype=wp.vec3d, device=device),
                wp.array(self.scale, dtype=wp.float64, device=device),
                wp.array(self._rest_normals, dtype=wp.vec3d, device=device),
                wp.array(self._G_inverse, dtype=wp.mat33d, device=device),
                wp.array(self.triangles.astype(np.int32), dtype=wp.vec3i, device=device),
                wp.zeros(self.count, dtype=wp.vec3d, device=device),
                wp.zeros(self.count, dtype=wp.mat33d, device=device))

    def _scale_of(self, e: np.ndarray) -> np.ndarray:
        """(n,) each vertex's mean edge length in a pose (its directed edges ``e``; 1 when isolated)."""
        degree = np.bincount(self.source, minlength=self.count)
        mean = np.bincount(self.source, weights=np.linalg.norm(e, axis=1), minlength=self.count) / np.maximum(degree, 1)
        return np.where(degree > 0, mean, 1.0)

    def _outer_sum(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(n, 3, 3) Σ over each vertex's directed edges of a bᵀ."""
        out = np.empty((self.count, 3, 3))
        for r in range(3):
            for c in range(3):
                out[:, r, c] = np.bincount(self.source, weights=a[:, r] * b[:, c], minlength=self.count)
        return out

    def gradients(self, posed: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """(n, 3, 3) deformation gradients from the rest pose (or from ``reference``, a pose of the
        same mesh) to ``posed``."""
        posed = np.asarray(posed, dtype=np.float64)
        if reference is None:
            e_ref, n_ref, G_inverse = self.rest[self.target] - self.rest[self.source], self._rest_normals, \
                self._G_inverse
        else:
            reference = np.asarray(reference, dtype=np.float64)
            e_ref = reference[self.target] - reference[self.source]
            n_ref = _normals(reference, self.triangles) * self._scale_of(e_ref)[:, None]
            G = self._outer_sum(e_ref, e_ref) + n_ref[:, :, None] * n_ref[:, None, :]
            G[self.isolated] = np.eye(3)
            G_inverse = np.linalg.pinv(G)
        e = posed[self.target] - posed[self.source]
        normals = _normals(posed, self.triangles) * self._scale_of(e)[:, None]
        C = self._outer_sum(e, e_ref) + normals[:, :, None] * n_ref[:, None, :]
        F = C @ G_inverse
        F[self.isolated] = np.eye(3)
        return F

    def rotations(self, posed: np.ndarray) -> np.ndarray:
        """(n, 3, 3) each vertex's rotation from the rest pose to ``posed`` (column vectors: x′ = R x)."""
        return polar_rotations(self.gradients(posed))

    def volume_ratios(self, posed: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """(n,) det F: the local volume of ``posed`` over that of the rest pose (or ``reference``)."""
        return np.linalg.det(self.gradients(posed, reference))
