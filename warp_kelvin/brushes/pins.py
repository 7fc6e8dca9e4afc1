"""Pinned Kelvinlets (point constraints by superposition, de Goes & James 2017): extra Kelvinlets at the pins,
solved in float64 on the host.

    u(x) = K(x − x0) f [+ ũ(x − x0; F)] + Σ_i K(x − p_i) g_i [+ Σ_i ũ(x − p_i; G_i)]

Equations: the brush's own calibration at the centre (u(x0) = Δ for a grab; u(x0) = 0 and
∇u(x0) = G for an affine brush), u(p_i) = 0, and with ``pin_gradients`` ∇u(p_i) = 0. Raw brushes
keep their load and solve only for the pins. Every Kelvinlet uses the brush's own scale ladder.

At ν = ½ (2b = a) every Kelvinlet is divergence-free: the trace of ∇u is zero everywhere, so the
trace row of each gradient constraint is redundant and the dilation part of each force matrix
(F = I) produces no field. Both are dropped there: gradient rows and force-matrix unknowns are
taken in the orthonormal trace-free basis of 3×3 matrices, and the rest stays exact.
The unit responses are evaluated for all (point, source) pairs at once; gradients are taken by
complex-step differentiation (exact to rounding: the Kelvinlets are analytic in r).
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import BrushError
from ..host import available_memory

_STEP = 1e-30  # complex step

Ladder = tuple[np.ndarray, np.ndarray, float, float]  # (eps, weights, a, b), unused scales dropped


def _trace_free_basis() -> np.ndarray:
    """(9, 8) orthonormal basis of the trace-free 3×3 matrices, flattened row-major."""
    q, _ = np.linalg.qr(np.hstack([np.eye(9)[:, [0]] + np.eye(9)[:, [4]] + np.eye(9)[:, [8]], np.eye(9)]))
    return q[:, 1:9]  # the complement of vec(I)/√3


TRACE_FREE = _trace_free_basis()


def incompressible(a: float, b: float) -> bool:
    """2b − a = 0 (ν = ½, to rounding): the Kelvinlets are divergence-free, the scale brush vanishes."""
    return abs(2.0 * b - a) <= 1e-12 * a


def _block_diag(blocks: Sequence[np.ndarray]) -> np.ndarray:
    rows = sum(b.shape[0] for b in blocks)
    cols = sum(b.shape[1] for b in blocks)
    out, i, j = np.zeros((rows, cols)), 0, 0
    for b in blocks:
        out[i:i + b.shape[0], j:j + b.shape[1]] = b
        i, j = i + b.shape[0], j + b.shape[1]
    return out


def grab_tensor(r: np.ndarray, eps: np.ndarray, weights: np.ndarray, a: float, b: float) -> Any:
    """K(r) (..., 3, 3) of the compound regularized grab; r (..., 3), real or complex."""
    r2 = (r * r).sum(-1)
    eye = np.eye(3)
    out = 0.0
    for e, w in zip(eps, weights):
        re2 = r2 + e * e
        re = np.sqrt(re2)
        A = (a - b) / re + 0.5 * a * e * e / (re * re2)
        B = b / (re * re2)
        out = out + w * (A[..., None, None] * eye + B[..., None, None] * r[..., :, None] * r[..., None, :])
    return out


def affine_tensor(r: np.ndarray, eps: np.ndarray, weights: np.ndarray, a: float, b: float) -> Any:
    """(..., 3, 9): ũ_i(r; E_kl) at column 3k + l, for the compound affine Kelvinlet (Eq. 12)."""
    r2 = (r * r).sum(-1)
    eye = np.eye(3)
    out = 0.0
    for e, w in zip(eps, weights):
        re2 = r2 + e * e
        inv3 = 1.0 / (np.sqrt(re2) * re2)
        inv5 = inv3 / re2
        c1 = -a * (inv3 + 1.5 * e * e * inv5)
        # F = E_kl: F r = e_k r_l, Fᵀ r = e_l r_k, tr F = δ_kl, rᵀ F r = r_k r_l.
        d_ik_rl = eye[:, :, None] * r[..., None, None, :]
        d_il_rk = np.swapaxes(d_ik_rl, -1, -2)
        d_kl_ri = eye * r[..., :, None, None]
        rk_rl_ri = r[..., :, None, None] * (r[..., None, :, None] * r[..., None, None, :])
        t = (c1 + b * inv3)[..., None, None, None] * d_ik_rl + (b * inv3)[..., None, None, None] * (d_il_rk + d_kl_ri)
        t = t - (3 * b * inv5)[..., None, None, None] * rk_rl_ri
        out = out + w * t.reshape(*t.shape[:-2], 9)
    return out


def _responses(points: np.ndarray, sources: np.ndarray, tensor: Callable[..., Any],
               ladder: Ladder, *, gradient: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Value (P, 3, Q, m) and gradient (P, 9, Q, m) rows of unit loads at ``sources`` (the gradient
    rows empty, (P, 9, Q, 0), unless ``gradient``)."""
    r = points[:, None, :] - sources[None, :, :]
    value = tensor(r, *ladder).transpose(0, 2, 1, 3)
    if not gradient:
        return value, np.empty((*value.shape[:1], 9, *value.shape[2:3], 0))
    grads = []
    for j in range(3):
        rc = r.astype(np.complex128)
        rc[..., j] += 1j * _STEP
        grads.append(tensor(rc, *ladder).imag / _STEP)  # ∂u_i/∂x_j: (P, Q, 3, m)
    grad = np.stack(grads, axis=3)  # (P, Q, i, j, m)
    P, Q = r.shape[:2]
    return value, grad.reshape(P, Q, 9, -1).transpose(0, 2, 1, 3)


@dataclass
class PinSolution:
    """Solved loads: the centre's grab force f, affine force matrix F, and per-pin g_i, G_i."""

    force: np.ndarray  # (3,) at the centre (zeros when unused)
    force_matrix: np.ndarray  # (3, 3) at the centre
    pin_forces: np.ndarray  # (n, 3)
    pin_matrices: np.ndarray | None  # (n, 3, 3) with gradient pins
    residual: float  # relative residual of the linear solve


MAX_PIN_UNKNOWNS = 12_000  # 4,000 pins, 1,000 with gradients: a dense system of about 1 GB, solved in minutes
SOLVE_BYTES = 60  # peak host bytes per entry of the system while it is built and solved (8 GB at 12,000)


def check_pin_count(count: int, *, gradients: bool) -> None:
    """A pin system is dense (its unknowns squared in memory, cubed in time): refuse one too large
    to solve, or larger than the memory available now, before anything is built."""
    per_pin = 12 if gradients else 3
    limit = MAX_PIN_UNKNOWNS // per_pin
    memory = available_memory()
    fits = math.isqrt(max(int(memory // SOLVE_BYTES), 0)) // per_pin if memory is not None else limit
    if count <= min(limit, fits):
        return
    unknowns = count * per_pin
    if count > limit:
        why = (f"more than {limit:,} pins{' with pin_gradients' if gradients else ''} (a dense system of "
               f"{unknowns:,} unknowns)")
    else:
        assert memory is not None  # fits < count only from the memory
        why = f"about {SOLVE_BYTES * unknowns**2 / 1e9:.3g} GB to solve, {memory / 1e9:.3g} GB available"
    raise BrushError(f"{count:,} pins are too many: {why}; pin fewer points (a pins_from region is thinned to "
                     "half the radius apart: a smaller region or a larger radius gives fewer)", key="pins",
                     value=count, allowed=f"at most {min(limit, fits):,} pins")


def check_pin_geometry(center: np.ndarray, pins: np.ndarray, radius: float) -> None:
    """Coincident pins, or a pin at the centre, make the system singular: an input error."""
    tol = 1e-6 * radius
    for i, p in enumerate(pins):
        if np.linalg.norm(p - center) < tol:
            raise BrushError(f"pin {i} is at the brush centre: the system is singular", key=f"pins[{i}]",
                             value=p.tolist(), allowed="pins away from the centre")
    if len(pins) > 1:
        d = np.linalg.norm(pins[:, None] - pins[None], axis=-1) + np.eye(len(pins)) * 1e30
        i, j = map(int, np.unravel_index(np.argmin(d), d.shape))
        if d[i, j] < tol:
            i, j = sorted((int(i), int(j)))
            raise BrushError(f"pins {i} and {j} coincide: the system is singular", key=f"pins[{j}]",
                             value=pins[j].tolist(), allowed="distinct pins")


def _singular_cause(center: np.ndarray, pins: np.ndarray, radius: float, a: float, b: float, *,
                    gradients: bool) -> str:
    """Why the pin system is singular, in words: the closest pins, or ν next to ½ with gradient rows."""
    nu = 1.0 - a / (4.0 * b)
    if gradients and 0.0 < 0.5 - nu < 1e-6:
        return (f"poisson_ratio = {nu:.12g} is {0.5 - nu:.2g} from 0.5, where the trace rows of the gradient "
                "constraints become redundant; use poisson_ratio = 0.5 exactly (solved without them) or "
                "a value farther from it")
    to_centre = np.linalg.norm(pins - center, axis=1)
    k = int(np.argmin(to_centre))
    cause = f"pin {k} is {to_centre[k] / radius:.3g} radii from the centre"
    if len(pins) > 1:
        d = np.linalg.norm(pins[:, None] - pins[None], axis=-1) + np.eye(len(pins)) * 1e300
        i, j = sorted(int(v) for v in np.unravel_index(np.argmin(d), d.shape))
        if d[i, j] < to_centre[k]:
            cause = f"pins {i} and {j} are {d[i, j] / radius:.3g} radii apart"
    return f"{cause} (the closest pair); space the pins about a radius apart, or thin them"


MAX_CONDITION = 1e13  # a pin system less well conditioned than this (2-norm) is refused as singular
# Up to this many unknowns the condition number is the singular values' exact ratio (0.1 s at 600);
# above, where the SVD costs 20x the solve (3,000 unknowns: 6.5 s against 0.3 s), it is estimated
# from the inverse by power iteration.
EXACT_CONDITION_UP_TO = 600
_POWER_STEPS = 40


def _norm_estimate(apply: Callable[[np.ndarray], np.ndarray], apply_t: Callable[[np.ndarray], np.ndarray],
                   size: int) -> float:
    """‖M‖₂ by power iteration on MᵀM from a fixed start: a lower bound, within a few per cent of it
    after _POWER_STEPS steps unless the top singular values are nearly equal (then near them too)."""
    v = np.random.default_rng(0).normal(size=size)
    v /= np.linalg.norm(v)
    sigma = 0.0
    for _ in range(_POWER_STEPS):
        w = apply(v)
        sigma = float(np.linalg.norm(w))
        if not np.isfinite(sigma) or sigma == 0.0:
            return sigma
        v = apply_t(w)
        v /= np.linalg.norm(v)
    return sigma


def condition_number(matrix: np.ndarray) -> tuple[float, np.ndarray | None]:
    """The 2-norm condition number of a square matrix and, when it was formed, the inverse: exact
    up to EXACT_CONDITION_UP_TO rows, above from ‖M‖₂ and ‖M⁻¹‖₂ by power iteration (inf where the
    inverse cannot be formed)."""
    if len(matrix) <= EXACT_CONDITION_UP_TO:
        return float(np.linalg.cond(matrix)), None
    try:
        inverse = np.linalg.inv(matrix)
    except np.linalg.LinAlgError:
        return float("inf"), None
    if not np.isfinite(inverse).all():
        return float("inf"), None
    size = len(matrix)
    norm = _norm_estimate(lambda v: matrix @ v, lambda w: matrix.T @ w, size)
    inverse_norm = _norm_estimate(lambda v: inverse @ v, lambda w: inverse.T @ w, size)
    return norm * inverse_norm, inverse


def _solve_conditioned(matrix: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray | None, float]:
    """(x with matrix @ x = rhs, or None where the matrix is singular, and its condition number); x
    from the inverse, when condition_number formed it, with one step of iterative refinement."""
    condition, inverse = condition_number(matrix)
    if not condition <= MAX_CONDITION:  # NaN and inf included
        return None, condition
    if inverse is None:
        try:
            return np.linalg.solve(matrix, rhs), condition
        except np.linalg.LinAlgError:
            return None, float("inf")
    x = inverse @ rhs
    return x + inverse @ (rhs - matrix @ x), condition


def solve(*, center: np.ndarray | Sequence[float], pins: np.ndarray | Sequence[Sequence[float]], gradients: bool,
          load_kind: str, load: np.ndarray, ladder: Ladder, radius: float) -> PinSolution:
    """Solve the superposition for one evaluation time.

    Args:
        center: (3,) brush centre x0.
        pins: (n, 3) pin positions.
        gradients: also pin ∇u.
        load_kind: ``displacement`` (Δ), ``force`` (raw f), ``gradient`` (G) or ``force_matrix`` (raw F).
        load: the load value.
        ladder: (eps, weights, a, b) with unused scales dropped.
    """
    pins = np.asarray(pins, np.float64).reshape(-1, 3)
    center = np.asarray(center, np.float64)
    n = len(pins)
    check_pin_count(n, gradients=gradients)
    check_pin_geometry(center, pins, radius)
    here = np.vstack([center[None], pins])
    # the pins' gradient rows only where they are pinned, the centre's where the load is a gradient
    gv, gg = _responses(pins, pins, grab_tensor, ladder, gradient=gradients)
    cgv, cgg = _responses(center[None], pins, grab_tensor, ladder, gradient=load_kind == "gradient")
    rows_value = [gv.reshape(3 * n, 3 * n)]  # u(p_i) from g
    rows_grad = [gg.reshape(9 * n, 3 * n)] if gradients else []
    centre_value = [cgv[0].reshape(3, 3 * n)]
    centre_grad = [cgg[0].reshape(9, -1)]
    if gradients:
        av, ag = _responses(here, pins, affine_tensor, ladder)
        rows_value.append(av[1:].reshape(3 * n, 9 * n))
        rows_grad.append(ag[1:].reshape(9 * n, 9 * n))
        centre_value.append(av[0].reshape(3, 9 * n))
        centre_grad.append(ag[0].reshape(9, 9 * n))
    pin_block = np.vstack([np.hstack(rows_value)] + ([np.hstack(rows_grad)] if gradients else []))
    c_value = np.hstack(centre_value)
    c_grad = np.hstack(centre_grad)
    # The centre's own Kelvinlets, responding at the centre and at the pins.
    cv, cg = _responses(here, center[None], grab_tensor, ladder)
    own_grab_pins = np.vstack([cv[1:].reshape(3 * n, 3)] + ([cg[1:].reshape(9 * n, 3)] if gradients else []))
    av0, ag0 = _responses(here, center[None], affine_tensor, ladder)
    own_aff_pins = np.vstack([av0[1:].reshape(3 * n, 9)] + ([ag0[1:].reshape(9 * n, 9)] if gradients else []))
    m_pins = pin_block.shape[1]
    force, force_matrix = np.zeros(3), np.zeros((3, 3))
    if load_kind in ("force", "force_matrix"):
        known = own_grab_pins @ load if load_kind == "force" else own_aff_pins @ np.asarray(load).ravel()
        matrix, rhs = pin_block, -known
    elif load_kind == "displacement":
        top = np.hstack([cv[0].reshape(3, 3), c_value])
        matrix = np.vstack([top, np.hstack([own_grab_pins, pin_block])])
        rhs = np.concatenate([load, np.zeros(m_pins)])
    else:  # gradient: unknown f and F at the centre, u(x0) = 0 and ∇u(x0) = G
        top = np.hstack([cv[0].reshape(3, 3), av0[0].reshape(3, 9), c_value])
        mid = np.hstack([cg[0].reshape(9, 3), ag0[0].reshape(9, 9), c_grad])
        matrix = np.vstack([top, mid, np.hstack([own_grab_pins, own_aff_pins, pin_block])])
        rhs = np.concatenate([np.zeros(3), np.asarray(load).ravel(), np.zeros(m_pins)])
    # Layout of unknowns and rows: 3-blocks (f, g_i, u rows) and 9-blocks (F, G_i, ∇u rows).
    col_blocks = {"force": [], "force_matrix": [], "displacement": [3], "gradient": [3, 9]}[load_kind]
    row_blocks = {"force": [], "force_matrix": [], "displacement": [3], "gradient": [3, 9]}[load_kind]
    col_blocks = col_blocks + [3] * n + ([9] * n if gradients else [])
    row_blocks = row_blocks + [3] * n + ([9] * n if gradients else [])
    a, b = ladder[2], ladder[3]
    if incompressible(a, b) and 9 in col_blocks:
        G = np.asarray(load, np.float64)
        if load_kind == "gradient" and abs(np.trace(G)) > 1e-12 * max(np.abs(G).max(), 1e-300):
            raise BrushError("a volume change (a trace in the gradient) is impossible for an incompressible "
                             "material: every Kelvinlet is divergence-free at poisson_ratio = 0.5",
                             key="material.poisson_ratio", value=0.5, allowed="poisson_ratio < 0.5 for a trace")
        # Unknown force matrices in the trace-free basis; gradient rows projected on it (trace row dropped).
        expand = _block_diag([TRACE_FREE if k == 9 else np.eye(k) for k in col_blocks])
        project = _block_diag([TRACE_FREE.T if k == 9 else np.eye(k) for k in row_blocks])
        reduced, reduced_rhs = project @ matrix @ expand, project @ rhs
    else:
        reduced, reduced_rhs = matrix, rhs
    x, condition = _solve_conditioned(reduced, reduced_rhs)
    if x is None:
        raise BrushError(f"the pin system is singular (condition number {condition:.3g}): "
                         + _singular_cause(center, pins, radius, a, b, gradients=gradients or load_kind == "gradient"),
                         key="pins", value=pins.tolist())
    if incompressible(a, b) and 9 in col_blocks:
        x = expand @ x
    residual = np.abs(matrix @ x - rhs).max() / max(np.abs(rhs).max(), 1e-300)
    if load_kind == "force":
        force = np.asarray(load, np.float64)
    elif load_kind == "force_matrix":
        force_matrix = np.asarray(load, np.float64)
    elif load_kind == "displacement":
        force, x = x[:3], x[3:]
    else:
        force, force_matrix, x = x[:3], x[3:12].reshape(3, 3), x[12:]
    pin_forces = x[: 3 * n].reshape(n, 3)
    pin_matrices = x[3 * n:].reshape(n, 3, 3) if gradients else None
    return PinSolution(force, force_matrix, pin_forces, pin_matrices, float(residual))


def field_at(points: np.ndarray, solution: PinSolution, *, center: np.ndarray, pins: np.ndarray,
             ladder: Ladder) -> np.ndarray:
    """The pinned brush's displacement at ``points`` (N, 3), float64 (for residual reports)."""
    points = np.atleast_2d(points)
    u = np.einsum("pij,j->pi", grab_tensor(points - center, *ladder), solution.force)
    u += np.einsum("pij,j->pi", affine_tensor(points - center, *ladder), solution.force_matrix.ravel())
    r = points[:, None, :] - np.asarray(pins)[None]
    u += np.einsum("pqij,qj->pi", grab_tensor(r, *ladder), solution.pin_forces)
    if solution.pin_matrices is not None:
        u += np.einsum("pqij,qj->pi", affine_tensor(r, *ladder), solution.pin_matrices.reshape(len(pins), 9))
    return u


def thin(points: np.ndarray, spacing: float) -> np.ndarray:

    """Greedy subset of ``points`` (N, 3) with no two closer than ``spacing`` (grid hashing)."""
    keep: list[int] = []
    cells: dict[tuple[int, ...], list[int]] = {}
    for i, p in enumerate(points):
        key = tuple(np.floor(p / spacing).astype(int))
        near = [j for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
                for j in cells.get((key[0] + dx, key[1] + dy, key[2] + dz), ())]
        if all(np.linalg.norm(points[j] - p) >= spacing for j in near):
            keep.append(i)
            cells.setdefault(key, []).append(i)
    return points[keep]
