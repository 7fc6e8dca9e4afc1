"""``wk.fit``: static Kelvinlet brushes that move a rest shape onto a target (arrays in, brushes out).

The model is the bake itself: the brushes act together on [0, 1) (duration 1, raw loads, fixed
centres) and the points are integrated by ``steps`` Euler or RK4 steps, so the fitted brushes
written to a scene reproduce the fit exactly. Brushes are placed greedily where the residual is
largest (matching pursuit: every family of ``types`` at a few radii, its load solved by linear
least squares on the static field, which is linear in the loads), then all parameters are
optimized jointly by Levenberg–Marquardt with the tape's Jacobian (each vertex gets its own copy
of the parameters, so three backward passes give every row; see ``gradients``). Loads are
re-solved by Gauss–Newton with the geometry fixed after every placement.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from warp_kelvin.kernels.differentiable import FitFamily

from ..brushes.kelvinlet import KelvinletBrush
from ..errors import SceneError
from ..material import Material
from .gradients import FAMILY_NAMES, INTEGRATORS, BrushArrays, BrushGeometry, DifferentiableBake

if TYPE_CHECKING:
    import warp as wp

_S2 = np.sqrt(0.5)
_S6 = np.sqrt(1.0 / 6.0)
# An orthonormal basis of the symmetric trace-free 3×3 matrices (pinch loads).
PINCH_BASIS = np.array([
    np.diag([_S2, -_S2, 0.0]), np.diag([_S6, _S6, -2.0 * _S6]),
    [[0, _S2, 0], [_S2, 0, 0], [0, 0, 0]], [[0, 0, _S2], [0, 0, 0], [_S2, 0, 0]], [[0, 0, 0], [0, 0, _S2], [0, _S2, 0]],
])
LOAD_SIZES = {FitFamily.GRAB: 3, FitFamily.TWIST: 3, FitFamily.SCALE: 1, FitFamily.PINCH: 5, FitFamily.AFFINE: 9}
FAMILIES = {name: family for family, name in FAMILY_NAMES.items()}
DEFAULT_TYPES = ("grab", "twist", "scale", "pinch")
MAX_MOVE = 10.0  # a target moving a vertex further than this many rest-shape sizes is not a deformation of it
LOADS_ONLY, JOINT = 3, 2  # iterations after each placement: loads only (geometry fixed), then everything
MIN_RADIUS = 0.02  # default lower bound of the radii, a fraction of the bounding-box diagonal
RADIUS_FRACTIONS = (0.05, 0.1, 0.2, 0.4)  # greedy radius candidates, fractions of the bounding-box diagonal


@dataclass(frozen=True)
class FitResult:
    """What ``wk.fit`` found.

    Attributes:
        brushes: the fitted brushes (raw loads, fixed centres, start 0, duration 1).
        points: (M, 3) fitted positions of the fitted vertices (all, or the markers).
        error: (M,) per-vertex distance |fit − target|, scene units.
        history: RMS residual relative to the bounding-box diagonal after each accepted iteration (over the
            vertices that iteration used: a sample while placing brushes, then all).
        max_error, rms_error: the final residual relative to the target's bounding-box diagonal.
        integrator, steps: the integration the fit (and the scene it writes) uses.
        material: the material of the fit.
    """

    brushes: tuple[KelvinletBrush, ...]
    points: np.ndarray
    error: np.ndarray
    history: tuple[float, ...]
    max_error: float
    rms_error: float
    integrator: str
    steps: int
    material: Material = field(default_factory=Material)


def _load_vector(g: BrushGeometry) -> np.ndarray:
    if g.family is FitFamily.SCALE:
        return np.array([g.load], dtype=np.float64)
    if g.family is FitFamily.PINCH:
        return np.einsum("kij,ij->k", PINCH_BASIS, np.asarray(g.load))
    return np.asarray(g.load, dtype=np.float64).reshape(-1)


def _set_load(g: BrushGeometry, values: np.ndarray) -> None:
    if g.family is FitFamily.SCALE:
        g.load = float(values[0])
    elif g.family is FitFamily.PINCH:
        g.load = np.einsum("k,kij->ij", values, PINCH_BASIS)
    elif g.family is FitFamily.AFFINE:
        g.load = np.asarray(values, dtype=np.float64).reshape(3, 3)
    else:
        g.load = np.asarray(values, dtype=np.float64)


class Layout:
    """θ: per brush [centre (3), log(radius − min_radius) (1), load (3, 3, 1, 5 or 9)]; ``load_mask`` marks
    the loads. The radius stays above ``min_radius``: a brush shrunk onto one vertex would fit that vertex
    alone (a singular Kelvinlet), not the shape."""

    def __init__(self, geometry: Sequence[BrushGeometry], min_radius: float = 0.0) -> None:
        self.min_radius = min_radius
        self.families = [g.family for g in geometry]
        self.scales = [(g.scales, g.scale_ratio) for g in geometry]
        self.offsets = np.cumsum([0] + [4 + LOAD_SIZES[f] for f in self.families])
        self.size = int(self.offsets[-1])
        self.load_mask = np.zeros(self.size, dtype=bool)
        for k in range(len(self.families)):
            self.load_mask[self.offsets[k] + 4:self.offsets[k + 1]] = True

    def pack(self, geometry: Sequence[BrushGeometry]) -> np.ndarray:
        # a radius at the minimum itself (placement clamps to it) packs as a finite log
        floor = 1e-12 * max(self.min_radius, 1.0)
        return np.concatenate([np.concatenate([g.center, [np.log(max(g.radius - self.min_radius, floor))],
                                               _load_vector(g)]) for g in geometry])

    def unpack(self, theta: np.ndarray) -> list[BrushGeometry]:
        theta = np.asarray(theta, dtype=np.float64)
        out = []
        for k, f in enumerate(self.families):
            t = theta[self.offsets[k]:self.offsets[k + 1]]
            g = BrushGeometry(f, t[:3].copy(), self.min_radius + float(np.exp(min(t[3], 700.0))), None, *self.scales[k])
            _set_load(g, t[4:])
            out.append(g)
        return out


class Model:
    """The bake of a list of brushes at fixed sample points, its value and its Jacobian."""

    def __init__(self, points: np.ndarray, *, material: Material, integrator: str, steps: int,
                 device: "str | wp.Device" = "cpu") -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.material, self.integrator, self.steps, self.device = material, integrator, steps, device

    def _bake(self, geometry: Sequence[BrushGeometry], replicas: int) -> tuple[BrushArrays, DifferentiableBake]:
        params = BrushArrays(geometry, self.material, replicas=replicas, device=self.device)
        return params, DifferentiableBake(params, self.points, integrator=self.integrator, steps=self.steps)

    def evaluate(self, geometry: Sequence[BrushGeometry]) -> np.ndarray:
        """(M, 3) final positions."""
        if not geometry:
            return self.points.copy()
        return self._bake(geometry, 1)[1].forward().numpy().copy()

    def jacobian(self, geometry: Sequence[BrushGeometry], layout: Layout) -> tuple[np.ndarray, np.ndarray]:
        """(positions (M, 3), J (3M, P)) with J = ∂x/∂θ for ``layout``'s θ: one backward pass per component."""
        M = len(self.points)
        params, bake = self._bake(geometry, M)
        x = bake.forward().numpy().copy()
        J = np.zeros((M, 3, layout.size))
        for c in range(3):
            seed = np.zeros((M, 3))
            seed[:, c] = 1.0
            params.zero_gradients()
            bake.backward(seed)
            g = params.gradients()
            for k, (geom, family) in enumerate(zip(geometry, layout.families)):
                o = layout.offsets[k]
                J[:, c, o:o + 3] = g["center"][:, k]
                J[:, c, o + 3] = g["radius"][:, k] * (geom.radius - layout.min_radius)
                load = slice(o + 4, layout.offsets[k + 1])
                if family in (FitFamily.GRAB, FitFamily.TWIST):
                    J[:, c, load] = g["vector"][:, k]
                elif family is FitFamily.SCALE:
                    J[:, c, o + 4] = g["scalar"][:, k]
                elif family is FitFamily.PINCH:
                    J[:, c, load] = np.einsum("mij,kij->mk", g["matrix"][:, k], PINCH_BASIS)
                else:
                    J[:, c, load] = g["matrix"][:, k].reshape(M, 9)
        return x, J.reshape(3 * M, layout.size)

    def field_basis(self, family: FitFamily, center: np.ndarray, radius: float, scales: int,
                    scale_ratio: float) -> np.ndarray:
        """(3M, n): the static field at the points of one brush per unit load component (linear in the load)."""
        n = LOAD_SIZES[family]
        columns = []
        for j in range(n):
            unit = np.zeros(n)
            unit[j] = 1.0
            g = BrushGeometry(family, np.asarray(center, np.float64), radius, None, scales, scale_ratio)
            _set_load(g, unit)
            columns.append(self._bake([g], 1)[1].field().numpy().reshape(-1))
        return np.stack(columns, axis=1)


class Problem:
    """The weighted residual r(θ) = √w (x(θ) − target) over the fitted vertices."""

    def __init__(self, model: Model, target: np.ndarray, weights: np.ndarray, scale: float, min_radius: float,
                 history: list[float]) -> None:
        self.model, self.target, self.scale, self.min_radius = model, target, scale, min_radius
        self.sqrt_w = np.repeat(np.sqrt(weights), 3)
        self.history = history
        # Rounding level of the residual (float64 positions): no iteration can do better.
        self.floor = float(np.sum(weights)) * (1e-15 * scale) ** 2

    def residual(self, geometry: Sequence[BrushGeometry]) -> tuple[np.ndarray, np.ndarray]:
        x = self.model.evaluate(geometry)
        return x, self.sqrt_w * (x - self.target).reshape(-1)

    def record(self, x: np.ndarray) -> None:
        err = np.linalg.norm(x - self.target, axis=1)
        self.history.append(float(np.sqrt(np.mean(err**2)) / self.scale))

    def levenberg_marquardt(self, geometry: list[BrushGeometry], *, iterations: int,
                            free: Callable[[Layout], np.ndarray] | None = None,
                            progress: Callable[[], object] | None = None,
                            tolerance: float = 1e-13) -> list[BrushGeometry]:
        """Minimize |r|² over θ (the columns ``free`` only, default all); returns the new geometry."""
        if not geometry or iterations <= 0:
            return geometry
        layout = Layout(geometry, self.min_radius)
        theta = layout.pack(geometry)
        mask = np.ones(layout.size, bool) if free is None else free(layout)
        lam = 1e-3
        x, J = self.model.jacobian(geometry, layout)
        r = self.sqrt_w * (x - self.target).reshape(-1)
        cost = r @ r
        for it in range(iterations):
            # Normal equations, equilibrated (Marquardt's scaling): (Â + λI) z = −ĝ, step = z/d.
            Jf = self.sqrt_w[:, None] * J[:, mask]
            A, g = Jf.T @ Jf, Jf.T @ r
            d = np.sqrt(np.diag(A))
            d = np.maximum(d, 1e-10 * max(d.max(), 1e-300))  # a column near zero must not take a huge step
            A_hat, g_hat = A / np.outer(d, d), g / d
            while True:
                step = np.linalg.lstsq(A_hat + lam * np.eye(len(d)), -g_hat, rcond=None)[0] / d
                trial = theta.copy()
                trial[mask] += step
                x_new, r_new = self.residual(layout.unpack(trial))
                cost_new = r_new @ r_new if np.all(np.isfinite(r_new)) else np.inf
                if cost_new < cost or lam > 1e12:
                    break
                lam *= 4.0
            if progress is not None:
                progress()
            if not cost_new < cost:
                break
            done = (cost - cost_new <= tolerance**2 * max(cost, 1e-300) or cost_new <= self.floor
                    or np.linalg.norm(step) <= tolerance * (1.0 + np.linalg.norm(theta[mask])))
            theta, r, cost, lam = trial, r_new, cost_new, max(lam / 3.0, 1e-12)
            self.record(x_new)
            if done or it + 1 == iterations:
                break
            x, J = self.model.jacobian(layout.unpack(theta), layout)
        return layout.unpack(theta)


def _greedy_brush(problem: Problem, geometry: Sequence[BrushGeometry], families: Sequence[FitFamily],
                  radii: Sequence[float], *, scales: int, scale_ratio: float) -> BrushGeometry:
    """The family, radius and load at the largest residual that best reduce it (linear least squares)."""
    x, r = problem.residual(geometry)
    per_vertex = np.linalg.norm(r.reshape(-1, 3), axis=1)
    center = problem.model.points[int(np.argmax(per_vertex))]
    best: tuple[float, FitFamily, float, np.ndarray] | None = None
    for family in families:
        for radius in radii:
            basis = problem.sqrt_w[:, None] * problem.model.field_basis(family, center, radius, scales, scale_ratio)
            load = np.linalg.lstsq(basis, -r, rcond=None)[0]
            cost = float(np.sum((r + basis @ load) ** 2))
            if best is None or cost < best[0]:
                best = (cost, family, radius, load)
    assert best is not None  # fit() places brushes only with families to place (and radii are never empty)
    _, family, radius, load = best
    g = BrushGeometry(family, center.copy(), float(radius), None, scales, scale_ratio)
    _set_load(g, load)
    return g


def _check_inputs(rest: ArrayLike, target: ArrayLike, markers: ArrayLike | None,
                  weights: ArrayLike | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rest = np.asarray(rest, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if rest.ndim != 2 or rest.shape[1] != 3 or len(rest) == 0:
        raise SceneError("the rest shape must be an (N, 3) array", key="rest", value=rest.shape,
                         allowed="(N, 3), N ≥ 1")
    if not np.all(np.isfinite(rest)):
        raise SceneError("the rest shape has NaN or infinite coordinates", key="rest", allowed="finite numbers")
    if markers is None:
        if target.shape != rest.shape:
            raise SceneError("the target's vertex count differs from the rest shape's", key="target",
                             value=target.shape, allowed=f"{rest.shape} (the same vertices in the same order)")
        index = np.arange(len(rest))
    else:
        index = np.asarray(markers)
        if index.ndim != 1 or len(index) == 0 or not np.issubdtype(index.dtype, np.integer):
            raise SceneError("markers must be a non-empty list of vertex indices", key="markers", value=index.shape)
        bad = index[(index < 0) | (index >= len(rest))]
        if len(bad):
            raise SceneError("marker vertex index out of range", key="markers", value=int(bad[0]),
                             allowed=f"0 … {len(rest) - 1}")
        if len(np.unique(index)) != len(index):
            raise SceneError("a vertex is given twice in markers", key="markers")
        if target.shape != (len(index), 3):
            raise SceneError("one target position per marker is needed", key="target", value=target.shape,
                             allowed=f"({len(index)}, 3)")
    if not np.all(np.isfinite(target)):
        row = int(np.argwhere(~np.isfinite(target))[0, 0])
        raise SceneError("the target has NaN or infinite coordinates", key="target", value=f"vertex {row}",
                         allowed="finite numbers")
    w = np.ones(len(index)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(index),) or not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
        raise SceneError("weights must be one finite number ≥ 0 per fitted vertex, not all zero", key="weights",
                         value=w.shape, allowed=f"({len(index)},)")
    lo, hi = np.minimum(rest.min(0), target.min(0)), np.maximum(rest.max(0), target.max(0))
    rest_lo, rest_hi, t_lo, t_hi = rest[index].min(0), rest[index].max(0), target.min(0), target.max(0)
    pad = 1e-9 * max(float(np.linalg.norm(hi - lo)), 1e-300)
    # a whole target's box must meet the rest's (a few markers' boxes need not: a pulled tip leaves it)
    if markers is None and (np.any(t_lo > rest_hi + pad) or np.any(rest_lo > t_hi + pad)):
        raise SceneError("the target does not overlap the rest shape (disjoint bounding boxes): not a deformation "
                         "of it (wrong file, units or transform?)", key="target",
                         value=f"bounds {t_lo.round(6).tolist()} … {t_hi.round(6).tolist()}",
                         allowed=f"bounds meeting {rest_lo.round(6).tolist()} … {rest_hi.round(6).tolist()}")
    size = float(np.linalg.norm(rest.max(0) - rest.min(0)))
    moves = np.linalg.norm(target - rest[index], axis=1)
    far = int(np.argmax(moves))
    if moves[far] > MAX_MOVE * max(size, 1e-300):
        raise SceneError(f"the target moves a vertex by {moves[far]:.4g}, {moves[far] / max(size, 1e-300):.3g}× the "
                         f"rest shape's size ({size:.4g}, its bounding-box diagonal): not a deformation of it (wrong "
                         "file, units or transform?)", key="target", value=f"vertex {int(index[far])}",
                         allowed=f"moves of at most {MAX_MOVE:g}× the rest shape's size")
    return rest, target, index, w


def fit(rest: ArrayLike, target: ArrayLike, *, markers: ArrayLike | None = None, brushes: Sequence[Any] | None = None,
        types: str | Sequence[str] = DEFAULT_TYPES, count: int | None = None, weights: ArrayLike | None = None,
        integrator: str = "rk4", steps: int = 4, material: Material | None = None, max_iterations: int = 50,
        scales: int = 1, scale_ratio: float = 1.1, min_radius: float | None = None, sample: int = 1500,
        progress: Callable[[int, int], object] | None = None, device: "str | wp.Device" = "cpu") -> FitResult:
    """Static Kelvinlets whose bake moves ``rest`` onto ``target``.

    Args:
        rest: (N, 3) rest positions, scene units.
        target: (N, 3) target positions of every vertex, or (M, 3) with ``markers``.
        markers: (M,) vertex indices of the target positions (a partial target), or None.
        brushes: starting brushes (static Kelvinlets with fixed centres); more are placed greedily
            until there are ``count`` (default: none given, ``count`` placed).
        types: families the greedy placement may use: grab, twist, scale, pinch, affine.
        count: the number of brushes (≥ the number given; default: the number given, or 4).
        weights: (M,) per-vertex weights of the squared residual (default 1).
        integrator, steps: ``rk4`` or ``euler`` and the step count of the bake over t ∈ [0, 1].
        material: ``wk.Material`` (default ``Material()``).
        max_iterations: Levenberg–Marquardt iterations of the final joint optimization.
        scales, scale_ratio: the compound ladder of placed brushes.
        min_radius: radii stay above it (default: 2 % of the rest shape's bounding-box diagonal, or half
            the smallest starting radius if that is smaller).
        sample: placement and its iterations use this many vertices (a fixed random sample); the final
            joint optimization uses all.
        progress: called as ``progress(done, total)`` after each iteration.

    Returns:
        FitResult. Raises SceneError for bad inputs.
    """
    material = Material() if material is None else material
    rest, target, index, w = _check_inputs(rest, target, markers, weights)
    if integrator not in INTEGRATORS:
        raise SceneError("unknown integrator", key="integrator", value=integrator, allowed=", ".join(INTEGRATORS))
    families = _families(types)
    geometry = [BrushGeometry.from_brush(b, material) for b in (brushes or ())]
    count = (len(geometry) or 4) if count is None else max(int(count), len(geometry))
    if count < 1 or not families and count > len(geometry):
        raise SceneError("nothing to fit: no brushes and no types to place", key="count", value=count)
    size = float(np.linalg.norm(rest.max(0) - rest.min(0)))
    if min_radius is None:
        min_radius = min([MIN_RADIUS * size] + [0.5 * g.radius for g in geometry])
    elif any(g.radius <= min_radius for g in geometry):
        raise SceneError("a starting brush's radius is not above min_radius", key="min_radius", value=min_radius)
    # the target's bounding-box diagonal (a single marker's is 0: the rest shape's instead)
    scale = float(np.linalg.norm(target.max(0) - target.min(0))) or size or 1.0
    history: list[float] = []

    def problem(rows: np.ndarray) -> Problem:
        model = Model(rest[index[rows]], material=material, integrator=integrator, steps=int(steps), device=device)
        return Problem(model, target[rows], w[rows], scale, float(min_radius), history)

    full = problem(np.arange(len(index)))
    # Placement and the first iterations on a fixed random sample of the vertices (independent of each other).
    coarse = full if len(index) <= sample else problem(np.sort(np.random.default_rng(0).choice(
        len(index), sample, replace=False)))
    placing = count - len(geometry)
    total, done = placing * (LOADS_ONLY + JOINT) + max_iterations, [0]

    def tick() -> None:
        done[0] = min(done[0] + 1, total)
        if progress is not None:
            progress(done[0], total)

    radii = [max(f * size, 2.0 * min_radius) for f in RADIUS_FRACTIONS]
    for _ in range(placing):
        geometry = geometry + [_greedy_brush(coarse, geometry, families, radii, scales=scales,
                                             scale_ratio=scale_ratio)]
        geometry = coarse.levenberg_marquardt(geometry, iterations=LOADS_ONLY, free=lambda lay: lay.load_mask,
                                              progress=tick)
        geometry = coarse.levenberg_marquardt(geometry, iterations=JOINT, progress=tick)
    geometry = full.levenberg_marquardt(geometry, iterations=max_iterations, progress=tick)
    x = full.model.evaluate(geometry)
    if progress is not None:
        progress(total, total)
    err = np.linalg.norm(x - target, axis=1)
    names = [f"fit {k} ({FAMILY_NAMES[g.family]})" for k, g in enumerate(geometry)]
    return FitResult(brushes=tuple(g.to_brush(name=n) for g, n in zip(geometry, names)), points=x, error=err,
                     history=tuple(history), max_error=float(err.max() / scale),
                     rms_error=float(np.sqrt(np.mean(err**2)) / scale), integrator=integrator, steps=int(steps),
                     material=material)


def _families(types: str | Sequence[str]) -> list[FitFamily]:
    if isinstance(types, str):
        types = [t.strip() for t in types.split(",") if t.strip()]
    out = []
    for name in types:
        if name not in FAMILIES:
            raise SceneError("unknown brush type", key="types", value=name, allowed=", ".join(FAMILIES))
        out.append(FAMILIES[name])
    return out


__all__ = ["FitResult", "fit"]
