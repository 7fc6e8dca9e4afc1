"""The dynamic lane kernel (kernels/dynamic_lanes.py: compact dynamic grab and affine records, every
response) against the independent mpmath reference (tests/dynamic_reference.py), through the
Simulator against the general kernel, on the CPU and CUDA; and the retirement of settled advected
load terms (warp_kelvin/sim/dynamic_packing.py ``Settling``)."""

import dataclasses
import itertools
import math
import platform
import types
import zlib

import numpy as np
import pytest
import warp as wp

import warp_kelvin as wk
from tests import dynamic_reference as ref
from warp_kelvin.apps.machine import cpu_fields
from warp_kelvin.brushes.dynamic import wave_speeds
from warp_kelvin.kernels.constants import BrushKind, Response
from warp_kelvin.kernels.dynamic_lanes import (
    C_ALPHA,
    C_BETA,
    C_PRECISE,
    CUDA_CHUNKS,
    CUDA_LANES,
    H_ALPHA,
    H_BETA,
    H_COUNT,
    H_F32,
    H_TERMS,
    PRECISE_AFTER,
    PRECISE_BELOW_PULSE,
    PRECISE_BELOW_PUSH,
    ROW,
    SERIES_TAIL,
    STATIC,
    SWITCH_F32,
    SWITCH_F32_ALPHA,
    SWITCH_F32_GRAB,
    SWITCH_F64,
    TERMS,
    W_C,
    W_F32,
    W_INV_S2,
    W_K,
    W_K2,
    W_SWITCH,
    W_V0,
    _check_rows,
    _layout,
    _shape,
    _statics,
    launch_evaluate_dynamic_lanes,
    launch_rk4_dynamic,
    launch_stage_coefficients,
)
from warp_kelvin.kernels.integrators import CLOCK_STRIDE
from warp_kelvin.sim.dynamic_packing import dynamic_static_rows
from warp_kelvin.sim.packing import Packed

EPS = 0.4
CENTER = np.array([0.1, -0.2, 0.05])
RESPONSES = {"pulse": Response.PULSE, "push": Response.PUSH, "rate": Response.PULSE_RATE}


def _records(kind, response, nu, rng, count=2):
    material = wk.Material(poisson_ratio=nu)
    alpha, beta, pressure = wave_speeds(material)
    records = []
    for _ in range(count):
        p = Packed(kind=kind, response=int(RESPONSES[response]), pressure=pressure, onset=0.0,
                   alpha=alpha if pressure else 0.0, beta=beta, density=material.density,
                   eps=np.array([EPS, 0.0, 0.0]), center=CENTER)
        if kind == BrushKind.DYNAMIC_GRAB:
            p.vector = rng.normal(size=3)
        else:
            p.matrix = rng.normal(size=(3, 3))
        records.append(p)
    return records, material, alpha, beta


def _points(t, alpha, beta, rng):
    """Radii: 0, the centre's neighbourhood, both wavefronts, random (a fixed set of directions)."""
    radii = [0.0, 1e-3 * EPS, 0.3 * EPS, beta * t, alpha * t if math.isfinite(alpha) else 2 * EPS,
             beta * t + 0.5 * EPS, *rng.uniform(0.0, beta * t + 4 * EPS, 6)]
    dirs = rng.normal(size=(len(radii), 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    return CENTER + dirs * np.array(radii)[:, None]


_CACHE: dict = {}


def _reference(kind, response, points, loads, t, material):
    """Σ of the records at the points, from the mpmath closed forms (r = 0: the limit at r = 1e-9 ε)."""
    out = np.zeros_like(points)
    for i, x in enumerate(points):
        r_vec = x - CENTER
        r = max(float(np.linalg.norm(r_vec)), 1e-9 * EPS)
        key = (response, r, t, material.poisson_ratio)
        if key not in _CACHE:
            _CACHE[key] = tuple(float(v) for v in ref.coefficients(response, r, t, EPS, material.shear_modulus,
                                                                   material.poisson_ratio, material.density))
        A, B, dA, dB = _CACHE[key]
        for load in loads:
            if kind == BrushKind.DYNAMIC_GRAB:
                out[i] += A * load + B * (r_vec @ load) * r_vec
            else:
                Fr = load @ r_vec
                out[i] += dA / r * Fr + dB / r * (r_vec @ Fr) * r_vec + B * (load.T @ r_vec + np.trace(load) * r_vec)
    return out


def _evaluate(records, kind, points, t, precision, device, shape=(None, None)):
    vec, vec4 = (wp.vec3f, wp.vec4f) if precision == "float32" else (wp.vec3d, wp.vec4d)
    rows = wp.array(dynamic_static_rows(records, segment_start=0.0), dtype=wp.float64, device=device)
    empty = wp.zeros((0, STATIC), dtype=wp.float64, device=device)
    grabs = wp.zeros(0, dtype=vec4, device=device)
    x = wp.array(points, dtype=vec, device=device)
    out = wp.zeros_like(x)
    dgrabs, daffines = (rows, empty) if kind == BrushKind.DYNAMIC_GRAB else (empty, rows)
    launch_evaluate_dynamic_lanes(grabs, dgrabs, daffines, t, x, out, device=device, lanes=shape[0], chunks=shape[1])
    return out.numpy().astype(np.float64)


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
@pytest.mark.parametrize("response", ["pulse", "push", "rate"])
@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_lanes_match_the_mpmath_reference(device, precision, kind, response, nu):
    rng = np.random.default_rng(zlib.crc32(f"{int(kind)} {response} {nu}".encode()))
    records, material, alpha, beta = _records(kind, response, nu, rng)
    loads = [p.vector if kind == BrushKind.DYNAMIC_GRAB else p.matrix for p in records]
    # just after the onset (float32 takes its direct forms in float64 there), ordinary times, late
    for t in (1e-4 * EPS / beta, 0.3 * EPS / beta, 2.5 * EPS / beta, 14 * EPS / beta):
        points = _points(t, alpha, beta, rng)
        if precision == "float32":
            points = points.astype(np.float32).astype(np.float64)
        u = _evaluate(records, kind, points, t, precision, device)
        expected = _reference(kind, response, points, loads, t, material)
        scale = np.abs(expected).max()
        # float64: the general kernel's bound (README Accuracy); the push just after its onset loses
        # 2e-8 to a few 1e-7 (by the load) where its series cancels against the exact 2/r_e part (the
        # forms of dynamic.py; float32 records take float64 there too)
        tolerance = 1e-5 if precision == "float32" else (1e-6 if response == "push" and t < 1e-3 else 1e-7)
        assert np.abs(u - expected).max() <= tolerance * scale, (t, np.abs(u - expected).max() / scale)


def _dense_points(t, alpha, beta, rng):
    """Dense radii where the lane forms are weakest: the series/direct switches (0.15 S, the grab's
    0.4 S, 0.6 S) and past them to 1.2 S, both wavefronts, r = 0, random (random directions)."""
    c = beta * t
    S = math.hypot(EPS, c)
    front = alpha * t if math.isfinite(alpha) else 2 * EPS
    radii = [0.0, 1e-3 * EPS, *np.linspace(0.1 * S, 0.25 * S, 8), *np.linspace(0.3 * S, 0.48 * S, 10),
             *np.linspace(0.5 * S, 1.2 * S, 36),
             *(c + EPS * np.linspace(-0.3, 0.3, 5)), *(front + EPS * np.linspace(-0.3, 0.3, 5)),
             *rng.uniform(0.0, c + 4 * EPS, 10)]
    dirs = rng.normal(size=(len(radii), 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    return CENTER + dirs * np.maximum(np.array(radii), 0.0)[:, None]


def _dense_sweep_failures(rng, kind, response, nu, precision, device, shape):
    """(βt, error) of each time of the dense radial sweep where the lanes (block ``shape``) leave
    their bound of the mpmath reference, relative to the largest displacement."""
    records, material, alpha, beta = _records(kind, response, nu, rng)
    loads = [p.vector if kind == BrushKind.DYNAMIC_GRAB else p.matrix for p in records]
    failures = []
    for bt in (1e-4, 0.06, 1.0, 9.0):
        t = bt * EPS / beta
        points = _dense_points(t, alpha, beta, rng)
        if precision == "float32":
            points = points.astype(np.float32).astype(np.float64)
        u = _evaluate(records, kind, points, t, precision, device, shape=shape)
        expected = _reference(kind, response, points, loads, t, material)
        error = np.abs(u - expected).max() / np.abs(expected).max()
        tolerance = 1e-5 if precision == "float32" else (1e-6 if response == "push" and bt < 1e-3 else 1e-7)
        if error > tolerance:
            failures.append((bt, float(error)))
    return failures


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
@pytest.mark.parametrize("response", ["pulse", "push"])
@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_lanes_match_the_mpmath_reference_on_dense_radii(device, precision, kind, response, nu):
    """A dense radial sweep at βt = 1e-4 ε (float32 records in float64: the series must stop at the
    float64 switch, 0.15 S), 0.06 ε (the direct pulse and push cancel just outside the series: the
    push lost 8e-5 in float32 there), ordinary and late times (the wavefronts)."""
    rng = np.random.default_rng(zlib.crc32(f"dense {int(kind)} {response} {nu}".encode()))
    assert not _dense_sweep_failures(rng, kind, response, nu, precision, device, (None, None))


@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
@pytest.mark.parametrize("nu", [0.0, 0.3, 0.45, 0.49])
def test_float32_alpha_wave_holds_at_its_own_switch(device, kind, nu):
    """A float32 affine record's α wave leaves its series at SWITCH_F32_ALPHA of the β wave's factor
    (a grab's at the β wave's): around that radius (from half to twice it, densely) its direct
    forms must hold 1e-5 of the largest displacement for every response, at times no record is
    flagged for (βt from just past the push's flag to 9ε), in the device's block shape and, on the
    CPU, in CUDA's. (At a share of 0.4 the affine lost 2.2e-5; with the direct forms' r clamped at
    the β wave's threshold, as it was before the α wave had a switch of its own, 0.17.)"""
    shapes = [(None, None)] + ([(CUDA_LANES, CUDA_CHUNKS)] if wp.get_device(device).is_cpu else [])
    for response, shape in itertools.product(RESPONSES, shapes):
        rng = np.random.default_rng(zlib.crc32(f"alpha switch {int(kind)} {response} {nu}".encode()))
        records, material, alpha, beta = _records(kind, response, nu, rng)
        loads = [p.vector if kind == BrushKind.DYNAMIC_GRAB else p.matrix for p in records]
        factor = SWITCH_F32_GRAB if kind == BrushKind.DYNAMIC_GRAB else SWITCH_F32_ALPHA * SWITCH_F32
        for bt in (PRECISE_BELOW_PUSH + 0.01, 1.0, 2.5, 5.0, 9.0):
            t = bt * EPS / beta
            radii = np.linspace(0.5, 2.0, 80) * factor * math.hypot(EPS, alpha * t)
            dirs = rng.normal(size=(len(radii), 3))
            dirs /= np.linalg.norm(dirs, axis=1)[:, None]
            points = (CENTER + dirs * radii[:, None]).astype(np.float32).astype(np.float64)
            u = _evaluate(records, kind, points, t, "float32", device, shape=shape)
            # relative to the largest displacement of the field (its peak is at r = 0 or on a front)
            field = _dense_points(t, alpha, beta, rng).astype(np.float32).astype(np.float64)
            scale = np.abs(_reference(kind, response, field, loads, t, material)).max()
            expected = _reference(kind, response, points, loads, t, material)
            error = np.abs(u - expected).max() / max(scale, np.abs(expected).max())
            assert error <= 1e-5, (response, shape, bt, error)


@pytest.mark.parametrize("response", RESPONSES)
@pytest.mark.parametrize("nu", [0.0, 0.45])
def test_float32_grab_lanes_hold_inside_the_affine_series_radius(device, response, nu):
    """A float32 grab record leaves its series at SWITCH_F32_GRAB·S, inside the affine's SWITCH_F32·S:
    between the two its direct forms must hold 1e-5 of the largest displacement, densely, for every
    response, at times no record is flagged for (βt from just past the push's flag to 2ε)."""
    assert SWITCH_F32_GRAB < SWITCH_F32
    rng = np.random.default_rng(zlib.crc32(f"grab switch {response} {nu}".encode()))
    records, material, alpha, beta = _records(BrushKind.DYNAMIC_GRAB, response, nu, rng)
    loads = [p.vector for p in records]
    for bt in (PRECISE_BELOW_PUSH + 0.01, 1.0, 2.0):
        t = bt * EPS / beta
        c = beta * t
        front = alpha * t if math.isfinite(alpha) else 2 * EPS
        radii = np.concatenate([np.linspace(0.15, SWITCH_F32, 60) * math.hypot(EPS, gamma * t)
                                for gamma in (beta, alpha if math.isfinite(alpha) else beta)]
                               + [np.linspace(0.0, max(c, front) + 3 * EPS, 120)])
        dirs = rng.normal(size=(len(radii), 3))
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        points = (CENTER + dirs * radii[:, None]).astype(np.float32).astype(np.float64)
        u = _evaluate(records, BrushKind.DYNAMIC_GRAB, points, t, "float32", device)
        expected = _reference(BrushKind.DYNAMIC_GRAB, response, points, loads, t, material)
        error = np.abs(u - expected).max() / np.abs(expected).max()
        assert error <= 1e-5, (bt, error)


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
@pytest.mark.parametrize("response", RESPONSES)
def test_block_shape_of_the_gpu_matches_the_mpmath_reference_on_the_cpu(precision, kind, response):
    """CUDA's block shape (CUDA_LANES × CUDA_CHUNKS) runs its own code (the native record code
    over 2 lanes at once, in float64 the Warp lane code with its native 2-lane series), not the
    CPU's native 16-lane blocks, and float32 blocks read the float32 copies of the coefficient
    rows: the same code on the CPU (a 2-lane vector where CUDA takes a register struct), on the
    dense sweep, within the same bounds."""
    rng = np.random.default_rng(zlib.crc32(f"shape {int(kind)} {response}".encode()))
    assert not _dense_sweep_failures(rng, kind, response, 0.3, precision, "cpu", (CUDA_LANES, CUDA_CHUNKS))


@pytest.fixture
def avx2_kernels(monkeypatch):
    """The dynamic lane kernels built for an AVX2 CPU without AVX-512 (Haswell's instruction set), so
    that the native block's 8-lane branch runs on a host that would take the AVX-512 one: a block
    shape of their own (16 lanes, 2 blocks a thread), whose module takes the owner's options when it
    is made, made while those options name that CPU, and dropped from the kernel table after."""
    from warp_kelvin.kernels import dynamic_lanes

    flags = cpu_fields().get("flags", "").split()
    if platform.machine() not in ("x86_64", "AMD64") or "avx2" not in flags or "fma" not in flags:
        pytest.skip("needs an x86-64 CPU with AVX2 and FMA")
    options = wp.get_module(dynamic_lanes.__name__).options
    native = options["cpu_compiler_flags"]
    assert "-march=native" in native
    monkeypatch.setitem(options, "cpu_compiler_flags", native.replace("-march=native", "-target-cpu haswell"))
    shape = (16, 2)
    key = (*shape, (), False)
    assert key not in dynamic_lanes._KERNELS
    dynamic_lanes.kernels_of(*shape)
    monkeypatch.setitem(options, "cpu_compiler_flags", native)
    yield shape
    dynamic_lanes._KERNELS.pop(key, None)


@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
@pytest.mark.parametrize("response", ["pulse", "push"])
def test_the_avx2_build_of_the_native_blocks_matches_the_mpmath_reference(avx2_kernels, kind, response):
    """Without AVX-512 the float32 native block runs two vectors of 8 lanes and takes 1/√x from the
    AVX estimate and two Newton steps: on the dense sweep, within the float32 bound."""
    rng = np.random.default_rng(zlib.crc32(f"avx2 {int(kind)} {response}".encode()))
    assert not _dense_sweep_failures(rng, kind, response, 0.3, "float32", "cpu", avx2_kernels)


@pytest.mark.parametrize("shape", [None, (4, 4), (8, 1), (4, 2), (2, 4)],
                         ids=lambda s: "default" if s is None else f"{s[0]}x{s[1]}")
def test_lanes_on_cuda_match_the_cpu_cuda(shape):
    """On CUDA in its default block shape and in the others measured (tools/cuda_shape_sweep.py)."""
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device")
    rng = np.random.default_rng(3)
    failures, worst = [], {}
    for kind in (BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE):
        for response in RESPONSES:
            records, _, alpha, beta = _records(kind, response, 0.3, rng, count=5)
            for t in (1e-4, 0.2, 3.0):
                points = np.concatenate([_points(t, alpha, beta, rng), rng.normal(size=(301, 3))])
                for precision in ("float32", "float64"):
                    cpu = _evaluate(records, kind, points, t, precision, "cpu")
                    gpu = _evaluate(records, kind, points, t, precision, "cuda:0", shape=shape or (None, None))
                    # float32: each device within its bound of the mpmath reference (1e-5; 5.2e-6
                    # measured at the late wavefronts, test_lanes_match_the_mpmath_reference_on_dense_radii).
                    # float64: the devices contract and order operations differently, and right after
                    # the onset the direct forms cancel like r/βt. Measured on an H100: float32 2.4e-6
                    # (affine pulse, t = 3), float64 1.9e-8 (affine push, t = 1e-4), the worst of all;
                    # the later times' float64 difference was not measured on its own.
                    tolerance = 1e-5 if precision == "float32" else 1e-7
                    error = float(np.abs(cpu - gpu).max() / np.abs(cpu).max())
                    key = f"{precision}, t {'< 1e-3' if t < 1e-3 else '>= 0.2'}"
                    worst[key] = max(worst.get(key, 0.0), error)
                    if error > tolerance:
                        failures.append((kind.name, response, t, precision, error))
    print("worst CPU-vs-CUDA difference (of the largest displacement):", worst)
    assert not failures, failures


# -- the step's two kernels -------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
@pytest.mark.parametrize("shape", [None, (2, 1), (4, 1)], ids=["default", "2x1", "4x1"])
def test_float32_lanes_evaluate_the_series_terms_the_row_gives(device, kind, shape):
    """Every float32 block (the CPU's native 16 lanes, CUDA's native 2-lane record code, the Warp
    lane code of other shapes) runs its series over the count at H_TERMS: set to all 31 terms the step
    moves by no more than float32 rounding (the dropped terms are below it), set to 3 it moves by
    far more, at points inside the series radius (a pulse at βt = ε, ν = 0.3)."""
    rng = np.random.default_rng(23 + int(kind))
    records, _, alpha, beta = _records(kind, "pulse", 0.3, rng)
    t = 1.0 * EPS / beta
    h = 0.1 * t
    S = math.hypot(EPS, beta * t)
    dirs = rng.normal(size=(200, 3))
    points = CENTER + dirs / np.linalg.norm(dirs, axis=1)[:, None] * rng.uniform(0.0, 0.35 * S, 200)[:, None]
    device = wp.get_device(device)
    rows = wp.array(dynamic_static_rows(records, segment_start=0.0), dtype=wp.float64, device=device)
    empty = wp.zeros((0, STATIC), dtype=wp.float64, device=device)
    other = wp.zeros((3, 1, ROW), dtype=wp.float64, device=device)
    clock = wp.array([t, t + 0.5 * h, t + h, h], dtype=wp.float32, device=device)
    coeffs = wp.zeros((3, len(records), ROW), dtype=wp.float64, device=device)
    grab = kind == BrushKind.DYNAMIC_GRAB
    args = (rows, coeffs, empty, other) if grab else (empty, other, rows, coeffs)
    launch_stage_coefficients(*args, clock, 0, device=device)
    table = coeffs.numpy()
    counts = table.view(np.float32)[:, :, 2 * H_F32 + H_TERMS:2 * H_F32 + H_TERMS + 2]
    assert (counts < TERMS).all() and not table[:, :, C_PRECISE].any()

    def step(count=None):
        written = table.copy()
        if count is not None:
            written.view(np.float32)[:, :, 2 * H_F32 + H_TERMS:2 * H_F32 + H_TERMS + 2] = count
        c = wp.array(written, dtype=wp.float64, device=device)
        x = wp.array(points, dtype=wp.vec3f, device=device)
        out = wp.zeros_like(x)
        g, a = (c, other) if grab else (other, c)
        lanes, chunks = shape or (None, None)
        launch_rk4_dynamic(wp.zeros(0, dtype=wp.vec4f, device=device), rows if grab else empty, g,
                           empty if grab else rows, a, clock, 0, x, out, device=device, lanes=lanes, chunks=chunks)
        return out.numpy().astype(np.float64) - points.astype(np.float32)

    moved = step()
    scale = np.abs(moved).max()
    assert scale > 1e-6
    assert np.abs(step(TERMS) - moved).max() <= 1e-5 * scale
    assert np.abs(step(3) - moved).max() > 1e-3 * scale


@pytest.mark.parametrize("flagged", ["none", "grab", "affine"])
def test_exactly_one_of_the_two_step_kernels_writes_the_step(device, flagged):
    """A float32 step has a kernel without the float64 path and one with it (in its own block
    shape); each reads the precise flags of both record arrays at the three stage times and returns
    at once unless it is the one to run: the first when no record is flagged, the second when one
    is (here a pulse at βt < 0.15ε, among the grab or the affine records; the others at βt = ε).
    The step that ran agrees with the float64 step (records in float64 are never flagged)."""
    rng = np.random.default_rng(5)
    grabs_, _, alpha, beta = _records(BrushKind.DYNAMIC_GRAB, "pulse", 0.3, rng)
    affines_, _, _, _ = _records(BrushKind.DYNAMIC_AFFINE, "pulse", 0.3, rng)
    t = 1.0 * EPS / beta
    for p in grabs_ if flagged == "grab" else affines_ if flagged == "affine" else []:
        p.onset = t - 0.01 * EPS / beta
    h = 0.1 * t
    device = wp.get_device(device)
    points = np.concatenate([_points(t, alpha, beta, rng), rng.normal(size=(40, 3)) * 0.4 + CENTER])

    def step(scalar, kernel=None):
        vec, vec4 = (wp.vec3f, wp.vec4f) if scalar == wp.float32 else (wp.vec3d, wp.vec4d)
        rows = [wp.array(dynamic_static_rows(r, segment_start=0.0), dtype=wp.float64, device=device)
                for r in (grabs_, affines_)]
        coeffs = [wp.zeros((3, a.shape[0], ROW), dtype=wp.float64, device=device) for a in rows]
        clock = wp.array([t, t + 0.5 * h, t + h, h], dtype=scalar, device=device)
        launch_stage_coefficients(rows[0], coeffs[0], rows[1], coeffs[1], clock, 0, device=device)
        flags = [bool((c.numpy()[:, :, C_PRECISE] != 0).any()) for c in coeffs]
        x = wp.array(points, dtype=vec, device=device)
        out = wp.array(np.full((len(points), 3), np.nan), dtype=vec, device=device)
        grabs = wp.zeros(0, dtype=vec4, device=device)
        arrays, families = _statics(None, scalar, device)
        inputs = [grabs, rows[0], coeffs[0], rows[1], coeffs[1], *arrays, clock, 0]
        if kernel is None:
            launch_rk4_dynamic(*inputs[:5], clock, 0, x, out, device=device)
        else:
            lanes, chunks = _shape(device, None, None, precise=kernel)
            (k, _), threads, layout = _layout(len(points), lanes, chunks, scalar, device, families, precise=kernel)
            wp.launch(k, dim=threads, inputs=[*inputs, *layout, x], outputs=[out], device=device)
        return out.numpy().astype(np.float64), flags

    reference, flags64 = step(wp.float64)
    assert flags64 == [False, False]
    working, flags = step(wp.float32, kernel=False)
    precise, _ = step(wp.float32, kernel=True)
    assert flags == [flagged == "grab", flagged == "affine"]
    assert [bool(np.isfinite(w).all()) for w in (working, precise)] == [flagged == "none", flagged != "none"]
    assert np.isnan(precise if flagged == "none" else working).all()
    out, _ = step(wp.float32)
    np.testing.assert_array_equal(out, working if flagged == "none" else precise)
    moved = np.abs(reference - points).max()
    assert moved > 1e-4
    assert np.abs(out - reference).max() <= 1e-5 * moved


@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
@pytest.mark.parametrize("response", ["pulse", "push", "rate"])
@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_coefficient_rows_hold_each_waves_series_and_their_float32_copies(device, kind, response, nu):
    """The rows stage_coefficients writes (one thread a wave, each value written as it is made; on
    CUDA in blocks of one thread), over rows full of NaN as a row reused from an earlier step may be:
    each wave's polynomials V, V′, V″ in y = s/S² against the mpmath closed forms (the push's without
    its exact 2/r_e part, k₂ times it) at radii inside the series, c = γt, the direct forms' factor k,
    their float32 copies and the float32 header the rounded float64 values, each wave's series term
    count for float32 lanes the fewest that SERIES_TAIL allows (recomputed here from the float64
    polynomials); at ν = ½ no α wave is written."""
    import mpmath as mp

    rng = np.random.default_rng(zlib.crc32(f"rows {int(kind)} {response} {nu}".encode()))
    records, material, alpha, beta = _records(kind, response, nu, rng)
    rows = wp.array(dynamic_static_rows(records, segment_start=0.0), dtype=wp.float64, device=device)
    empty = wp.zeros((0, STATIC), dtype=wp.float64, device=device)
    t = 1.3 * EPS / beta
    clock = wp.array([t, 1.1 * t, 1.2 * t, 0.1 * t], dtype=wp.float32, device=device)
    coeffs = wp.array(np.full((3, len(records), ROW), np.nan), dtype=wp.float64, device=device)
    other = wp.zeros((3, 1, ROW), dtype=wp.float64, device=device)
    args = (rows, coeffs, empty, other) if kind == BrushKind.DYNAMIC_GRAB else (empty, other, rows, coeffs)
    launch_stage_coefficients(*args, clock, 0, device=device)
    table = coeffs.numpy()
    U = ref.RESPONSES[response]
    waves = [(C_BETA, H_BETA, beta)] + ([(C_ALPHA, H_ALPHA, alpha)] if nu < 0.5 else [])
    for stage in range(3):
        tau = float(np.float32([t, 1.1 * t, 1.2 * t][stage]))
        for j, p in enumerate(records):
            row = table[stage, j]
            floats = row.view(np.float32)
            header = floats[2 * H_F32:2 * H_F32 + H_COUNT]
            load = p.vector if kind == BrushKind.DYNAMIC_GRAB else p.matrix.ravel()
            clamp = min(row[C_BETA + W_SWITCH], row[C_ALPHA + W_SWITCH]) if nu < 0.5 else row[C_BETA + W_SWITCH]
            expected = [*CENTER, EPS * EPS, clamp, *load, *([0.0] * (9 - len(load)))]
            expected.append(0.0 if kind == BrushKind.DYNAMIC_GRAB else np.trace(p.matrix))
            for base in (C_BETA, C_ALPHA):
                expected += [row[base + W_SWITCH], row[base + W_INV_S2], row[base + W_C], row[base + W_K],
                             row[base + W_K2]]
            assert row[0] == 1.0 and row[C_PRECISE] == 0.0  # live, not flagged (βt = 1.3–1.6 ε)
            np.testing.assert_array_equal(header[:20], np.float32(expected[:20]))
            if nu == 0.5:  # the α wave's slots and header not written
                fill = np.full(ROW, np.nan)
                np.testing.assert_array_equal(row[C_ALPHA:H_F32].view(np.uint64), fill[C_ALPHA:H_F32].view(np.uint64))
                unwritten = [*range(20, 25), H_TERMS + 1]
                np.testing.assert_array_equal(header[unwritten].view(np.uint32),
                                              fill.view(np.uint32)[[2 * H_F32 + i for i in unwritten]])
            else:
                np.testing.assert_array_equal(header[20:25], np.float32(expected[20:]))
            for w, (base, _, _) in enumerate(waves):
                _assert_fewest_terms(row[base + W_V0:base + W_V0 + 3 * TERMS - 3], header[H_TERMS + w],
                                     row[base + W_SWITCH] * row[base + W_INV_S2], kind == BrushKind.DYNAMIC_AFFINE)
            for base, _, gamma in waves:
                assert row[base + W_C] == pytest.approx(gamma * tau, rel=1e-15)
                k_direct = 1.0 / (16.0 * math.pi * material.density * gamma)
                k_direct *= {"pulse": 1.0, "push": 1.0 / gamma, "rate": gamma}[response]
                assert row[base + W_K] == pytest.approx(k_direct, rel=1e-14)
                polys = row[base + W_V0:base + W_V0 + 3 * TERMS - 3]
                assert np.isfinite(polys).all()
                np.testing.assert_array_equal(floats[2 * (base + W_F32):2 * (base + W_F32) + 3 * TERMS - 3],
                                              polys.astype(np.float32))
                V = [polys[:TERMS], polys[TERMS:2 * TERMS - 1], polys[2 * TERMS - 1:]]
                S2 = 1.0 / row[base + W_INV_S2]
                assert S2 == pytest.approx(EPS**2 + (gamma * tau) ** 2, rel=1e-12)
                k2 = row[base + W_K2]
                for r in (0.05 * math.sqrt(S2), 0.3 * math.sqrt(S2)):
                    y = r * r / S2
                    got = [np.polynomial.polynomial.polyval(y, v) for v in V]
                    with mp.workdps(60):
                        def wave(s, gamma=gamma, k2=k2, tau=tau):
                            s = mp.mpf(s)
                            exact = 2 * k2 / mp.sqrt(s + EPS**2) if response == "push" else 0
                            return U(mp.sqrt(s), mp.mpf(tau), mp.mpf(EPS), mp.mpf(gamma), mp.mpf(material.density)) \
                                - exact
                        want = [float(mp.diff(wave, r * r, n)) for n in range(3)]
                    for n in range(3):
                        scale = max(abs(V[n][0]), abs(want[n]))
                        assert abs(got[n] - want[n]) <= 1e-9 * scale, (stage, j, r, n, got[n], want[n])


def _assert_fewest_terms(polys, count, y, affine):
    """``count`` is the fewest terms (≥ 3) of the series for which each of V, V' (one term fewer) and,
    for an affine record, V'' (two fewer) drops terms whose |a_k| y^k sum to at most SERIES_TAIL of
    the kept ones' (with 1e-9 of slack for the kernel's order of summation)."""
    V = [polys[:TERMS], polys[TERMS:2 * TERMS - 1], polys[2 * TERMS - 1:]][:3 if affine else 2]

    def holds(n, slack):
        for shift, v in enumerate(V):
            terms = np.abs(v) * y ** np.arange(len(v))
            kept = n - shift
            if terms[kept:].sum() > SERIES_TAIL * terms[:kept].sum() * slack:
                return False
        return True
    n = int(count)
    assert count == n and 3 <= n <= TERMS, count
    assert holds(n, 1 + 1e-9)
    assert n == 3 or not holds(n - 1, 1 - 1e-9)


def _span_rows(records, kind, clock, slot, steps, device):
    """The rows launch_stage_coefficients writes for ``steps`` steps from ``slot``, over NaN."""
    rows = wp.array(dynamic_static_rows(records, segment_start=0.0), dtype=wp.float64, device=device)
    empty = wp.zeros((0, STATIC), dtype=wp.float64, device=device)
    other = wp.zeros((3 * steps, 1, ROW), dtype=wp.float64, device=device)
    coeffs = wp.array(np.full((3 * steps, len(records), ROW), np.nan), dtype=wp.float64, device=device)
    args = (rows, coeffs, empty, other) if kind == BrushKind.DYNAMIC_GRAB else (empty, other, rows, coeffs)
    launch_stage_coefficients(*args, clock, slot, device=device, steps=steps)
    return coeffs.numpy()


def test_a_spans_rows_are_each_steps_rows(device):
    """launch_stage_coefficients(steps=k) writes step s's rows at coeffs[3s : 3s + 3] from the clock
    entry at slot + CLOCK_STRIDE·s: bit for bit the rows of that step launched alone, over rows full
    of NaN (grab and affine records of every response at ν = 0.3 and ½; one not yet live at the
    first steps, others flagged precise at the last ones)."""
    rng = np.random.default_rng(21)
    steps, slot = 5, CLOCK_STRIDE
    for kind in (BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE):
        records, beta = [], 1.0
        for response in RESPONSES:
            for nu in (0.3, 0.5):
                some, _, _, beta = _records(kind, response, nu, rng, count=1)
                records += some
        records[1].onset = 0.3 * EPS / beta
        times = np.linspace(0.1, 11.0, 3 * steps).reshape(steps, 3) * EPS / beta  # βt > 10ε at the end
        clock = np.zeros(slot + CLOCK_STRIDE * steps)
        for s in range(steps):
            clock[slot + CLOCK_STRIDE * s:slot + CLOCK_STRIDE * s + 3] = times[s]
        clock = wp.array(clock, dtype=wp.float32, device=device)
        span = _span_rows(records, kind, clock, slot, steps, device)
        alone = np.concatenate([_span_rows(records, kind, clock, slot + CLOCK_STRIDE * s, 1, device)
                                for s in range(steps)])
        np.testing.assert_array_equal(span.view(np.uint64), alone.view(np.uint64))
        live, flagged = span[:, :, 0], span[:, :, C_PRECISE]
        assert not live[0, 1] and live[-1].all() and flagged[-1].any() and not flagged[3].any()


def test_a_record_not_yet_live_keeps_no_precise_flag():
    """The coefficient rows are reused from step to step: a record flagged at one time (βt > 10ε)
    and not yet live at the next (time run backwards, as when a preview scrubs) is not flagged
    there, so that a stale flag does not send the step to the kernel with the float64 path."""
    records, _, _, beta = _records(BrushKind.DYNAMIC_GRAB, "pulse", 0.3, np.random.default_rng(6))
    records[1].onset = 1.0
    rows = wp.array(dynamic_static_rows(records, segment_start=0.0), dtype=wp.float64, device="cpu")
    empty = wp.zeros((0, STATIC), dtype=wp.float64, device="cpu")
    coeffs = wp.zeros((3, 2, ROW), dtype=wp.float64, device="cpu")
    other = wp.zeros((3, 1, ROW), dtype=wp.float64, device="cpu")
    flags = []
    for t in (1.0 + 12 * EPS / beta, 0.5):
        clock = wp.array([t, t, t, 0.0], dtype=wp.float32, device="cpu")
        launch_stage_coefficients(rows, coeffs, empty, other, clock, 0, device="cpu")
        flags.append((coeffs.numpy()[:, :, C_PRECISE] != 0).any(axis=0).tolist())
    assert flags == [[True, True], [False, False]]  # at t = 0.5 record 0 is live at βt = 1.25ε, record 1 not yet


def test_cuda_rows_must_be_contiguous_and_16_byte_aligned():
    """CUDA's float32 blocks read each coefficient row's float32 header 16 bytes a load at fixed
    offsets, so a CUDA step refuses rows that are not contiguous or not 16-byte aligned (a ValueError
    naming the strides) rather than read past them; the CPU, which reads a row element by element
    where it is not contiguous, takes any. Checked on CPU arrays with a stand-in CUDA device."""
    cuda, cpu = types.SimpleNamespace(is_cuda=True), types.SimpleNamespace(is_cuda=False)
    made = wp.zeros((3, 2, ROW), dtype=wp.float64, device="cpu")  # as the simulator makes them
    assert made.strides[1] % 16 == 0 and made.ptr % 16 == 0
    odd = wp.zeros((3, 2, ROW + 1), dtype=wp.float64, device="cpu")  # rows 8 bytes off alignment
    even = wp.zeros((3, 2, ROW + 2), dtype=wp.float64, device="cpu")
    views = {
        "rows 8 bytes apart from 16": wp.array(ptr=odd.ptr, dtype=wp.float64, shape=(3, 2, ROW),
                                               strides=odd.strides, device="cpu"),
        "start 8 bytes off": wp.array(ptr=even.ptr + 8, dtype=wp.float64, shape=(3, 2, ROW),
                                      strides=even.strides, device="cpu"),
        "every other value": wp.array(ptr=even.ptr, dtype=wp.float64, shape=(3, 2, ROW // 2),
                                      strides=(even.strides[0], even.strides[1], 16), device="cpu"),
    }
    empty = wp.array(ptr=even.ptr + 8, dtype=wp.float64, shape=(3, 0, ROW), strides=even.strides, device="cpu")
    _check_rows(cuda, made, made)
    _check_rows(cuda, made, empty)  # an empty list of records reads nothing
    for name, view in views.items():
        _check_rows(cpu, made, view)
        with pytest.raises(ValueError, match="contiguous and 16-byte aligned") as caught:
            _check_rows(cuda, made, view)
        assert str(view.strides) in str(caught.value), name


def _stage(records, kind, t, precision):
    """The coefficient rows launch_stage_coefficients writes for ``records`` of ``kind`` (in that
    kind's array, the other array empty) at the three stage times t."""
    rows = wp.array(dynamic_static_rows(records, segment_start=0.0), dtype=wp.float64, device="cpu")
    empty = wp.zeros((0, STATIC), dtype=wp.float64, device="cpu")
    coeffs = wp.zeros((3, len(records), ROW), dtype=wp.float64, device="cpu")
    other = wp.zeros((3, 1, ROW), dtype=wp.float64, device="cpu")
    clock = wp.array([t, t, t, 0.0], dtype=precision, device="cpu")
    if kind == BrushKind.DYNAMIC_GRAB:
        launch_stage_coefficients(rows, coeffs, empty, other, clock, 0, device="cpu")
    else:
        launch_stage_coefficients(empty, other, rows, coeffs, clock, 0, device="cpu")
    return coeffs.numpy()


@pytest.mark.parametrize("response", ["pulse", "push", "rate"])
def test_float64_records_are_never_flagged_precise(response):
    """A float64 step is the working step alone, which returns at once when a record is flagged
    (its twin with the float64 path runs only for float32): so no float64 record may ever be
    flagged, from just after its onset to long after its wave has left (_switch's thresholds),
    while float32 records are, where float32 does not hold (the top of kernels/dynamic_lanes.py)."""
    rng = np.random.default_rng(9)
    for kind in (BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE):
        records, _, _, beta = _records(kind, response, 0.3, rng)
        # βt/ε at each time -> whether a float32 record is flagged there
        early = response != "rate"  # a pulse below PRECISE_BELOW_PULSE·ε, a push below PRECISE_BELOW_PUSH·ε
        below = (PRECISE_BELOW_PULSE, PRECISE_BELOW_PUSH)
        assert 0.05 < min(below) and max(below) < 0.5
        cases = {1e-9: early, 0.05: early, 0.5: False, PRECISE_AFTER + 2: True, 1e9: True}
        for c_over_eps, flagged32 in cases.items():
            t = c_over_eps * EPS / beta
            for precision, flagged in ((wp.float64, False), (wp.float32, flagged32)):
                got = bool((_stage(records, kind, t, precision)[:, :, C_PRECISE] != 0).any())
                assert got == flagged, (kind, c_over_eps, precision)


@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
def test_each_record_kind_switches_at_its_own_series_radius(kind):
    """The squared switch radius each wave's coefficient row holds, (switch·S)² with S² = ε² + (γt)²:
    a float32 grab record at SWITCH_F32_GRAB·S, a float32 affine one at SWITCH_F32·S (its V'' needs
    the series that far out) and its α wave at SWITCH_F32_ALPHA of that, float64 records and flagged
    float32 ones at SWITCH_F64·S."""
    records, _, alpha, beta = _records(kind, "push", 0.3, np.random.default_rng(10))
    for c_over_eps, precision, switch in ((1.0, wp.float32, SWITCH_F32_GRAB if kind == BrushKind.DYNAMIC_GRAB
                                           else SWITCH_F32), (1.0, wp.float64, SWITCH_F64),
                                          (PRECISE_AFTER + 2, wp.float32, SWITCH_F64)):
        t = c_over_eps * EPS / beta
        rows = _stage(records, kind, t, precision)
        for base, gamma in ((C_BETA, beta), (C_ALPHA, alpha)):
            share = SWITCH_F32_ALPHA if base == C_ALPHA and switch == SWITCH_F32 else 1.0
            expected = (share * switch) ** 2 * (EPS**2 + (gamma * t) ** 2)
            np.testing.assert_allclose(rows[:, :, base + W_SWITCH], expected, rtol=1e-6)


# -- RK4 through the Simulator -----------------------------------------------------------------------------

BRUSHES = [
    {"type": "dynamic.grab", "center": [0.1, 0.0, 0.0], "radius": 0.2, "displacement": [0.0, 0.04, 0.02],
     "profile": "step", "evaluation": "advected"},
    {"type": "dynamic.grab", "center": [-0.2, 0.1, 0.0], "radius": 0.25, "displacement": [0.03, 0.0, 0.0],
     "profile": "impulse", "evaluation": "advected", "start": 0.05},
    {"type": "dynamic.twist", "center": [0.0, -0.1, 0.1], "radius": 0.3, "axis": [0, 1, 0], "angle": 0.3,
     "profile": "hold", "hold": 0.15, "evaluation": "advected"},
    {"type": "dynamic.affine", "center": [0.2, 0.2, -0.1], "radius": 0.2, "profile": "impulse",
     "gradient": [[0.05, 0.1, 0], [-0.05, 0, 0.05], [0, 0.02, -0.05]], "evaluation": "advected", "start": 0.1},
    {"type": "kelvinlet.grab", "center": [0.0, 0.2, 0.0], "radius": 0.2, "displacement": [0.05, 0, 0],
     "duration": 0.4},
]
MATERIAL = wk.Material(poisson_ratio=0.3)


def simulate(brushes, points, *, precision, device, steps=12, h=0.025):
    sim = wk.Simulator(wk.BrushModel(brushes, material=MATERIAL, vertex_count=len(points)), precision=precision,
                       device=device, threads=1)
    a, b = sim.state(points), sim.state(points)
    a, b = sim.advance(a, b, 0.0, steps * h, steps=steps)
    segment = sim.segments.at(0.5 * steps * h)
    sim.close()
    return a.numpy().astype(np.float64), segment


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_rk4_step_matches_the_general_kernel(device, precision):
    rng = np.random.default_rng(11)
    points = np.concatenate([rng.normal(size=(1001, 3)) * 0.4, [[0.1, 0.0, 0.0], [0.0, -0.1, 0.1]]])
    brushes = [wk.brush_from_dict(b) for b in BRUSHES]
    lanes, segment = simulate(brushes, points, precision=precision, device=device)
    assert segment.dynamic is not None and segment.dynamic.count >= 4  # the dynamic lane kernel ran
    general, other = simulate([dataclasses.replace(b, targets=("mesh",)) for b in brushes], points,
                              precision=precision, device=device)
    assert other.dynamic is None
    moved = np.abs(general - points).max()
    assert moved > 0.01
    tolerance = 1e-10 if precision == "float64" else 1e-5
    assert np.abs(lanes - general).max() <= tolerance * moved


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("window", [(0.0, 0.024), (0.2, 0.28)], ids=["flagged", "working"])
def test_a_span_of_steps_matches_step_by_step(device, precision, window, monkeypatch):
    """A span of steps inside one segment as advance() launches it for a CUDA graph (run here
    eagerly, as the first time a span comes) writes the segment's coefficient rows for up to
    span_steps() steps by one launch, here 3, so that 8 steps take launches of 3, 3 and 2, and
    gives bit for bit the state of Simulator.step one step at a time; in float32 early on (βt
    below 0.15ε for the pulses, 0.4ε for the pushes) the records are flagged and the step with the
    float64 path runs, later the working step."""
    from warp_kelvin.sim import stepping

    monkeypatch.setattr(stepping, "SPAN_STEPS", 3)
    launches = []

    def counted(*args, steps=1, **kwargs):
        launches.append(steps)
        launch_stage_coefficients(*args, steps=steps, **kwargs)
    monkeypatch.setattr(stepping, "launch_stage_coefficients", counted)
    rng = np.random.default_rng(13)
    points = rng.normal(size=(701, 3)) * 0.4
    brushes = [wk.brush_from_dict(b) for b in BRUSHES]
    out, flagged = [], []
    for span in (True, False):
        sim = wk.Simulator(wk.BrushModel(brushes, material=MATERIAL, vertex_count=len(points)), precision=precision,
                           device=device, threads=1)
        a, b = sim.state(points), sim.state(points)
        plan = sim.schedule.substeps(*window, 8)
        launches.clear()
        if span:
            assert sim._advance_graph(a, b, plan)
            assert launches == [3, 3, 2]
        else:
            for t, h in plan:
                sim.step(a, b, t, h)
                a, b = b, a
            assert launches == [1] * 8
        d = sim.segments.at(sum(window) / 2).dynamic
        assert d is not None
        flagged.append(bool((d.dgrab_coeffs.numpy()[:, :, C_PRECISE] != 0).any()))
        out.append(a.numpy())
        sim.close()
    assert np.array_equal(out[0], out[1])
    assert not np.array_equal(out[0], points.astype(out[0].dtype))
    assert flagged[1] == (precision == "float32" and window[0] == 0.0)


STATIC_BRUSHES = [
    {"type": "kelvinlet.twist", "center": [0.05, 0.1, -0.1], "radius": 0.25, "axis": [0, 0, 1], "angle": 0.4,
     "duration": 0.4},
    {"type": "kelvinlet.grab", "center": [-0.1, -0.1, 0.1], "radius": 0.2, "displacement": [0, 0.03, 0.01],
     "scales": 3, "duration": 0.4},
    {"type": "classic.grab", "center": [0.15, -0.05, 0.0], "radius": 0.35, "displacement": [0.02, 0, 0.02],
     "duration": 0.4},
    {"type": "field.rotate", "center": [0.0, 0.0, 0.0], "axis": [1, 0, 0], "angle": 0.3, "inner_radius": 0.1,
     "outer_radius": 0.4, "duration": 0.4},
    {"type": "kelvinlet.grab", "center": [0.1, 0.1, 0.1], "radius": 0.15, "displacement": [0.02, 0.02, 0],
     "kernel": "cusp", "duration": 0.4},
]


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("statics", [(0, 1, 2, 3, 4), (2, 4)], ids=["every", "classic+sharp"])
def test_rk4_step_with_static_families_matches_the_general_kernel(device, precision, statics):
    """Dynamic terms with a twist, a tri-scale grab, a classic, a vector-field and a sharp brush (or
    the classic and the sharp one only): one fused lane kernel, compiled for those static families
    (their lanes summed with the dynamic ones)."""
    rng = np.random.default_rng(12)
    points = np.concatenate([rng.normal(size=(1001, 3)) * 0.4, [[0.1, 0.0, 0.0], [0.0, -0.1, 0.1]]])
    brushes = [wk.brush_from_dict(b) for b in BRUSHES + [STATIC_BRUSHES[k] for k in statics]]
    lanes, segment = simulate(brushes, points, precision=precision, device=device)
    assert segment.dynamic is not None and segment.dynamic.statics is not None  # the fused lane kernel ran
    assert [k for k, a in enumerate(segment.dynamic.statics) if a.shape[0]] == list(statics)
    general, other = simulate([dataclasses.replace(b, targets=("mesh",)) for b in brushes], points,
                              precision=precision, device=device)
    assert other.dynamic is None
    moved = np.abs(general - points).max()
    assert moved > 0.01
    tolerance = 1e-10 if precision == "float64" else 1e-5
    assert np.abs(lanes - general).max() <= tolerance * moved


# -- retirement of settled advected terms -------------------------------------------------------------------


def _impulses(count, spacing, rng):
    return [wk.brush_from_dict({"type": "dynamic.grab", "center": list(rng.normal(size=3) * 0.2), "radius": 0.1,
                                "displacement": list(rng.normal(size=3) * 0.01), "evaluation": "advected",
                                "profile": "impulse" if k % 2 else "step", "start": k * spacing})
            for k in range(count)]


def _run(brushes, points, t1, steps, *, retire):
    sim = wk.Simulator(wk.BrushModel(brushes, material=MATERIAL, vertex_count=len(points)), precision="float64")
    if not retire:
        sim.segments.settling.settle = lambda *args: False
    a, b = sim.state(points), sim.state(points)
    a, _ = sim.advance(a, b, 0.0, t1, steps=steps)
    live = sim.segments.at(t1 - 1e-9).records.shape[0]
    return a.numpy(), live, len(sim.segments.settling.retired), sim


def test_retirement_keeps_the_result_and_drops_the_terms():
    rng = np.random.default_rng(5)
    points = rng.uniform(-0.4, 0.4, size=(400, 3))
    brushes = _impulses(8, 0.25, rng)
    t1 = 4.0
    kept, live_kept, _, _ = _run(brushes, points, t1, 160, retire=False)
    retired, live, count, sim = _run(brushes, points, t1, 160, retire=True)
    beta = wave_speeds(MATERIAL)[1]
    # the last onset is at 1.75 s; the farthest reach is below 1.5 and 24 radii are 2.4: by 4 s the
    # first terms' fronts (onsets ≤ 0.0…0.25) are 24 radii past every vertex
    assert live_kept == 8
    assert count >= 1 and live == 8 - count
    moved = np.abs(kept - points).max()
    assert moved > 1e-3
    assert np.abs(retired - kept).max() <= 1e-6 * moved
    # every retired term is really settled: its shear front is SETTLE_RADII radii past every vertex
    for b in brushes:
        if (id(b), b.start) in sim.segments.settling.retired:
            reach = np.linalg.norm(retired - np.asarray(b.center), axis=1).max()
            assert beta * (t1 - b.start) >= reach + 24 * b.radius
