"""Closed-form evaluation of a record array of dynamic Kelvinlets only, at one time for every vertex.

The general kernel (``field_at``) evaluates each dynamic record near its centre by the series of
kernels/dynamic.py, regenerating the Gegenbauer recurrences and the powers of y = s/S² for every
vertex, though the series' coefficients depend only on the record and the time. Here, for one
evaluation time:

1. ``series_coefficients`` (one thread per record) writes, for each wave speed γ ∈ {β, α}, the
   polynomials in y of V, V' and V'' (the series of ``dynamic_V``, its constant factors folded in)
   and the wave's S², switch threshold and 1/S² into one float64 row per record (ROW entries);
2. ``evaluate_dynamic`` (one thread per vertex) sums the records as ``field_at`` does, taking
   (V, V', V'') of each wave by Horner from those polynomials where r < SERIES_SWITCH·S and from
   the direct closed forms (``dynamic_V_direct``, the same function as the general kernel's) elsewhere.

The series/direct decision, the centre, r and the combinations (A, B, ∂rA/r, ∂rB/r) are computed
exactly as in the general kernel, so the two paths differ only by the rounding of the series sums.
"""

from typing import Any

import warp as wp

from .brush import BrushF32, BrushF64
from .constants import KIND_DYNAMIC_AFFINE, KIND_DYNAMIC_GRAB, RESPONSE_PULSE, RESPONSE_PULSE_RATE, RESPONSE_PUSH
from .dynamic import (
    _PI,
    SERIES_ORDER,
    SERIES_SWITCH,
    dynamic_V_direct,
    gegenbauer_next,
    gegenbauer_start,
    series_weights,
)
from .modules import shape_module

wp.set_module_options({"enable_backward": False})

# One coefficient row per record: wave β at [0, WAVE), wave α at [WAVE, 2·WAVE). Inside a wave:
# S², the switch threshold (SERIES_SWITCH·S)², 1/S², k₂ = 1/(16πργ²) (the push's exact 2/r_e part),
# then the polynomials in y of V (TERMS coefficients, constant term first), V' (TERMS − 1) and V'' (TERMS − 2).
TERMS = wp.constant(SERIES_ORDER + 1)
C_S2 = wp.constant(0)
C_SWITCH = wp.constant(1)
C_INV_S2 = wp.constant(2)
C_K2 = wp.constant(3)
C_V0 = wp.constant(4)
C_V1 = wp.constant(4 + TERMS)
C_V2 = wp.constant(4 + TERMS + TERMS - 1)
WAVE = 4 + 3 * TERMS - 3
ROW = 2 * WAVE
WAVE_STRIDE = wp.constant(WAVE)


@wp.func
def _add(coeffs: wp.array2d(dtype=wp.float64), j: wp.int32, base: wp.int32, k: wp.int32, term: wp.float64):
    """Add ``term`` to the raw series coefficient of y^k (held in the V slots until scaled)."""
    if k <= SERIES_ORDER:
        coeffs[j, base + C_V0 + k] = coeffs[j, base + C_V0 + k] + term


@wp.func
def _series_terms(coeffs: wp.array2d(dtype=wp.float64), j: wp.int32, base: wp.int32, c: wp.float64,
                  eps: wp.float64, response: wp.int32):
    """The coefficients a_k of Σ = Σ_k a_k y^k of ``dynamic_series`` (the same recurrences and terms,
    collected by power instead of summed at one y), written to the V slots of the wave at ``base``."""
    S2 = eps * eps + c * c
    S = wp.sqrt(S2)
    x = -c / S
    ch = c / S
    e2 = eps * eps / S2
    two = wp.float64(2.0)
    for k in range(TERMS):
        coeffs[j, base + C_V0 + k] = wp.float64(0.0)
    g = gegenbauer_start()
    n_max = 2 * SERIES_ORDER + 4
    for n in range(n_max + 1):
        if n >= 1:
            g = gegenbauer_next(g, n, x)
        w = series_weights(g, ch, e2)
        w0 = w[0]
        w1 = w[1]
        p_hat = w[2]
        odd = n % 2 == 1
        if response == RESPONSE_PULSE:
            if n >= 2:
                _add(coeffs, j, base, (n - 2) // 2, wp.where(odd, w0, w1))
        elif response == RESPONSE_PULSE_RATE:
            if n >= 3:
                _add(coeffs, j, base, (n - 3) // 2, wp.float64(n) * wp.where(odd, w1, w0))
        else:
            if odd:
                _add(coeffs, j, base, (n - 1) // 2, -two * p_hat)
                if n >= 3:
                    _add(coeffs, j, base, (n - 3) // 2, w[3])


@wp.func
def _wave_coefficients(coeffs: wp.array2d(dtype=wp.float64), j: wp.int32, base: wp.int32, t: wp.float64,
                       eps: wp.float64, gamma: wp.float64, rho: wp.float64, response: wp.int32):
    """One wave's row: S², threshold, 1/S², k₂ and the V, V', V'' polynomials in y (as dynamic_V scales them)."""
    c = gamma * t
    S2 = eps * eps + c * c
    S = wp.sqrt(S2)
    _series_terms(coeffs, j, base, c, eps, response)
    k = wp.float64(0.0)
    k2 = wp.float64(0.0)
    if response == RESPONSE_PULSE:
        k = wp.float64(2.0) / (wp.float64(16.0) * _PI * rho * gamma * S2)
    elif response == RESPONSE_PULSE_RATE:
        k = wp.float64(2.0) / (wp.float64(16.0) * _PI * rho * S2 * S)
    else:
        k2 = wp.float64(1.0) / (wp.float64(16.0) * _PI * rho * gamma * gamma)
        k = k2 / S
    coeffs[j, base + C_S2] = S2
    coeffs[j, base + C_SWITCH] = SERIES_SWITCH * SERIES_SWITCH * S2
    coeffs[j, base + C_INV_S2] = wp.float64(1.0) / S2
    coeffs[j, base + C_K2] = k2
    k1 = k / S2
    k2s = k / (S2 * S2)
    # V' and V'' first: they read the raw a_k that the V slots still hold.
    for m in range(TERMS - 1):
        coeffs[j, base + C_V1 + m] = k1 * wp.float64(m + 1) * coeffs[j, base + C_V0 + m + 1]
    for m in range(TERMS - 2):
        coeffs[j, base + C_V2 + m] = k2s * wp.float64((m + 2) * (m + 1)) * coeffs[j, base + C_V0 + m + 2]
    for m in range(TERMS):
        coeffs[j, base + C_V0 + m] = k * coeffs[j, base + C_V0 + m]


@wp.kernel
def series_coefficients(records: wp.array(dtype=Any), tau: Any, coeffs: wp.array2d(dtype=wp.float64)):
    """Row j of ``coeffs``: record j's series polynomials for both waves at tau (nothing for t ≤ 0)."""
    j = wp.tid()
    rec = records[j]
    t = wp.float64(tau) - rec.onset
    if t > wp.float64(0.0):
        eps = rec.eps[0]
        _wave_coefficients(coeffs, j, 0, t, eps, rec.beta, rec.density, rec.response)
        if rec.pressure != 0:
            _wave_coefficients(coeffs, j, WAVE_STRIDE, t, eps, rec.alpha, rec.density, rec.response)
        else:
            coeffs[j, WAVE_STRIDE + C_SWITCH] = wp.float64(0.0)  # read, never used, by the vertex kernel


def _lane_kernel(lanes):
    """The vertex kernel with ``lanes`` consecutive vertices per thread: each record and its
    coefficient row are loaded once for all lanes, and the series of all lanes are summed together
    (Horner, lane by lane in the inner loop: SIMD on the CPU); the direct closed forms run lane by
    lane, only where r ≥ SERIES_SWITCH·S. Indices past the last vertex load the last vertex and store
    nothing. ``zero`` is a zero 3 × lanes matrix in the records' precision (it fixes the overload)."""
    module = shape_module(__name__, "vertex", lanes)
    lane_s = wp.types.vector(length=lanes, dtype=wp.float64)
    lane_i = wp.types.vector(length=lanes, dtype=wp.int32)
    lane_v = wp.types.matrix(shape=(3, lanes), dtype=wp.float64)

    @wp.func(module=module)
    def wave_lanes(coeffs: wp.array2d(dtype=wp.float64), j: wp.int32, base: wp.int32, s: lane_s, t: wp.float64,
                   eps: wp.float64, gamma: wp.float64, rho: wp.float64, response: wp.int32):
        """(V, ∂V/∂s, ∂²V/∂s²) of one wave at each lane's s = r² (the columns) from the series of
        ``dynamic_V``, read from the coefficient row: right where s < (SERIES_SWITCH·S)², to be
        replaced by the direct forms elsewhere (all zero when no lane is in the series)."""
        switch = coeffs[j, base + C_SWITCH]
        V = lane_v()
        series = wp.int32(0)
        for lane in range(lanes):
            series = series + wp.where(s[lane] < switch, 1, 0)
        if series > 0:
            inv_S2 = coeffs[j, base + C_INV_S2]
            y = lane_s()
            v0 = lane_s()
            v1 = lane_s()
            v2 = lane_s()
            top0 = coeffs[j, base + C_V0 + TERMS - 1]
            top1 = coeffs[j, base + C_V1 + TERMS - 2]
            top2 = coeffs[j, base + C_V2 + TERMS - 3]
            for lane in range(lanes):
                y[lane] = s[lane] * inv_S2
                v0[lane] = top0
                v1[lane] = top1
                v2[lane] = top2
            for m in range(TERMS - 1):
                a0 = coeffs[j, base + C_V0 + TERMS - 2 - m]
                for lane in range(lanes):
                    v0[lane] = v0[lane] * y[lane] + a0
            for m in range(TERMS - 2):
                a1 = coeffs[j, base + C_V1 + TERMS - 3 - m]
                for lane in range(lanes):
                    v1[lane] = v1[lane] * y[lane] + a1
            for m in range(TERMS - 3):
                a2 = coeffs[j, base + C_V2 + TERMS - 4 - m]
                for lane in range(lanes):
                    v2[lane] = v2[lane] * y[lane] + a2
            if response == RESPONSE_PUSH:
                # The push's 2/r_e part is exact (its own series would only converge for r < ε).
                k2 = coeffs[j, base + C_K2]
                e2 = eps * eps
                for lane in range(lanes):
                    re2 = s[lane] + e2
                    re = wp.sqrt(re2)
                    v0[lane] = v0[lane] + wp.float64(2.0) * k2 / re
                    v1[lane] = v1[lane] - k2 / (re2 * re)
                    v2[lane] = v2[lane] + wp.float64(1.5) * k2 / (re2 * re2 * re)
            for lane in range(lanes):
                V[0, lane] = v0[lane]
                V[1, lane] = v1[lane]
                V[2, lane] = v2[lane]
        return V

    @wp.func(module=module)
    def field_lanes(records: wp.array(dtype=Any), targets: wp.array2d(dtype=wp.uint8),
                    coeffs: wp.array2d(dtype=wp.float64), meshes: lane_i, p: Any, tau: Any):
        """Σ_j of the dynamic records at the lanes' points (``field_at`` for dynamic records)."""
        u = p * type(tau)(0.0)
        for j in range(records.shape[0]):
            rec = records[j]
            t = wp.float64(tau) - rec.onset
            if t > wp.float64(0.0):
                c = rec.center + tau * rec.center_velocity
                rd = lane_v()
                s = lane_s()
                for lane in range(lanes):
                    # r = x − c in the records' precision, then float64 (as brush_field does)
                    r = wp.vec3d(type(c)(p[0, lane], p[1, lane], p[2, lane]) - c)
                    rd[0, lane] = r[0]
                    rd[1, lane] = r[1]
                    rd[2, lane] = r[2]
                    s[lane] = wp.dot(r, r)
                eps = rec.eps[0]
                Vb = wave_lanes(coeffs, j, 0, s, t, eps, rec.beta, rec.density, rec.response)
                Va = lane_v()
                if rec.pressure != 0:
                    Va = wave_lanes(coeffs, j, WAVE_STRIDE, s, t, eps, rec.alpha, rec.density, rec.response)
                # the direct forms lane by lane, both waves together (the α row is unused without pressure)
                switch_b = coeffs[j, C_SWITCH]
                switch_a = coeffs[j, WAVE_STRIDE + C_SWITCH]
                cb = rec.beta * t
                ca = rec.alpha * t
                for lane in range(lanes):
                    if not (s[lane] < switch_b):
                        d = dynamic_V_direct(s[lane], cb, eps, rec.beta, rec.density, rec.response)
                        Vb[0, lane] = d[0]
                        Vb[1, lane] = d[1]
                        Vb[2, lane] = d[2]
                    if rec.pressure != 0 and not (s[lane] < switch_a):
                        d = dynamic_V_direct(s[lane], ca, eps, rec.alpha, rec.density, rec.response)
                        Va[0, lane] = d[0]
                        Va[1, lane] = d[1]
                        Va[2, lane] = d[2]
                f = wp.vec3d(rec.vector)
                F = wp.mat33d(rec.matrix)
                FT = wp.transpose(F)
                trF = F[0, 0] + F[1, 1] + F[2, 2]
                for lane in range(lanes):
                    if rec.targeted == 0 or targets[j, meshes[lane]] != wp.uint8(0):
                        q = wp.vec3d(rd[0, lane], rd[1, lane], rd[2, lane])
                        sl = s[lane]
                        # (A, B, ∂rA/r, ∂rB/r) as dynamic_coefficients forms them
                        A = Va[0, lane] + wp.float64(2.0) * Vb[0, lane] + wp.float64(2.0) * sl * Vb[1, lane]
                        B = wp.float64(2.0) * (Va[1, lane] - Vb[1, lane])
                        w = wp.vec3d()
                        if rec.kind == KIND_DYNAMIC_GRAB:
                            w = A * f + (B * wp.dot(q, f)) * q
                        elif rec.kind == KIND_DYNAMIC_AFFINE:
                            Ar = wp.float64(2.0) * Va[1, lane] + wp.float64(8.0) * Vb[1, lane] \
                                + wp.float64(4.0) * sl * Vb[2, lane]
                            Br = wp.float64(4.0) * (Va[2, lane] - Vb[2, lane])
                            Fr = F * q
                            w = Ar * Fr + (Br * wp.dot(q, Fr)) * q + B * (FT * q + trF * q)
                        du = type(c)(w)
                        u[0, lane] = u[0, lane] + du[0]
                        u[1, lane] = u[1, lane] + du[1]
                        u[2, lane] = u[2, lane] + du[2]
        return u

    @wp.kernel(module=module)
    def evaluate(
        records: wp.array(dtype=Any),
        targets: wp.array2d(dtype=wp.uint8),
        mesh_index: wp.array(dtype=wp.int32),
        tau: Any,
        coeffs: wp.array2d(dtype=wp.float64),
        zero: Any,
        points: wp.array(dtype=Any),
        out: wp.array(dtype=Any),
    ):
        """out[i] = Σ_j of the dynamic records at points[i], ``lanes`` vertices per thread (records of
        other kinds add nothing)."""
        block = wp.tid()
        n = points.shape[0]
        p = zero
        meshes = lane_i()
        for lane in range(lanes):
            i = wp.min(block * lanes + lane, n - 1)
            x = points[i]
            p[0, lane] = x[0]
            p[1, lane] = x[1]
            p[2, lane] = x[2]
            meshes[lane] = mesh_index[i]
        u = field_lanes(records, targets, coeffs, meshes, p, tau)
        for lane in range(lanes):
            i = block * lanes + lane
            if i < n:
                out[i] = type(points[0])(u[0, lane], u[1, lane], u[2, lane])

    for brush, vec, scalar in ((BrushF32, wp.vec3f, wp.float32), (BrushF64, wp.vec3d, wp.float64)):
        wp.overload(evaluate, {"records": wp.array(dtype=brush), "tau": scalar,
                               "zero": wp.types.matrix(shape=(3, lanes), dtype=scalar),
                               "points": wp.array(dtype=vec), "out": wp.array(dtype=vec)})
    return evaluate


for _brush, _scalar in ((BrushF32, wp.float32), (BrushF64, wp.float64)):
    wp.overload(series_coefficients, {"records": wp.array(dtype=_brush), "tau": _scalar})

CPU_LANES, CUDA_LANES = 8, 1
_LANE_KERNELS = {lanes: _lane_kernel(lanes) for lanes in (CPU_LANES, CUDA_LANES)}


def launch_evaluate_dynamic(records, targets, mesh_index, tau, points, out, *, device, coefficients=None,
                            lanes=None):
    """out[i] = Σ_b u_b(points[i]) at tau seconds into the segment, for an array of dynamic records
    only (``launch_evaluate``'s arguments and result): one pass over the records for their series
    coefficients at tau, then one over the vertices, ``lanes`` per thread (default CPU_LANES on the
    CPU, CUDA_LANES on CUDA). ``coefficients``: an optional float64 array of at least
    (len(records), ROW) to hold the coefficient rows (allocated per call otherwise)."""
    device = wp.get_device(device)
    n = records.shape[0]
    if coefficients is None or coefficients.shape[0] < n or coefficients.shape[1] != ROW:
        coefficients = wp.empty((n, ROW), dtype=wp.float64, device=device)
    lanes = lanes or (CUDA_LANES if device.is_cuda else CPU_LANES)
    kernel = _LANE_KERNELS.get(lanes) or _LANE_KERNELS.setdefault(lanes, _lane_kernel(lanes))
    scalar = wp.float64 if points.dtype == wp.vec3d else wp.float32
    zero = wp.types.matrix(shape=(3, lanes), dtype=scalar)()
    wp.launch(series_coefficients, dim=n, inputs=[records, tau, coefficients], device=device)
    wp.launch(kernel, dim=(points.shape[0] + lanes - 1) // lanes,
              inputs=[records, targets, mesh_index, tau, coefficients, zero, points], outputs=[out], device=device)
