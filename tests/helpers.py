"""Shared helpers of the test suite."""

import zlib

import numpy as np


def relative_error(u, ref):
    """max_i ‖u_i − ref_i‖ / max_i ‖ref_i‖ (DESIGN.md's accuracy metric)."""
    u = np.asarray(u, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    return np.linalg.norm(u - ref, axis=1).max() / np.linalg.norm(ref, axis=1).max()


def random_points(rng, center, radius, n=200):
    """Points within three radii of the centre, the centre itself included."""
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = 3 * radius * rng.random(n) ** (1 / 3)
    pts = np.asarray(center) + directions * radii[:, None]
    pts[0] = center
    return pts


def seed(*parts):
    """A stable seed from test parameters (hash() is salted per process)."""
    return zlib.crc32(repr(parts).encode())
