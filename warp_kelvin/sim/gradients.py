"""Gradients of a bake with respect to brush parameters: differentiable static Kelvinlets on a tape.

``BrushArrays`` holds the parameters of B static Kelvinlets (raw loads, fixed centres) as float64
Warp arrays with ``requires_grad``; ``DifferentiableBake`` integrates points through their
generators (t from 0 to 1, ``steps`` Euler or RK4 steps, duration-1 events: what ``wk.integrate``
and a bake do for events on [0, 1)) and runs the backward pass with ``wp.Tape``, checkpointed:
the forward pass keeps every ``checkpoint_every``-th state only, and the backward pass recomputes
each segment's states from its checkpoint under a fresh tape.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
import warp as wp

from warp_kelvin.kernels.differentiable import FitFamily, launch_field, launch_step

from ..brushes.calibration import affine_force_matrix, scale_ladder
from ..brushes.kelvinlet import (
    KelvinletAffine,
    KelvinletBrush,
    KelvinletGrab,
    KelvinletPinch,
    KelvinletScale,
    KelvinletTwist,
)
from ..errors import SceneError
from ..material import Material

FAMILY_CLASSES: dict[FitFamily, type[KelvinletBrush]] = {
    FitFamily.GRAB: KelvinletGrab,
    FitFamily.TWIST: KelvinletTwist,
    FitFamily.SCALE: KelvinletScale,
    FitFamily.PINCH: KelvinletPinch,
    FitFamily.AFFINE: KelvinletAffine,
}
FAMILY_NAMES = {f: f.name.lower() for f in FitFamily}
INTEGRATORS = ("euler", "rk4")


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass
class BrushGeometry:
    """One static Kelvinlet as plain float64 numbers (raw load, fixed centre).

    Attributes:
        family: a ``FitFamily``.
        center: (3,) scene units.
        radius: ε > 0.
        load: grab: f (3,); twist: q (3,); scale: s (a float); pinch, affine: the force matrix (3, 3).
        scales: 1, 2 or 3; scale_ratio: > 1 (the compound ladder).
    """

    family: FitFamily
    center: np.ndarray
    radius: float
    load: np.ndarray | float | None  # None: not set yet
    scales: int = 1
    scale_ratio: float = 1.1

    @classmethod
    def from_brush(cls, brush: Any, material: Material) -> Self:
        """A static Kelvinlet brush (raw load, or a calibrated twist, scale, pinch or affine) as geometry; any
        other brush raises SceneError (hence ``Any``)."""
        family = next((f for f, c in FAMILY_CLASSES.items() if type(brush) is c), None)
        if family is None:
            raise SceneError("only static Kelvinlets (grab, twist, scale, pinch, affine) are differentiable",
                             key="brushes", value=type(brush).__name__)
        if brush.center is None or brush.pinned or getattr(brush, "kernel", "regularized") != "regularized":
            raise SceneError("a differentiable brush needs a fixed center, no pins and the regularized kernel",
                             key="brushes", value=brush.name or brush.type)
        if family is FitFamily.GRAB and brush.force is None:
            raise SceneError("a grab's displacement is a moving stroke: give the raw force to differentiate it",
                             key="force", value=None)
        kind, load = brush._load(time=brush.start)
        if family is not FitFamily.GRAB and kind == "gradient":
            eps, weights = brush._ladder()
            load = affine_force_matrix(load, material.a, material.b, eps, weights)
        F = np.asarray(load, dtype=np.float64)
        loads: dict[FitFamily, Callable[[], np.ndarray | float]] = {
            FitFamily.GRAB: lambda: F, FitFamily.TWIST: lambda: 0.5 * np.array(
                [F[2, 1] - F[1, 2], F[0, 2] - F[2, 0], F[1, 0] - F[0, 1]]),
            FitFamily.SCALE: lambda: float(np.trace(F)) / 3.0, FitFamily.PINCH: lambda: F,
            FitFamily.AFFINE: lambda: F}
        return cls(family, np.asarray(brush.center, np.float64), float(brush.radius), loads[family](), brush.scales,
                   float(brush.scale_ratio))

    def to_brush(self, *, name: str | None = None) -> KelvinletBrush:
        """The equivalent scene brush: raw load, fixed centre, start 0, duration 1."""
        keys: dict[str, Any] = dict(center=tuple(map(float, self.center)), radius=float(self.radius),
                                    scales=int(self.scales), scale_ratio=float(self.scale_ratio), name=name, start=0.0,
                                    duration=1.0)
        load: Any = self.load  # an array or, for scale, a float
        matrix = lambda: tuple(tuple(map(float, row)) for row in np.asarray(load))  # noqa: E731
        extra: dict[FitFamily, Callable[[], dict[str, Any]]] = {
            FitFamily.GRAB: lambda: {"force": tuple(map(float, load))},
            FitFamily.TWIST: lambda: {"torque": tuple(map(float, load))},
            FitFamily.SCALE: lambda: {"strength": float(load)},
            FitFamily.PINCH: lambda: {"force_matrix": matrix()},
            FitFamily.AFFINE: lambda: {"force_matrix": matrix()}}
        return FAMILY_CLASSES[self.family](**keys, **extra[self.family]())


class BrushArrays:
    """Differentiable device arrays of B brushes, (R, B) each (R = 1 shared, or one row per vertex).

    Attributes:
        center, radius, vector (f or q), scalar (s), matrix (P or F): float64 arrays with gradients.
        a, b: (1,) float64 arrays with gradients, a = 1/(4πμ), b = a/(4(1−ν)).
    """

    def __init__(self, brushes: Sequence[BrushGeometry], material: Material, *, replicas: int = 1,
                 device: "str | wp.Device" = "cpu") -> None:
        self.device = device
        self.replicas = replicas
        B = len(brushes)
        center = np.zeros((B, 3))
        radius = np.zeros(B)
        vector = np.zeros((B, 3))
        scalar = np.zeros(B)
        matrix = np.zeros((B, 3, 3))
        ladders, weights = np.zeros((B, 3)), np.zeros((B, 3))
        for k, g in enumerate(brushes):
            center[k], radius[k] = g.center, g.radius
            if g.family in (FitFamily.GRAB, FitFamily.TWIST):
                vector[k] = g.load
            elif g.family is FitFamily.SCALE:
                scalar[k] = g.load
            else:
                matrix[k] = g.load
            eps, w = scale_ladder(1.0, g.scales, g.scale_ratio)
            ladders[k], weights[k] = eps, w
        rows = lambda x: np.ascontiguousarray(np.broadcast_to(x, (replicas,) + x.shape))  # noqa: E731
        grad = dict(device=device, requires_grad=True)
        self.families = wp.array(np.array([int(g.family) for g in brushes], np.int32), dtype=int, device=device)
        self.scale_counts = wp.array(np.array([g.scales for g in brushes], np.int32), dtype=int, device=device)
        self.ladders = wp.array(ladders, dtype=wp.vec3d, device=device)
        self.weights = wp.array(weights, dtype=wp.vec3d, device=device)
        self.center = wp.array(rows(center), dtype=wp.vec3d, **grad)
        self.radius = wp.array(rows(radius), dtype=wp.float64, **grad)
        self.vector = wp.array(rows(vector), dtype=wp.vec3d, **grad)
        self.scalar = wp.array(rows(scalar), dtype=wp.float64, **grad)
        self.matrix = wp.array(rows(matrix), dtype=wp.mat33d, **grad)
        self.a = wp.array([material.a], dtype=wp.float64, **grad)
        self.b = wp.array([material.b], dtype=wp.float64, **grad)

    def inputs(self) -> list[Any]:
        """The kernels' parameter arguments, in order."""
        return [int(self.replicas > 1), self.families, self.scale_counts, self.ladders, self.weights, self.center,
                self.radius, self.vector, self.scalar, self.matrix, self.a, self.b]

    def differentiable(self) -> dict[str, wp.array]:
        """name -> array for every parameter that has a gradient."""
        return {"center": self.center, "radius": self.radius, "vector": self.vector, "scalar": self.scalar,
                "matrix": self.matrix, "a": self.a, "b": self.b}

    def gradients(self) -> dict[str, np.ndarray]:
        """name -> NumPy copy of the accumulated gradient of every parameter."""
        return {k: v.grad.numpy().copy() for k, v in self.differentiable().items()}

    def zero_gradients(self) -> None:
        for v in self.differentiable().values():
            v.grad.zero_()


class DifferentiableBake:
    """Points moved by static Kelvinlets from t = 0 to 1 in ``steps`` steps, with a checkpointed backward pass.

    Args:
        params: ``BrushArrays`` (R = 1, or R = the number of points).
        points: (N, 3) float64 rest positions.
        integrator: ``euler`` or ``rk4``; ``steps`` ≥ 1.
        checkpoint_every: states kept by the forward pass (every k-th); the backward pass recomputes the rest.
    """

    def __init__(self, params: BrushArrays, points: np.ndarray, *, integrator: str = "rk4", steps: int = 4,
                 checkpoint_every: int = 8) -> None:
        if integrator not in INTEGRATORS:
            raise SceneError("unknown integrator", key="integrator", value=integrator, allowed=", ".join(INTEGRATORS))
        self.params, self.device = params, params.device
        self.integrator, self.steps = integrator, int(steps)
        self.every = max(1, int(checkpoint_every))
        self.h = 1.0 / self.steps
        self.rest = wp.array(np.ascontiguousarray(points, np.float64), dtype=wp.vec3d, device=self.device)
        self.checkpoints: dict[int, wp.array] = {}

    def field(self) -> wp.array:
        """The static field Σ u_k at the rest points, (N, 3) (differentiable: call it under a tape)."""
        out = wp.zeros_like(self.rest, requires_grad=True)
        launch_field(self.rest, self.params, out, device=self.device)
        return out

    def forward(self) -> wp.array:
        """Final positions (N, 3) as a Warp array; keeps the checkpoints for ``backward``."""
        x = wp.clone(self.rest)
        scratch = wp.empty_like(x)
        self.checkpoints = {0: wp.clone(x)}
        for k in range(self.steps):
            launch_step(self.integrator, x, self.h, self.params, scratch, device=self.device)
            x, scratch = scratch, x
            if (k + 1) % self.every == 0 and k + 1 < self.steps:
                self.checkpoints[k + 1] = wp.clone(x)
        return x

    def backward(self, adjoint: np.ndarray | wp.array) -> np.ndarray:
        """Add d(⟨adjoint, x_final⟩)/dθ to the parameters' gradients; returns the gradient at the rest points.

        ``adjoint``: (N, 3) NumPy or Warp float64. Call ``forward`` first.
        """
        adj = wp.array(np.asarray(adjoint.numpy() if isinstance(adjoint, wp.array) else adjoint, np.float64),
                       dtype=wp.vec3d, device=self.device)
        for start in sorted(self.checkpoints, reverse=True):
            stop = min(self.steps, start + self.every)
            states = [wp.clone(self.checkpoints[start], requires_grad=True)]
            tape = wp.Tape()
            with tape:
                for _ in range(start, stop):
                    states.append(wp.zeros_like(states[0], requires_grad=True))
                    launch_step(self.integrator, states[-2], self.h, self.params, states[-1], device=self.device)
            tape.backward(grads={states[-1]: adj})
            adj = wp.clone(states[0].grad)
        return adj.numpy()
