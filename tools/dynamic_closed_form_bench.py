"""Closed-form dynamic records: the general kernel against the dynamic-records kernel, in one run.

1. ``bench.run_closed_form`` rows (one evaluation of b impulse records at n points, the two kernels
   timed in turns), ``--rounds`` times each, each round a median of ``--repeats``;
2. the same where every vertex is in the series, and where nearly every one is in the direct forms;
3. the bunny_hop bake (scenes/bunny_hop.toml, every frame, to .usdc), before (ClosedFormDynamics
   evaluating through the general kernel, ``launch_evaluate``) and after (``launch_evaluate_dynamic``),
   in turns, ``--bakes`` times each; the baked points are compared frame by frame.

Writes the JSON report (default benchmarks/cpu_2core_dynamic_closed_form.json) and prints ratios
with their spread (min–max over rounds). Run on a quiet machine: ``python tools/dynamic_closed_form_bench.py``.
"""

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import warp as wp

ROOT = Path(__file__).resolve().parents[1]
SIZES = [(100_000, 16), (6_000, 256)]


def spread(values):
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "runs": values}


def closed_form_rows(rounds, repeats):
    from warp_kelvin.apps.bench import run_closed_form

    out = []
    for n, b in SIZES:
        runs = [run_closed_form("warp-cpu", n, b, repeats=repeats) for _ in range(rounds)]
        general = [r[0]["evals_per_s"] for r in runs]
        fast = [r[1]["evals_per_s"] for r in runs]
        ratio = [r[1]["speedup"] for r in runs]
        row = {"vertices": n, "brushes": b, "precision": "float32", "repeats_per_round": repeats,
               "general_evals_per_s": spread(general), "dynamic_records_evals_per_s": spread(fast),
               "speedup": spread(ratio),
               "max_relative_difference": max(r[1]["max_relative_difference"] for r in runs)}
        out.append(row)
        print(f"closed-form {n:>7,} × {b:>3}: general {statistics.median(general) / 1e6:6.2f} M/s, "
              f"dynamic-records {statistics.median(fast) / 1e6:6.2f} M/s, ratio {row['speedup']['median']:.2f}× "
              f"({row['speedup']['min']:.2f}–{row['speedup']['max']:.2f}), "
              f"difference {row['max_relative_difference']:.1e}", flush=True)
    return out


REGIMES = {"all series (ages 100 s)": 100.0, "all direct (ages 0.01 s)": 0.01}


def regime_rows(rounds, repeats, n=20_000, b=16):
    """The two kernels where every vertex is in the series (impulses 100 s old: r < 0.15·S everywhere)
    and where nearly every vertex is in the direct forms (0.01 s old), float32 records."""
    from warp_kelvin.apps.bench import _closed_form_records, _interleaved_medians, _problem
    from warp_kelvin.kernels import launch_evaluate, launch_evaluate_dynamic
    from warp_kelvin.sim.packing import to_device

    x, centers, forces = _problem(n, b)
    packed = _closed_form_records(centers, forces)
    out = []
    for name, age in REGIMES.items():
        for q in packed:
            q.onset = 0.0
        records = to_device(packed, precision="float32", device="cpu")
        targets = wp.ones((b, 1), dtype=wp.uint8)
        mesh = wp.zeros(n, dtype=wp.int32)
        points = wp.array(x.astype(np.float32), dtype=wp.vec3f)
        outs = [wp.zeros_like(points), wp.zeros_like(points)]

        def timed(launch, o, records=records, points=points, targets=targets, mesh=mesh, age=age):
            return lambda: launch(records, targets, mesh, wp.float32(age), points, o, device="cpu")

        general, fast = [], []
        for _ in range(rounds):
            times = _interleaved_medians([timed(launch_evaluate, outs[0]), timed(launch_evaluate_dynamic, outs[1])],
                                         repeats)
            general.append(n * b / statistics.median(times[0]))
            fast.append(n * b / statistics.median(times[1]))
        ratio = [f / g for g, f in zip(general, fast)]
        row = {"regime": name, "vertices": n, "brushes": b, "general_evals_per_s": spread(general),
               "dynamic_records_evals_per_s": spread(fast), "speedup": spread(ratio)}
        out.append(row)
        print(f"{name}: general {statistics.median(general) / 1e6:6.2f} M/s, dynamic-records "
              f"{statistics.median(fast) / 1e6:6.2f} M/s, ratio {row['speedup']['median']:.1f}× "
              f"({row['speedup']['min']:.1f}–{row['speedup']['max']:.1f})", flush=True)
    return out


def bake_once(scene_path, output, *, general):
    import warp_kelvin.sim.closed_form as closed_form
    from warp_kelvin.io.bake import bake
    from warp_kelvin.kernels import launch_evaluate, launch_evaluate_dynamic
    from warp_kelvin.scene.scene import load_scene

    closed_form.launch_evaluate_dynamic = launch_evaluate if general else launch_evaluate_dynamic
    try:
        timings = {}
        t0 = time.perf_counter()
        summary = bake(load_scene(scene_path), output, timings=timings)
        wall = time.perf_counter() - t0
    finally:
        closed_form.launch_evaluate_dynamic = launch_evaluate_dynamic
    return {"wall_s": wall, "bake_seconds": summary["seconds"], "kernels_s": timings.get("kernels"),
            "usd_s": timings.get("usd")}


def points_of(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
    attr = mesh.GetPointsAttr()
    return [np.asarray(attr.Get(t)) for t in attr.GetTimeSamples()]


def bunny_hop(bakes):
    scene = ROOT / "scenes" / "bunny_hop.toml"
    runs = {"general": [], "dynamic-records": []}
    with tempfile.TemporaryDirectory() as tmp:
        paths = {"general": Path(tmp) / "general.usdc", "dynamic-records": Path(tmp) / "records.usdc"}
        for name in runs:  # warm-up: kernels compiled or loaded, the mesh read once
            bake_once(scene, paths[name], general=name == "general")
        for _ in range(bakes):
            for name in runs:
                runs[name].append(bake_once(scene, paths[name], general=name == "general"))
        a, b = points_of(paths["general"]), points_of(paths["dynamic-records"])
        difference = max(float(np.abs(x - y).max()) for x, y in zip(a, b))
        frames = len(a)
    before = [r["bake_seconds"] for r in runs["general"]]
    after = [r["bake_seconds"] for r in runs["dynamic-records"]]
    ratios = [x / y for x, y in zip(before, after)]
    k_before = [r["kernels_s"] for r in runs["general"]]
    k_after = [r["kernels_s"] for r in runs["dynamic-records"]]
    out = {"scene": "scenes/bunny_hop.toml", "frames": frames, "bakes": bakes,
           "before_s": spread(before), "after_s": spread(after), "speedup": spread(ratios),
           "kernels_before_s": spread(k_before), "kernels_after_s": spread(k_after),
           "kernels_speedup": spread([x / y for x, y in zip(k_before, k_after)]),
           "max_abs_point_difference": difference, "runs": runs}
    print(f"bunny_hop bake ({frames} frames): before {out['before_s']['median']:.2f} s, after "
          f"{out['after_s']['median']:.2f} s, ratio {out['speedup']['median']:.2f}× "
          f"({out['speedup']['min']:.2f}–{out['speedup']['max']:.2f}); kernels {statistics.median(k_before):.2f} → "
          f"{statistics.median(k_after):.2f} s; max point difference {difference:.1e}", flush=True)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--bakes", type=int, default=3)
    parser.add_argument("--json", default=str(ROOT / "benchmarks" / "cpu_2core_dynamic_closed_form.json"))
    args = parser.parse_args(argv)
    wp.config.quiet = True
    from warp_kelvin.apps.bench import machine_info, versions

    report = {"machine": machine_info(), "versions": versions(),
              "note": ("one thread, float32 records (the bake's default precision; both kernels evaluate in "
                       "float64); rates are evaluations (vertices × records) per second; spreads are min–max "
                       "over rounds, each round the two kernels timed in turns"),
              "closed_form": closed_form_rows(args.rounds, args.repeats),
              "regimes": regime_rows(args.rounds, args.repeats), "bunny_hop": bunny_hop(args.bakes)}
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print("wrote", args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
