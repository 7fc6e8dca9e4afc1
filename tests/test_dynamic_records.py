"""The dynamic-records kernel (per-record series coefficients, then Horner per vertex) against the
general kernel it replaces for closed-form dynamic loads: the same sums to 1e-12, float64.

On the CPU the two kernels run the same operations in the direct closed forms (bit for bit) and
differ only by the rounding of the series sums (≤ 5e-15 measured). On CUDA the compiler fuses
multiply-adds differently in the two kernels, and the direct forms' cancellation (up to (S/r)⁷ near
the switch, and at the wavefronts) magnifies those roundings: measured up to 5.5e-11 of the field's
largest value on an H100. There the bound is CUDA_TOLERANCE, below the 1e-9 of the reference tests.
"""

import numpy as np
import pytest
import warp as wp

from warp_kelvin.kernels import launch_evaluate, launch_evaluate_dynamic
from warp_kelvin.kernels.constants import BrushKind, Response
from warp_kelvin.kernels.dynamic_records import ROW
from warp_kelvin.sim.packing import Packed, to_device

from .helpers import seed

SWITCH = 0.15  # kernels/dynamic.py SERIES_SWITCH
RESPONSES = [Response.PULSE, Response.PUSH, Response.PULSE_RATE]
CUDA_TOLERANCE = 1e-10
KINDS = [BrushKind.DYNAMIC_GRAB, BrushKind.DYNAMIC_AFFINE]


def random_record(rng, kind, response, *, pressure=True, targeted=False):
    """A dynamic load term with random radius, wave speeds, density, onset, load and a moving centre."""
    beta = rng.uniform(0.3, 3.0)
    common = dict(kind=kind, response=int(response), pressure=pressure, onset=rng.uniform(-0.5, 0.5),
                  beta=beta, alpha=beta * rng.uniform(1.2, 5.0), density=rng.uniform(0.5, 2.0),
                  eps=np.array([rng.uniform(0.05, 0.6), 0.0, 0.0]), center=rng.normal(scale=0.5, size=3),
                  center_velocity=rng.normal(scale=0.2, size=3), targeted=targeted)
    if kind == BrushKind.DYNAMIC_GRAB:
        return Packed(vector=rng.normal(size=3), **common)
    return Packed(matrix=rng.normal(size=(3, 3)), **common)


def special_points(rng, p, tau):
    """Points at the centre, on both wavefronts, on both sides of both series/direct switches (and
    exactly on them), around r = ε, and spread out to a few metres, for record p at tau."""
    centre = p.center + tau * p.center_velocity
    t = tau - p.onset
    eps = p.eps[0]
    radii = [0.0, 1e-9 * eps, eps, 0.5, 2.0, 5.0]
    if t > 0:
        for gamma in (p.beta, p.alpha):
            S = np.hypot(eps, gamma * t)
            radii += [gamma * t, gamma * t * (1 + 1e-6), SWITCH * S, SWITCH * S * (1 - 1e-9),
                      SWITCH * S * (1 + 1e-9), 0.5 * SWITCH * S]
    radii += list(eps * 10 ** rng.uniform(-4, 1, 24))
    d = rng.normal(size=(len(radii), 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return centre + d * np.asarray(radii)[:, None]


def evaluate_both(records, points, tau, *, precision="float64", mesh_index=None, targets=None, lanes=None,
                  device="cpu"):
    """(general kernel, dynamic-records kernel) at the points, tau seconds into the segment."""
    dtype, vec, scalar = ((np.float64, wp.vec3d, wp.float64) if precision == "float64"
                          else (np.float32, wp.vec3f, wp.float32))
    recs = to_device(records, precision=precision, device=device)
    n = len(points)
    mesh = wp.array(np.zeros(n, np.int32) if mesh_index is None else mesh_index, dtype=wp.int32, device=device)
    table = wp.array(np.ones((len(records), 1), np.uint8) if targets is None else targets, dtype=wp.uint8,
                     device=device)
    pts = wp.array(np.asarray(points, dtype=dtype), dtype=vec, device=device)
    old, new = wp.zeros_like(pts), wp.zeros_like(pts)
    launch_evaluate(recs, table, mesh, scalar(tau), pts, old, device=device)
    launch_evaluate_dynamic(recs, table, mesh, scalar(tau), pts, new, device=device, lanes=lanes)
    return old.numpy().astype(np.float64), new.numpy().astype(np.float64)


def relative(old, new):
    """max_i ‖new_i − old_i‖ / max_i ‖old_i‖ (0 where both vanish)."""
    scale = np.linalg.norm(old, axis=1).max()
    return 0.0 if scale == 0 else np.linalg.norm(new - old, axis=1).max() / scale


@pytest.mark.parametrize("kind", KINDS, ids=["grab", "affine"])
@pytest.mark.parametrize("response", RESPONSES, ids=["pulse", "push", "pulse-rate"])
def test_each_record_agrees_with_the_general_kernel(kind, response, device):
    """One record at a time, at random times (before the onset too) and at the special radii:
    relative to the field's largest value, and pointwise relative to each point's own value."""
    rng = np.random.default_rng(seed("dynamic-records", int(kind), int(response)))
    worst = 0.0
    for k in range(24):
        p = random_record(rng, kind, response, pressure=k % 4 != 3)
        for tau in (p.onset - 0.1, p.onset, *rng.uniform(p.onset, p.onset + 4.0, 3), p.onset + 30.0):
            pts = special_points(rng, p, tau)
            old, new = evaluate_both([p], pts, tau, device=device)
            if tau <= p.onset:
                assert np.all(old == 0) and np.all(new == 0)
                continue
            assert np.all(np.isfinite(new))
            worst = max(worst, relative(old, new))
            if device == "cpu":
                size = np.linalg.norm(old, axis=1)
                keep = size > 1e-3 * size.max()  # away from the field's own zeros (the wavefront's nodes)
                np.testing.assert_array_less(np.linalg.norm(new - old, axis=1)[keep], 1e-12 * size[keep] + 1e-300)
    assert worst <= (1e-12 if device == "cpu" else CUDA_TOLERANCE), worst


def test_direct_forms_are_the_general_kernels_bit_for_bit():
    """Where both waves use the direct closed forms (r ≥ SERIES_SWITCH·S_α > SERIES_SWITCH·S_β), the
    two kernels run the same float64 operations: equal results, bit for bit (on the CPU; see the
    module docstring for CUDA)."""
    device = "cpu"
    rng = np.random.default_rng(seed("dynamic-records", "direct"))
    compared = 0
    for k in range(36):
        p = random_record(rng, KINDS[k % 2], RESPONSES[k % 3], pressure=k % 4 != 3)
        tau = p.onset + rng.uniform(0.01, 3.0)
        centre = p.center + tau * p.center_velocity
        pts = centre + rng.normal(size=(64, 3)) * rng.uniform(0.1, 3.0)
        old, new = evaluate_both([p], pts, tau, device=device)
        S = np.hypot(p.eps[0], max(p.alpha, p.beta) * (tau - p.onset))
        direct = np.linalg.norm(pts - centre, axis=1) > SWITCH * S * (1 + 1e-6)
        assert np.array_equal(old[direct], new[direct])
        compared += direct.sum()
    assert compared > 1000


def test_mixed_records_targets_and_lanes_agree(device):
    """Many records of every kind and response summed, two meshes with a target table, point
    counts that leave partial lane blocks, and a reused coefficient array."""
    rng = np.random.default_rng(seed("dynamic-records", "mixed"))
    records = [random_record(rng, KINDS[k % 2], RESPONSES[k % 3], pressure=k % 5 != 0, targeted=k % 3 == 0)
               for k in range(30)]
    targets = (rng.random((len(records), 2)) < 0.5).astype(np.uint8)
    for n in (1, 7, 8, 9, 333):
        pts = rng.normal(scale=1.5, size=(n, 3))
        pts[0] = records[0].center  # r = 0 of the first record at tau = 0
        meshes = rng.integers(0, 2, n).astype(np.int32)
        for tau in (0.0, 0.3, 2.5, 20.0):
            for lanes in (None, 1, 3, 8):
                old, new = evaluate_both(records, pts, tau, mesh_index=meshes, targets=targets, lanes=lanes,
                                         device=device)
                assert relative(old, new) <= (1e-12 if device == "cpu" else CUDA_TOLERANCE), (n, tau, lanes)


def test_float32_records_agree_to_float32_rounding(device):
    """Records in float32 (the bake's default precision): the same field to float32 rounding."""
    rng = np.random.default_rng(seed("dynamic-records", "float32"))
    records = [random_record(rng, KINDS[k % 2], RESPONSES[k % 3]) for k in range(12)]
    pts = rng.normal(scale=1.0, size=(500, 3))
    for tau in (0.1, 1.0, 6.0):
        old, new = evaluate_both(records, pts, tau, precision="float32", device=device)
        assert relative(old, new) <= 1e-6, tau


def test_empty_record_array_and_coefficient_reuse():
    rng = np.random.default_rng(1)
    pts = wp.array(rng.normal(size=(20, 3)), dtype=wp.vec3d)
    mesh = wp.zeros(20, dtype=wp.int32)
    out = wp.array(np.ones((20, 3)), dtype=wp.vec3d)
    empty = to_device([], precision="float64", device="cpu")
    launch_evaluate_dynamic(empty, wp.zeros((0, 1), dtype=wp.uint8), mesh, wp.float64(1.0), pts, out, device="cpu")
    assert np.all(out.numpy() == 0)
    records = [random_record(rng, BrushKind.DYNAMIC_GRAB, Response.PULSE) for _ in range(3)]
    recs = to_device(records, precision="float64", device="cpu")
    table = wp.array(np.ones((3, 1), np.uint8), dtype=wp.uint8)
    scratch = wp.zeros((5, ROW), dtype=wp.float64)
    fresh = wp.zeros_like(pts)
    for tau in (0.5, 1.5):
        launch_evaluate_dynamic(recs, table, mesh, wp.float64(tau), pts, out, device="cpu", coefficients=scratch)
        launch_evaluate_dynamic(recs, table, mesh, wp.float64(tau), pts, fresh, device="cpu")
        assert np.array_equal(out.numpy(), fresh.numpy())


def test_closed_form_bench_rows():
    from warp_kelvin.apps.bench import run_closed_form

    general, fast = run_closed_form("warp-cpu", 300, 4, precision="float64", repeats=1)
    assert (general["kernel"], fast["kernel"]) == ("general", "dynamic-records")
    assert fast["max_relative_difference"] <= 1e-12
    assert fast["speedup_min"] <= fast["speedup"] <= fast["speedup_max"]
    assert fast["evals_per_s"] == 300 * 4 / fast["median_s"]
