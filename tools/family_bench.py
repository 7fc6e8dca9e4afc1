"""Evaluation rate of every brush family in one RK4 step (``Simulator.step``), beside the plain grab.

    python tools/family_bench.py [--device cuda] [--vertices 1000000] [--brushes 16] [--json OUT]
    python tools/family_bench.py --long-shot [--vertices 200000] [--json OUT]
    python tools/family_bench.py --long-shot --closed-form [--vertices 10000] [--json OUT]

One run, every family measured in turns within each of ``--repeats`` steps, for ``--rounds``
rounds (the median of each family's steps in a round); ``vs_grab`` from wall time,
``vs_grab_cpu_time`` from process CPU time (steadier on a shared machine: time the process waits
for a core does not count; compare one-thread runs only). Rates count one evaluation per vertex,
brush, RK4 stage and scale (a tri-scale brush is three). Ratios to the plain grab of the same
round are what to compare on shared machines.

``--long-shot``: 500 advected dynamic grabs (impulses and steps, one load term each) spread over
2,400 frames at 24 fps; one RK4 step at the last frame with the settled terms retired, beside the
same step with only the still-ringing brushes and the same step with every term kept (retirement
off), in turns (CPU time, median of ``--repeats`` steps each).

``--long-shot --closed-form``: the long shot of ``warp-kelvin bench`` (500 onset-mode loads, impulses
and steps, grabs and affines, over 2,400 frames, apps/bench_families.py) reached in time order as a
bake does, then the last frame's closed-form Σ u_k with settled pushes folded into the settled array,
beside the same frame with only the still-ringing loads and with every push kept dynamic (folding
off), in turns (wall time, median of ``--repeats`` evaluations each), with the terms summed and the
snapshots held by each.
"""

import argparse
import json
import sys
import time

import numpy as np

FAMILIES = {
    "grab": ({"type": "kelvinlet.grab", "displacement": [0.05, 0, 0], "radius": 0.2}, 1),
    "grab-bi": ({"type": "kelvinlet.grab", "displacement": [0.05, 0, 0], "radius": 0.2, "scales": 2}, 2),
    "grab-tri": ({"type": "kelvinlet.grab", "displacement": [0.05, 0, 0], "radius": 0.2, "scales": 3}, 3),
    "twist": ({"type": "kelvinlet.twist", "axis": [0, 1, 0], "angle": 0.5, "radius": 0.2}, 1),
    "twist-tri": ({"type": "kelvinlet.twist", "axis": [0, 1, 0], "angle": 0.5, "radius": 0.2, "scales": 3}, 3),
    "scale": ({"type": "kelvinlet.scale", "factor": 0.2, "radius": 0.2}, 1),
    "pinch": ({"type": "kelvinlet.pinch", "matrix": [[0.1, 0, 0], [0, -0.1, 0], [0, 0, 0]], "radius": 0.2}, 1),
    "sharp-cusp": ({"type": "kelvinlet.grab", "displacement": [0.05, 0, 0], "radius": 0.2, "kernel": "cusp"}, 1),
    "sharp-laplacian": ({"type": "kelvinlet.grab", "displacement": [0.05, 0, 0], "radius": 0.2,
                         "kernel": "laplacian"}, 1),
    "sharp-bilaplacian": ({"type": "kelvinlet.grab", "displacement": [0.05, 0, 0], "radius": 0.2,
                           "kernel": "bilaplacian"}, 1),
    "sharp-cusp-bilaplacian": ({"type": "kelvinlet.grab", "displacement": [0.05, 0, 0], "radius": 0.2,
                                "kernel": "cusp-bilaplacian"}, 1),
    "classic-grab": ({"type": "classic.grab", "displacement": [0.05, 0, 0], "radius": 0.4}, 1),
    "classic-grab-linear": ({"type": "classic.grab", "displacement": [0.05, 0, 0], "radius": 0.4,
                             "falloff": "linear"}, 1),
    "classic-grab-constant": ({"type": "classic.grab", "displacement": [0.05, 0, 0], "radius": 0.4,
                               "falloff": "constant"}, 1),
    "classic-grab-gaussian": ({"type": "classic.grab", "displacement": [0.05, 0, 0], "radius": 0.4,
                               "falloff": "gaussian"}, 1),
    "classic-twist": ({"type": "classic.twist", "axis": [0, 1, 0], "angle": 0.5, "radius": 0.4}, 1),
    "classic-scale": ({"type": "classic.scale", "factor": 0.2, "radius": 0.4}, 1),
    "field-rotate": ({"type": "field.rotate", "axis": [0, 1, 0], "angle": 0.5, "inner_radius": 0.1,
                      "outer_radius": 0.4}, 1),
    "field-translate": ({"type": "field.translate", "displacement": [0.05, 0, 0], "inner_radius": 0.1,
                         "outer_radius": 0.4}, 1),
    "dynamic-grab": ({"type": "dynamic.grab", "displacement": [0.05, 0, 0], "radius": 0.2, "profile": "step",
                      "evaluation": "advected"}, 1),
    "dynamic-affine": ({"type": "dynamic.affine", "gradient": [[0.1, 0.2, 0], [-0.1, 0, 0.1], [0, 0.05, -0.1]],
                        "radius": 0.2, "profile": "step", "evaluation": "advected"}, 1),
}


def long_shot(args: argparse.Namespace) -> dict:
    """The --long-shot measurement (see the module doc)."""
    import warp as wp

    import warp_kelvin as wk

    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.5, 0.5, size=(args.vertices, 3))
    material = wk.Material(poisson_ratio=0.3)
    fps, frames, count = 24.0, 2400, 500
    brushes = [wk.brush_from_dict({"type": "dynamic.grab", "center": list(rng.uniform(-0.4, 0.4, 3)), "radius": 0.1,
                                   "displacement": list(rng.normal(size=3) * 0.01), "evaluation": "advected",
                                   "profile": "impulse" if k % 2 else "step",
                                   "start": float(k) * (frames - 1) / fps / count})
               for k in range(count)]
    t, h = (frames - 1) / fps, 1.0 / fps

    def simulator(chosen: list, *, retire: bool) -> tuple:
        sim = wk.Simulator(wk.BrushModel(chosen, material=material, vertex_count=args.vertices),
                           precision=args.precision, device=args.device)
        if not retire:
            sim.segments.settling.settle = lambda *a: False
        s0, s1 = sim.state(pts), sim.state(pts)
        sim.step(s0, s1, t, h)  # compiles, packs and (with retirement) retires the settled terms
        return sim, s0, s1

    retired = simulator(brushes, retire=True)
    gone = retired[0].segments.settling.retired
    ringing = [b for b in brushes if (id(b), b.start) not in gone and b.start <= t]
    runs = {"retired": retired, "ringing only": simulator(ringing, retire=True),
            "every term": simulator(brushes, retire=False)}
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, (sim, s0, s1) in runs.items():
            steps = []
            for _ in range(args.repeats):
                start = time.process_time()
                sim.step(s0, s1, t, h)
                wp.synchronize_device(args.device)
                steps.append(time.process_time() - start)
            times[name].append(float(np.median(steps)))
    records = {name: int(sim.segments.at(t + 0.5 * h).records.shape[0]) for name, (sim, _, _) in runs.items()}
    for sim, _, _ in runs.values():
        sim.close()
    return {"vertices": args.vertices, "impulses": count, "frames": frames, "precision": args.precision,
            "retired": len(gone), "records": records,
            "step_s": {name: [round(v, 5) for v in vs] for name, vs in times.items()},
            "retired_vs_ringing_only": [round(a / b, 3) for a, b in zip(times["retired"], times["ringing only"])],
            "every_term_vs_retired": [round(a / b, 2) for a, b in zip(times["every term"], times["retired"])]}


def closed_form_long_shot(args: argparse.Namespace) -> dict:
    """The --long-shot --closed-form measurement (see the module doc)."""
    import warp as wp

    import warp_kelvin as wk
    from warp_kelvin.apps import bench_families as bf
    from warp_kelvin.sim.closed_form import ClosedFormDynamics

    frames, count = 2400, 500
    x = np.random.default_rng(4).random((args.vertices, 3))
    t = (frames - 1) / bf.FPS
    brushes = bf.long_shot_brushes(count, frames, evaluation="onset")
    still = bf.ringing(brushes, x, t)

    def prepared(chosen: list, *, fold: bool) -> tuple:
        sim = wk.Simulator(wk.BrushModel(chosen, material=bf.MATERIAL, vertex_count=args.vertices),
                           precision=args.precision, device=args.device)
        state, out = sim.state(x), sim.state(x)
        dynamics = ClosedFormDynamics(sim, sim.state(x), fold_pushes=fold)
        for onset in (s for s in dynamics.onsets if s <= t):
            dynamics.snapshot(onset, state)
            dynamics.active(onset)
        dynamics.field(state, t, out)  # packs the records
        return sim, state, out, dynamics

    runs = {"folded": prepared(brushes, fold=True), "ringing only": prepared(still, fold=True),
            "every push kept": prepared(brushes, fold=False)}
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, (_, state, out, dynamics) in runs.items():
            calls = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                dynamics.field(state, t, out)
                wp.synchronize_device(args.device)
                calls.append(time.perf_counter() - start)
            times[name].append(float(np.median(calls)))
    held = {name: {"summed": len(d.active(t)), "snapshots": len(d._snapshots), "folded_pushes": d._folded}
            for name, (_, _, _, d) in runs.items()}
    for sim, _, _, _ in runs.values():
        sim.close()
    return {"vertices": args.vertices, "loads": count, "frames": frames, "precision": args.precision,
            "ringing": len(still), "held": held,
            "frame_s": {name: [round(v, 5) for v in vs] for name, vs in times.items()},
            "folded_vs_ringing_only": [round(a / b, 3) for a, b in zip(times["folded"], times["ringing only"])],
            "kept_vs_folded": [round(a / b, 2) for a, b in zip(times["every push kept"], times["folded"])]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--vertices", type=int, default=200_000)
    parser.add_argument("--brushes", type=int, default=16)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--precision", default="float32")
    parser.add_argument("--families", help="comma-separated subset (the plain grab is always measured)")
    parser.add_argument("--long-shot", action="store_true", help="the retirement measurement instead")
    parser.add_argument("--closed-form", action="store_true",
                        help="with --long-shot: the closed-form frame with settled pushes folded")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    if args.long_shot:
        import warp as wp

        wp.config.quiet = True
        result = json.dumps(closed_form_long_shot(args) if args.closed_form else long_shot(args), indent=1)
        print(result)
        if args.json:
            with open(args.json, "w") as fh:
                fh.write(result)
        return 0
    families = FAMILIES if not args.families else \
        {name: FAMILIES[name] for name in ["grab", *args.families.split(",")] if name in FAMILIES}
    import warp as wp

    wp.config.quiet = True
    import warp_kelvin as wk

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(args.vertices, 3)) * 0.5
    material = wk.Material(poisson_ratio=0.3)
    sims = {}
    for name, (table, _) in families.items():
        brushes = []
        for _ in range(args.brushes):
            extra = {"center": list(rng.normal(size=3) * 0.3)}
            if not table["type"].startswith("dynamic."):
                extra["duration"] = 1.0
            brushes.append(wk.brush_from_dict(table | extra))
        sim = wk.Simulator(wk.BrushModel(brushes, material=material, vertex_count=args.vertices),
                           precision=args.precision, device=args.device)
        s0, s1 = sim.state(pts), sim.state(pts)
        sim.step(s0, s1, 0.1, 0.01)  # compiles and packs
        wp.synchronize_device(args.device)
        sims[name] = (sim, s0, s1)
    rates: dict[str, list[float]] = {name: [] for name in families}
    cpu_rates: dict[str, list[float]] = {name: [] for name in families}
    for _ in range(args.rounds):
        # the families in turns within each repeat, so that a change of load on a shared machine
        # falls on all of them alike; wall and CPU time (process_time: preemption by other
        # processes does not count) of each step
        times: dict[str, list[float]] = {name: [] for name in sims}
        cpu: dict[str, list[float]] = {name: [] for name in sims}
        for _ in range(args.repeats):
            for name, (sim, s0, s1) in sims.items():
                t, c = time.perf_counter(), time.process_time()
                sim.step(s0, s1, 0.1, 0.01)
                wp.synchronize_device(args.device)
                times[name].append(time.perf_counter() - t)
                cpu[name].append(time.process_time() - c)
        for name in sims:
            evaluations = args.vertices * args.brushes * 4 * FAMILIES[name][1]
            rates[name].append(evaluations / float(np.median(times[name])))
            cpu_rates[name].append(evaluations / float(np.median(cpu[name])))
    for sim, _, _ in sims.values():
        sim.close()
    grab = np.array(rates["grab"])
    device = wp.get_device(args.device)
    out = {"device": str(getattr(device, "name", args.device)),
           "vertices": args.vertices, "brushes": args.brushes, "precision": args.precision,
           "families": {name: {"G_evals_per_s": [round(r / 1e9, 4) for r in rs],
                               "vs_grab": [round(r / g, 3) for r, g in zip(rs, grab)],
                               "vs_grab_cpu_time": [round(r / g, 3) for r, g in zip(cpu_rates[name],
                                                                                     cpu_rates["grab"])]}
                        for name, rs in rates.items()}}
    text = json.dumps(out, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
