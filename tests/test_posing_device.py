"""The device kernels of animated input, on every device: the one-ring posing (kernels/posing.py)
against the float64 NumPy construction (scene/one_ring.py), and the soft displacement limit."""

import numpy as np
import warp as wp

from warp_kelvin.kernels import launch_add_soft_limited
from warp_kelvin.kernels.posing import launch_pose
from warp_kelvin.scene.meshes import fan_triangles
from warp_kelvin.scene.one_ring import OneRings
from warp_kelvin.scene.primitives import PRIMITIVES


def test_posing_kernel_matches_numpy(device):
    builder, _ = PRIMITIVES["uv-sphere"]  # NumPy only (the icosphere needs trimesh)
    rest, counts, indices = builder(radius=0.5, resolution=(24, 12))
    rings = OneRings(rest, counts, indices, fan_triangles(counts, indices))
    rng = np.random.default_rng(3)
    n = len(rest)
    theta = 0.7
    Q = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    posed = rest @ Q.T + 0.2 * np.sin(3 * rest) + [0.3, 0.1, -0.2]  # rotated and bent: not rigid
    simulated = np.concatenate([rest + 0.02 * rng.normal(size=(n, 3)), np.repeat(rest, 6, axis=0)
                                + 1e-3 * rng.normal(size=(6 * n, 3))])
    R = rings.rotations(posed)
    expected = posed + np.einsum("nij,nj->ni", R, simulated[:n] - rest)
    probe_rest = np.repeat(rest, 6, axis=0)
    expected_probes = np.repeat(posed, 6, axis=0) + np.einsum("nij,nj->ni", np.repeat(R, 6, axis=0),
                                                              simulated[n:] - probe_rest)
    for dtype in (wp.vec3d, wp.vec3f):
        sim = wp.array(simulated, dtype=dtype, device=device)
        out = wp.zeros_like(sim)
        launch_pose(rings.device_topology(device), wp.array(posed, dtype=wp.vec3d, device=device), sim, 0, out,
                    probes=n, device=device)
        got = out.numpy().astype(np.float64)
        tolerance = 1e-12 if dtype == wp.vec3d else 2e-7
        assert np.abs(got[:n] - expected).max() <= tolerance * np.abs(expected).max()
        assert np.abs(got[n:] - expected_probes).max() <= tolerance * np.abs(expected).max()


def test_soft_limit(device):
    u = np.array([[0.0, 0.0, 0.0], [1e-9, 0, 0], [0.01, 0.0, 0.0], [0.0, 0.3, 0.4], [5.0, 0.0, 0.0]])
    base = np.ones((5, 3))
    for dtype in (wp.vec3d, wp.vec3f):
        out = wp.zeros(5, dtype=dtype, device=device)
        launch_add_soft_limited(wp.array(base, dtype=dtype, device=device), wp.array(u, dtype=dtype, device=device),
                                0.1, out, device=device)
        n = np.linalg.norm(u, axis=1, keepdims=True)
        expected = base + np.where(n > 1e-7, u * 0.1 * np.tanh(n / 0.1) / np.where(n > 0, n, 1.0), u)
        assert np.abs(out.numpy() - expected).max() <= (1e-15 if dtype == wp.vec3d else 1e-7)
