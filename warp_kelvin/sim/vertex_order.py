"""A spatially coherent order of the vertices, in which CUDA's dynamic lane kernels take them.

A block of the dynamic lanes evaluates a wave's series when one of its vertices is inside the
series radius and the direct forms when one is outside, and on CUDA a warp pays for what any of its
vertices takes. In random vertex order most warps near a brush centre take both; taken along a
Morton curve, a warp's vertices are neighbours and most warps take one. The order changes which
thread computes a vertex, not what it computes: a result differs only in its last bits (the two
lanes of a CUDA block round an affine's field differently: the compiler's multiply-adds).
"""

import numpy as np

BITS = 10  # per axis: 2^30 cells over the points' bounding box


def _spread(v: np.ndarray) -> np.ndarray:
    """The low BITS bits of v with two zero bits after each (v's bit k at bit 3k)."""
    v = v & np.uint64(0x3FF)
    for shift, mask in ((16, 0x30000FF), (8, 0x300F00F), (4, 0x30C30C3), (2, 0x9249249)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def morton_order(points: np.ndarray) -> np.ndarray:
    """The vertices' indices (int32) sorted along a Morton curve over the bounding box of the
    finite ``points`` ((N, 3)); a non-finite point is placed at the box's low corner."""
    x = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    finite = np.isfinite(x).all(axis=1)
    if not finite.any():
        return np.arange(len(x), dtype=np.int32)
    lo, hi = x[finite].min(axis=0), x[finite].max(axis=0)
    scale = np.where(hi > lo, ((1 << BITS) - 1) / np.where(hi > lo, hi - lo, 1.0), 0.0)
    q = np.zeros((len(x), 3), dtype=np.uint64)
    q[finite] = np.clip((x[finite] - lo) * scale, 0, (1 << BITS) - 1).astype(np.uint64)
    code = _spread(q[:, 0]) | (_spread(q[:, 1]) << np.uint64(1)) | (_spread(q[:, 2]) << np.uint64(2))
    return np.argsort(code, kind="stable").astype(np.int32)
