"""Gradients of a bake with respect to brush parameters: differentiable static Kelvinlets on a tape.

``BrushArrays`` holds the parameters of B static Kelvinlets (raw loads, fixed centres) as float64
Warp arrays with ``requires_grad``; ``DifferentiableBake`` integrates points through their
generators (t from 0 to 1, ``steps`` Euler or RK4 steps, duration-1 events: what ``wk.integrate``
and a bake do for events on [0, 1)) and runs the backward pass with ``wp.Tape``, checkpointed:
the forward pass keeps every ``checkpoint_every``-th state only, and the backward pass recomputes
each segment's states from its checkpoint under a fresh tape.
"""

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Self, cast

import numpy as np
import warp as wp

from warp_kelvin.kernels.constants import Falloff, SharpKernel
from warp_kelvin.kernels.differentiable import (
    Calibration,
    FitFamily,
    SceneKind,
    launch_calibrate,
    launch_field,
    launch_scene_field,
    launch_scene_step,
    launch_step,
)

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

    def _step(self, k: int, x_in: wp.array, x_out: wp.array) -> None:
        """Step ``k`` (from t = k·h) of the integrator, x_in -> x_out."""
        launch_step(self.integrator, x_in, self.h, self.params, x_out, device=self.device)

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
            self._step(k, x, scratch)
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
                for k in range(start, stop):
                    states.append(wp.zeros_like(states[0], requires_grad=True))
                    self._step(k, states[-2], states[-1])
            tape.backward(grads={states[-1]: adj})
            adj = wp.clone(states[0].grad)
        return adj.numpy()


# -- Scene brushes: the parameters users write, differentiated through their calibration -----------------

# parameter array -> what it holds; a SceneBrush's ``keys`` names the brush field behind each one
SCENE_PARAMETERS = ("center", "radius", "outer", "vector", "scalar", "matrix")


@dataclass
class SceneBrush:
    """One static scene brush as the parameters of the differentiable scene kernels (float64).

    Attributes:
        kind: a ``SceneKind``; calibration: a ``Calibration`` (which parameters the brush gives); sub: its
            ``SharpKernel`` (sharp grabs) or ``Falloff`` (classic brushes).
        center, radius (ε, the classic R or the inner radius r_i), outer (r_o, vector fields), vector (3,),
            scalar, matrix (3, 3): the parameters, as the brush gives them.
        keys: parameter name -> the brush's field (``vector`` -> ``axis``, ``scalar`` -> ``angle`` …).
        scales, scale_ratio: the Kelvinlet compound; helper: a vector-field translation's frame vector.
        brush: the scene brush it was made from (``to_brush`` rebuilds it with new parameters).
    """

    kind: SceneKind
    calibration: Calibration
    sub: int
    center: np.ndarray
    radius: float
    keys: dict[str, str]
    brush: Any
    outer: float = 0.0
    vector: np.ndarray = field(default_factory=lambda: np.zeros(3))
    scalar: float = 0.0
    matrix: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    scales: int = 1
    scale_ratio: float = 1.1
    helper: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_brush(cls, brush: Any) -> Self:
        """A static scene brush with a fixed ``center`` (a drag stroke given by ``displacement``), start 0 and
        duration 1: Kelvinlets (regularized, compound or sharp; raw or calibrated loads; no pins), classic and
        vector-field brushes. Anything else raises SceneError (hence ``Any``)."""
        name = getattr(brush, "name", None) or getattr(brush, "type", type(brush).__name__)
        if getattr(brush, "dynamic", True) or brush.center is None or brush.path is not None:
            raise SceneError("a differentiable scene brush is static with a fixed center (no path, no anchor)",
                             key="brushes", value=name)
        if getattr(brush, "pinned", False):
            raise SceneError("pinned brushes are not differentiable", key="pins", value=name)
        if brush.start != 0.0 or brush.duration != 1.0:
            raise SceneError("a differentiable scene brush acts from t = 0 to 1 (start 0, duration 1)",
                             key="duration", value=(brush.start, brush.duration))
        spec = _scene_spec(brush)
        if spec is None:
            raise SceneError("not a differentiable scene brush", key="brushes", value=name)
        kind, calibration, sub, keys = spec
        g = cls(kind, calibration, sub, np.asarray(brush.center, np.float64), 0.0, keys, brush)
        for param, key in keys.items():
            value = getattr(brush, key)
            if param in ("radius", "outer", "scalar"):
                setattr(g, param, float(value))
            elif param != "center":
                setattr(g, param, np.asarray(value, np.float64))
        g.scales = int(getattr(brush, "scales", 1))
        g.scale_ratio = float(getattr(brush, "scale_ratio", 1.1))
        if kind is SceneKind.FIELD_TRANSLATE and np.linalg.norm(g.vector) > 0.0:
            n = g.vector / np.linalg.norm(g.vector)
            g.helper = np.eye(3)[int(np.argmin(np.abs(n)))]  # as the brush: constant away from ties
        return g

    def values(self) -> dict[str, np.ndarray]:
        """parameter name -> its current value (the parameters ``keys`` names)."""
        return {p: np.array(getattr(self, p), np.float64) for p in self.keys}

    def to_brush(self, **values: Any) -> Any:
        """The scene brush with the given parameters (name -> value) replaced, the others kept."""
        changes: dict[str, Any] = {}
        for param, value in values.items():
            v = np.asarray(value, np.float64)
            changes[self.keys[param]] = float(v) if v.ndim == 0 else (
                tuple(map(float, v)) if v.ndim == 1 else tuple(tuple(map(float, row)) for row in v))
        return dataclasses.replace(self.brush, **changes)


def _scene_spec(brush: Any) -> tuple[SceneKind, Calibration, int, dict[str, str]] | None:
    """(kind, calibration, sub, keys) of a scene brush, None for brushes without gradients."""
    from ..brushes.classic import ClassicBrush, ClassicGrab, ClassicScale, ClassicShear, ClassicTwist
    from ..brushes.vector_field import FieldRotate, FieldTranslate

    keys = {"center": "center", "radius": "radius"}
    t = type(brush)
    if t is KelvinletGrab:
        kernel = SharpKernel[brush.kernel.upper().replace("-", "_")]
        kind = SceneKind.KELVINLET_GRAB if kernel is SharpKernel.REGULARIZED else SceneKind.SHARP_GRAB
        if brush.force is not None:
            return kind, Calibration.FORCE, int(kernel), {**keys, "vector": "force"}
        return kind, Calibration.DISPLACEMENT, int(kernel), {**keys, "vector": "displacement"}
    if t in (KelvinletTwist, KelvinletScale, KelvinletPinch, KelvinletAffine):
        affine = SceneKind.KELVINLET_AFFINE
        if t is KelvinletTwist:
            if brush.torque is not None:
                return affine, Calibration.TORQUE, 0, {**keys, "vector": "torque"}
            return affine, Calibration.AXIS_ANGLE, 0, {**keys, "vector": "axis", "scalar": "angle"}
        if t is KelvinletScale:
            if brush.strength is not None:
                return affine, Calibration.STRENGTH, 0, {**keys, "scalar": "strength"}
            return affine, Calibration.FACTOR, 0, {**keys, "scalar": "factor"}
        if brush.force_matrix is not None:
            return affine, Calibration.FORCE_MATRIX, 0, {**keys, "matrix": "force_matrix"}
        return affine, Calibration.GRADIENT, 0, {**keys, "matrix": "matrix" if t is KelvinletPinch else "gradient"}
    if isinstance(brush, ClassicBrush):
        falloff = int(Falloff[brush.falloff.upper()])
        classic: dict[type, tuple[Calibration, dict[str, str]]] = {
            ClassicGrab: (Calibration.DISPLACEMENT, {"vector": "displacement"}),
            ClassicTwist: (Calibration.AXIS_ANGLE, {"vector": "axis", "scalar": "angle"}),
            ClassicScale: (Calibration.FACTOR, {"scalar": "factor"}),
            ClassicShear: (Calibration.GRADIENT, {"matrix": "matrix"})}
        if t not in classic:
            return None
        calibration, extra = classic[t]
        return SceneKind.CLASSIC, calibration, falloff, {**keys, **extra}
    radii = {"center": "center", "radius": "inner_radius", "outer": "outer_radius"}
    if t is FieldTranslate:
        return SceneKind.FIELD_TRANSLATE, Calibration.DISPLACEMENT, 0, {**radii, "vector": "displacement"}
    if t is FieldRotate:
        return SceneKind.FIELD_ROTATE, Calibration.AXIS_ANGLE, 0, {**radii, "vector": "axis", "scalar": "angle"}
    return None


class SceneArrays:
    """Differentiable device arrays of B scene brushes: their parameters, and what the calibration makes of them.

    Attributes:
        center, radius, outer, vector, scalar, matrix: (B,) float64 parameter arrays with gradients (see
            ``SceneBrush``); a, b: (1,) float64 arrays with gradients, a = 1/(4πμ), b = a/(4(1−ν)).
        c0, cvel, load_vector, load_matrix, direction, eps: the derived arrays (centre at t = 0, centre velocity,
            f / T / ∇e, F / L, w / axis, radii), written by ``calibrate`` under a tape.
    """

    def __init__(self, brushes: Sequence[SceneBrush], material: Material, *,
                 device: "str | wp.Device" = "cpu") -> None:
        self.device = device
        self.count = B = len(brushes)
        ladders, weights = np.zeros((B, 3)), np.zeros((B, 3))
        for k, g in enumerate(brushes):
            ladders[k] = scale_ladder(1.0, g.scales, g.scale_ratio)[0]
            weights[k] = scale_ladder(max(g.radius, 1e-300), g.scales, g.scale_ratio)[1]
        ints = lambda values: wp.array(np.array(values, np.int32), dtype=int, device=device)  # noqa: E731
        self.kind = ints([int(g.kind) for g in brushes])
        self.sub = ints([g.sub for g in brushes])
        self.calibration = ints([int(g.calibration) for g in brushes])
        self.scale_count = ints([g.scales for g in brushes])
        self.ladder = wp.array(ladders, dtype=wp.vec3d, device=device)
        self.weights = wp.array(weights, dtype=wp.vec3d, device=device)
        self.helper = wp.array(np.array([g.helper for g in brushes]).reshape(B, 3), dtype=wp.vec3d, device=device)
        grad = dict(device=device, requires_grad=True)
        stack = lambda name, shape: np.array([getattr(g, name) for g in brushes], np.float64).reshape(shape)  # noqa: E731
        self.center = wp.array(stack("center", (B, 3)), dtype=wp.vec3d, **grad)
        self.radius = wp.array(stack("radius", (B,)), dtype=wp.float64, **grad)
        self.outer = wp.array(stack("outer", (B,)), dtype=wp.float64, **grad)
        self.vector = wp.array(stack("vector", (B, 3)), dtype=wp.vec3d, **grad)
        self.scalar = wp.array(stack("scalar", (B,)), dtype=wp.float64, **grad)
        self.matrix = wp.array(stack("matrix", (B, 3, 3)), dtype=wp.mat33d, **grad)
        self.a = wp.array([material.a], dtype=wp.float64, **grad)
        self.b = wp.array([material.b], dtype=wp.float64, **grad)
        self.c0 = wp.zeros(B, dtype=wp.vec3d, **grad)
        self.cvel = wp.zeros(B, dtype=wp.vec3d, **grad)
        self.load_vector = wp.zeros(B, dtype=wp.vec3d, **grad)
        self.load_matrix = wp.zeros(B, dtype=wp.mat33d, **grad)
        self.direction = wp.zeros(B, dtype=wp.vec3d, **grad)
        self.eps = wp.zeros(B, dtype=wp.vec3d, **grad)
        self.tape: wp.Tape | None = None

    def calibration_inputs(self) -> list[Any]:
        """The calibration kernel's inputs, in order."""
        return [self.kind, self.sub, self.calibration, self.scale_count, self.ladder, self.weights, self.helper,
                self.center, self.radius, self.outer, self.vector, self.scalar, self.matrix, self.a, self.b]

    def derived_outputs(self) -> list[Any]:
        """The calibration kernel's outputs (the derived arrays), in order."""
        return [self.c0, self.cvel, self.load_vector, self.load_matrix, self.direction, self.eps]

    def inputs(self) -> list[Any]:
        """The field and step kernels' brush arguments, in order."""
        return [self.kind, self.sub, self.scale_count, self.weights, *self.derived_outputs(), self.a, self.b]

    def calibrate(self) -> None:
        """Parameters -> derived arrays, recorded on ``self.tape`` (call after changing a parameter)."""
        self.tape = wp.Tape()
        with self.tape:
            launch_calibrate(self, device=self.device)

    def backward_calibration(self) -> None:
        """Add the derived arrays' accumulated gradients, through the calibration, to the parameters'."""
        assert self.tape is not None, "calibrate first"
        self.tape.backward()

    def differentiable(self) -> dict[str, wp.array]:
        """name -> array for every parameter that has a gradient."""
        return {"center": self.center, "radius": self.radius, "outer": self.outer, "vector": self.vector,
                "scalar": self.scalar, "matrix": self.matrix, "a": self.a, "b": self.b}

    def gradients(self) -> dict[str, np.ndarray]:
        """name -> NumPy copy of the accumulated gradient of every parameter."""
        return {k: v.grad.numpy().copy() for k, v in self.differentiable().items()}

    def zero_derived_gradients(self) -> None:
        for v in self.derived_outputs():
            v.grad.zero_()

    def zero_gradients(self) -> None:
        for v in self.differentiable().values():
            v.grad.zero_()
        self.zero_derived_gradients()

    def material_gradients(self, material: Material) -> dict[str, float]:
        """d/dν and d/dμ from the gradients of a and b (chain rule: a = 1/(4πμ), b = a/(4(1−ν)))."""
        ga, gb = float(self.a.grad.numpy()[0]), float(self.b.grad.numpy()[0])
        nu, mu = material.poisson_ratio, material.shear_modulus
        return {"poisson_ratio": gb * material.a / (4.0 * (1.0 - nu) ** 2),
                "shear_modulus": -(ga * material.a + gb * material.b) / mu}


class SceneBake(DifferentiableBake):
    """Points moved by scene brushes from t = 0 to 1 (moving drag-stroke centres), checkpointed backward pass
    through the steps and then the calibration (arguments as for ``DifferentiableBake``)."""

    def __init__(self, params: SceneArrays, points: np.ndarray, *, integrator: str = "rk4", steps: int = 4,
                 checkpoint_every: int = 8) -> None:
        super().__init__(cast(BrushArrays, params), points, integrator=integrator, steps=steps,
                         checkpoint_every=checkpoint_every)
        self.scene = params
        self._field: tuple[wp.Tape, wp.array] | None = None

    def _step(self, k: int, x_in: wp.array, x_out: wp.array) -> None:
        launch_scene_step(self.integrator, x_in, k * self.h, self.h, self.scene, x_out, device=self.device)

    def forward(self) -> wp.array:
        self.scene.calibrate()
        return super().forward()

    def backward(self, adjoint: np.ndarray | wp.array) -> np.ndarray:
        """Add d(⟨adjoint, x_final⟩)/dθ to the parameters' gradients (θ: every ``SceneArrays`` parameter)."""
        self.scene.zero_derived_gradients()
        adj = super().backward(adjoint)
        self.scene.backward_calibration()
        return adj

    def field(self) -> wp.array:
        """The static field (generators, centres at t = 0) at the rest points, (N, 3); ``field_backward`` next."""
        self.scene.calibrate()
        out = wp.zeros_like(self.rest, requires_grad=True)
        tape = wp.Tape()
        with tape:
            launch_scene_field(self.rest, self.scene, out, device=self.device)
        self._field = (tape, out)
        return out

    def field_backward(self, adjoint: np.ndarray) -> None:
        """Add d(⟨adjoint, field⟩)/dθ to the parameters' gradients (after ``field``)."""
        assert self._field is not None, "call field first"
        tape, out = self._field
        self.scene.zero_derived_gradients()
        tape.backward(grads={out: wp.array(np.asarray(adjoint, np.float64), dtype=wp.vec3d, device=self.device)})
        self.scene.backward_calibration()
