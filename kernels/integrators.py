"""Field evaluation and time-integration kernels, one launch per step over all vertices.

Each kernel loops over the active brushes in-kernel (``field_at``); the launchers below and those
of kernels/grab.py (the plain-grab fast path) are the only places that call ``wp.launch``. Generic
kernels are overloaded for float32 and float64 here, before any launch.
"""

from typing import Any

import warp as wp

from .brush import BrushF32, BrushF64
from .field import field_at

# Nothing differentiates through these kernels: no adjoints to generate and compile.
wp.set_module_options({"enable_backward": False})


@wp.kernel
def evaluate_field(
    brushes: wp.array(dtype=Any),
    targets: wp.array2d(dtype=wp.uint8),
    mesh_index: wp.array(dtype=wp.int32),
    tau: Any,
    points: wp.array(dtype=Any),
    out: wp.array(dtype=Any),
):
    i = wp.tid()
    out[i] = field_at(brushes, targets, mesh_index[i], points[i], tau)


@wp.kernel
def add_displacement(points: wp.array(dtype=Any), u: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """out = points + u (rest-mode dynamic displacement added to the simulated positions)."""
    i = wp.tid()
    out[i] = points[i] + u[i]


@wp.kernel
def add_soft_limited(points: wp.array(dtype=Any), u: wp.array(dtype=Any), limit: Any, tiny: Any,
                     out: wp.array(dtype=Any)):
    """out = points + u·L·tanh(|u|/L)/|u|: u bounded softly by L (unchanged to first order while |u| ≪ L)."""
    i = wp.tid()
    v = u[i]
    n = wp.length(v)
    if n > tiny:  # below (1e-6 L), tanh(x)/x = 1 − x²/3 + … is 1 to rounding
        v = v * (limit * wp.tanh(n / limit) / n)
    out[i] = points[i] + v


@wp.kernel
def add_soft_limited_rate(points: wp.array(dtype=Any), u: wp.array(dtype=Any), rate: wp.array(dtype=Any),
                          limit: Any, tiny: Any, out: wp.array(dtype=Any)):
    """out = points + J(u) u̇, J the Jacobian of u ↦ L tanh(|u|/L) u/|u|:
    J = (L tanh(n/L)/n)(I − ûûᵀ) + sech²(n/L) ûûᵀ (the identity below 1e-6 L)."""
    i = wp.tid()
    v = rate[i]
    n = wp.length(u[i])
    if n > tiny:
        d = u[i] / n
        along = wp.dot(d, v) * d
        th = wp.tanh(n / limit)
        v = (limit * th / n) * (v - along) + (type(n)(1.0) - th * th) * along
    out[i] = points[i] + v


# The step kernels take one brush array per stage time: a (t), b (t + h/2), c (t + h). Usually all
# three are one cached array; a pinned moving stroke solves its pins at each stage time, so it
# packs three. They read the step's times from a device "clock": clock[slot : slot + 4] =
# (tau_a, tau_b, tau_c, h), each tau the stage's time since its array's reference time. With the
# times in device memory, a frame's launches can be captured once as a CUDA graph and replayed
# with new times (Simulator.advance).
CLOCK_STRIDE = wp.constant(4)


@wp.kernel
def euler_step(
    brushes_a: wp.array(dtype=Any),
    targets: wp.array2d(dtype=wp.uint8),
    mesh_index: wp.array(dtype=wp.int32),
    clock: wp.array(dtype=Any),
    slot: wp.int32,
    x_in: wp.array(dtype=Any),
    x_out: wp.array(dtype=Any),
):
    """Explicit Euler: x' = x + h v(x, t)."""
    i = wp.tid()
    tau_a = clock[slot]
    h = clock[slot + 3]
    x = x_in[i]
    x_out[i] = x + h * field_at(brushes_a, targets, mesh_index[i], x, tau_a)


@wp.kernel
def rk4_step(
    brushes_a: wp.array(dtype=Any),
    brushes_b: wp.array(dtype=Any),
    brushes_c: wp.array(dtype=Any),
    targets: wp.array2d(dtype=wp.uint8),
    mesh_index: wp.array(dtype=wp.int32),
    clock: wp.array(dtype=Any),
    slot: wp.int32,
    x_in: wp.array(dtype=Any),
    x_out: wp.array(dtype=Any),
):
    """Classical RK4 with its stages at t, t + h/2, t + h/2, t + h (fused: one launch per step)."""
    i = wp.tid()
    tau_a = clock[slot]
    tau_b = clock[slot + 1]
    tau_c = clock[slot + 2]
    h = clock[slot + 3]
    m = mesh_index[i]
    x = x_in[i]
    half = h * type(h)(0.5)
    k1 = field_at(brushes_a, targets, m, x, tau_a)
    k2 = field_at(brushes_b, targets, m, x + half * k1, tau_b)
    k3 = field_at(brushes_b, targets, m, x + half * k2, tau_b)
    k4 = field_at(brushes_c, targets, m, x + h * k3, tau_c)
    x_out[i] = x + (h / type(h)(6.0)) * (k1 + type(h)(2.0) * (k2 + k3) + k4)


@wp.kernel
def implicit_euler_step(
    brushes_c: wp.array(dtype=Any),
    targets: wp.array2d(dtype=wp.uint8),
    mesh_index: wp.array(dtype=wp.int32),
    clock: wp.array(dtype=Any),
    slot: wp.int32,
    tolerance: Any,
    max_iterations: wp.int32,
    x_in: wp.array(dtype=Any),
    x_out: wp.array(dtype=Any),
    iterations: wp.array(dtype=wp.int32),
):
    """Implicit Euler x' = x + h v(x', t + h), solved per vertex by fixed-point iteration.

    Stops when an update moves the iterate by at most ``tolerance`` (scene units); writes the
    iteration count, or max_iterations + 1 when the cap was hit without converging.
    """
    i = wp.tid()
    tau_c = clock[slot + 2]
    h = clock[slot + 3]
    m = mesh_index[i]
    x = x_in[i]
    y = x + h * field_at(brushes_c, targets, m, x, tau_c)
    count = max_iterations + 1
    for k in range(max_iterations):
        y_next = x + h * field_at(brushes_c, targets, m, y, tau_c)
        change = wp.length(y_next - y)
        y = y_next
        if change <= tolerance:
            count = k + 1
            break
    x_out[i] = y
    iterations[i] = count


_PRECISIONS = ((BrushF32, wp.vec3f, wp.float32), (BrushF64, wp.vec3d, wp.float64))
for _brush, _vec, _scalar in _PRECISIONS:
    _arr = wp.array(dtype=_brush)
    _io = {"clock": wp.array(dtype=_scalar), "x_in": wp.array(dtype=_vec), "x_out": wp.array(dtype=_vec)}
    wp.overload(evaluate_field, {"brushes": _arr, "tau": _scalar, "points": wp.array(dtype=_vec),
                                 "out": wp.array(dtype=_vec)})
    wp.overload(add_displacement, {"points": wp.array(dtype=_vec), "u": wp.array(dtype=_vec),
                                   "out": wp.array(dtype=_vec)})
    wp.overload(euler_step, {"brushes_a": _arr, **_io})
    wp.overload(rk4_step, {"brushes_a": _arr, "brushes_b": _arr, "brushes_c": _arr, **_io})
    wp.overload(implicit_euler_step, {"brushes_c": _arr, "tolerance": _scalar, **_io})


def launch_evaluate(brushes, targets, mesh_index, tau, points, out, *, device):
    """out[i] = Σ_b u_b(points[i]) at tau seconds into the segment."""
    wp.launch(evaluate_field, dim=points.shape[0], inputs=[brushes, targets, mesh_index, tau, points],
              outputs=[out], device=device)


def launch_add_displacement(points, u, out, *, device):
    wp.launch(add_displacement, dim=points.shape[0], inputs=[points, u], outputs=[out], device=device)


def launch_add_soft_limited(points, u, limit, out, *, device):
    """out = points + u bounded softly by ``limit`` (a float of the arrays' precision)."""
    scalar = wp.float64 if u.dtype == wp.vec3d else wp.float32
    wp.launch(add_soft_limited, dim=points.shape[0], inputs=[points, u, scalar(limit), scalar(1.0e-6 * limit)],
              outputs=[out], device=device)


def launch_add_soft_limited_rate(points, u, rate, limit, out, *, device):
    """out = points + the rate of the soft-limited displacement (u, its raw rate ``rate``)."""
    scalar = wp.float64 if u.dtype == wp.vec3d else wp.float32
    wp.launch(add_soft_limited_rate, dim=points.shape[0],
              inputs=[points, u, rate, scalar(limit), scalar(1.0e-6 * limit)], outputs=[out], device=device)


def launch_euler(records, targets, mesh_index, clock, slot, x_in, x_out, *, device):
    """One explicit Euler step; ``records`` = the brush arrays at t, t + h/2, t + h; the step's
    times at clock[slot : slot + 4]."""
    wp.launch(euler_step, dim=x_in.shape[0], inputs=[records[0], targets, mesh_index, clock, slot, x_in],
              outputs=[x_out], device=device)


def launch_rk4(records, targets, mesh_index, clock, slot, x_in, x_out, *, device):
    """One fused RK4 step over all vertices (arguments as for launch_euler)."""
    wp.launch(rk4_step, dim=x_in.shape[0], inputs=[*records, targets, mesh_index, clock, slot, x_in],
              outputs=[x_out], device=device)


def launch_implicit_euler(records, targets, mesh_index, clock, slot, tolerance, max_iterations, x_in, x_out,
                          iterations, *, device):
    """One implicit Euler step; ``iterations`` receives the per-vertex iteration counts."""
    wp.launch(implicit_euler_step, dim=x_in.shape[0],
              inputs=[records[2], targets, mesh_index, clock, slot, tolerance, max_iterations, x_in],
              outputs=[x_out, iterations], device=device)
