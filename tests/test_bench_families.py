"""The family, mixed and long-shot workloads of `warp-kelvin bench`: the NumPy references against the
Simulator in float64, and a quick run through the CLI (timings are not asserted)."""

import json

import numpy as np
import pytest

from warp_kelvin import BrushModel, Simulator, brush_from_dict
from warp_kelvin.apps import bench_families, bench_numpy
from warp_kelvin.apps.cli import main


def _compare(brushes, x):
    sim = Simulator(BrushModel(brushes, material=bench_families.MATERIAL, vertex_count=len(x)), precision="float64")
    a, b = sim.state(x), sim.state(x)
    sim.step(a, b, bench_families.STEP_TIME, bench_families.H)
    got = b.numpy().reshape(-1, 3)
    want = bench_numpy.rk4_step(brushes, bench_families.MATERIAL, x, bench_families.STEP_TIME, bench_families.H)
    moved = np.abs(want - x).max()
    assert moved > 1e-6  # the step does something
    np.testing.assert_allclose(want, got, rtol=0, atol=1e-9 * moved)


@pytest.mark.parametrize("family", list(bench_families.FAMILIES))
def test_numpy_family_reference_agrees_with_the_simulator(family):
    brushes = bench_families.family_brushes(family, 3)
    rng = np.random.default_rng(5)
    # random points, points near a centre (the small-r forms) and one almost at it
    centre = np.asarray(brushes[0].center)
    x = np.concatenate([bench_families.family_points(400), centre + rng.normal(size=(40, 3)) * 1e-3,
                        centre[None] + 1e-7])
    _compare(brushes, x)


def test_numpy_reference_of_the_showcase_mix_agrees_with_the_simulator():
    tables = bench_families.showcase_mix()
    assert {t["type"] for t in tables} == {"kelvinlet.grab", "classic.grab", "kelvinlet.twist", "kelvinlet.pinch",
                                           "kelvinlet.scale"}
    assert any("path" in t for t in tables) and any(t.get("scales") == 2 for t in tables)
    _compare([brush_from_dict(t) for t in tables], bench_families.mixed_points(tables, 500))


def test_ringing_counts_the_impulses_whose_waves_have_not_passed():
    x = np.random.default_rng(0).random((200, 3))
    brushes = bench_families.long_shot_brushes(30, 240, evaluation="onset")
    t = 239 / 24
    still = bench_families.ringing(brushes, x, t)
    assert 0 < len(still) < len(brushes)
    assert all(b.start <= t for b in still) and min(b.start for b in still) > 0.0


def test_every_timed_run_starts_from_the_same_points(device):
    """A family run (one step on the CPU; on CUDA 10 frames of the same time span, each its own
    state pair) starts from the bench's points every time it is reset, so that no run times a
    dynamic brush on vertices the runs before it had moved."""
    cuda = device != "cpu"
    x = bench_families.family_points(3000)
    stepper = bench_families._stepper("warp-cuda" if cuda else "warp-cpu",
                                      bench_families.family_brushes("dynamic-grab", 4), x, precision="float32")
    ends = []
    for reset in (True, True, False):
        if reset:
            stepper.reset()
        stepper.run()
        ends.append([b.numpy() if not cuda else a.numpy() for a, b in stepper.states])
    stepper.close()
    assert len(ends[0]) == (bench_families.CUDA_FRAMES if cuda else 1)
    assert all(np.array_equal(e, ends[0][0]) for e in ends[0] + ends[1])  # every frame, every reset run
    assert not np.allclose(ends[0][0], x, atol=1e-4)
    if cuda:  # a run not reset goes on from where the one before it ended
        assert not np.array_equal(ends[2][0], ends[0][0])
    else:  # a CPU run always steps from x
        assert np.array_equal(ends[2][0], ends[0][0])


def test_quick_family_mixed_and_long_shot_through_the_cli(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--workload", "family,mixed,long-shot", "--backend", "numpy,warp-cpu",
                 "--json", str(path)]) == 0
    results = json.loads(path.read_text())["results"]
    family = [r for r in results if r["workload"] == "family"]
    assert {(r["backend"], r["family"]) for r in family} == {
        (b, f) for b in ("numpy", "warp-cpu") for f in bench_families.FAMILIES}
    for r in family:
        assert r["evals_per_s"] > 0 and r["vs_grab_min"] <= r["vs_grab"] <= r["vs_grab_max"]
        assert r["scales"] == (2 if r["family"] == "grab-bi" else 3 if r["family"].endswith("-tri") else 1)
        if r["family"] == "grab":
            assert r["vs_grab"] == 1.0
    mixed = {r["backend"]: r for r in results if r["workload"] == "mixed"}
    assert set(mixed) == {"numpy", "warp-cpu"}
    assert mixed["numpy"]["precision"] == "float64" and mixed["warp-cpu"]["vs_numpy"] > 0
    assert mixed["warp-cpu"]["max_relative_difference"] < 1e-3  # float32 against float64
    assert mixed["numpy"]["mix"] == {"kelvinlet.grab (2 scales)": 2, "classic.grab": 1,
                                     "kelvinlet.twist (2 scales)": 1, "kelvinlet.pinch": 1, "kelvinlet.scale": 1}
    shots = [r for r in results if r["workload"] == "long-shot"]
    assert {(r["evaluation"], r["variant"]) for r in shots} == {
        (e, v) for e in ("closed-form", "advected") for v in ("all", "ringing")}
    for r in shots:
        assert r["median_s"] > 0 and r["peak_rss_bytes"] > 0
        assert r["brushes"] == (r["impulses"] if r["variant"] == "all" else r["ringing"])
        assert ("vs_ringing" in r) == (r["variant"] == "all")
    out = capsys.readouterr().out
    assert "family" in out and "mixed" in out and "long-shot" in out
