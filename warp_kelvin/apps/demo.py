"""A small built-in demo: twist a bar with Euler and RK4 and compare their volume change."""

import math
import time
from collections.abc import Callable

import numpy as np

from ..brushes import Brush, KelvinletGrab, KelvinletTwist
from ..material import Material
from ..sim.simulator import integrate


def bar_points(n: int = 24) -> np.ndarray:
    """A 1 × 0.25 × 0.25 bar of n × n/4 × n/4 grid points, centred at the origin."""
    xs = np.linspace(-0.5, 0.5, n)
    ys = np.linspace(-0.125, 0.125, max(2, n // 4))
    return np.stack(np.meshgrid(xs, ys, ys, indexing="ij"), axis=-1).reshape(-1, 3)


def centre_volume_change(brush: Brush, material: Material, *, integrator: str, steps: int, h: float = 1e-5) -> float:
    """det of the flow map's Jacobian at the brush centre (1: volume kept)."""
    c = np.asarray(brush.center)
    pts = np.array([c + s * h * e for e in np.eye(3) for s in (1, -1)])
    out = integrate(brush, pts, material=material, steps=steps, integrator=integrator)
    J = np.stack([(out[2 * j] - out[2 * j + 1]) / (2 * h) for j in range(3)], axis=1)
    return float(np.linalg.det(J))


def run(out: Callable[[str], object] = print) -> None:
    material = Material(shear_modulus=1.0, poisson_ratio=0.5)
    twist = KelvinletTwist(center=(0.25, 0, 0), radius=0.2, scales=2, axis=(1, 0, 0), angle=math.pi / 4)
    grab = KelvinletGrab(center=(-0.5, 0, 0), radius=0.15, scales=3, displacement=(0, 0.2, 0), start=1.0)
    pts = bar_points()
    t0 = time.perf_counter()
    moved = integrate([twist, grab], pts, material=material, steps=48, precision="float32")
    seconds = time.perf_counter() - t0
    out(f"warp-kelvin demo: {len(pts)} vertices, 2 brushes (45° twist, tri-scale drag), RK4, 48 steps "
        f"in {seconds:.2f} s (first kernel compile included)")
    out(f"  largest vertex travel: {np.linalg.norm(moved - pts, axis=1).max():.4f}")
    for integrator, steps in (("euler", 1), ("rk4", 1), ("rk4", 4)):
        det = centre_volume_change(twist, material, integrator=integrator, steps=steps)
        out(f"  twist centre volume ratio, {integrator:5s} × {steps}: {det:.6f}")
