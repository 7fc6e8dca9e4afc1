"""`warp-kelvin bench --quick` smoke run (timings are not asserted: benchmarks are separate)."""

import json

import numpy as np

from warp_kelvin.apps.bench import numpy_rk4_step, run_workload
from warp_kelvin.apps.cli import main

from .reference import rk4_grab_step


def test_quick_bench_writes_the_documented_json(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--workload", "field,displacement,dynamic", "--backend",
                 "numpy,warp-cpu,warp-cpu-threads",
                 "--json", str(path)]) == 0
    report = json.loads(path.read_text())
    assert set(report) == {"machine", "versions", "results"}
    backends = {r["backend"] for r in report["results"]}
    assert backends == {"numpy", "warp-cpu", "warp-cpu-threads"}
    assert {r["workload"] for r in report["results"]} == {"field", "displacement", "dynamic"}
    for r in report["results"]:
        per_pair = 1 if r["workload"] == "displacement" else 4  # one evaluation, or an RK4 step
        assert r["median_s"] > 0 and r["evals_per_s"] == per_pair * r["vertices"] * r["brushes"] / r["median_s"]
    assert all(r["bitwise_identical"] for r in report["results"] if r["backend"] == "warp-cpu-threads")


def test_numpy_baseline_agrees_with_the_warp_step():
    """The baseline computes the same maths (so the comparison is of like with like)."""
    from warp_kelvin.apps.bench import MATERIAL, RADIUS, H, _field_brushes, _problem, _warp_step

    x, centers, forces = _problem(500, 3)
    run, read = _warp_step(_field_brushes(centers, forces), x, device="cpu", precision="float64", threads=1, t=0.0)
    run()
    expected = rk4_grab_step(x, centers, forces, RADIUS, MATERIAL.a, MATERIAL.b, H)
    np.testing.assert_allclose(numpy_rk4_step(x, centers, forces, RADIUS, MATERIAL.a, MATERIAL.b, H), expected,
                               rtol=0, atol=1e-13)
    np.testing.assert_allclose(read(), expected, rtol=0, atol=1e-12)
    assert run_workload("field", "warp-cpu", 100, 1, repeats=1)["evals_per_s"] > 0


def test_an_unknown_backend_is_refused(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--workload", "field", "--backend", "nump", "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--backend" in err and "nump" in err and "warp-cpu" in err
    assert not out.exists()


def test_a_backend_this_machine_lacks_is_exit_2_with_the_reason(tmp_path, capsys, monkeypatch):
    from warp_kelvin.apps import bench

    monkeypatch.setattr(bench.wp, "is_cuda_available", lambda: False)
    out = tmp_path / "b.json"
    assert main(["bench", "--quick", "--workload", "field", "--backend", "warp-cuda", "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "warp-cuda needs a CUDA device" in err and "warp-cpu" in err and not out.exists()


def test_backends_with_no_row_in_the_workloads_are_exit_2(tmp_path, capsys, monkeypatch):
    from warp_kelvin.apps import bench

    monkeypatch.setattr(bench, "unavailable", lambda backend: None)  # as if libigl were installed
    assert main(["bench", "--quick", "--workload", "family", "--backend", "libigl"]) == 2
    assert "no benchmark of these workloads runs on these backends" in capsys.readouterr().err
