"""RK4 steps and displacements of advected dynamic Kelvinlets (grab and affine, every response) and
plain grabs: compact records, several vertices per thread, in the working precision.

The general kernel evaluates a dynamic record in float64 for one vertex at a time, regenerating
the series of kernels/dynamic.py at every vertex. Here, per step:

1. ``stage_coefficients`` (one thread per record, RK4 stage time and wave) writes, in float64, what
   depends only on the record and the time: for each wave γ ∈ {β, α} c = γt, the switch threshold
   (switch·S)², 1/S², the direct forms' factor k, the push's k₂ and the polynomials in y = r²/S²
   of V, V' and V'' (LANE_TERMS terms, their constant factors folded in), with float32 copies of
   the polynomials and of what a float32 block reads of the record (the header at H_F32), with the
   terms a float32 lane evaluates of each wave's series (SERIES_TAIL: 11–30 of the 31). Its
   threads are few, so on CUDA its time is one thread's chain of dependent operations: each value
   is written as it is made and none read back (H100, 16 records: 91 → 70 µs a step, and the
   dynamic grab 91.6 → 95.7 G evaluations/s at 1M × 16, benchmarks/gpu_h100_dynamic_stage_rows_ab.json),
   and each thread is a CUDA block of its own (STAGE_BLOCK: 95.7 → 99.5–99.7 G);
2. the lane kernels (16 vertices a thread on the CPU; on CUDA blocks of 2 vertices, one a thread:
   CUDA_LANES × CUDA_CHUNKS, a thread's lanes neighbouring vertices: CUDA_ADJACENT)
   take (V, V', V'') of each wave lane by lane from the series where r < switch·S and from the
   direct closed forms elsewhere, chosen with selects; a block computes the series only when one
   of its lanes needs it, and the direct forms only when one lane is outside it (in float32 a
   block of lanes all outside both waves' series takes the field from the direct forms at once,
   without the selects: the native record code's all-direct path). The push's exact
   2/r_e part, the same in both waves and in the series and the direct forms, is added once per
   record (each wave's k₂ times it). A float32 block of 16 lanes runs ``records_16`` (the loop
   over the records; ``record_16`` one record): the same operations in native code on explicit
   vectors (one AVX-512 register, else two of 8 lanes; a lane at a time in a CUDA kernel of 16
   lanes), as LLVM's vectorization of the Warp lane loops spilled and shuffled.
   CUDA's float32 blocks of 2 lanes run the same native code (``records_2``; on the CPU too, in
   that block shape), both lanes at once in a register struct with the vector operations, the
   loop over the records included: the record's float32 header read once, 16 bytes a load, at
   fixed offsets from one pointer (the Warp lane code computed each value's address from the
   row's strides), a block outside both waves' series on the all-direct path, and each lane's sum
   taken in the field's last multiply-adds. A CUDA thread's two lanes are neighbouring vertices
   (CUDA_ADJACENT), which in the vertex order take the same path far more often. Measured at 1M ×
   16 float32, alternating, twice each: on an H100 the native record a lane at a time took the
   dynamic grab 101.6 → 124.2 G evaluations/s and the affine 76.6 → 88.5
   (benchmarks/gpu_h100_dynamic_record_2.json); on an H200 both lanes at once with the native
   loop and neighbouring lanes 135.8 / 97.7 against 121.3 / 85.7 for that code
   (benchmarks/gpu_h200_dynamic_record_loop.json). The float32 step takes 128 registers, unspilled.

In float32 the series reaches SWITCH_F32·S (the direct forms lose (S/r)⁷ ulps in V'' as r
shrinks), which takes up to LANE_TERMS terms; a grab record, which needs no V'', only SWITCH_F32_GRAB·S
(fewer blocks then take its series: on an H100 at 1M × 16 the dynamic grab 76.7 → 91.7 G
evaluations/s, benchmarks/gpu_h100_dynamic_grab_switch_ab.json). Two places where float32 does not hold 1e-5 of the
largest displacement: right after the onset the direct pulse is a difference W(r, r + c) −
W(r, r − c) that cancels like r/c (and the push's series against its exact 2/r_e part), and late,
at the wavefronts r ≈ γt ≫ ε, the field varies over ε while float32 positions round at 6e-8·r.
So a float32 record is evaluated in float64 (``precise``, chosen per stage time, with the float64
switch SWITCH_F64: the float32 switch's 31-term truncation, amplified by the early cancellation,
costs 2e-5) while βt < PRECISE_BELOW_PULSE·ε (pulse; the direct pulse's error grows like ε/βt,
6e-6 at 0.06ε), βt < PRECISE_BELOW_PUSH·ε (push; like (ε/βt)², 8e-6 at 0.2ε, 8e-5 at 0.06ε, just
outside the series at 0.6–1.0 S; measured with the series to 0.6 S, and held by the tests for the
grab's 0.4 S) or βt > PRECISE_AFTER·ε. Measured against the mpmath reference on a dense radial
sweep (tests/test_dynamic_lanes.py; bound 1e-5), float32 with the series to 0.6 S stays within
2.6e-6 of the largest displacement for βt ≤ 5ε and 5.2e-6 up to 10ε (at the wavefronts r ≈ γt, from float32 r − γt),
the float64-evaluated records within 2e-7; a grab record's direct forms inside 0.6 S lose up to 4.9e-6
(the pulse rate just after its onset, where nothing is flagged for it; a sweep of 0.15–0.6 S and the
fronts over βt = 0.155–9.9ε, four Poisson ratios: 4.2e-6 with the series to 0.6 S, 7.2e-6 to 0.35 S,
9.9e-6 to 0.3 S).

A float32 step is two kernels, each in a module and block shape of its own: one without that
float64 path (the working step) and one with it (the precise step). Each first reads the
records' precise flags of the three stage times and returns at once unless it is the one to run
(the working step when no record is flagged); CUDA launches both, one after the other (the
device chooses, and a captured graph stays valid), the CPU only the one to run. So the registers
of the float64 evaluation are not reserved in the kernel that runs when no record is flagged (for
sm_90, read from the cubins: at 4 × 4 blocks the float32 step keeps 255 registers and its stack
frame falls from 528 bytes a thread to 0; at 2 × 2 it takes 128 registers instead of 254, and
128 at 2 × 1). Measured on an H100 at 1M × 16 float32: at 4 × 4 the dynamic grab 43.6 → 52.1 G
evaluations/s and the affine 27.6 → 33.0; with the smaller blocks this allows, 2 × 1, 73.4 and 48.5
while the precise step still shared its module and shape (benchmarks/gpu_h100_family_dynamic_2x1.json),
76.7 and 50.0 with the precise step in its own 4 × 4 module (another lease of the card;
gpu_h100_dynamic_flagged.json). With every record flagged (βt = 15ε) the precise step ran 15.3 / 15.0 G.
"""

from typing import Any

import warp as wp

from .constants import RESPONSE_PULSE, RESPONSE_PULSE_RATE, RESPONSE_PUSH
from .dynamic import _PI, gegenbauer_next, gegenbauer_start, series_weights
from .grab import load_row, rsqrt, static_lanes_of
from .integrators import CLOCK_STRIDE
from .modules import shape_module

# LLVM's default SLP settings (see kernels/grab.py): the lane loops below vectorize only with them.
# Multiply-adds contracted to FMAs, and every function inlined into the kernels, so that the 3 ×
# lanes blocks of the per-wave functions stay in registers instead of going through the stack
# (measured: the inlining alone 1.3× on the CPU at 200k vertices × 16 records).
wp.set_module_options({"cpu_compiler_flags": "-march=native -ffp-contract=fast -mllvm=-inline-threshold=100000"
                                             " -mllvm=-inline-cold-callsite-threshold=100000",
                       "enable_backward": False, "fast_math": True})

# 1/√x without a square root or a division on the CPU: the bit-level first guess and three Newton
# steps (≤ 2 ulp; the lanes' square roots and divisions were most of their time); rsqrtf on CUDA.
@wp.func_native("""
#if defined(__CUDA_ARCH__)
    return rsqrtf(x);
#else
    union { float f; unsigned int i; } v;
    v.f = x;
    v.i = 0x5f375a86u - (v.i >> 1);
    float y = v.f;
    const float h = 0.5f * x;
    y = y * (1.5f - h * y * y);
    y = y * (1.5f - h * y * y);
    y = y * (1.5f - h * y * y);
    return y;
#endif
""")
def rsqrt_lane(x: wp.float32) -> wp.float32: ...


@wp.func_native("return 1.0 / sqrt(x);")
def rsqrt_lane(x: wp.float64) -> wp.float64: ...  # noqa: F811  (the float64 overload)


# 1/√x of 16 lanes at once: with AVX-512 the hardware estimate (relative error ≤ 2⁻¹⁴) and one
# Newton step (≤ 1.5·2⁻²⁸ + 2 ulp), eight lanes an instruction; elsewhere as rsqrt_lane.
@wp.func_native("""
    wp::vec_t<16, wp::float32> y;
#if !defined(__CUDA_ARCH__) && defined(__AVX512VL__)
    typedef float lanes8 __attribute__((vector_size(32)));
    for (int i = 0; i < 16; i += 8) {
        lanes8 v;
        __builtin_memcpy(&v, &x.c[i], sizeof(v));
        const lanes8 e = __builtin_ia32_rsqrt14ps256_mask(v, (lanes8){0, 0, 0, 0, 0, 0, 0, 0}, (unsigned char)0xff);
        const lanes8 r = e * (1.5f - (0.5f * v) * (e * e));
        __builtin_memcpy(&y.c[i], &r, sizeof(r));
    }
#elif defined(__CUDA_ARCH__)
    for (int i = 0; i < 16; ++i)
        y.c[i] = rsqrtf(x.c[i]);
#else
    for (int i = 0; i < 16; ++i) {
        union { float f; unsigned int i; } v;
        v.f = x.c[i];
        v.i = 0x5f375a86u - (v.i >> 1);
        float e = v.f;
        const float h = 0.5f * x.c[i];
        e = e * (1.5f - h * e * e);
        e = e * (1.5f - h * e * e);
        y.c[i] = e * (1.5f - h * e * e);
    }
#endif
    return y;
""")
def rsqrt_16(x: wp.types.vector(length=16, dtype=wp.float32)) -> wp.types.vector(length=16, dtype=wp.float32): ...


@wp.func_native("""
    wp::vec_t<16, wp::float64> y;
    for (int i = 0; i < 16; ++i)
        y.c[i] = 1.0 / sqrt(x.c[i]);
    return y;
""")
def rsqrt_16(x: wp.types.vector(length=16, dtype=wp.float64)  # noqa: F811  (the float64 overload)
             ) -> wp.types.vector(length=16, dtype=wp.float64): ...


# Series terms (powers of y = r²/S², constant first) and where the direct forms take over, r = switch·S.
TERMS = 31
LANE_TERMS = wp.constant(TERMS)
SWITCH_F32 = 0.6
# A float32 grab record needs V and V' only, whose direct forms lose fewer ulps as r shrinks
# ((S/r)⁵ in V'): its series stops at SWITCH_F32_GRAB·S, so that fewer blocks take it (see the top).
SWITCH_F32_GRAB = 0.4
SWITCH_F64 = 0.15
# A float32 affine record's α wave leaves its series at SWITCH_F32_ALPHA of the β wave's switch
# factor: at 0.36 S_α (S_α² = ε² + (αt)²). Its direct forms' rounding grows as fast as the β
# wave's as r shrinks, but the α wave is the weaker (its push (β/α)² of the β wave's), so its
# rounding reaches the same share of the largest displacement further in. Fewer blocks then take
# its series, the larger of the two (S_α > S_β), and at fewer terms. The direct forms' r is clamped
# at the smaller threshold (the α wave's now, often): clamped at the β wave's, as before, the α
# wave's lanes between the two took a wrong r (0.17 of the largest displacement). Against the
# mpmath reference (tests/test_dynamic_lanes.py; ν = 0–0.49, every response, βt = 0.41–9ε), around
# the α switch the worst float32 error is 5.3e-6 of the largest displacement (5.6e-6 with the β
# wave's factor, at a late time) and 4.7e-6 in CUDA's 2-lane shape (3.4e-6); on the dense sweep
# 2.6e-6 → 3.4e-6 (2.6e-6 → 4.4e-6) for βt ≤ 5ε; at a share of 0.4 it reaches 2.2e-5. A grab
# record keeps one factor for both waves (at 0.6 of its 0.4 S its error there went 3.3e-6 → 7.8e-6,
# and its series is short already).
SWITCH_F32_ALPHA = 0.6
# A float32 record is evaluated in float64 (and switches at SWITCH_F64·S, as float64 records do)
# while βt < PRECISE_BELOW_PULSE·ε (pulse), βt < PRECISE_BELOW_PUSH·ε (push) or βt > PRECISE_AFTER·ε.
PRECISE_BELOW_PULSE = 0.15
PRECISE_BELOW_PUSH = 0.4
PRECISE_AFTER = 10.0

# The static lane families a dynamic lane kernel can also take (kernels/grab.py's MIXED_FAMILIES
# but the plain grabs, which it always takes), in their argument order
STATIC_FAMILIES = ("affines", "compounds", "classics", "fields", "sharps")

# The static row of a compact dynamic record (float64): centre, onset (seconds after the segment
# start), ε, α, β, ρ, response, pressure, then f (grab) or F row-major (affine), then tr F.
S_CENTER = wp.constant(0)
S_ONSET = wp.constant(3)
S_EPS = wp.constant(4)
S_ALPHA = wp.constant(5)
S_BETA = wp.constant(6)
S_RHO = wp.constant(7)
S_RESPONSE = wp.constant(8)
S_PRESSURE = wp.constant(9)
S_LOAD = wp.constant(10)
S_TRACE = wp.constant(19)
STATIC = 20

# A coefficient row (float64) of one record at one stage time: live (t > 0), precise, then the β
# wave at C_BETA and the α wave at C_ALPHA: c = γt, threshold, 1/S², k, k₂, V (LANE_TERMS
# coefficients), V' (LANE_TERMS − 1), V'' (LANE_TERMS − 2).
C_LIVE = wp.constant(0)
C_PRECISE = wp.constant(1)
W_C = wp.constant(0)
W_SWITCH = wp.constant(1)
W_INV_S2 = wp.constant(2)
W_K = wp.constant(3)
W_K2 = wp.constant(4)
W_V0 = wp.constant(5)
W_V1 = wp.constant(5 + TERMS)
W_V2 = wp.constant(5 + 2 * TERMS - 1)
# then the same 3·LANE_TERMS − 3 coefficients as float32, two to a slot, from W_F32 (read by the
# float32 lanes of record_16 without a conversion each)
W_F32 = wp.constant(5 + 3 * TERMS - 3)
WAVE = 5 + 3 * TERMS - 3 + (3 * TERMS - 2) // 2
C_BETA = wp.constant(2)
C_ALPHA = wp.constant(2 + WAVE)
# then, from H_F32, what the float32 lanes read of the record at every block, as float32 (two to a
# slot): the centre, ε², the clamp of r (the smaller of the two waves' thresholds), F (or f)
# row-major, tr F, then of each wave its threshold, 1/S², c, k and k₂ (H_WAVE floats from H_BETA
# and H_ALPHA), then the terms of each wave's series a float32 lane evaluates (β at H_TERMS, α at
# H_TERMS + 1; see SERIES_TAIL)
H_F32 = wp.constant(2 + 2 * WAVE)
H_BETA = wp.constant(15)
H_ALPHA = wp.constant(20)
H_TERMS = wp.constant(25)
H_COUNT = 27
# A float32 lane's series of a wave keeps the fewest terms (at least 3) for which, at the wave's
# switch radius, the terms dropped from each of V, V' and V'' (|a_k| y^k summed) come to at most
# SERIES_TAIL of those kept: half a float32 rounding of the sum, which its float32 Horner
# evaluation loses in rounding as it is. The count is one for the three polynomials (V' keeps one
# term fewer than V, V'' two, as their Horner loops run together), chosen per record, wave and
# stage time by stage_coefficients; a float64 lane evaluates every LANE_TERMS term. (A grab at
# 0.4 S keeps 11–16 of the 31, an affine at 0.6 S 22–29, over βt = 0.5–5ε, every response, ν = 0,
# 0.3 and 0.45; at βt = 9ε up to 16 and 30.)
SERIES_TAIL = 2.0 ** -25
ROW = 2 + 2 * WAVE + (H_COUNT + 1) // 2
# CUDA's blocks copy the float32 header 16 bytes a load (_check_rows: rows 16-byte aligned, so a
# row is a 16-byte multiple); the last load must stay within the row's (H_COUNT + 1) // 2 slots
assert ROW % 2 == 0
assert (H_COUNT + 3) // 4 * 4 <= 2 * ((H_COUNT + 1) // 2)

# The series of one wave at 16 lanes (series_lanes' operations, in its order): Horner in y = s/S²
# over the coefficient row (read through a pointer: Warp's indexing wraps negative indices and
# multiplies by the strides at every term), V leading by one term and V'' trailing V' by one.
_SERIES_16 = """
    typedef T lanes_t __attribute__((vector_size(8 * sizeof(T))));
    const char* row = (const char*)coeffs.data + stage * coeffs.strides[0] + j * coeffs.strides[1];
    const int step = coeffs.strides[2];
#define A(i) ((T)(*(const double*)(row + (size_t)(base + (i)) * step)))
    const int n = LANE_TERMS_;
    wp::mat_t<3, 16, T> V;
#if defined(__CUDA_ARCH__)
    const T inv_S2 = A(W_INV_S2_);
    for (int lane = 0; lane < 16; ++lane) {
        const T y = s.c[lane] * inv_S2;
        T v0 = A(W_V0_ + n - 1) * y + A(W_V0_ + n - 2);
        T v1 = A(W_V1_ + n - 2);
        T v2 = second ? A(W_V2_ + n - 3) : T(0);
        for (int m = 0; m < n - 3; ++m) {
            v0 = v0 * y + A(W_V0_ + n - 3 - m);
            v1 = v1 * y + A(W_V1_ + n - 3 - m);
            if (second) v2 = v2 * y + A(W_V2_ + n - 4 - m);
        }
        v0 = v0 * y + A(W_V0_);
        v1 = v1 * y + A(W_V1_);
        V.data[0][lane] = v0; V.data[1][lane] = v1; V.data[2][lane] = v2;
    }
#else
    const T inv_S2 = A(W_INV_S2_);
    lanes_t y[2], v0[2], v1[2], v2[2];
    for (int h = 0; h < 2; ++h) {
        __builtin_memcpy(&y[h], &s.c[8 * h], sizeof(lanes_t));
        y[h] = y[h] * inv_S2;
        v0[h] = y[h] * A(W_V0_ + n - 1) + A(W_V0_ + n - 2);
        v1[h] = (lanes_t){} + A(W_V1_ + n - 2);
        v2[h] = (lanes_t){};
    }
    if (second) {
        for (int h = 0; h < 2; ++h)
            v2[h] = v2[h] + A(W_V2_ + n - 3);
        for (int m = 0; m < n - 3; ++m) {
            const T a0 = A(W_V0_ + n - 3 - m), a1 = A(W_V1_ + n - 3 - m), a2 = A(W_V2_ + n - 4 - m);
            for (int h = 0; h < 2; ++h) {
                v0[h] = v0[h] * y[h] + a0;
                v1[h] = v1[h] * y[h] + a1;
                v2[h] = v2[h] * y[h] + a2;
            }
        }
        const T a0 = A(W_V0_), a1 = A(W_V1_);
        for (int h = 0; h < 2; ++h) {
            v0[h] = v0[h] * y[h] + a0;
            v1[h] = v1[h] * y[h] + a1;
        }
    } else {
        for (int m = 0; m < n - 2; ++m) {
            const T a0 = A(W_V0_ + n - 3 - m), a1 = A(W_V1_ + n - 3 - m);
            for (int h = 0; h < 2; ++h) {
                v0[h] = v0[h] * y[h] + a0;
                v1[h] = v1[h] * y[h] + a1;
            }
        }
    }
    for (int h = 0; h < 2; ++h) {
        __builtin_memcpy(&V.data[0][8 * h], &v0[h], sizeof(lanes_t));
        __builtin_memcpy(&V.data[1][8 * h], &v1[h], sizeof(lanes_t));
        __builtin_memcpy(&V.data[2][8 * h], &v2[h], sizeof(lanes_t));
    }
#endif
#undef A
    return V;
"""


def _native(snippet):
    """A native snippet with its NAME_ placeholders replaced by this module's constants."""
    names = {"S_CENTER_": S_CENTER, "S_EPS_": S_EPS, "S_RESPONSE_": S_RESPONSE, "S_PRESSURE_": S_PRESSURE,
             "S_LOAD_": S_LOAD, "C_LIVE_": C_LIVE, "S_TRACE_": S_TRACE, "C_BETA_": C_BETA, "C_ALPHA_": C_ALPHA,
             "W_SWITCH_": W_SWITCH,
             "W_INV_S2_": W_INV_S2, "W_C_": W_C, "W_K2_": W_K2, "W_K_": W_K, "W_V0_": W_V0, "W_V1_": W_V1,
             "W_V2_": W_V2, "W_F32_": W_F32, "H_F32_": H_F32, "H_COUNT_": H_COUNT, "H_BETA_": H_BETA,
             "H_ALPHA_": H_ALPHA, "H_TERMS_": H_TERMS, "LANE_TERMS_": TERMS,
             "RESPONSE_PULSE_RATE_": RESPONSE_PULSE_RATE, "RESPONSE_PULSE_": RESPONSE_PULSE,
             "RESPONSE_PUSH_": RESPONSE_PUSH}
    for key in sorted(names, key=len, reverse=True):  # longest first: RESPONSE_PULSE_RATE_ before RESPONSE_PULSE_
        snippet = snippet.replace(key, str(int(names[key])))
    return snippet


def _series_snippet(scalar):
    return "    typedef " + scalar + " T;\n" + _native(_SERIES_16)


@wp.func_native(_series_snippet("float"))
def series_16(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32,
              s: wp.types.vector(length=16, dtype=wp.float32), second: wp.int32
              ) -> wp.types.matrix(shape=(3, 16), dtype=wp.float32): ...


@wp.func_native(_series_snippet("double"))
def series_16(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32,  # noqa: F811
              s: wp.types.vector(length=16, dtype=wp.float64), second: wp.int32
              ) -> wp.types.matrix(shape=(3, 16), dtype=wp.float64): ...


# The series of one wave at a block of 2 lanes (series_lanes' operations, in its order; float64
# blocks of 2 lanes, as float32 ones take the native record code), read through a pointer to the
# row's coefficients with the Horner loops unrolled, so that every read is one load at a constant
# offset: through Warp's array indexing each read took its own address arithmetic, and its loop, a
# counter.
SERIES_UNROLL = 4
_SERIES_2 = """
    const char* row = (const char*)coeffs.data + stage * coeffs.strides[0] + j * coeffs.strides[1];
    const int step = coeffs.strides[2];
    const int n = LANE_TERMS_;
    const bool f32 = sizeof(T) == sizeof(float);
    // the terms a float32 lane evaluates (H_TERMS), every one for a float64 lane
    const int k = H_TERMS_ + (base == C_BETA_ ? 0 : 1);
    const int L = f32 ? (int)*(const float*)(row + (size_t)(H_F32_ + (k >> 1)) * step + (k & 1) * sizeof(float)) : n;
    const T inv_S2 = f32 && step == sizeof(double)
        ? ((const T*)(row + (size_t)H_F32_ * step))[(base == C_BETA_ ? H_BETA_ : H_ALPHA_) + 1]
        : (T)(*(const double*)(row + (size_t)(base + W_INV_S2_) * step));
    const T y0 = s.data[0][0] * inv_S2, y1 = s.data[0][1] * inv_S2;
    T p0, q0, p1, q1, p2 = T(0), q2 = T(0);
    // Horner over the coefficients read by F(i), i the index after W_V0 (V0[k] at k, V1[k] at n + k,
    // V2[k] at 2n - 1 + k), the first L terms: float32 lanes read the float32 copies (W_F32) of a
    // contiguous row
    auto horner = [&](auto F) {
        p0 = F(L - 1) * y0 + F(L - 2); q0 = F(L - 1) * y1 + F(L - 2);
        p1 = q1 = F(n + L - 2);
        if (second) {
            p2 = q2 = F(2 * n + L - 4);
#pragma unroll UNROLL_
            for (int m = 0; m < L - 3; ++m) {
                const T a0 = F(L - 3 - m), a1 = F(n + L - 3 - m), a2 = F(2 * n + L - 5 - m);
                p0 = p0 * y0 + a0; q0 = q0 * y1 + a0;
                p1 = p1 * y0 + a1; q1 = q1 * y1 + a1;
                p2 = p2 * y0 + a2; q2 = q2 * y1 + a2;
            }
            const T a0 = F(0), a1 = F(n);
            p0 = p0 * y0 + a0; q0 = q0 * y1 + a0;
            p1 = p1 * y0 + a1; q1 = q1 * y1 + a1;
        } else {
#pragma unroll UNROLL_
            for (int m = 0; m < L - 2; ++m) {
                const T a0 = F(L - 3 - m), a1 = F(n + L - 3 - m);
                p0 = p0 * y0 + a0; q0 = q0 * y1 + a0;
                p1 = p1 * y0 + a1; q1 = q1 * y1 + a1;
            }
        }
    };
    if (step == sizeof(double)) {
        const T* a = (const T*)(row + (size_t)(base + (f32 ? W_F32_ : W_V0_)) * step);
#if defined(__CUDA_ARCH__)
        horner([&](int i) -> T { return __ldg(a + i); });
#else
        horner([&](int i) -> T { return a[i]; });
#endif
    } else {
        horner([&](int i) -> T { return (T)(*(const double*)(row + (size_t)(base + W_V0_ + i) * step)); });
    }
    wp::mat_t<3, 2, T> V;
    V.data[0][0] = p0; V.data[0][1] = q0;
    V.data[1][0] = p1; V.data[1][1] = q1;
    V.data[2][0] = p2; V.data[2][1] = q2;
    return V;
"""


@wp.func_native("    typedef float T;\n" + _native(_SERIES_2).replace("UNROLL_", str(SERIES_UNROLL)))
def series_2(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32,
             s: wp.types.matrix(shape=(3, 2), dtype=wp.float32), second: wp.int32
             ) -> wp.types.matrix(shape=(3, 2), dtype=wp.float32): ...


@wp.func_native("    typedef double T;\n" + _native(_SERIES_2).replace("UNROLL_", str(SERIES_UNROLL)))
def series_2(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32,  # noqa: F811
             s: wp.types.matrix(shape=(3, 2), dtype=wp.float64), second: wp.int32
             ) -> wp.types.matrix(shape=(3, 2), dtype=wp.float64): ...


# One compact record's field at a block of 16 float32 lanes (record_lanes' operations, in its
# order), written on explicit vectors of 8 lanes on the CPU: Warp's lane loops, vectorized by LLVM,
# gathered scalars into vectors and spilled (a quarter of the time in stack moves and shuffles).
# A vector of 8 lanes takes the series only where one of its lanes needs it, and the direct forms
# only where one is outside; a vector with every lane outside both waves' series takes the field
# from the direct forms at once (the all-direct path: no clamp, no selects, the waves' factors
# combined). A CUDA kernel of 16 lanes (made on request) runs the same code a lane at a time;
# blocks of fewer than 8 lanes (CUDA's 2) take all their lanes at once, on CUDA in a register
# struct, on the CPU in a vector of that many lanes.
# The prologue of the record code: its vector types and operations (then _RECORD_BODY, then the
# field: u).
_RECORD_PROLOGUE = """
#if defined(__CUDA_ARCH__) && LANES_ >= 8
    typedef float V;
    typedef int M;
    const int W = 1;
    auto rs = [](V x) -> V { return rsqrtf(x); };
    auto bits = [](M m) -> int { return m ? 1 : 0; };
    auto any_ = [](M m) -> bool { return m != 0; };
    auto all_ = any_;
    auto sel = [](M m, V a, V b) -> V { return m ? a : b; };
    auto load = [](const float* a) -> V { return *a; };
    auto store = [](float* a, V v) { *a = v; };
#elif defined(__CUDA_ARCH__)
    // the block's lanes at once, in registers (CUDA C++ has no vector types with operators: a
    // scalar is always the right operand)
    struct M { bool m[LANES_]; };
    struct V {
        float v[LANES_];
#define OP_(op) \
        CUDA_CALLABLE V operator op(const V& o) const { \
            V r; for (int i = 0; i < LANES_; ++i) r.v[i] = v[i] op o.v[i]; return r; } \
        CUDA_CALLABLE V operator op(float o) const { \
            V r; for (int i = 0; i < LANES_; ++i) r.v[i] = v[i] op o; return r; }
        OP_(+) OP_(-) OP_(*)
#undef OP_
        CUDA_CALLABLE V operator-() const { V r; for (int i = 0; i < LANES_; ++i) r.v[i] = -v[i]; return r; }
        CUDA_CALLABLE M operator<(float o) const { M r; for (int i = 0; i < LANES_; ++i) r.m[i] = v[i] < o; return r; }
        CUDA_CALLABLE M operator>(float o) const { M r; for (int i = 0; i < LANES_; ++i) r.m[i] = v[i] > o; return r; }
    };
    const int W = LANES_;
    auto rs = [](V x) -> V { V r; for (int i = 0; i < LANES_; ++i) r.v[i] = rsqrtf(x.v[i]); return r; };
    auto bits = [](M m) -> int { int b = 0; for (int i = 0; i < LANES_; ++i) b |= (int)m.m[i] << i; return b; };
    auto any_ = [](M m) -> bool { bool b = false; for (int i = 0; i < LANES_; ++i) b = b || m.m[i]; return b; };
    auto all_ = [](M m) -> bool { bool b = true; for (int i = 0; i < LANES_; ++i) b = b && m.m[i]; return b; };
    auto sel = [](M m, V a, V b) -> V {
        V r; for (int i = 0; i < LANES_; ++i) r.v[i] = m.m[i] ? a.v[i] : b.v[i]; return r; };
    auto load = [](const float* a) -> V { V r; for (int i = 0; i < LANES_; ++i) r.v[i] = a[i]; return r; };
    auto store = [](float* a, V v) { for (int i = 0; i < LANES_; ++i) a[i] = v.v[i]; };
#elif LANES_ < 8
    // the block's lanes at once, as CUDA takes them, with rsqrt_lane's first guess and Newton steps
    typedef float V __attribute__((vector_size(4 * LANES_)));
    typedef int M __attribute__((vector_size(4 * LANES_)));
    const int W = LANES_;
    auto rs = [](V x) -> V {
        M i;
        __builtin_memcpy(&i, &x, sizeof(i));
        i = 0x5f375a86 - (i >> 1);
        V y;
        __builtin_memcpy(&y, &i, sizeof(y));
        const V h = 0.5f * x;
        y = y * (1.5f - h * y * y);
        y = y * (1.5f - h * y * y);
        return y * (1.5f - h * y * y);
    };
    auto bits = [](M m) -> int {
        int b = 0;
        for (int i = 0; i < LANES_; ++i)
            b |= (m[i] != 0) << i;
        return b;
    };
#elif defined(__AVX512DQ__)
    typedef float V __attribute__((vector_size(64)));
    typedef int M __attribute__((vector_size(64)));
    const int W = 16;
    auto rs = [](V x) -> V {
        const V e = __builtin_ia32_rsqrt14ps512_mask(x, (V){}, (unsigned short)0xffff);
        return e * (1.5f - (0.5f * x) * (e * e));
    };
    auto bits = [](M m) -> int { return (int)__builtin_ia32_cvtd2mask512(m); };
#else
    typedef float V __attribute__((vector_size(32)));
    typedef int M __attribute__((vector_size(32)));
    const int W = 8;
    auto rs = [](V x) -> V {
        const V h = 0.5f * x;
#if defined(__AVX__)
        // the hardware estimate (relative error ≤ 1.5·2⁻¹²) and two Newton steps, 8 lanes at once
        V e = __builtin_ia32_rsqrtps256(x);
        e = e * (1.5f - h * (e * e));
        return e * (1.5f - h * (e * e));
#else
        // the bit-level first guess and three Newton steps, on the whole vector
        M i;
        __builtin_memcpy(&i, &x, sizeof(i));
        i = 0x5f375a86 - (i >> 1);
        V e;
        __builtin_memcpy(&e, &i, sizeof(e));
        e = e * (1.5f - h * (e * e));
        e = e * (1.5f - h * (e * e));
        return e * (1.5f - h * (e * e));
#endif
    };
    auto bits = [](M m) -> int {
#if defined(__AVX__)
        return __builtin_ia32_movmskps256((V)m);
#else
        int b = 0;
        for (int i = 0; i < 8; ++i)
            b |= (m[i] != 0) << i;
        return b;
#endif
    };
#endif
#if !defined(__CUDA_ARCH__)
    auto any_ = [&](M m) -> bool { return bits(m) != 0; };
    auto all_ = [&](M m) -> bool { return bits(m) == (1 << W) - 1; };
    auto sel = [](M m, V a, V b) -> V { return (V)((m & (M)a) | (~m & (M)b)); };
    auto load = [](const float* a) -> V { V v; __builtin_memcpy(&v, a, sizeof(v)); return v; };
    auto store = [](float* a, V v) { __builtin_memcpy(a, &v, sizeof(v)); };
#endif
"""

# The field of record j at the block, added to u (the rows' S_ and C_ macros left defined).
_RECORD_BODY = """
    const char* row = (const char*)rows.data + j * rows.strides[0];
    const int row_step = rows.strides[1];
    const char* crow = (const char*)coeffs.data + stage * coeffs.strides[0] + j * coeffs.strides[1];
    const int c_step = coeffs.strides[2];
#define S_(i) (*(const double*)(row + (size_t)(i) * row_step))
#define C_(i) (*(const double*)(crow + (size_t)(i) * c_step))
    // the record's float32 header (on the CPU converted here where the rows are not contiguous)
    const float* H = (const float*)(crow + (size_t)H_F32_ * c_step);
#if !defined(__CUDA_ARCH__)
    // (CUDA's rows must be contiguous: launch_rk4_dynamic checks; launch_evaluate_dynamic_lanes
    // makes its own)
    float header[H_COUNT_];
    if (c_step != sizeof(double)) {
        for (int i = 0; i < 3; ++i)
            header[i] = (float)S_(S_CENTER_ + i);
        header[3] = (float)(S_(S_EPS_) * S_(S_EPS_));
        header[4] = (float)(S_(S_PRESSURE_) != 0.0 && C_(C_ALPHA_ + W_SWITCH_) < C_(C_BETA_ + W_SWITCH_)
                            ? C_(C_ALPHA_ + W_SWITCH_) : C_(C_BETA_ + W_SWITCH_));
        for (int i = 0; i < 9; ++i)
            header[5 + i] = (float)S_(S_LOAD_ + i);
        header[14] = (float)S_(S_TRACE_);
        for (int w = 0; w < 2; ++w) {
            const int base = w == 0 ? C_BETA_ : C_ALPHA_;
            float* h = header + (w == 0 ? H_BETA_ : H_ALPHA_);
            h[0] = (float)C_(base + W_SWITCH_);
            h[1] = (float)C_(base + W_INV_S2_);
            h[2] = (float)C_(base + W_C_);
            h[3] = (float)C_(base + W_K_);
            h[4] = (float)C_(base + W_K2_);
            // the series' term count has no float64 source: its float32 in the row's header
            const int k = H_TERMS_ + w;
            header[k] = *(const float*)(crow + (size_t)(H_F32_ + (k >> 1)) * c_step + (k & 1) * sizeof(float));
        }
        H = header;
    }
#elif LANES_ < 8
    // the header read into registers once a record (H_COUNT_ floats in (H_COUNT_ + 1) / 2 slots;
    // the 16-byte loads stay within them: the module's assert at ROW)
    float header[(H_COUNT_ + 3) / 4 * 4];
#pragma unroll
    for (int i = 0; i < (H_COUNT_ + 3) / 4; ++i) {
        // 16 bytes a load (_check_rows: CUDA's rows are 16-byte aligned)
        const float4 v = ((const float4*)H)[i];
        header[4 * i] = v.x;
        header[4 * i + 1] = v.y;
        header[4 * i + 2] = v.z;
        header[4 * i + 3] = v.w;
    }
    H = header;
#endif
    const float cx = H[0], cy = H[1], cz = H[2];
    const int response = (int)S_(S_RESPONSE_);
    const bool pressure = S_(S_PRESSURE_) != 0.0;
    const float floor_ = H[4];
    const float e2 = H[3];
    const float e4 = e2 * e2;

    // The direct forms' (D, D', D'') of one wave (header Hw) at r = |r| (clamped), V = k D / r³ etc.
    // As D, D'/r and D'' − 7D'/r: V = kD/r³, V' = k(rQ − 3D/r)/(2r⁴), V'' = k(T + 15D/r²)/(4r⁵) with
    // Q = D'/r and T = D'' − 7Q, each response's Q and T in the fewest operations (r·(1/r) taken as 1).
    auto forms = [&](const float* Hw, V s, V r, V& D0, V& Q, V& T) {
        const float c = Hw[2];
        const V Rp = r + c, Rm = r - c;
        const V Ap = Rp * Rp + e2, Am = Rm * Rm + e2;
        const V ip = rs(Ap), im = rs(Am);
        const V ip2 = ip * ip, im2 = im * im;
        const V ip3 = ip * ip2, im3 = im * im2;
        const V ip5 = ip3 * ip2, im5 = im3 * im2;
        T = s * 0.0f;
        if (response == RESPONSE_PULSE_) {
            // W(r, s) = (2s² + ε² − 3rs)/s_e + r s³/s_e³ at s = R±
            const V Rp2 = Rp * Rp, Rm2 = Rm * Rm;
            const V Wp = (Rp2 * 2.0f + e2 - (r * Rp) * 3.0f) * ip + (r * (Rp * Rp2)) * ip3;
            const V Wm = (Rm2 * 2.0f + e2 - (r * Rm) * 3.0f) * im + (r * (Rm * Rm2)) * im3;
            D0 = Wp - Wm;
            const float q3 = -3.0f * e4;
            // D' = q3 r (i₊⁵ − i₋⁵), D'' = q3 ((i₊⁵ − 5 r R₊ i₊⁷) − (i₋⁵ − 5 r R₋ i₋⁷))
            Q = (ip5 - im5) * q3;
            if (second != 0)
                T = ((ip5 - im5) * -6.0f - (r * (Rp * (ip5 * ip2) - Rm * (im5 * im2))) * 5.0f) * q3;
        } else if (response == RESPONSE_PULSE_RATE_) {
            const V Rp2 = Rp * Rp, Rm2 = Rm * Rm;
            const V ip7 = ip5 * ip2, im7 = im5 * im2;
            const float q = 3.0f * e4 * c;
            D0 = (Rp * Rp2) * (Rp2 * 2.0f + 5.0f * e2) + q;
            D0 = D0 * ip5 + ((Rm * Rm2) * (Rm2 * 2.0f + 5.0f * e2) - q) * im5;
            // D' = k15 r g, D'' = k15 (g + r((A₊ − 7R₊²) i₊⁹ + (A₋ − 7R₋²) i₋⁹))
            const V g = Rp * ip7 + Rm * im7;
            const float k15 = 15.0f * e4;
            Q = g * k15;
            if (second != 0)
                T = (r * ((Ap - Rp2 * 7.0f) * (ip7 * ip2) + (Am - Rm2 * 7.0f) * (im7 * im2)) - g * 6.0f) * k15;
        } else {
            // the push's wave part (its exact 2/r_e part is added per record, below): D' = −rG,
            // D'' = −G − 3ε⁴ r (i₊⁵ + i₋⁵)
            const V Xp = Rp * ip, Xm = Rm * im;
            const V X = Xp + Xm;
            D0 = (ip - im) * (c * e2) - (Rp * Rm) * X;
            const V G = X * 2.0f + (Xp * ip2 + Xm * im2) * e2;
            Q = -G;
            if (second != 0)
                T = G * 6.0f - (r * (ip5 + im5)) * (3.0f * e4);
        }
    };

    // (V, V', V'') of the wave at base: the series where s < (switch S)², the direct forms elsewhere
    auto wave = [&](int base, V s, V cl, V r, V ir, V& v0, V& v1, V& v2) {
#define A_(i) ((float)C_(base + (i)))
        const float* Hw = H + (base == C_BETA_ ? H_BETA_ : H_ALPHA_);
        const M in = s < Hw[0];
        v0 = v1 = v2 = s * 0.0f;
        // Horner over the coefficients read by F(index in the row), the wave's first n terms
        const int n = (int)H[H_TERMS_ + (base == C_BETA_ ? 0 : 1)];
        auto horner = [&](auto F) {
            const V y = s * Hw[1];
            v0 = y * F(W_V0_ + n - 1) + F(W_V0_ + n - 2);
            v1 = v1 + F(W_V1_ + n - 2);
            if (second != 0) {
                v2 = v2 + F(W_V2_ + n - 3);
                for (int m = 0; m < n - 3; ++m) {
                    v0 = v0 * y + F(W_V0_ + n - 3 - m);
                    v1 = v1 * y + F(W_V1_ + n - 3 - m);
                    v2 = v2 * y + F(W_V2_ + n - 4 - m);
                }
                v0 = v0 * y + F(W_V0_);
                v1 = v1 * y + F(W_V1_);
            } else {
                for (int m = 0; m < n - 2; ++m) {
                    v0 = v0 * y + F(W_V0_ + n - 3 - m);
                    v1 = v1 * y + F(W_V1_ + n - 3 - m);
                }
            }
        };
        if (any_(in)) {
            // the float32 copy of the coefficients where the rows are contiguous
            const float* cf = (const float*)(crow + (size_t)(base + W_F32_) * c_step) - W_V0_;
            if (c_step == sizeof(double))
                horner([&](int i) -> float { return cf[i]; });
            else
                horner([&](int i) -> float { return A_(i); });
        }
        if (!all_(in)) {
            const float k = Hw[3];
            V D0, Q, T;
            forms(Hw, s, r, D0, Q, T);
            const V ir2 = ir * ir, ir3 = ir * ir2;
            const V d0 = (D0 * ir3) * k;
            const V d1 = ((r * Q - (D0 * ir) * 3.0f) * (ir2 * ir2)) * (0.5f * k);
            v0 = sel(in, v0, d0);
            v1 = sel(in, v1, d1);
            if (second != 0) {
                const V d2 = ((T + (D0 * ir2) * 15.0f) * (ir3 * ir2)) * (0.25f * k);
                v2 = sel(in, v2, d2);
            }
        }
#undef A_
    };

    // The field at lanes h … h + W − 1 from its radial factors, added to u: a grab's A and B
    // (u = A f + B(r·f) r; Bt unused), an affine's ∂rA/r, ∂rB/r and B
    // (ũ = (∂rA/r) F r + (∂rB/r)(rᵀFr) r + B(Fᵀr + tr(F) r)).
    auto put = [&](int h, V rx, V ry, V rz, V A, V Bq, V Bt) {
        V ux, uy, uz;
        if (second == 0) {
            const float fx = H[5], fy = H[6], fz = H[7];
            const V B = Bq * (rx * fx + ry * fy + rz * fz);
            ux = load(&u.data[0][h]) + A * fx + B * rx;
            uy = load(&u.data[1][h]) + A * fy + B * ry;
            uz = load(&u.data[2][h]) + A * fz + B * rz;
        } else {
            const float f00 = H[5], f01 = H[6], f02 = H[7];
            const float f10 = H[8], f11 = H[9], f12 = H[10];
            const float f20 = H[11], f21 = H[12], f22 = H[13];
            const float trace = H[14];
            const V frx = rx * f00 + ry * f01 + rz * f02;
            const V fry = rx * f10 + ry * f11 + rz * f12;
            const V frz = rx * f20 + ry * f21 + rz * f22;
            const V ftx = rx * (f00 + trace) + ry * f10 + rz * f20;
            const V fty = rx * f01 + ry * (f11 + trace) + rz * f21;
            const V ftz = rx * f02 + ry * f12 + rz * (f22 + trace);
            const V Br = Bq * (rx * frx + ry * fry + rz * frz);
            ux = load(&u.data[0][h]) + A * frx + Br * rx + Bt * ftx;
            uy = load(&u.data[1][h]) + A * fry + Br * ry + Bt * fty;
            uz = load(&u.data[2][h]) + A * frz + Br * rz + Bt * ftz;
        }
        store(&u.data[0][h], ux);
        store(&u.data[1][h], uy);
        store(&u.data[2][h], uz);
    };

    for (int h = 0; h < LANES_; h += W) {
        const V rx = load(&p.data[0][h]) - cx, ry = load(&p.data[1][h]) - cy, rz = load(&p.data[2][h]) - cz;
        const V s = rx * rx + ry * ry + rz * rz;
        if (!any_(s < H[H_BETA_]) && !(pressure && any_(s < H[H_ALPHA_]))) {
            // A block with every lane in both waves' direct forms (most blocks): the field from the
            // forms' D, D', D'' at once, without the selects and the per-wave factors of wave()
            // (no clamp: every lane is past it, the smaller of the waves' thresholds). With E = rQ − 3D/r
            // and F = T + 15D/r² of each wave: V = kD/r³, V' = kE/(2r⁴), V'' = kF/(4r⁵).
            const V ir = rs(s);
            const V r = s * ir;
            V Db0, Qb, Tb, Da0 = s * 0.0f, Qa = Da0, Ta = Da0;
            forms(H + H_BETA_, s, r, Db0, Qb, Tb);
            if (pressure)
                forms(H + H_ALPHA_, s, r, Da0, Qa, Ta);
            const float kb = H[H_BETA_ + 3], ka = pressure ? H[H_ALPHA_ + 3] : 0.0f;
            const V ir2 = ir * ir, ir3 = ir * ir2, ir4 = ir2 * ir2;
            const V Eb = (r * Qb - (Db0 * ir) * 3.0f) * kb, Ea = (r * Qa - (Da0 * ir) * 3.0f) * ka;
            V ie = s * 0.0f, t1 = ie;
            float kb2 = 0.0f, ka2 = 0.0f;
            if (response == RESPONSE_PUSH_) {
                // the exact 2/r_e part: V, V', V'' = 2, −r_e⁻², 1.5 r_e⁻⁴ times 1/r_e, k₂ of each wave
                ie = rs(s + e2);
                kb2 = H[H_BETA_ + 4];
                ka2 = pressure ? H[H_ALPHA_ + 4] : 0.0f;
                t1 = -(ie * ie) * ie;
            }
            if (second == 0) {
                // A = Vα + 2Vβ + 2sVβ', B = 2(Vα' − Vβ')
                const V A = ir3 * (Da0 * ka + Db0 * (2.0f * kb)) + Eb * ir2
                    + ie * (2.0f * (ka2 + 2.0f * kb2)) + (s * t1) * (2.0f * kb2);
                put(h, rx, ry, rz, A, (Ea - Eb) * ir4 + t1 * (2.0f * (ka2 - kb2)), s * 0.0f);
            } else {
                // B = 2(Vα' − Vβ'), ∂rA/r = 2Vα' + 8Vβ' + 4sVβ'', ∂rB/r = 4(Vα'' − Vβ'')
                const V Fb = (Tb + (Db0 * ir2) * 15.0f) * kb;
                const V Fa = (Ta + (Da0 * ir2) * 15.0f) * ka;
                const V t2 = ((ie * ie) * -1.5f) * t1;
                const V B = (Ea - Eb) * ir4 + t1 * (2.0f * (ka2 - kb2));
                const V Ar = ir4 * (Ea + Eb * 4.0f) + Fb * ir3 + t1 * (2.0f * ka2 + 8.0f * kb2)
                    + (s * t2) * (4.0f * kb2);
                put(h, rx, ry, rz, Ar, (Fa - Fb) * (ir4 * ir) + t2 * (4.0f * (ka2 - kb2)), B);
            }
            continue;
        }
        const V cl = sel(s > floor_, s, s * 0.0f + floor_);
        const V ir = rs(cl);
        const V r = cl * ir;
        V b0, b1, b2, a0 = s * 0.0f, a1 = a0, a2 = a0;
        wave(C_BETA_, s, cl, r, ir, b0, b1, b2);
        if (pressure)
            wave(C_ALPHA_, s, cl, r, ir, a0, a1, a2);
        if (response == RESPONSE_PUSH_) {
            // the exact 2/r_e part: V, V', V'' = 2, −r_e⁻², 1.5 r_e⁻⁴ times 1/r_e, k₂ of each wave
            const V ie = rs(s + e2);
            const float kb = H[H_BETA_ + 4];
            const float ka = pressure ? H[H_ALPHA_ + 4] : 0.0f;
            const V t0 = ie * 2.0f;
            const V ie2 = ie * ie;
            const V t1 = -ie2 * ie;
            const V t2 = ie2 * -1.5f * t1;
            b0 = b0 + t0 * kb; b1 = b1 + t1 * kb; b2 = b2 + t2 * kb;
            a0 = a0 + t0 * ka; a1 = a1 + t1 * ka; a2 = a2 + t2 * ka;
        }
        if (second == 0)
            put(h, rx, ry, rz, a0 + (b0 + s * b1) * 2.0f, (a1 - b1) * 2.0f, s * 0.0f);
        else
            put(h, rx, ry, rz, a1 * 2.0f + b1 * 8.0f + s * 4.0f * b2, (a2 - b2) * 4.0f, (a1 - b1) * 2.0f);
    }
"""

# One record's field at the block.
_RECORD_16 = _RECORD_PROLOGUE + """
    wp::mat_t<3, LANES_, float> u;
    {
""" + _RECORD_BODY + """
#undef S_
#undef C_
    }
    return u;
"""

# acc plus the field of every live record at the block: the loop over the records in native code
# too, so that a record costs no more than its field (no address from the array's strides for its
# live flag, and each lane's sum taken in its last multiply-adds).
_RECORDS = _RECORD_PROLOGUE + """
    wp::mat_t<3, LANES_, float> u = acc;
    for (int j = 0; j < rows.shape[0]; ++j) {
        if (*(const double*)((const char*)coeffs.data + stage * coeffs.strides[0] + j * coeffs.strides[1]
                             + (size_t)C_LIVE_ * coeffs.strides[2]) == 0.0)
            continue;
""" + _RECORD_BODY + """
#undef S_
#undef C_
    }
    return u;
"""


@wp.func_native(_native(_RECORD_16.replace("LANES_", "16")))
def record_16(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
              j: wp.int32, second: wp.int32, p: wp.types.matrix(shape=(3, 16), dtype=wp.float32)
              ) -> wp.types.matrix(shape=(3, 16), dtype=wp.float32): ...


# The same at CUDA's blocks of 2 lanes (both lanes at once, on the CPU too): the header's float32
# copy read at fixed offsets from one pointer, and the all-direct path's combined factors.
@wp.func_native(_native(_RECORD_16.replace("LANES_", "2")))
def record_2(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
             j: wp.int32, second: wp.int32, p: wp.types.matrix(shape=(3, 2), dtype=wp.float32)
             ) -> wp.types.matrix(shape=(3, 2), dtype=wp.float32): ...


@wp.func_native(_native(_RECORDS.replace("LANES_", "16")))
def records_16(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
               second: wp.int32, p: wp.types.matrix(shape=(3, 16), dtype=wp.float32),
               acc: wp.types.matrix(shape=(3, 16), dtype=wp.float32)
               ) -> wp.types.matrix(shape=(3, 16), dtype=wp.float32): ...


@wp.func_native(_native(_RECORDS.replace("LANES_", "2")))
def records_2(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
              second: wp.int32, p: wp.types.matrix(shape=(3, 2), dtype=wp.float32),
              acc: wp.types.matrix(shape=(3, 2), dtype=wp.float32)
              ) -> wp.types.matrix(shape=(3, 2), dtype=wp.float32): ...


# One float32 value at float index k from slot ``slot`` of a coefficient row (two to a float64 slot).
@wp.func_native("""
    char* row = (char*)coeffs.data + stage * coeffs.strides[0] + j * coeffs.strides[1];
    *(float*)(row + (size_t)(slot + (k >> 1)) * coeffs.strides[2] + (k & 1) * sizeof(float)) = (float)value;
""")
def _put_float32(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, slot: wp.int32, k: wp.int32,
                 value: wp.float64): ...


# What the lanes read of a coefficient row, in their precision. A float32 lane reads the float32
# copy that stage_coefficients wrote of the float64 value: the same number as converting it at
# every block, without the conversion (on CUDA a float64-to-float32 conversion issues at an eighth
# of the multiply-add rate, and the series took three per Horner step of a block). A float64 lane
# reads the float64 value itself.
@wp.func_native(_native("""
    const int i = slot - W_V0_;
    const char* row = (const char*)coeffs.data + stage * coeffs.strides[0] + j * coeffs.strides[1];
    const float* a = (const float*)(row + (size_t)(base + W_F32_ + (i >> 1)) * coeffs.strides[2]) + (i & 1);
#if defined(__CUDA_ARCH__)
    return __ldg(a);
#else
    return *a;
#endif
"""))
def coefficient(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32, slot: wp.int32,
                like: wp.float32) -> wp.float32: ...


@wp.func_native("return wp::index(coeffs, stage, j, base + slot);")
def coefficient(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32,  # noqa: F811
                slot: wp.int32, like: wp.float64) -> wp.float64: ...


# Float k of a record's float32 header (H_F32) for a float32 lane, ``value`` (its float64 source)
# for a float64 lane.
@wp.func_native(_native("""
    const char* row = (const char*)coeffs.data + stage * coeffs.strides[0] + j * coeffs.strides[1];
    const float* a = (const float*)(row + (size_t)(H_F32_ + (k >> 1)) * coeffs.strides[2]) + (k & 1);
#if defined(__CUDA_ARCH__)
    return __ldg(a);
#else
    return *a;
#endif
"""))
def header(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, k: wp.int32, value: wp.float64,
           like: wp.float32) -> wp.float32: ...


@wp.func_native("return value;")
def header(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, k: wp.int32,  # noqa: F811
           value: wp.float64, like: wp.float64) -> wp.float64: ...


# The terms of a wave's series a lane evaluates: for a float32 lane the count at float k of the
# header (H_TERMS, written by stage_coefficients), for a float64 lane every one (LANE_TERMS).
@wp.func_native(_native("""
    const char* row = (const char*)coeffs.data + stage * coeffs.strides[0] + j * coeffs.strides[1];
    return (int)*((const float*)(row + (size_t)(H_F32_ + (k >> 1)) * coeffs.strides[2]) + (k & 1));
"""))
def series_terms(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, k: wp.int32,
                 like: wp.float32) -> wp.int32: ...


@wp.func_native(_native("return LANE_TERMS_;"))
def series_terms(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, k: wp.int32,  # noqa: F811
                 like: wp.float64) -> wp.int32: ...


@wp.func
def _put_coefficient(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32,
                     k: wp.int32, a: wp.float64, kv: wp.float64, k1: wp.float64, k2s: wp.float64):
    """From the raw series coefficient a_k: coefficient k of V (kv·a_k), k − 1 of V' (k1·k·a_k) and
    k − 2 of V'' (k2s·k(k − 1)·a_k) of the wave at ``base``, and their float32 copies (W_F32)."""
    if k < LANE_TERMS:
        v0 = kv * a
        coeffs[stage, j, base + W_V0 + k] = v0
        _put_float32(coeffs, stage, j, base + W_F32, k, v0)
        if k >= 1:
            v1 = k1 * wp.float64(k) * a
            coeffs[stage, j, base + W_V1 + k - 1] = v1
            _put_float32(coeffs, stage, j, base + W_F32, LANE_TERMS + k - 1, v1)
        if k >= 2:
            v2 = k2s * wp.float64(k * (k - 1)) * a
            coeffs[stage, j, base + W_V2 + k - 2] = v2
            _put_float32(coeffs, stage, j, base + W_F32, 2 * LANE_TERMS - 1 + k - 2, v2)


@wp.func
def _series_terms(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32,
                  c: wp.float64, eps: wp.float64, response: wp.int32, kv: wp.float64, k1: wp.float64,
                  k2s: wp.float64):
    """The raw coefficients a_k of ``dynamic_series`` (kernels/dynamic.py: the same recurrences and
    terms, each a_k summed in the same order from 0), collected by power of y, made into the wave's
    polynomials of V, V' and V'' by _put_coefficient as they come. Each a_k takes two degrees n
    (2k + 2 and 2k + 3 for the pulse, 2k + 3 and 2k + 4 for the pulse rate, 2k + 1 and 2k + 3 for
    the push), summed in a register, and nothing written is read back: one thread a record, stage
    time and wave does this, so on CUDA its time is the chain of one thread's dependent operations,
    which loads of what it had just stored lengthened (a_k summed in its slot, the V slots read back
    for V' and V'', all three for their float32 copies)."""
    S2 = eps * eps + c * c
    S = wp.sqrt(S2)
    x = -c / S
    ch = c / S
    e2 = eps * eps / S2
    two = wp.float64(2.0)
    zero = wp.float64(0.0)
    g = gegenbauer_start()
    n_max = 2 * LANE_TERMS + 2
    acc = zero  # the a_k being summed
    for n in range(n_max + 1):
        if n >= 1:
            g = gegenbauer_next(g, n, x)
        w = series_weights(g, ch, e2)
        w0 = w[0]
        w1 = w[1]
        p_hat = w[2]
        odd = n % 2 == 1
        if response == RESPONSE_PULSE:
            # a_k = w1 at n = 2k + 2, then + w0 at n = 2k + 3
            if n >= 2:
                if odd:
                    _put_coefficient(coeffs, stage, j, base, (n - 2) // 2, acc + w0, kv, k1, k2s)
                else:
                    acc = zero + w1
        elif response == RESPONSE_PULSE_RATE:
            # a_k = n w1 at n = 2k + 3, then + n w0 at n = 2k + 4
            if n >= 3:
                if odd:
                    acc = zero + wp.float64(n) * w1
                else:
                    _put_coefficient(coeffs, stage, j, base, (n - 3) // 2, acc + wp.float64(n) * w0, kv, k1,
                                     k2s)
        else:
            # a_k = −2p̂ at n = 2k + 1, then + w[3] at n = 2k + 3
            if odd:
                if n >= 3:
                    _put_coefficient(coeffs, stage, j, base, (n - 3) // 2, acc + w[3], kv, k1, k2s)
                acc = zero + (-two * p_hat)


@wp.func
def _polynomial_terms(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, first: wp.int32,
                      count: wp.int32, y: wp.float64, fewest: wp.int32):
    """The fewest terms n ≥ ``fewest`` of the polynomial of ``count`` coefficients from slot
    ``first`` for which the dropped terms' |a_k| y^k sum to at most SERIES_TAIL of the kept ones'
    (it reads back what _series_terms wrote: the rows kernel runs once for a span of steps)."""
    total = wp.float64(0.0)
    power = wp.float64(1.0)
    for k in range(count):
        total = total + wp.abs(coeffs[stage, j, first + k]) * power
        power = power * y
    inv_y = wp.float64(1.0) / y
    power = power * inv_y  # y^(count − 1)
    n = count
    tail = wp.float64(0.0)
    while n > fewest:
        term = wp.abs(coeffs[stage, j, first + n - 1]) * power
        if tail + term > wp.float64(SERIES_TAIL) * (total - tail - term):
            break
        tail = tail + term
        power = power * inv_y
        n = n - 1
    return n


@wp.func
def _series_count(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32,
                  y: wp.float64, second: wp.int32):
    """The terms of the wave's series a float32 lane evaluates (H_TERMS, at least 3, which the lanes'
    Horner loops need): those V needs, V' (one fewer) and, for an affine record (``second``), V''
    (two fewer), at y = (switch radius / S)²."""
    n = wp.max(_polynomial_terms(coeffs, stage, j, base + W_V0, LANE_TERMS, y, 3),
               _polynomial_terms(coeffs, stage, j, base + W_V1, LANE_TERMS - 1, y, 2) + 1)
    if second != 0:
        n = wp.max(n, _polynomial_terms(coeffs, stage, j, base + W_V2, LANE_TERMS - 2, y, 1) + 2)
    return n


@wp.func
def _threshold(switch_at: wp.float64, eps: wp.float64, c: wp.float64):
    """A wave's switch threshold, (switch·S)² with S² = ε² + c²."""
    return switch_at * switch_at * (eps * eps + c * c)


@wp.func
def _wave_row(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32, h: wp.int32,
              t: wp.float64, eps: wp.float64, gamma: wp.float64, rho: wp.float64, response: wp.int32,
              switch_at: wp.float64, second: wp.int32):
    """One wave of a coefficient row (the factors of ``dynamic_V``) and its part of the float32
    header (from H_F32 + h, and its series' term count); returns its switch threshold."""
    c = gamma * t
    S2 = eps * eps + c * c
    S = wp.sqrt(S2)
    k_direct = wp.float64(1.0) / (wp.float64(16.0) * _PI * rho * gamma)
    k = wp.float64(0.0)
    k2 = wp.float64(0.0)
    if response == RESPONSE_PULSE:
        k = wp.float64(2.0) / (wp.float64(16.0) * _PI * rho * gamma * S2)
    elif response == RESPONSE_PULSE_RATE:
        k = wp.float64(2.0) / (wp.float64(16.0) * _PI * rho * S2 * S)
        k_direct = k_direct * gamma
    else:
        k2 = wp.float64(1.0) / (wp.float64(16.0) * _PI * rho * gamma * gamma)
        k = k2 / S
        k_direct = k_direct / gamma
    threshold = _threshold(switch_at, eps, c)
    inv_S2 = wp.float64(1.0) / S2
    coeffs[stage, j, base + W_C] = c
    coeffs[stage, j, base + W_SWITCH] = threshold
    coeffs[stage, j, base + W_INV_S2] = inv_S2
    coeffs[stage, j, base + W_K] = k_direct
    coeffs[stage, j, base + W_K2] = k2
    _put_float32(coeffs, stage, j, H_F32, h, threshold)
    _put_float32(coeffs, stage, j, H_F32, h + 1, inv_S2)
    _put_float32(coeffs, stage, j, H_F32, h + 2, c)
    _put_float32(coeffs, stage, j, H_F32, h + 3, k_direct)
    _put_float32(coeffs, stage, j, H_F32, h + 4, k2)
    _series_terms(coeffs, stage, j, base, c, eps, response, k, k / S2, k / (S2 * S2))
    _put_float32(coeffs, stage, j, H_F32, wp.where(base == C_BETA, H_TERMS, H_TERMS + 1),
                 wp.float64(_series_count(coeffs, stage, j, base, switch_at * switch_at, second)))
    return threshold


@wp.kernel
def stage_coefficients(records: wp.array2d(dtype=wp.float64), clock: wp.array(dtype=Any), slot: wp.int32,
                       switch_at: wp.float64, switch_precise: wp.float64, precise_below_pulse: wp.float64,
                       precise_below_push: wp.float64, precise_after: wp.float64, second: wp.int32,
                       alpha_share: wp.float64, coeffs: wp.array3d(dtype=wp.float64)):
    """coeffs[stage, j]: record j's coefficient row at stage time stage % 3 of step stage // 3 from
    ``slot`` (clock[slot + CLOCK_STRIDE·(stage // 3) + stage % 3]; one step: stages 0, 1, 2), the β
    wave's part (with the flags and the common header) by thread w = 0, the α wave's by w = 1; a
    record evaluated in float64 at that time (precise) switches to its direct forms at switch_precise·S.
    (The two waves were one thread's work, one after the other: on CUDA this kernel's time is that
    of one thread's chain of dependent operations, which is why a span of steps has all its rows
    written by one launch.)"""
    stage, j, w = wp.tid()
    t = wp.float64(clock[slot + (stage // 3) * CLOCK_STRIDE + stage % 3]) - records[j, S_ONSET]
    live = t > wp.float64(0.0)
    if w == 0:
        coeffs[stage, j, C_LIVE] = wp.where(live, wp.float64(1.0), wp.float64(0.0))
        coeffs[stage, j, C_PRECISE] = wp.float64(0.0)  # a flag of an earlier time would pick the other step
    if live:
        eps = records[j, S_EPS]
        beta = records[j, S_BETA]
        response = wp.int32(records[j, S_RESPONSE])
        c = beta * t
        below = wp.where(response == RESPONSE_PUSH, precise_below_push,
                         wp.where(response == RESPONSE_PULSE, precise_below_pulse, wp.float64(0.0)))
        precise = c < below * eps or c > precise_after * eps
        switch = wp.where(precise, switch_precise, switch_at)
        switch_alpha = wp.where(precise, switch_precise, switch_at * alpha_share)
        pressure = records[j, S_PRESSURE] != wp.float64(0.0)
        if w == 0:
            coeffs[stage, j, C_PRECISE] = wp.where(precise, wp.float64(1.0), wp.float64(0.0))
            threshold = _wave_row(coeffs, stage, j, C_BETA, H_BETA, t, eps, beta, records[j, S_RHO], response,
                                  switch, second)
            # the float32 header of record_16
            for i in range(3):
                _put_float32(coeffs, stage, j, H_F32, i, records[j, S_CENTER + i])
            _put_float32(coeffs, stage, j, H_F32, 3, eps * eps)
            # the clamp of the direct forms' r: the smaller of the two waves' thresholds
            if pressure:
                threshold = wp.min(threshold, _threshold(switch_alpha, eps, records[j, S_ALPHA] * t))
            _put_float32(coeffs, stage, j, H_F32, 4, threshold)
            for i in range(9):
                _put_float32(coeffs, stage, j, H_F32, 5 + i, records[j, S_LOAD + i])
            _put_float32(coeffs, stage, j, H_F32, 14, records[j, S_TRACE])
        elif pressure:  # (no α wave at ν = ½: nothing of it is read)
            _wave_row(coeffs, stage, j, C_ALPHA, H_ALPHA, t, eps, records[j, S_ALPHA], records[j, S_RHO], response,
                      switch_alpha, second)


@wp.func
def any_precise(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64)) -> wp.bool:
    """Whether a record is flagged to be evaluated in float64 at one of the three stage times."""
    for i in range(3):
        for j in range(rows.shape[0]):
            if coeffs[i, j, C_PRECISE] != wp.float64(0.0):
                return True
    return False


def _lane_parts(lanes, module, families=()):
    """The per-block functions of the dynamic lane kernels (``lanes`` vertices per block), in the
    Warp module ``module``, with the static lane families ``families`` (of STATIC_FAMILIES)."""
    static_lanes = static_lanes_of(lanes, module, families)

    @wp.func(module=module)
    def rsqrt_lanes(x: Any):
        y = x
        for lane in range(lanes):
            y[lane] = rsqrt_lane(x[lane])
        return y

    rsqrt_v = rsqrt_16 if lanes == 16 else rsqrt_lanes

    @wp.func(module=module)
    def fill(like: Any, value: Any):
        out = like
        for lane in range(lanes):
            out[lane] = value
        return out

    @wp.func(module=module)
    def direct_lanes(s: Any, floor: Any, c: Any, e2: Any, e4: Any, k: Any, response: wp.int32, second: wp.int32):
        """The direct forms of one wave (kernels/dynamic.py ``dynamic_direct`` and ``dynamic_V_direct``)
        at each lane's s = s[0, lane] (rows: V, V', V''), with 1/r and r of max(s, floor) in the rows
        s[1] and s[2]; lanes inside the series take s = floor (> 0, finite), to be replaced; V'' only
        with ``second``. Written as operations on whole lane
        vectors, which vectorize where one long expression per lane does not."""
        sl = s[0]
        for lane in range(lanes):
            sl[lane] = wp.max(sl[lane], floor)
        ir = s[1]
        r = s[2]
        cv = fill(sl, c)
        e2v = fill(sl, e2)
        Rp = r + cv
        Rm = r - cv
        Rp2 = wp.cw_mul(Rp, Rp)
        Rm2 = wp.cw_mul(Rm, Rm)
        Ap = Rp2 + e2v
        Am = Rm2 + e2v
        ip = rsqrt_v(Ap)
        im = rsqrt_v(Am)
        ip2 = wp.cw_mul(ip, ip)
        im2 = wp.cw_mul(im, im)
        ip3 = wp.cw_mul(ip, ip2)
        im3 = wp.cw_mul(im, im2)
        ip5 = wp.cw_mul(ip3, ip2)
        im5 = wp.cw_mul(im3, im2)
        two = type(c)(2.0)
        three = type(c)(3.0)
        five = type(c)(5.0)
        seven = type(c)(7.0)
        D0 = sl * type(c)(0.0)
        D1 = D0
        D2 = D0
        if response == RESPONSE_PULSE:
            # W(r, s) = (2s² + ε² − 3rs)/s_e + r s³/s_e³ at s = R±
            Wp = (wp.cw_mul(two * Rp2 + e2v - three * wp.cw_mul(r, Rp), ip)
                  + wp.cw_mul(wp.cw_mul(r, wp.cw_mul(Rp, Rp2)), ip3))
            Wm = (wp.cw_mul(two * Rm2 + e2v - three * wp.cw_mul(r, Rm), im)
                  + wp.cw_mul(wp.cw_mul(r, wp.cw_mul(Rm, Rm2)), im3))
            D0 = Wp - Wm
            q3 = -three * e4
            D1 = q3 * wp.cw_mul(r, ip5 - im5)
            if second != 0:
                D2 = q3 * ((ip5 - five * wp.cw_mul(wp.cw_mul(r, Rp), wp.cw_mul(ip5, ip2)))
                           - (im5 - five * wp.cw_mul(wp.cw_mul(r, Rm), wp.cw_mul(im5, im2))))
        elif response == RESPONSE_PULSE_RATE:
            ip7 = wp.cw_mul(ip5, ip2)
            im7 = wp.cw_mul(im5, im2)
            qv = fill(sl, three * e4 * c)
            D0 = (wp.cw_mul(wp.cw_mul(Rp, Rp2), two * Rp2 + five * e2v) + qv)
            D0 = wp.cw_mul(D0, ip5) + wp.cw_mul(wp.cw_mul(wp.cw_mul(Rm, Rm2), two * Rm2 + five * e2v) - qv, im5)
            g = wp.cw_mul(Rp, ip7) + wp.cw_mul(Rm, im7)
            k15 = type(c)(15.0) * e4
            D1 = k15 * wp.cw_mul(r, g)
            if second != 0:
                D2 = k15 * (g + wp.cw_mul(r, wp.cw_mul(Ap - seven * Rp2, wp.cw_mul(ip7, ip2))
                                          + wp.cw_mul(Am - seven * Rm2, wp.cw_mul(im7, im2))))
        else:
            # The wave part only: the push's exact 2/r_e part, common to both waves and to the
            # series, is added once per record by record_lanes. With A± = R±² + ε² and i± = A±^(-1/2),
            # R±(2R±² + 3ε²)i±³ = 2R± i± + ε² R± i±³.
            Xp = wp.cw_mul(Rp, ip)
            Xm = wp.cw_mul(Rm, im)
            X = Xp + Xm
            D0 = (c * e2) * (ip - im) - wp.cw_mul(wp.cw_mul(Rp, Rm), X)
            G = two * X + e2 * (wp.cw_mul(Xp, ip2) + wp.cw_mul(Xm, im2))
            D1 = -wp.cw_mul(r, G)
            if second != 0:
                D2 = -G - (three * e4) * wp.cw_mul(r, ip5 + im5)
        ir2 = wp.cw_mul(ir, ir)
        ir3 = wp.cw_mul(ir, ir2)
        v0 = k * wp.cw_mul(D0, ir3)
        v1 = (type(c)(0.5) * k) * wp.cw_mul(D1 - three * wp.cw_mul(D0, ir), wp.cw_mul(ir2, ir2))
        V = s * type(c)(0.0)
        for lane in range(lanes):
            V[0, lane] = v0[lane]
            V[1, lane] = v1[lane]
        if second != 0:
            v2 = (type(c)(0.25) * k) * wp.cw_mul(D2 - seven * wp.cw_mul(D1, ir) + type(c)(15.0) * wp.cw_mul(D0, ir2),
                                                 wp.cw_mul(ir3, ir2))
            for lane in range(lanes):
                V[2, lane] = v2[lane]
        return V

    @wp.func(module=module)
    def series_lanes(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32, s: Any,
                     eps: wp.float64, response: wp.int32, second: wp.int32):
        """(V, ∂V/∂s, ∂²V/∂s²) of one wave from its series at each lane's s = s[0, lane] (Horner over
        the n terms series_terms gives: H_TERMS's for a float32 lane, every one for float64)."""
        zero = s[0, 0] * type(s[0, 0])(0.0)
        V = s * zero
        inv_S2 = header(coeffs, stage, j, wp.where(base == C_BETA, H_BETA, H_ALPHA) + 1,
                        coeffs[stage, j, base + W_INV_S2], zero)
        n = series_terms(coeffs, stage, j, wp.where(base == C_BETA, H_TERMS, H_TERMS + 1), zero)
        y = s * zero
        # One loop for the two or three polynomials (independent multiply-add chains; the same
        # operations as three separate Horner loops): V leads by one step, V'' trails V' by one.
        a_top = coefficient(coeffs, stage, j, base, W_V0 + n - 1, zero)
        a_next = coefficient(coeffs, stage, j, base, W_V0 + n - 2, zero)
        top1 = coefficient(coeffs, stage, j, base, W_V1 + n - 2, zero)
        for lane in range(lanes):
            y[0, lane] = s[0, lane] * inv_S2
            V[0, lane] = a_top * y[0, lane] + a_next
            V[1, lane] = top1
        if second != 0:
            top2 = coefficient(coeffs, stage, j, base, W_V2 + n - 3, zero)
            for lane in range(lanes):
                V[2, lane] = top2
            for m in range(n - 3):
                a0 = coefficient(coeffs, stage, j, base, W_V0 + n - 3 - m, zero)
                a1 = coefficient(coeffs, stage, j, base, W_V1 + n - 3 - m, zero)
                a2 = coefficient(coeffs, stage, j, base, W_V2 + n - 4 - m, zero)
                for lane in range(lanes):
                    V[0, lane] = V[0, lane] * y[0, lane] + a0
                    V[1, lane] = V[1, lane] * y[0, lane] + a1
                    V[2, lane] = V[2, lane] * y[0, lane] + a2
            a0 = coefficient(coeffs, stage, j, base, W_V0, zero)
            a1 = coefficient(coeffs, stage, j, base, W_V1, zero)
            for lane in range(lanes):
                V[0, lane] = V[0, lane] * y[0, lane] + a0
                V[1, lane] = V[1, lane] * y[0, lane] + a1
        else:
            for m in range(n - 2):
                a0 = coefficient(coeffs, stage, j, base, W_V0 + n - 3 - m, zero)
                a1 = coefficient(coeffs, stage, j, base, W_V1 + n - 3 - m, zero)
                for lane in range(lanes):
                    V[0, lane] = V[0, lane] * y[0, lane] + a0
                    V[1, lane] = V[1, lane] * y[0, lane] + a1
        return V

    @wp.func(module=module)
    def series_native(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32, s: Any,
                      eps: wp.float64, response: wp.int32, second: wp.int32):
        return series_16(coeffs, stage, j, base, s[0], second)

    @wp.func(module=module)
    def series_pair(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32, s: Any,
                    eps: wp.float64, response: wp.int32, second: wp.int32):
        return series_2(coeffs, stage, j, base, s, second)

    series_v = series_native if lanes == 16 else (series_pair if lanes == 2 else series_lanes)

    @wp.func(module=module)
    def wave_lanes(coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32, j: wp.int32, base: wp.int32, s: Any,
                   eps: wp.float64, response: wp.int32, second: wp.int32):
        """(V, ∂V/∂s, ∂²V/∂s²) of one wave at each lane (the columns; V'' only with ``second``):
        the series where s < (switch·S)², the direct forms elsewhere, chosen lane by lane."""
        zero = s[0, 0] * type(s[0, 0])(0.0)
        h = wp.where(base == C_BETA, H_BETA, H_ALPHA)
        threshold = header(coeffs, stage, j, h, coeffs[stage, j, base + W_SWITCH], zero)
        inside = 0
        for lane in range(lanes):
            inside = inside + wp.where(s[0, lane] < threshold, 1, 0)
        V = s * zero
        if inside > 0:
            V = series_v(coeffs, stage, j, base, s, eps, response, second)
        if inside < lanes:
            e2 = header(coeffs, stage, j, 3, eps * eps, zero)
            floor = header(coeffs, stage, j, 4, coeffs[stage, j, C_BETA + W_SWITCH], zero)  # record_lanes' clamp
            D = direct_lanes(s, floor, header(coeffs, stage, j, h + 2, coeffs[stage, j, base + W_C], zero), e2,
                             e2 * e2, header(coeffs, stage, j, h + 3, coeffs[stage, j, base + W_K], zero), response,
                             second)
            for lane in range(lanes):
                out = s[0, lane] < threshold
                V[0, lane] = wp.where(out, V[0, lane], D[0, lane])
                V[1, lane] = wp.where(out, V[1, lane], D[1, lane])
                V[2, lane] = wp.where(out, V[2, lane], D[2, lane])
        return V

    @wp.func(module=module)
    def record_lanes(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
                     j: wp.int32, second: wp.int32, p: Any):
        """The field of compact dynamic record j (grab: second = 0, affine: second = 1) at the block,
        in the precision of p."""
        zero = p[0, 0] * type(p[0, 0])(0.0)
        u = p * zero
        cx = header(coeffs, stage, j, 0, rows[j, S_CENTER + 0], zero)
        cy = header(coeffs, stage, j, 1, rows[j, S_CENTER + 1], zero)
        cz = header(coeffs, stage, j, 2, rows[j, S_CENTER + 2], zero)
        d = p * zero  # rows: r
        s = p * zero  # rows: r², then 1/r and r of max(r², the clamp) for the direct forms
        # the clamp: float32's header holds the smaller of the waves' thresholds; in float64 (and a
        # flagged record's) both waves switch at one factor, where β's is the smaller (S_β ≤ S_α)
        floor = header(coeffs, stage, j, 4, coeffs[stage, j, C_BETA + W_SWITCH], zero)
        for lane in range(lanes):
            rx = p[0, lane] - cx
            ry = p[1, lane] - cy
            rz = p[2, lane] - cz
            d[0, lane] = rx
            d[1, lane] = ry
            d[2, lane] = rz
            s[0, lane] = rx * rx + ry * ry + rz * rz
        clamped = s[0]
        for lane in range(lanes):
            clamped[lane] = wp.max(s[0, lane], floor)
        ir = rsqrt_v(clamped)
        for lane in range(lanes):
            s[1, lane] = ir[lane]
            s[2, lane] = clamped[lane] * ir[lane]
        eps = rows[j, S_EPS]
        response = wp.int32(rows[j, S_RESPONSE])
        pressure = rows[j, S_PRESSURE] != wp.float64(0.0)
        Vb = wave_lanes(coeffs, stage, j, C_BETA, s, eps, response, second)
        Va = p * zero
        if pressure:
            Va = wave_lanes(coeffs, stage, j, C_ALPHA, s, eps, response, second)
        if response == RESPONSE_PUSH:
            # The push's exact 2/r_e part (V, V', V'' = 2, −r_e⁻², 1.5 r_e⁻⁴ times 1/r_e, r_e² = r² + ε²),
            # k₂ of each wave times the same terms, in the series as in the direct forms.
            eps2 = header(coeffs, stage, j, 3, eps * eps, zero)
            ie = s[0] * zero
            for lane in range(lanes):
                ie[lane] = s[0, lane] + eps2
            ie = rsqrt_v(ie)
            kb = header(coeffs, stage, j, H_BETA + 4, coeffs[stage, j, C_BETA + W_K2], zero)
            ka = zero
            if pressure:
                ka = header(coeffs, stage, j, H_ALPHA + 4, coeffs[stage, j, C_ALPHA + W_K2], zero)
            for lane in range(lanes):
                e0 = type(zero)(2.0) * ie[lane]
                ie2 = ie[lane] * ie[lane]
                e1 = -ie2 * ie[lane]
                e2 = type(zero)(-1.5) * ie2 * e1
                Vb[0, lane] = Vb[0, lane] + kb * e0
                Vb[1, lane] = Vb[1, lane] + kb * e1
                Vb[2, lane] = Vb[2, lane] + kb * e2
                Va[0, lane] = Va[0, lane] + ka * e0
                Va[1, lane] = Va[1, lane] + ka * e1
                Va[2, lane] = Va[2, lane] + ka * e2
        two = type(zero)(2.0)
        if second == 0:
            fx = header(coeffs, stage, j, 5, rows[j, S_LOAD + 0], zero)
            fy = header(coeffs, stage, j, 6, rows[j, S_LOAD + 1], zero)
            fz = header(coeffs, stage, j, 7, rows[j, S_LOAD + 2], zero)
            for lane in range(lanes):
                rx = d[0, lane]
                ry = d[1, lane]
                rz = d[2, lane]
                A = Va[0, lane] + two * (Vb[0, lane] + s[0, lane] * Vb[1, lane])
                B = two * (Va[1, lane] - Vb[1, lane]) * (rx * fx + ry * fy + rz * fz)
                u[0, lane] = A * fx + B * rx
                u[1, lane] = A * fy + B * ry
                u[2, lane] = A * fz + B * rz
        else:
            f00 = header(coeffs, stage, j, 5, rows[j, S_LOAD + 0], zero)
            f01 = header(coeffs, stage, j, 6, rows[j, S_LOAD + 1], zero)
            f02 = header(coeffs, stage, j, 7, rows[j, S_LOAD + 2], zero)
            f10 = header(coeffs, stage, j, 8, rows[j, S_LOAD + 3], zero)
            f11 = header(coeffs, stage, j, 9, rows[j, S_LOAD + 4], zero)
            f12 = header(coeffs, stage, j, 10, rows[j, S_LOAD + 5], zero)
            f20 = header(coeffs, stage, j, 11, rows[j, S_LOAD + 6], zero)
            f21 = header(coeffs, stage, j, 12, rows[j, S_LOAD + 7], zero)
            f22 = header(coeffs, stage, j, 13, rows[j, S_LOAD + 8], zero)
            trace = header(coeffs, stage, j, 14, rows[j, S_TRACE], zero)
            for lane in range(lanes):
                rx = d[0, lane]
                ry = d[1, lane]
                rz = d[2, lane]
                frx = f00 * rx + f01 * ry + f02 * rz
                fry = f10 * rx + f11 * ry + f12 * rz
                frz = f20 * rx + f21 * ry + f22 * rz
                ftx = f00 * rx + f10 * ry + f20 * rz + trace * rx
                fty = f01 * rx + f11 * ry + f21 * rz + trace * ry
                ftz = f02 * rx + f12 * ry + f22 * rz + trace * rz
                # ũ = (∂rA/r) F r + (∂rB/r)(rᵀFr) r + B(Fᵀr + tr(F) r)
                B = two * (Va[1, lane] - Vb[1, lane])
                Ar = (two * Va[1, lane] + type(zero)(8.0) * Vb[1, lane]
                      + type(zero)(4.0) * s[0, lane] * Vb[2, lane])
                Br = type(zero)(4.0) * (Va[2, lane] - Vb[2, lane]) * (rx * frx + ry * fry + rz * frz)
                u[0, lane] = Ar * frx + Br * rx + B * ftx
                u[1, lane] = Ar * fry + Br * ry + B * fty
                u[2, lane] = Ar * frz + Br * rz + B * ftz
        return u

    @wp.func(module=module)
    def records_lanes(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
                      second: wp.int32, p: Any, u: Any):
        """u plus the field of every live record at the block (the Warp lane code)."""
        for j in range(rows.shape[0]):
            if coeffs[stage, j, C_LIVE] != wp.float64(0.0):
                u = u + record_lanes(rows, coeffs, stage, j, second, p)
        return u

    if lanes in (2, 16):
        # float32 blocks of these shapes take the native record code (one record, and the loop over
        # the records), float64 ones the Warp lane code
        record_native, records_native = (record_16, records_16) if lanes == 16 else (record_2, records_2)
        block32 = wp.types.matrix(shape=(3, lanes), dtype=wp.float32)
        block64 = wp.types.matrix(shape=(3, lanes), dtype=wp.float64)

        @wp.func(module=module)
        def record_block(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
                         j: wp.int32, second: wp.int32, p: block32):
            return record_native(rows, coeffs, stage, j, second, p)

        @wp.func(module=module)
        def record_block(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64),  # noqa: F811
                         stage: wp.int32, j: wp.int32, second: wp.int32, p: block64):
            return record_lanes(rows, coeffs, stage, j, second, p)

        @wp.func(module=module)
        def records_block(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
                          second: wp.int32, p: block32, u: block32):
            return records_native(rows, coeffs, stage, second, p, u)

        @wp.func(module=module)
        def records_block(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64),  # noqa: F811
                          stage: wp.int32, second: wp.int32, p: block64, u: block64):
            return records_lanes(rows, coeffs, stage, second, p, u)
    else:
        record_block = record_lanes
        records_block = records_lanes

    def dynamic_of(precise):
        if not precise:
            @wp.func(module=module, name="dynamic_lanes_0")
            def working_lanes(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64),
                              stage: wp.int32, second: wp.int32, p: Any, zero64: Any, tau: Any):
                """Σ of compact dynamic grab (second = 0) or affine (second = 1) records at the block,
                every record in the precision of p (for kernels that run only when no record is
                flagged)."""
                return records_block(rows, coeffs, stage, second, p, p * type(tau)(0.0))

            return working_lanes

        @wp.func(module=module, name="dynamic_lanes_1")
        def dynamic_lanes(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64),
                          stage: wp.int32, second: wp.int32, p: Any, zero64: Any, tau: Any):
            """Σ of compact dynamic grab (second = 0) or affine (second = 1) records at the block, a
            record flagged precise at this stage evaluated in float64 (positions converted exactly)."""
            u = p * type(tau)(0.0)
            for j in range(rows.shape[0]):
                if coeffs[stage, j, C_LIVE] != wp.float64(0.0):
                    if coeffs[stage, j, C_PRECISE] != wp.float64(0.0):
                        p64 = zero64
                        for lane in range(lanes):
                            p64[0, lane] = wp.float64(p[0, lane])
                            p64[1, lane] = wp.float64(p[1, lane])
                            p64[2, lane] = wp.float64(p[2, lane])
                        w = record_lanes(rows, coeffs, stage, j, second, p64)
                        for lane in range(lanes):
                            u[0, lane] = u[0, lane] + type(tau)(w[0, lane])
                            u[1, lane] = u[1, lane] + type(tau)(w[1, lane])
                            u[2, lane] = u[2, lane] + type(tau)(w[2, lane])
                    else:
                        u = u + record_block(rows, coeffs, stage, j, second, p)
            return u

        return dynamic_lanes

    @wp.func(module=module)
    def grab_lanes(grabs: wp.array(dtype=Any), p: Any, tau: Any):
        """Σ of compact plain-grab records (kernels/grab.py's layout) at the block."""
        u = p * type(tau)(0.0)
        for r in range(grabs.shape[0] // 4):
            j = r * 4
            g0 = load_row(grabs, j)
            g1 = load_row(grabs, j + 1)
            g2 = load_row(grabs, j + 2)
            b_term = load_row(grabs, j + 3)[0]
            cx = g0[0] + tau * g1[0]
            cy = g0[1] + tau * g1[1]
            cz = g0[2] + tau * g1[2]
            for lane in range(lanes):
                rx = p[0, lane] - cx
                ry = p[1, lane] - cy
                rz = p[2, lane] - cz
                inv = rsqrt(g0[3] + rx * rx + ry * ry + rz * rz)
                inv3 = inv * inv * inv
                a = g1[3] * inv + g2[3] * inv3
                b = b_term * inv3 * (rx * g2[0] + ry * g2[1] + rz * g2[2])
                u[0, lane] = u[0, lane] + a * g2[0] + b * rx
                u[1, lane] = u[1, lane] + a * g2[1] + b * ry
                u[2, lane] = u[2, lane] + a * g2[2] + b * rz
        return u

    def field_of(precise):
        dynamic_lanes = dynamic_of(precise=precise)

        @wp.func(module=module, name=f"field_lanes_{int(precise)}")
        def field_lanes(grabs: wp.array(dtype=Any), dgrabs: wp.array2d(dtype=wp.float64),
                        dgrab_coeffs: wp.array3d(dtype=wp.float64), daffines: wp.array2d(dtype=wp.float64),
                        daffine_coeffs: wp.array3d(dtype=wp.float64), affines: wp.array(dtype=Any),
                        compounds: wp.array(dtype=Any), classics: wp.array(dtype=Any), fields: wp.array(dtype=Any),
                        sharps: wp.array(dtype=Any), stage: wp.int32, p: Any, zero64: Any, tau: Any):
            u = (grab_lanes(grabs, p, tau) + dynamic_lanes(dgrabs, dgrab_coeffs, stage, 0, p, zero64, tau)
                 + dynamic_lanes(daffines, daffine_coeffs, stage, 1, p, zero64, tau))
            if wp.static(len(families) > 0):
                u = u + static_lanes(affines, compounds, classics, fields, sharps, p, tau)
            return u

        return field_lanes

    @wp.func(module=module)
    def load_lanes(x_in: wp.array(dtype=Any), order: wp.array(dtype=wp.int32), block: wp.int32, block_step: wp.int32,
                   lane_step: wp.int32, p: Any):
        n = x_in.shape[0]
        ordered = order.shape[0] == n
        for lane in range(lanes):
            i = wp.min(block * block_step + lane * lane_step, n - 1)
            if ordered:
                i = order[i]
            x = x_in[i]
            p[0, lane] = x[0]
            p[1, lane] = x[1]
            p[2, lane] = x[2]
        return p

    @wp.func(module=module)
    def store_lanes(out: wp.array(dtype=Any), order: wp.array(dtype=wp.int32), q: Any, block: wp.int32,
                    block_step: wp.int32, lane_step: wp.int32):
        n = out.shape[0]
        ordered = order.shape[0] == n
        if block < (n + lanes - 1) // lanes:
            for lane in range(lanes):
                i = block * block_step + lane * lane_step
                if i < n:
                    if ordered:
                        i = order[i]
                    out[i] = type(out[0])(q[0, lane], q[1, lane], q[2, lane])

    return field_of, load_lanes, store_lanes


def _lane_kernel(lanes, chunks=1, families=(), *, precise=False):
    """(the RK4 steps by precision, the evaluation kernel) over plain grabs, compact dynamic records and the
    compact records of the static lane families ``families`` (a tuple of STATIC_FAMILIES names, in
    that order; the kernels take every family's array but compile only these families' loops),
    with ``lanes`` vertices per block and ``chunks`` blocks per thread (the layout of
    kernels/grab.py's lane kernels). The dynamic records' coefficient rows of the three stage times
    are written by ``stage_coefficients`` before the step. The step is the one without the float64
    path (the working step, float32 and float64), or with ``precise`` the one with it (float32; its
    module has no evaluation kernel: None); each runs only when it is the one to (see the top)."""
    families = tuple(families)
    tag = "".join(f"_{STATIC_FAMILIES.index(f) + 1}" for f in families)
    module = shape_module(__name__, ("rk4p" if precise else "rk4") + tag, lanes, chunks,
                          role="_PRECISE" if precise else "")
    field_of, load_lanes, store_lanes = _lane_parts(lanes, module, families)

    field = field_of(precise=precise)

    def step(
        grabs: wp.array(dtype=Any),
        dgrabs: wp.array2d(dtype=wp.float64),
        dgrab_coeffs: wp.array3d(dtype=wp.float64),
        daffines: wp.array2d(dtype=wp.float64),
        daffine_coeffs: wp.array3d(dtype=wp.float64),
        affines: wp.array(dtype=Any),
        compounds: wp.array(dtype=Any),
        classics: wp.array(dtype=Any),
        fields: wp.array(dtype=Any),
        sharps: wp.array(dtype=Any),
        clock: wp.array(dtype=Any),
        slot: wp.int32,
        zero: Any,
        zero64: Any,
        block_step: wp.int32,
        lane_step: wp.int32,
        thread_step: wp.int32,
        order_in: wp.array(dtype=wp.int32),
        order_out: wp.array(dtype=wp.int32),
        x_in: wp.array(dtype=Any),
        x_out: wp.array(dtype=Any),
    ):
        first = wp.tid()
        # this kernel or its twin: the one without the float64 path unless a record is flagged
        flagged = any_precise(dgrabs, dgrab_coeffs) or any_precise(daffines, daffine_coeffs)
        if wp.static(precise):
            if not flagged:
                return
        elif flagged:
            return
        tau_a = clock[slot]
        tau_b = clock[slot + 1]
        tau_c = clock[slot + 2]
        h = clock[slot + 3]
        half = h * type(h)(0.5)
        sixth = h / type(h)(6.0)
        two = type(h)(2.0)
        zero_h = type(h)(0.0)
        one = type(h)(1.0)
        # The four stages as a loop whose bound the compiler does not know (the clock holds at least
        # slot + 4 values, three stage times and the step, so it is 4), summed as they come (k1 +
        # 2k2 + 2k3 + k4, left to right), and each block's points loaded when it starts: the field
        # is compiled once, not at four call sites, and fewer values stay live across it. Measured
        # on an H100 at 1M × 16 float32 against the four stages written out with the next block's
        # points loaded ahead: dynamic grab 34.7 → 44.0 G evaluations/s, dynamic affine 19.5 → 27.8
        # (4 × 4 blocks); on the CPU within noise.
        stages = wp.min(clock.shape[0] - slot, 4)
        for chunk in range(chunks):
            block = first + chunk * thread_step
            p = load_lanes(x_in, order_in, block, block_step, lane_step, zero)
            k = zero
            total = zero
            for i in range(stages):
                step_of_k = wp.where(i == 0, zero_h, wp.where(i == 3, h, half))
                tau = wp.where(i == 0, tau_a, wp.where(i == 3, tau_c, tau_b))
                row = wp.where(i == 0, 0, wp.where(i == 3, 2, 1))
                k = field(grabs, dgrabs, dgrab_coeffs, daffines, daffine_coeffs, affines, compounds, classics,
                          fields, sharps, row, p + step_of_k * k, zero64, tau)
                total = total + wp.where(i == 0 or i == 3, one, two) * k
            store_lanes(x_out, order_out, p + sixth * total, block, block_step, lane_step)

    zero64 = wp.types.matrix(shape=(3, lanes), dtype=wp.float64)
    name = f"rk4_step_{'precise' if precise else 'working'}"
    if precise:
        zero = wp.types.matrix(shape=(3, lanes), dtype=wp.float32)
        rows = wp.array(dtype=wp.vec4f)
        kernel = wp.kernel(step, module=module, name=name)
        wp.overload(kernel, {"grabs": rows, "zero": zero, "zero64": zero64, **{n: rows for n in STATIC_FAMILIES},
                             "clock": wp.array(dtype=wp.float32), "x_in": wp.array(dtype=wp.vec3f),
                             "x_out": wp.array(dtype=wp.vec3f)})
        return {wp.float32: kernel}, None
    # a kernel for each precision, so that only float32's is capped at WORKING_REGISTERS (float64's
    # takes up to 242, which the cap would spill)
    steps = {wp.float32: wp.kernel(step, module=module, name=name,
                                   cuda_max_registers=WORKING_REGISTERS.get((lanes, chunks))),
             wp.float64: wp.kernel(step, module=module, name=f"{name}_float64")}
    field_lanes = field_of(precise=True)

    @wp.kernel(module=module)
    def evaluate(
        grabs: wp.array(dtype=Any),
        dgrabs: wp.array2d(dtype=wp.float64),
        dgrab_coeffs: wp.array3d(dtype=wp.float64),
        daffines: wp.array2d(dtype=wp.float64),
        daffine_coeffs: wp.array3d(dtype=wp.float64),
        affines: wp.array(dtype=Any),
        compounds: wp.array(dtype=Any),
        classics: wp.array(dtype=Any),
        fields: wp.array(dtype=Any),
        sharps: wp.array(dtype=Any),
        tau: Any,
        zero: Any,
        zero64: Any,
        block_step: wp.int32,
        lane_step: wp.int32,
        thread_step: wp.int32,
        order: wp.array(dtype=wp.int32),
        points: wp.array(dtype=Any),
        out: wp.array(dtype=Any),
    ):
        """out = Σ of the records at the points at tau (the coefficient rows' stage 0)."""
        first = wp.tid()
        p_next = load_lanes(points, order, first, block_step, lane_step, zero)
        for chunk in range(chunks):
            block = first + chunk * thread_step
            p = p_next
            if chunk + 1 < chunks:
                p_next = load_lanes(points, order, block + thread_step, block_step, lane_step, zero)
            u = field_lanes(grabs, dgrabs, dgrab_coeffs, daffines, daffine_coeffs, affines, compounds, classics,
                            fields, sharps, 0, p, zero64, tau)
            store_lanes(out, order, u, block, block_step, lane_step)

    for row, vec, scalar in ((wp.vec4f, wp.vec3f, wp.float32), (wp.vec4d, wp.vec3d, wp.float64)):
        zero = wp.types.matrix(shape=(3, lanes), dtype=scalar)
        rows = wp.array(dtype=row)
        common = {"grabs": rows, "zero": zero, "zero64": zero64, **{name: rows for name in STATIC_FAMILIES}}
        wp.overload(steps[scalar], {**common, "clock": wp.array(dtype=scalar), "x_in": wp.array(dtype=vec),
                                    "x_out": wp.array(dtype=vec)})
        wp.overload(evaluate, {**common, "tau": scalar, "points": wp.array(dtype=vec), "out": wp.array(dtype=vec)})
    return steps, evaluate


for _scalar in (wp.float32, wp.float64):
    wp.overload(stage_coefficients, {"clock": wp.array(dtype=_scalar)})

# The float32 working step's register cap on CUDA, by block shape: at 128 a thread two 256-thread
# blocks fit on a multiprocessor; past it, one (registers go 8 at a time). CUDA's 2 × 1 step with
# static families took 130 once it read the vertices through an order (sim/vertex_order.py); other
# shapes (tools/cuda_shape_sweep.py) are not capped.
WORKING_REGISTERS = {(2, 1): 128}
CPU_LANES, CPU_CHUNKS = 16, 1
CPU_PRECISE_LANES, CPU_PRECISE_CHUNKS = CPU_LANES, CPU_CHUNKS
# CUDA: blocks of 2 vertices, one a thread (the float32 step without the float64 path takes 128
# registers; on an H100, 1M × 16, the fastest shape of 1 × 1 … 8 × 1 and 4 × 4 measured: dynamic
# grab / affine 73.9 / 48.7 G evaluations/s, against 69.6 / 46.6 at 4 × 1 and 52.1 / 33.0 at 4 × 4)
CUDA_LANES, CUDA_CHUNKS = 2, 1
# A CUDA thread's lanes are neighbouring vertices (block b holds vertices lanes·b …), as on the CPU,
# not kernels/grab.py's CUDA layout (lane l of block b: vertex b + l·blocks, loads coalesced lane by
# lane): in the vertex order (sim/vertex_order.py) a thread's lanes then lie close together, and
# take the same path through a record far more often than two vertices half the order apart.
CUDA_ADJACENT = True
# The step with the float64 path keeps the 4 × 4 blocks of the single step it replaces (255
# registers there; that kernel, timed on an H100 at 1M × 16 in unflagged steps, ran 44.0 / 27.8 G
# evaluations/s at 4 × 4 against 37.8 / 26.9 at 1 × 4; its flagged steps were not timed by shape).
CUDA_PRECISE_LANES, CUDA_PRECISE_CHUNKS = 4, 4
_DEFAULT_SHAPES = (((CPU_LANES, CPU_CHUNKS), False), ((CPU_PRECISE_LANES, CPU_PRECISE_CHUNKS), True),
                   ((CUDA_LANES, CUDA_CHUNKS), False), ((CUDA_PRECISE_LANES, CUDA_PRECISE_CHUNKS), True))
_KERNELS = {(*shape, (), precise): _lane_kernel(*shape, (), precise=precise) for shape, precise in _DEFAULT_SHAPES}


def _shape(device, lanes, chunks, *, precise=False):
    """(lanes, chunks) as given, or the device's {CPU,CUDA}[_PRECISE]_LANES × …_CHUNKS of the working or
    precise step (the names kernels/modules.py's device_modules reads; looked up at each call, as
    tools/cuda_shape_sweep.py sets them)."""
    prefix = ("CUDA" if device.is_cuda else "CPU") + ("_PRECISE" if precise else "")
    return lanes or globals()[f"{prefix}_LANES"], chunks or globals()[f"{prefix}_CHUNKS"]


def kernels_of(lanes, chunks, families=(), *, precise=False):
    """(steps, evaluate) of one block shape and set of static families, made if not yet: the working
    steps ({wp.float32: kernel, wp.float64: kernel}) and the evaluation kernel, or with ``precise``
    the step with the float64 path ({wp.float32: kernel}, and None)."""
    key = (lanes, chunks, tuple(families), bool(precise))
    return _KERNELS.get(key) or _KERNELS.setdefault(key, _lane_kernel(lanes, chunks, families, precise=precise))


def _statics(statics, scalar, device):
    """(the five static families' arrays, the families with a record: the kernels take those)."""
    row = wp.vec4d if scalar == wp.float64 else wp.vec4f
    arrays = [wp.zeros(0, dtype=row, device=device) if a is None else a for a in (statics or (None,) * 5)]
    return arrays, tuple(name for name, a in zip(STATIC_FAMILIES, arrays) if a.shape[0])


def prepare(statics, scalar, device, *, lanes=None, chunks=None):
    """Make and load the kernels that launch_rk4_dynamic with ``statics`` takes on ``device`` (see
    kernels/grab.py's prepare_mixed: before launching from several threads)."""
    device = wp.get_device(device)
    lanes, chunks = _shape(device, lanes, chunks)
    families = _statics(statics, scalar, device)[1]
    steps, _ = kernels_of(lanes, chunks, families)
    wp.load_module(steps[scalar].module, device=device)
    if scalar == wp.float32:
        steps, _ = kernels_of(*_shape(device, None, None, precise=True), families, precise=True)
        wp.load_module(steps[scalar].module, device=device)


def _layout(n, lanes, chunks, scalar, device, families=(), *, precise=False, orders=(None, None)):
    steps, evaluate = kernels_of(lanes, chunks, families, precise=precise)
    kernels = (steps.get(scalar), evaluate)  # the step of this precision (None: no such step)
    blocks = (n + lanes - 1) // lanes
    threads = (blocks + chunks - 1) // chunks
    zero = wp.types.matrix(shape=(3, lanes), dtype=scalar)()
    zero64 = wp.types.matrix(shape=(3, lanes), dtype=wp.float64)()
    block_step, lane_step = (1, blocks) if device.is_cuda and not CUDA_ADJACENT else (lanes, 1)
    # the vertex orders the kernel takes (the step's in and out, the evaluation's one), empty for none
    return kernels, threads, [zero, zero64, block_step, lane_step, threads, *(_order(o, n, device) for o in orders)]


# Threads of stage_coefficients a CUDA block (stage_block): one, so that its few threads (6 ×
# records × the steps it writes) spread over the multiprocessors; with Warp's 256 they shared one multiprocessor's
# float64 units (H100, 1M × 16: dynamic grab 95.7 → 99.5–99.7 G evaluations/s, 32 a block
# 95.7–96.5; benchmarks/gpu_h100_dynamic_stage_block.json). A block of one still takes a warp, and
# the kernel's 160 registers a thread (sm_90, `tools/cuda_prebuild.py --resources`) leave room for
# 12 warps a multiprocessor (1,584 on an H100 SXM's 132, 1,368 on the PCIe card's 114), so past
# STAGE_SPREAD threads (about 220 records for one step) they go 32 a block and still run at once (a
# span of steps writes its rows at once only while it stays within STAGE_SPREAD: sim/stepping.py).
STAGE_BLOCK = 1
STAGE_BLOCK_WIDE = 32
STAGE_SPREAD = 1344
# the block sizes this module's kernel is launched with on CUDA (built ahead by tools/cuda_prebuild.py)
CUDA_BLOCK_DIMS = (STAGE_BLOCK, STAGE_BLOCK_WIDE)


def stage_block(threads):
    """The CUDA block size of a stage_coefficients launch of ``threads`` threads."""
    return STAGE_BLOCK if threads <= STAGE_SPREAD else STAGE_BLOCK_WIDE


def _switch(scalar, *, grab=False):
    """(switch, precise switch, precise below: pulse, push, precise after, the α wave's share of the
    switch) of grab or affine records in ``scalar``."""
    if scalar == wp.float32:
        return (SWITCH_F32_GRAB if grab else SWITCH_F32), SWITCH_F64, PRECISE_BELOW_PULSE, PRECISE_BELOW_PUSH, \
            PRECISE_AFTER, 1.0 if grab else SWITCH_F32_ALPHA
    return SWITCH_F64, SWITCH_F64, 0.0, 0.0, 1e300, 1.0


def launch_stage_coefficients(dgrabs, dgrab_coeffs, daffines, daffine_coeffs, clock, slot, *, device, steps=1):
    """The coefficient rows of both record arrays at the stage times of ``steps`` steps from
    ``slot``: coeffs[3 s + i] at clock[slot + CLOCK_STRIDE·s + i] (each coefficient array is
    (3·steps or more, records, ROW) float64; step s's rows are the view coeffs[3 s : 3 s + 3]).
    Each row is the same whether written for one step or with a span's."""
    device = wp.get_device(device)
    for static, coeffs, grab in ((dgrabs, dgrab_coeffs, True), (daffines, daffine_coeffs, False)):
        if static.shape[0]:
            *switches, alpha_share = [wp.float64(v) for v in _switch(clock.dtype, grab=grab)]
            wp.launch(stage_coefficients, dim=(3 * steps, static.shape[0], 2),
                      inputs=[static, clock, slot, *switches, 0 if grab else 1, alpha_share],
                      outputs=[coeffs], device=device,
                      block_dim=stage_block(6 * steps * static.shape[0]) if device.is_cuda else None)


def _check_rows(device, *coeffs):
    """CUDA's float32 blocks read a coefficient row's float32 header at fixed offsets, 16 bytes a
    load: each row must be contiguous and 16-byte aligned (as the arrays this module's callers
    make are: ROW·8 bytes a row)."""
    if device.is_cuda and any(c.strides[-1] != 8 or c.strides[1] % 16 or c.strides[0] % 16 or c.ptr % 16
                              for c in coeffs if c.shape[0] and c.shape[1]):
        raise ValueError("dynamic coefficient rows must be contiguous and 16-byte aligned on CUDA "
                         f"(strides {[c.strides for c in coeffs]})")


_NO_ORDER: dict = {}  # an empty vertex order by device


def _order(order, n, device):
    """``order`` if it is a vertex order for n vertices, else an empty array (the vertices in turn)."""
    if order is not None and order.shape[0] == n:
        return order
    key = str(device)
    if key not in _NO_ORDER:
        _NO_ORDER[key] = wp.zeros(0, dtype=wp.int32, device=device)
    return _NO_ORDER[key]


def launch_rk4_dynamic(grabs, dgrabs, dgrab_coeffs, daffines, daffine_coeffs, clock, slot, x_in, x_out, *, device,
                       statics=None, lanes=None, chunks=None, order_in=None, order_out=None):
    """One RK4 step over compact plain-grab rows (kernels/grab.py's layout), compact dynamic grab
    and affine records whose coefficient rows ``launch_stage_coefficients`` wrote for this step, and
    ``statics``: None, or the compact rows of the static lane families (STATIC_FAMILIES, in order,
    in kernels/grab.py's mixed layout; any may be None or hold no record). ``lanes`` and ``chunks``
    set the working step's block shape; the precise step takes its device's. ``order_in`` and
    ``order_out``: None, or a permutation of the vertices (int32, N): the kernels' i-th vertex is
    x_in[order_in[i]] and its result goes to x_out[order_out[i]] (None: the i-th; sim/vertex_order.py).
    On CUDA each coefficient row must be contiguous (a ValueError if not): the float32 blocks read
    its header at fixed offsets (a direct wp.launch of these kernels must hold to that too)."""
    device = wp.get_device(device)
    _check_rows(device, dgrab_coeffs, daffine_coeffs)
    lanes, chunks = _shape(device, lanes, chunks)
    arrays, families = _statics(statics, clock.dtype, device)
    orders = (order_in, order_out)
    (step, _), threads, layout = _layout(x_in.shape[0], lanes, chunks, clock.dtype, device, families, orders=orders)
    launches = [(step, threads, layout)]
    if clock.dtype == wp.float32:
        # and the step with the float64 path, in its own block shape: the one without it runs unless
        # a record is flagged. On CUDA both are launched (one returns at once: each reads the
        # records' precise flags of the three stage times), so that the device chooses and a
        # captured graph stays valid; on the CPU, whose arrays the host reads without a copy, only
        # the one to run (it checks the flags too).
        p_lanes, p_chunks = _shape(device, None, None, precise=True)
        (precise, _), p_threads, p_layout = _layout(x_in.shape[0], p_lanes, p_chunks, clock.dtype, device, families,
                                                    precise=True, orders=orders)
        launches.append((precise, p_threads, p_layout))
        if not device.is_cuda:
            flagged = any(bool((c.numpy()[:, :r.shape[0], C_PRECISE] != 0.0).any())
                          for r, c in ((dgrabs, dgrab_coeffs), (daffines, daffine_coeffs)))
            launches = launches[1:] if flagged else launches[:1]
    for kernel, dim, args in launches:
        wp.launch(kernel, dim=dim, inputs=[grabs, dgrabs, dgrab_coeffs, daffines, daffine_coeffs, *arrays, clock,
                                           slot, *args, x_in], outputs=[x_out], device=device)


def launch_evaluate_dynamic_lanes(grabs, dgrabs, daffines, tau, points, out, *, device, statics=None, lanes=None,
                                  chunks=None, order=None):
    """out[i] = Σ of the compact records (as for launch_rk4_dynamic) at points[i], tau seconds after
    the segment start."""
    device = wp.get_device(device)
    lanes, chunks = _shape(device, lanes, chunks)
    scalar = wp.float64 if points.dtype == wp.vec3d else wp.float32
    arrays, families = _statics(statics, scalar, device)
    clock = wp.array([tau, tau, tau, 0.0], dtype=scalar, device=device)
    coeffs = [wp.zeros((3, max(a.shape[0], 1), ROW), dtype=wp.float64, device=device) for a in (dgrabs, daffines)]
    launch_stage_coefficients(dgrabs, coeffs[0], daffines, coeffs[1], clock, 0, device=device)
    (_, evaluate), threads, layout = _layout(points.shape[0], lanes, chunks, scalar, device, families,
                                             orders=(order,))
    wp.launch(evaluate, dim=threads, inputs=[grabs, dgrabs, coeffs[0], daffines, coeffs[1], *arrays, scalar(tau),
                                             *layout, points], outputs=[out], device=device)
