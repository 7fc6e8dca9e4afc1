"""Evaluation rate of every brush family in one RK4 step (``Simulator.step``), beside the plain grab.

    python tools/family_bench.py [--device cuda] [--vertices 1000000] [--brushes 16] [--json OUT]

One run, every family measured in turns for ``--rounds`` rounds (median of ``--repeats`` steps
each); rates count one evaluation per vertex, brush, RK4 stage and scale (a tri-scale brush is
three). Ratios to the plain grab of the same round are what to compare on shared machines.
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
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--vertices", type=int, default=200_000)
    parser.add_argument("--brushes", type=int, default=16)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--precision", default="float32")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    import warp_kelvin as wk

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(args.vertices, 3)) * 0.5
    material = wk.Material(poisson_ratio=0.3)
    sims = {}
    for name, (table, _) in FAMILIES.items():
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
    rates: dict[str, list[float]] = {name: [] for name in FAMILIES}
    for _ in range(args.rounds):
        for name, (sim, s0, s1) in sims.items():
            times = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                sim.step(s0, s1, 0.1, 0.01)
                wp.synchronize_device(args.device)
                times.append(time.perf_counter() - t)
            scales = FAMILIES[name][1]
            rates[name].append(args.vertices * args.brushes * 4 * scales / float(np.median(times)))
    for sim, _, _ in sims.values():
        sim.close()
    grab = np.array(rates["grab"])
    device = wp.get_device(args.device)
    out = {"device": str(getattr(device, "name", args.device)),
           "vertices": args.vertices, "brushes": args.brushes, "precision": args.precision,
           "families": {name: {"G_evals_per_s": [round(r / 1e9, 4) for r in rs],
                               "vs_grab": [round(r / g, 3) for r, g in zip(rs, grab)]}
                        for name, rs in rates.items()}}
    text = json.dumps(out, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
