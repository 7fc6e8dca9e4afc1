"""CUDA's float32 2-lane blocks run the native record code's register-struct branch, which only a
CUDA compiler builds. Here that branch is compiled on the CPU (its one CUDA intrinsic, rsqrtf,
and the float4 and float2 types given portable stand-ins) and held to the CPU's 2-lane vector branch, which
the CPU tests hold to the mpmath reference: the two compute the same operations, so they agree to
float32 rounding, for grab and affine records of every response, with a record not yet live."""

import numpy as np
import pytest
import warp as wp

from warp_kelvin.kernels import dynamic_lanes as dl
from warp_kelvin.kernels.constants import BrushKind
from warp_kelvin.sim.dynamic_packing import dynamic_static_rows

from .test_dynamic_lanes import EPS, RESPONSES, _points, _records

wp.set_module_options({"enable_backward": False, "fast_math": True})

_STAND_INS = """
#define STRUCT_BRANCH_ 1
#define rsqrtf(x) (1.0f / wp::sqrt((float)(x)))
    struct float4 { float x, y, z, w; };
    struct float2 { float x, y; };
"""


def _struct_branch(snippet):
    """The snippet with its CUDA branches taken on the CPU."""
    return _STAND_INS + snippet.replace("defined(__CUDA_ARCH__)", "defined(STRUCT_BRANCH_)")


@wp.func_native(_struct_branch(dl._native(dl._RECORDS).replace("LANES_", "2")))
def struct_records_2(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), stage: wp.int32,
                     second: wp.int32, p: wp.types.matrix(shape=(3, 2), dtype=wp.float32),
                     acc: wp.types.matrix(shape=(3, 2), dtype=wp.float32)
                     ) -> wp.types.matrix(shape=(3, 2), dtype=wp.float32): ...


_Block = wp.types.matrix(shape=(3, 2), dtype=wp.float32)


@wp.kernel
def _both(rows: wp.array2d(dtype=wp.float64), coeffs: wp.array3d(dtype=wp.float64), second: wp.int32,
          points: wp.array(dtype=wp.vec3f), out: wp.array3d(dtype=wp.float32)):
    b = wp.tid()
    p = _Block()
    for lane in range(2):
        x = points[b * 2 + lane]
        p[0, lane] = x[0]
        p[1, lane] = x[1]
        p[2, lane] = x[2]
    vector = dl.records_2(rows, coeffs, 0, second, p, _Block())
    struct = struct_records_2(rows, coeffs, 0, second, p, _Block())
    for lane in range(2):
        for c in range(3):
            out[0, b * 2 + lane, c] = vector[c, lane]
            out[1, b * 2 + lane, c] = struct[c, lane]


@pytest.mark.parametrize("kind", [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE], ids=["grab", "affine"])
@pytest.mark.parametrize("response", RESPONSES)
def test_cudas_struct_branch_matches_the_cpus_vector_branch(kind, response):
    rng = np.random.default_rng(11)
    grab = kind == BrushKind.DYNAMIC_GRAB
    for nu in (0.3, 0.5):
        records, _, alpha, beta = _records(kind, response, nu, rng, count=3)
        records[1].onset = 1e9  # not yet live: its row must be skipped
        for bt in (0.5, 1.0, 3.0, 9.0):
            t = bt * EPS / beta
            points = np.concatenate([_points(t, alpha, beta, rng) for _ in range(4)]
                                    + [records[0].center + rng.normal(size=(256, 3)) * (beta * t + EPS)])
            points = points[: len(points) // 2 * 2].astype(np.float32)
            rows = wp.array(dynamic_static_rows(records, segment_start=0.0), dtype=wp.float64, device="cpu")
            coeffs = wp.zeros((3, len(records), dl.ROW), dtype=wp.float64, device="cpu")
            other = wp.zeros((3, 1, dl.ROW), dtype=wp.float64, device="cpu")
            empty = wp.zeros((0, dl.STATIC), dtype=wp.float64, device="cpu")
            clock = wp.array([t, t, t, 0.0], dtype=wp.float32, device="cpu")
            dl.launch_stage_coefficients(*((rows, coeffs, empty, other) if grab else (empty, other, rows, coeffs)),
                                         clock, 0, device="cpu")
            assert coeffs.numpy()[0, 1, dl.C_LIVE] == 0.0 and coeffs.numpy()[0, 0, dl.C_LIVE] != 0.0
            out = wp.zeros((2, len(points), 3), dtype=wp.float32, device="cpu")
            wp.launch(_both, dim=len(points) // 2, inputs=[rows, coeffs, 0 if grab else 1,
                                                          wp.array(points, dtype=wp.vec3f, device="cpu"), out],
                      device="cpu")
            vector, struct = out.numpy().astype(np.float64)
            assert np.isfinite(struct).all()
            scale = np.abs(vector).max()
            assert scale > 0.0
            # the two branches' rsqrt differ (Newton steps against a division), so the field
            # rounds apart by float32 roundings, amplified where the direct forms cancel
            assert np.abs(struct - vector).max() <= 1e-5 * scale, (nu, bt)
