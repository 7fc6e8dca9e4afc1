"""RK4 steps and displacements for segments of plain grabs: compact records, several vertices
per thread.

A Warp module of its own, so that a CUDA run of the common case compiles only these few kernels
(not the general kernel with every brush family), and so that its CPU build can use its own
compiler flags.

Each thread of the lane kernels integrates ``lanes`` vertices held as the columns of a 3 × lanes
matrix, and loads each brush record (and moves its centre) once for all of them:
- on the CPU, 32 consecutive vertices per thread, written as loops over the lanes, which LLVM
  vectorizes into full-width SIMD (two AVX-512 registers of float32 lanes, four AVX2 ones). Warp
  unrolls loops of up to 16 iterations, where LLVM's SLP vectorizer takes the unrolled code (it
  did at 16 lanes); at 32 the loops stay loops and LLVM's loop vectorizer takes them. Each
  record's loads and broadcasts serve twice as many vertices as at 16 (measured on a 2-core AMD
  EPYC with AVX-512, 200k × 16 float32, one thread, 16/32/48/64 lanes timed in turns: 32 was
  1.3–1.5× faster than 16 for the plain grab and 1.2–2.6× for every other static family; 48 and
  64 gained on some families and lost on others; unrolling the 32-lane loops was slower);
- on CUDA, blocks of 4 vertices, a coalesced load per lane, and 4 blocks per thread (the plain
  grabs' step loads each block's points while the previous block computes; the mixed step, whose
  families cost more arithmetic, loads them when the block starts); amortizing the record loads over
  four vertices is what lifts the kernel from load-bound to arithmetic-bound (measured on an
  H100 over 2, 4 and 8 lanes and 1, 2 and 4 blocks per thread: 4 × 4 and 4 × 2 were fastest,
  within 1 %, at 1M and 16M vertices, 1 and 16 brushes).
A record is GRAB_ROWS vec4 rows, read on CUDA with 128-bit loads (load_row), and the inner loop
is written instruction by instruction: one reciprocal square root (rsqrt) and multiply-adds.
The CUDA build uses fast math: its float32 error is the same as the IEEE build's (tested against
float64 NumPy on every device).
"""

from typing import Any

import warp as wp

from .constants import AFFINE_ISOTROPIC, AFFINE_ROTATION, AFFINE_SYMMETRIC
from .lanes import CLASSIC_ROWS, COMPOUND_ROWS, FIELD_ROWS, SHARP_ROWS, family_lanes, load_row, rsqrt
from .modules import shape_module

# LLVM's default SLP settings: Warp's global CPU flags cap the SLP recursion depth at 4, which
# keeps the lane loops below from vectorizing fully (measured: 1.8× slower at 16 lanes).
wp.set_module_options({"cpu_compiler_flags": "-march=native", "enable_backward": False, "fast_math": True})


@wp.func
def plain_grab(center: Any, force: Any, k: Any, x: Any):
    """Single-scale regularized grab (Eq. 6) from precomputed k = (ε², a − b, aε²/2, b)."""
    r = x - center
    inv = rsqrt(wp.dot(r, r) + k[0])
    inv3 = inv * inv * inv
    return (k[1] * inv + k[2] * inv3) * force + (k[3] * inv3 * wp.dot(r, force)) * r


def _affine_lanes_of(lanes, module):
    """``affine_lanes(affines, p, tau)`` in ``module``, for blocks of ``lanes`` vertices."""

    @wp.func(module=module)
    def affine_lanes(affines: wp.array(dtype=Any), p: Any, tau: Any):
        """Σ of compact affine records (twist, scale, pinch, affine; single scale) at the block:
        ũ = α F r + β Fᵀr + γ r with β = b/r_e³, α = β − a/r_e³ − (3/2)aε²/r_e⁵ and
        γ = β tr F − 3b (rᵀFr)/r_e⁵. With F = S + W (symmetric and skew parts, W r = w × r) this is
          ũ = (α + β) S r + (α − β) w × r + γ r,   rᵀFr = rᵀSr,
        and a rotation (S = 0, tr F = 0: a twist) keeps only ũ = −(a/r_e³ + (3/2)aε²/r_e⁵) w × r and an
        isotropic S = sI with w = 0 (a scale) only ũ = s(5β − a/r_e³ − (3/2)aε²/r_e⁵ − 3b|r|²/r_e⁵) r;
        a symmetric F (w = 0: a pinch) drops the cross product, and a general F takes both parts in
        one pass."""
        u = p * type(tau)(0.0)
        for r in range(affines.shape[0] // AFFINE_ROWS):
            # (centre, ε²), (centre velocity, tr F), (S00, S11, S22, a), (S01, S02, S12, (3/2)aε²),
            # (w, b), (variant, 0, 0, 0)
            j = r * AFFINE_ROWS
            g0 = load_row(affines, j)
            g1 = load_row(affines, j + 1)
            sd = load_row(affines, j + 2)
            so = load_row(affines, j + 3)
            w = load_row(affines, j + 4)
            variant = wp.int32(load_row(affines, j + 5)[0])
            cx = g0[0] + tau * g1[0]
            cy = g0[1] + tau * g1[1]
            cz = g0[2] + tau * g1[2]
            three_b = type(tau)(3.0) * w[3]
            if variant == AFFINE_ROTATION:
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    inv = rsqrt(g0[3] + rx * rx + ry * ry + rz * rz)
                    inv2 = inv * inv
                    inv3 = inv * inv2
                    q = -(sd[3] * inv3 + so[3] * inv3 * inv2)
                    u[0, lane] = u[0, lane] + q * (w[1] * rz - w[2] * ry)
                    u[1, lane] = u[1, lane] + q * (w[2] * rx - w[0] * rz)
                    u[2, lane] = u[2, lane] + q * (w[0] * ry - w[1] * rx)
            elif variant == AFFINE_ISOTROPIC:
                five_b = type(tau)(5.0) * w[3]
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    d2 = rx * rx + ry * ry + rz * rz
                    inv = rsqrt(g0[3] + d2)
                    inv2 = inv * inv
                    inv3 = inv * inv2
                    inv5 = inv3 * inv2
                    q = sd[0] * ((five_b - sd[3]) * inv3 - (so[3] + three_b * d2) * inv5)
                    u[0, lane] = u[0, lane] + q * rx
                    u[1, lane] = u[1, lane] + q * ry
                    u[2, lane] = u[2, lane] + q * rz
            elif variant == AFFINE_SYMMETRIC:  # w = 0
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    inv = rsqrt(g0[3] + rx * rx + ry * ry + rz * rz)
                    inv2 = inv * inv
                    inv3 = inv * inv2
                    inv5 = inv3 * inv2
                    srx = sd[0] * rx + so[0] * ry + so[1] * rz
                    sry = so[0] * rx + sd[1] * ry + so[2] * rz
                    srz = so[1] * rx + so[2] * ry + sd[2] * rz
                    beta = w[3] * inv3
                    apb = beta + beta - sd[3] * inv3 - so[3] * inv5
                    gamma = beta * g1[3] - three_b * inv5 * (rx * srx + ry * sry + rz * srz)
                    u[0, lane] = u[0, lane] + apb * srx + gamma * rx
                    u[1, lane] = u[1, lane] + apb * sry + gamma * ry
                    u[2, lane] = u[2, lane] + apb * srz + gamma * rz
            else:  # general: both parts in one pass
                for lane in range(lanes):
                    rx = p[0, lane] - cx
                    ry = p[1, lane] - cy
                    rz = p[2, lane] - cz
                    inv = rsqrt(g0[3] + rx * rx + ry * ry + rz * rz)
                    inv2 = inv * inv
                    inv3 = inv * inv2
                    inv5 = inv3 * inv2
                    srx = sd[0] * rx + so[0] * ry + so[1] * rz
                    sry = so[0] * rx + sd[1] * ry + so[2] * rz
                    srz = so[1] * rx + so[2] * ry + sd[2] * rz
                    beta = w[3] * inv3
                    amb = -(sd[3] * inv3 + so[3] * inv5)
                    apb = beta + beta + amb
                    gamma = beta * g1[3] - three_b * inv5 * (rx * srx + ry * sry + rz * srz)
                    u[0, lane] = u[0, lane] + apb * srx + gamma * rx + amb * (w[1] * rz - w[2] * ry)
                    u[1, lane] = u[1, lane] + apb * sry + gamma * ry + amb * (w[2] * rx - w[0] * rz)
                    u[2, lane] = u[2, lane] + apb * srz + gamma * rz + amb * (w[0] * ry - w[1] * rx)
        return u

    return affine_lanes


def static_lanes_of(lanes, module, families):
    """``static_lanes(affines, compounds, classics, fields, sharps, p, tau)`` in ``module``: Σ of the
    compact records of the lane families but the plain grabs (MIXED_FAMILIES[1:], kernels/lanes.py's
    layouts) at a block of ``lanes`` vertices, compiled with the loops of those in ``families`` only
    (wp.static); the mixed and the dynamic lane kernels take it."""
    affine_lanes = _affine_lanes_of(lanes, module)
    classic_lanes, vector_field_lanes, sharp_lanes, compound_lanes = family_lanes(lanes, module)

    @wp.func(module=module)
    def static_lanes(affines: wp.array(dtype=Any), compounds: wp.array(dtype=Any), classics: wp.array(dtype=Any),
                     fields: wp.array(dtype=Any), sharps: wp.array(dtype=Any), p: Any, tau: Any):
        u = p * type(tau)(0.0)
        if wp.static("affines" in families):
            u = u + affine_lanes(affines, p, tau)
        if wp.static("compounds" in families):
            u = u + compound_lanes(compounds, p, tau)
        if wp.static("classics" in families):
            u = u + classic_lanes(classics, p, tau)
        if wp.static("fields" in families):
            u = u + vector_field_lanes(fields, p, tau)
        if wp.static("sharps" in families):
            u = u + sharp_lanes(sharps, p, tau)
        return u

    return static_lanes


def _lane_parts(lanes, module):
    """The per-block functions of the lane kernels (``lanes`` vertices per block): the field of
    compact grab records at a 3 × lanes block of points, and the block's load and store."""

    @wp.func(module=module)
    def field_lanes(grabs: wp.array(dtype=Any), p: Any, tau: Any):
        u = p * type(tau)(0.0)
        # A loop over records, not range(0, rows, GRAB_ROWS): LLVM does not vectorize the lanes
        # inside a stepped range (measured 1.5× slower on the CPU).
        for r in range(grabs.shape[0] // GRAB_ROWS):
            # (centre, ε²), (centre velocity, a − b), (force, aε²/2), (b, 0, 0, 0)
            j = r * GRAB_ROWS
            g0 = load_row(grabs, j)
            g1 = load_row(grabs, j + 1)
            g2 = load_row(grabs, j + 2)
            b_term = load_row(grabs, j + 3)[0]
            cx = g0[0] + tau * g1[0]
            cy = g0[1] + tau * g1[1]
            cz = g0[2] + tau * g1[2]
            f = g2
            for lane in range(lanes):
                # Ordered for multiply-adds: ε² + rx² + ry² + rz² is three, each sum's update two.
                rx = p[0, lane] - cx
                ry = p[1, lane] - cy
                rz = p[2, lane] - cz
                inv = rsqrt(g0[3] + rx * rx + ry * ry + rz * rz)
                inv3 = inv * inv * inv
                a = g1[3] * inv + g2[3] * inv3
                b = b_term * inv3 * (rx * f[0] + ry * f[1] + rz * f[2])
                u[0, lane] = u[0, lane] + a * f[0] + b * rx
                u[1, lane] = u[1, lane] + a * f[1] + b * ry
                u[2, lane] = u[2, lane] + a * f[2] + b * rz
        return u

    @wp.func(module=module)
    def load_lanes(x_in: wp.array(dtype=Any), block: wp.int32, block_step: wp.int32, lane_step: wp.int32, p: Any):
        n = x_in.shape[0]
        for lane in range(lanes):
            x = x_in[wp.min(block * block_step + lane * lane_step, n - 1)]
            p[0, lane] = x[0]
            p[1, lane] = x[1]
            p[2, lane] = x[2]
        return p

    @wp.func(module=module)
    def store_lanes(out: wp.array(dtype=Any), q: Any, block: wp.int32, block_step: wp.int32, lane_step: wp.int32):
        n = out.shape[0]
        if block < (n + lanes - 1) // lanes:
            for lane in range(lanes):
                i = block * block_step + lane * lane_step
                if i < n:
                    out[i] = type(out[0])(q[0, lane], q[1, lane], q[2, lane])

    return field_lanes, load_lanes, store_lanes


def _lane_kernel(lanes, chunks=1):
    """The RK4 step (rk4_step over compact records) and the displacement kernels of plain grabs,
    with ``lanes`` vertices per block, held as the columns of a 3 × lanes matrix, and ``chunks``
    blocks per thread.

    Vertex ``lane`` of block ``b`` is ``b * block_step + lane * lane_step``: contiguous blocks on
    the CPU (block_step = lanes, lane_step = 1, so a block is one SIMD register), and on CUDA a
    warp-wide coalesced load per lane (block_step = 1, lane_step = number of blocks). Thread
    ``t`` takes blocks t, t + thread_step, ...; it loads the next block's points before it works
    on the current one, so that a thread's memory traffic overlaps its arithmetic. Each record is
    loaded and its centre moved once per block for all its lanes. Indices past the last vertex
    load the last vertex and store nothing. ``zero`` is a zero 3 × lanes matrix that fixes the
    overload's precision.
    """
    module = shape_module(__name__, "grab", lanes, chunks)
    field_lanes, load_lanes, store_lanes = _lane_parts(lanes, module)

    @wp.kernel(module=module)
    def step(
        grabs_a: wp.array(dtype=Any),
        grabs_b: wp.array(dtype=Any),
        grabs_c: wp.array(dtype=Any),
        clock: wp.array(dtype=Any),
        slot: wp.int32,
        zero: Any,
        block_step: wp.int32,
        lane_step: wp.int32,
        thread_step: wp.int32,
        x_in: wp.array(dtype=Any),
        x_out: wp.array(dtype=Any),
    ):
        first = wp.tid()
        tau_a = clock[slot]
        tau_b = clock[slot + 1]
        tau_c = clock[slot + 2]
        h = clock[slot + 3]
        half = h * type(h)(0.5)
        sixth = h / type(h)(6.0)
        p_next = load_lanes(x_in, first, block_step, lane_step, zero)
        for chunk in range(chunks):
            block = first + chunk * thread_step
            p = p_next
            if chunk + 1 < chunks:
                p_next = load_lanes(x_in, block + thread_step, block_step, lane_step, zero)
            k1 = field_lanes(grabs_a, p, tau_a)
            k2 = field_lanes(grabs_b, p + half * k1, tau_b)
            k3 = field_lanes(grabs_b, p + half * k2, tau_b)
            k4 = field_lanes(grabs_c, p + h * k3, tau_c)
            store_lanes(x_out, p + sixth * (k1 + type(h)(2.0) * (k2 + k3) + k4), block, block_step, lane_step)

    @wp.kernel(module=module)
    def evaluate(
        grabs: wp.array(dtype=Any),
        tau: Any,
        zero: Any,
        block_step: wp.int32,
        lane_step: wp.int32,
        thread_step: wp.int32,
        points: wp.array(dtype=Any),
        out: wp.array(dtype=Any),
    ):
        """out = Σ of the grabs at the points, tau seconds into the segment (blocks as in step)."""
        first = wp.tid()
        p_next = load_lanes(points, first, block_step, lane_step, zero)
        for chunk in range(chunks):
            block = first + chunk * thread_step
            p = p_next
            if chunk + 1 < chunks:
                p_next = load_lanes(points, block + thread_step, block_step, lane_step, zero)
            store_lanes(out, field_lanes(grabs, p, tau), block, block_step, lane_step)

    for row, vec, scalar in ((wp.vec4f, wp.vec3f, wp.float32), (wp.vec4d, wp.vec3d, wp.float64)):
        zero = wp.types.matrix(shape=(3, lanes), dtype=scalar)
        wp.overload(step, {**_step_types(row, vec, scalar), "zero": zero})
        wp.overload(evaluate, {"grabs": wp.array(dtype=row), "tau": scalar, "zero": zero,
                               "points": wp.array(dtype=vec), "out": wp.array(dtype=vec)})
    return step, evaluate


def _mixed_kernel(lanes, chunks=1, families=None):
    """The RK4 step and displacement kernels of segments of lane-capable records: the grab lane
    kernels with the compact affine (``affine_lanes``), compound, classic, vector-field and sharp
    records (kernels/lanes.py) summed in each stage. A family with no record costs an empty loop.
    ``families`` (a subset of MIXED_FAMILIES; default all): the kernels take every family's
    arrays but compile only these families' loops."""
    families = tuple(MIXED_FAMILIES if families is None else families)
    tag = "" if families == MIXED_FAMILIES else "_" + "".join(str(MIXED_FAMILIES.index(f)) for f in families)
    module = shape_module(__name__, "mixed" + tag, lanes, chunks)
    field_lanes, load_lanes, store_lanes = _lane_parts(lanes, module)
    static_lanes = static_lanes_of(lanes, module, families)
    has_static = any(f != "grabs" for f in families)

    @wp.func(module=module)
    def every(grabs: wp.array(dtype=Any), affines: wp.array(dtype=Any), compounds: wp.array(dtype=Any),
              classics: wp.array(dtype=Any), fields: wp.array(dtype=Any), sharps: wp.array(dtype=Any), p: Any,
              tau: Any):
        u = p * type(tau)(0.0)
        if wp.static("grabs" in families):
            u = u + field_lanes(grabs, p, tau)
        if wp.static(has_static):
            u = u + static_lanes(affines, compounds, classics, fields, sharps, p, tau)
        return u

    @wp.kernel(module=module)
    def step(
        grabs_a: wp.array(dtype=Any),
        grabs_b: wp.array(dtype=Any),
        grabs_c: wp.array(dtype=Any),
        affines_a: wp.array(dtype=Any),
        affines_b: wp.array(dtype=Any),
        affines_c: wp.array(dtype=Any),
        compounds_a: wp.array(dtype=Any),
        compounds_b: wp.array(dtype=Any),
        compounds_c: wp.array(dtype=Any),
        classics_a: wp.array(dtype=Any),
        classics_b: wp.array(dtype=Any),
        classics_c: wp.array(dtype=Any),
        fields_a: wp.array(dtype=Any),
        fields_b: wp.array(dtype=Any),
        fields_c: wp.array(dtype=Any),
        sharps_a: wp.array(dtype=Any),
        sharps_b: wp.array(dtype=Any),
        sharps_c: wp.array(dtype=Any),
        clock: wp.array(dtype=Any),
        slot: wp.int32,
        zero: Any,
        block_step: wp.int32,
        lane_step: wp.int32,
        thread_step: wp.int32,
        x_in: wp.array(dtype=Any),
        x_out: wp.array(dtype=Any),
    ):
        first = wp.tid()
        tau_a = clock[slot]
        tau_b = clock[slot + 1]
        tau_c = clock[slot + 2]
        h = clock[slot + 3]
        half = h * type(h)(0.5)
        sixth = h / type(h)(6.0)
        for chunk in range(chunks):
            # Each block's points loaded when it starts (not while the previous block computes, as
            # the plain grabs' step does) and k2 + k3 summed as soon as k3 is known: on CUDA the
            # float32 step of the affine, sharp and vector-field families then takes 128 registers
            # instead of 149–168 (two 256-thread blocks a multiprocessor instead of one), and measured on an
            # H100 at 1M × 16 their rates rose 1.12–1.27× (affine 363 → 409 G evaluations/s, sharp
            # cusp bi-Laplacian 358 → 402; README: GPU). The same operations in the same order.
            block = first + chunk * thread_step
            p = load_lanes(x_in, block, block_step, lane_step, zero)
            k1 = every(grabs_a, affines_a, compounds_a, classics_a, fields_a, sharps_a, p, tau_a)
            k = every(grabs_b, affines_b, compounds_b, classics_b, fields_b, sharps_b, p + half * k1, tau_b)
            k23 = k
            k = every(grabs_b, affines_b, compounds_b, classics_b, fields_b, sharps_b, p + half * k, tau_b)
            k23 = k23 + k
            k = every(grabs_c, affines_c, compounds_c, classics_c, fields_c, sharps_c, p + h * k, tau_c)
            store_lanes(x_out, p + sixth * (k1 + type(h)(2.0) * k23 + k), block, block_step, lane_step)

    @wp.kernel(module=module)
    def evaluate(
        grabs: wp.array(dtype=Any),
        affines: wp.array(dtype=Any),
        compounds: wp.array(dtype=Any),
        classics: wp.array(dtype=Any),
        fields: wp.array(dtype=Any),
        sharps: wp.array(dtype=Any),
        tau: Any,
        zero: Any,
        block_step: wp.int32,
        lane_step: wp.int32,
        thread_step: wp.int32,
        points: wp.array(dtype=Any),
        out: wp.array(dtype=Any),
    ):
        first = wp.tid()
        p_next = load_lanes(points, first, block_step, lane_step, zero)
        for chunk in range(chunks):
            block = first + chunk * thread_step
            p = p_next
            if chunk + 1 < chunks:
                p_next = load_lanes(points, block + thread_step, block_step, lane_step, zero)
            store_lanes(out, every(grabs, affines, compounds, classics, fields, sharps, p, tau), block, block_step,
                        lane_step)

    for row, vec, scalar in ((wp.vec4f, wp.vec3f, wp.float32), (wp.vec4d, wp.vec3d, wp.float64)):
        zero = wp.types.matrix(shape=(3, lanes), dtype=scalar)
        rows = wp.array(dtype=row)
        arrays = {f"{name}_{stage}": rows for name in MIXED_FAMILIES[1:] for stage in "abc"}
        wp.overload(step, {**_step_types(row, vec, scalar), **arrays, "zero": zero})
        wp.overload(evaluate, {**{name: rows for name in MIXED_FAMILIES}, "tau": scalar, "zero": zero,
                               "points": wp.array(dtype=vec), "out": wp.array(dtype=vec)})
    return step, evaluate


def _step_types(row, vec, scalar):
    grabs = wp.array(dtype=row)
    return {"grabs_a": grabs, "grabs_b": grabs, "grabs_c": grabs, "clock": wp.array(dtype=scalar),
            "x_in": wp.array(dtype=vec), "x_out": wp.array(dtype=vec)}


GRAB_ROWS = 4  # vec4 rows per compact grab record (packing.grabs_to_device writes them)
AFFINE_ROWS = 6  # vec4 rows per compact affine record (packing.affines_to_device writes them)
# the mixed kernel's record families, in argument order, and each one's rows per record
MIXED_FAMILIES = ("grabs", "affines", "compounds", "classics", "fields", "sharps")
MIXED_ROWS = (GRAB_ROWS, AFFINE_ROWS, COMPOUND_ROWS, CLASSIC_ROWS, FIELD_ROWS, SHARP_ROWS)
CPU_LANES, CPU_CHUNKS = 32, 1
CUDA_LANES, CUDA_CHUNKS = 4, 4
_LANE_KERNELS = {shape: _lane_kernel(*shape) for shape in ((CPU_LANES, CPU_CHUNKS), (CUDA_LANES, CUDA_CHUNKS))}
_MIXED_KERNELS = {shape: _mixed_kernel(*shape) for shape in ((CPU_LANES, CPU_CHUNKS), (CUDA_LANES, CUDA_CHUNKS))}


def _kernels(lanes, chunks, *, mixed=False, families=None):
    """The (step, evaluate) kernels of one lane shape (the mixed kernels of ``families`` only, when
    given), made if not yet."""
    if mixed and families is not None:
        return _mixed_kernels(lanes, chunks, families)
    table, make = (_MIXED_KERNELS, _mixed_kernel) if mixed else (_LANE_KERNELS, _lane_kernel)
    return table.get((lanes, chunks)) or table.setdefault((lanes, chunks), make(lanes, chunks))


def prepare_mixed(stages, device, *, lanes=None, chunks=None, specialized=True):
    """Make and load the mixed kernels that launch_rk4_mixed over ``stages`` (its six family
    arguments) takes on ``device``. Call it before launching from several threads: the kernels of
    a family set are made on first use, and two threads that make them, or load their module, at
    once race."""
    device = wp.get_device(device)
    lanes, chunks = _shape(device, lanes, chunks)
    step, _ = _kernels(lanes, chunks, mixed=True, families=_present(stages, specialized))
    wp.load_module(step.module, device=device)


def _lane_launch(n, lanes, chunks, scalar, device, *, mixed=False, families=None):
    """(step and evaluate kernels, thread count, their layout arguments) of one lane shape (the
    mixed kernels of ``families`` only, when given)."""
    kernels = _kernels(lanes, chunks, mixed=mixed, families=families)
    blocks = (n + lanes - 1) // lanes
    threads = (blocks + chunks - 1) // chunks
    zero = wp.types.matrix(shape=(3, lanes), dtype=scalar)()
    block_step, lane_step = (1, blocks) if device.is_cuda else (lanes, 1)
    return kernels, threads, [zero, block_step, lane_step, threads]


def cuda_mixed_kernels(families):
    """The CUDA shape's mixed kernels of ``families`` (MIXED_FAMILIES names, in that order), made
    if not yet (tools/cuda_prebuild.py builds them ahead of time)."""
    families = tuple(families)
    return _kernels(CUDA_LANES, CUDA_CHUNKS, mixed=True, families=None if families == MIXED_FAMILIES else families)


def _mixed_kernels(lanes, chunks, families):
    key = (lanes, chunks, families)
    return _MIXED_KERNELS.get(key) or _MIXED_KERNELS.setdefault(key, _mixed_kernel(lanes, chunks, families))


def _check_rows(*rows, per=GRAB_ROWS, what="grab"):
    """load_row reads rows by raw index: the arrays must be contiguous, ``per`` rows a record."""
    for r in rows:
        if not r.is_contiguous or r.shape[0] % per:
            raise ValueError(f"{what} records must be a contiguous array of {per} rows per {what}, "
                             f"got shape {r.shape} (contiguous: {r.is_contiguous})")


def _shape(device, lanes, chunks):
    lanes = lanes or (CUDA_LANES if device.is_cuda else CPU_LANES)
    return lanes, chunks or (CUDA_CHUNKS if device.is_cuda else CPU_CHUNKS)


def launch_rk4_grabs(records, clock, slot, x_in, x_out, *, device, lanes=None, chunks=None):
    """One RK4 step over compact grab records (arguments as for launch_rk4; each of ``records`` is
    an array of GRAB_ROWS vec4f/vec4d rows per grab), ``lanes`` vertices per block and ``chunks``
    blocks per thread (defaults: CPU_* on the CPU, CUDA_* on CUDA)."""
    device = wp.get_device(device)
    _check_rows(*records)
    lanes, chunks = _shape(device, lanes, chunks)
    (step, _), threads, layout = _lane_launch(x_in.shape[0], lanes, chunks, clock.dtype, device)
    wp.launch(step, dim=threads, inputs=[*records, clock, slot, *layout, x_in], outputs=[x_out], device=device)


def launch_evaluate_grabs(grabs, tau, points, out, *, device, lanes=None, chunks=None):
    """out[i] = Σ of the compact grab records at points[i], tau seconds into the segment."""
    device = wp.get_device(device)
    _check_rows(grabs)
    lanes, chunks = _shape(device, lanes, chunks)
    scalar = wp.float64 if points.dtype == wp.vec3d else wp.float32
    (_, evaluate), threads, layout = _lane_launch(points.shape[0], lanes, chunks, scalar, device)
    wp.launch(evaluate, dim=threads, inputs=[grabs, scalar(tau), *layout, points], outputs=[out], device=device)


def _present(stages, specialized):
    """The families with a record in any stage (a tuple of MIXED_FAMILIES names), unless all of them
    or ``specialized`` is False: their own mixed kernels compile only those families' loops, which
    runs faster (on the 2-core AMD EPYC CPU, 200k × 16 float32, one kernel launch: a general affine
    segment 0.71–0.72 → 0.82–0.83 G evaluations/s, pinch 0.94–0.95 → 1.16–1.17, field.rotate 0.86 →
    1.14–1.17, twist 1.10–1.13 → 1.39–1.41; benchmarks/cpu_2core_family_variants_amd.json). Else
    None: the kernels of every family."""
    if not specialized:
        return None
    present = tuple(name for name, arrays in zip(MIXED_FAMILIES, stages)
                    if arrays is not None and any(a.shape[0] for a in arrays))
    return None if present == MIXED_FAMILIES or not present else present


def _mixed_rows(stages, scalar, device):
    """Each family's stage arrays, checked (a family passed as None: no record)."""
    row = wp.vec4d if scalar == wp.float64 else wp.vec4f
    count = max(len(arrays) for arrays in stages if arrays is not None)
    out = []
    for name, per, arrays in zip(MIXED_FAMILIES, MIXED_ROWS, stages):
        if arrays is None:
            arrays = (wp.zeros(0, dtype=row, device=device),) * count
        _check_rows(*arrays, per=per, what=name[:-1])
        out += arrays
    return out


def launch_rk4_mixed(grabs, affines, compounds, clock, slot, x_in, x_out, *, device, classics=None, fields=None,
                     sharps=None, lanes=None, chunks=None, specialized=True):
    """One RK4 step over compact grab, affine, compound, classic, vector-field and sharp records
    (each a tuple of the three stage arrays, as for launch_rk4_grabs; any may hold no record, and
    classics, fields and sharps may be None). ``specialized`` (default True): run kernels compiled
    for the families with records only; False: the kernels of every family."""
    device = wp.get_device(device)
    stages = (grabs, affines, compounds, classics, fields, sharps)
    rows = _mixed_rows(stages, clock.dtype, device)
    lanes, chunks = _shape(device, lanes, chunks)
    (step, _), threads, layout = _lane_launch(x_in.shape[0], lanes, chunks, clock.dtype, device, mixed=True,
                                              families=_present(stages, specialized))
    wp.launch(step, dim=threads, inputs=[*rows, clock, slot, *layout, x_in], outputs=[x_out], device=device)


def launch_evaluate_mixed(grabs, affines, compounds, tau, points, out, *, device, classics=None, fields=None,
                          sharps=None, lanes=None, chunks=None, specialized=True):
    """out[i] = Σ of the compact records (as for launch_rk4_mixed, one array each) at points[i], tau
    seconds into the segment."""
    device = wp.get_device(device)
    scalar = wp.float64 if points.dtype == wp.vec3d else wp.float32
    families = [None if a is None else (a,) for a in (grabs, affines, compounds, classics, fields, sharps)]
    rows = _mixed_rows(families, scalar, device)
    lanes, chunks = _shape(device, lanes, chunks)
    (_, evaluate), threads, layout = _lane_launch(points.shape[0], lanes, chunks, scalar, device, mixed=True,
                                                  families=_present(families, specialized))
    wp.launch(evaluate, dim=threads, inputs=[*rows, scalar(tau), *layout, points], outputs=[out], device=device)
