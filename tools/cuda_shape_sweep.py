"""Block shapes and kernel variants of the lane kernels on CUDA, measured side by side in one run.

    python tools/cuda_shape_sweep.py --json OUT [--quick]       (on a GPU)
    python tools/cuda_shape_sweep.py --prebuild CACHE_DIR        (anywhere: NVRTC, no GPU needed)

Three parts, every rate in G evaluations/s of 1M vertices × 16 brushes of one family, float32:

- ``shape``: `warp-kelvin bench --workload family` (kernels/grab.py's lane kernels through the
  Simulator, frames as CUDA graphs) with grab.CUDA_LANES × CUDA_CHUNKS set to each shape in turn;
- ``dynamic``: the same for the dynamic families with dynamic_lanes.CUDA_LANES × CUDA_CHUNKS;
- ``variant``: one RK4 step launched directly (40 steps in one CUDA graph, median of rounds) of
  each static family's segment rows through the mixed kernel of every family and through one
  compiled for the families present only (``_mixed_kernel(..., families=...)``), and the plain
  grabs also through their own lane kernel.

``--prebuild`` compiles every module these runs load into a kernel cache for sm_90, so that the
GPU spends its time measuring (use it with tools/cuda_prebuild.py's cache: the same folder).
"""

import argparse
import json
import os
import statistics
import sys
import time

SHAPES = ((4, 4), (4, 2), (4, 1), (8, 1), (2, 4))
DYNAMIC_SHAPES = ((2, 1), (4, 1), (4, 4), (8, 1), (4, 2), (2, 4))
STATIC = ("grab", "grab-bi", "grab-tri", "twist", "twist-tri", "scale", "pinch", "affine", "sharp-laplacian",
          "sharp-bilaplacian", "sharp-cusp", "sharp-cusp-bilaplacian", "classic-grab", "classic-twist",
          "field-translate", "field-rotate")
DYNAMIC = ("grab", "dynamic-grab", "dynamic-affine")
VARIANT_SHAPE = (4, 4)
STEPS_PER_GRAPH = 40


def _families_of(mixed):
    from warp_kelvin.kernels.grab import MIXED_FAMILIES

    return tuple(name for name, rows in zip(MIXED_FAMILIES, mixed) if rows is not None and rows.shape[0])


def _kernel(families, shape):
    """The step kernel of the mixed lane kernels of ``families`` (all: the default kernels)."""
    from warp_kelvin.kernels import grab

    return grab._kernels(*shape, mixed=True, families=None if families == grab.MIXED_FAMILIES else families)[0]


def define_modules():
    """Make every Warp module the runs load: the lane kernels of each shape, with the mixed kernels of
    each single family (what a segment of one family runs), and the dynamic lane kernels."""
    from warp_kelvin.kernels import dynamic_lanes, grab

    for shape in SHAPES:
        grab._kernels(*shape)
        for name in (None,) + tuple((f,) for f in grab.MIXED_FAMILIES):
            grab._kernels(*shape, mixed=True, families=name)
    for shape in DYNAMIC_SHAPES:
        dynamic_lanes.kernels_of(*shape)


def prebuild(cache_dir, only=None):
    """Compile the modules for sm_90 into ``cache_dir``, skipping those already there (by name),
    and, with ``only``, those whose name holds none of its strings."""
    import warp as wp

    define_modules()
    from warp._src.context import user_modules

    os.makedirs(cache_dir, exist_ok=True)
    wp.config.kernel_cache_dir = os.path.abspath(cache_dir)
    wp.init()
    shapes = {f"{a}x{b}" for a, b in SHAPES + DYNAMIC_SHAPES}
    for name, module in sorted(user_modules.items()):
        if name.startswith("warp_kelvin.kernels.") and module.kernels and name.rsplit("_", 1)[-1] in shapes and (
                "_mixed" in name or "_grab_" in name or "_rk4_" in name or "_rk4p_" in name):
            if only and not any(o in name for o in only):
                continue
            if any(d.startswith(f"wp_{name}_") for d in os.listdir(os.path.join(cache_dir, wp.__version__))
                   if os.path.isdir(os.path.join(cache_dir, wp.__version__, d)) and "_p" not in d[len(name) + 3:]):
                print(f"{name}: in the cache", flush=True)
                continue
            t0 = time.perf_counter()
            wp.compile_aot_module(module, arch=90)
            print(f"{name} in {time.perf_counter() - t0:.0f} s", flush=True)


def _shapes(backend_module, shape):
    backend_module.CUDA_LANES, backend_module.CUDA_CHUNKS = shape


def run_shapes(n, b, rounds, repeats, parts, shapes_of=None):
    from warp_kelvin.apps.bench_families import run_family
    from warp_kelvin.kernels import dynamic_lanes, grab

    rows = []
    default = (grab.CUDA_LANES, grab.CUDA_CHUNKS), (dynamic_lanes.CUDA_LANES, dynamic_lanes.CUDA_CHUNKS)
    for part, module, shapes, families in (("shape", grab, SHAPES, STATIC),
                                           ("dynamic", dynamic_lanes, DYNAMIC_SHAPES, DYNAMIC)):
        if part not in parts:
            continue
        shapes = (shapes_of or {}).get(part) or shapes
        for shape in shapes:
            _shapes(module, shape)
            t0 = time.perf_counter()
            for row in run_family("warp-cuda", n, b, rounds=rounds, repeats=repeats, families=families):
                row.update(part=part, shape=f"{shape[0]}x{shape[1]}")
                rows.append(row)
                print(f"{part} {row['shape']} {row['family']:24s} {row['evals_per_s'] / 1e9:8.1f} G", flush=True)
            print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
        _shapes(grab, default[0])
        _shapes(dynamic_lanes, default[1])
    return rows


def _time_graph(launch, device, rounds, repeats):
    import warp as wp

    launch()
    wp.synchronize_device(device)
    if device.is_cuda:
        with wp.ScopedCapture(device=device) as capture:
            for _ in range(STEPS_PER_GRAPH // 2):
                launch()

        def run():
            wp.capture_launch(capture.graph)
    else:
        def run():
            for _ in range(STEPS_PER_GRAPH // 2):
                launch()
    medians = []
    for _ in range(rounds):
        times = []
        for _ in range(repeats):
            wp.synchronize_device(device)
            t0 = time.perf_counter()
            run()
            wp.synchronize_device(device)
            times.append((time.perf_counter() - t0) / STEPS_PER_GRAPH)
        medians.append(statistics.median(times))
    return medians


def _pair(kernel, inputs, a, b, threads, device):
    """Two steps, a -> b -> a, of one RK4 kernel (``inputs``: its arguments before the points)."""
    import warp as wp

    def launch():
        wp.launch(kernel, dim=threads, inputs=[*inputs, a], outputs=[b], device=device)
        wp.launch(kernel, dim=threads, inputs=[*inputs, b], outputs=[a], device=device)
    return launch


def _family_variants(family, n, b, device):
    """(simulator, {kernel name: launch of two steps}) of one family's segment at STEP_TIME."""
    import warp as wp

    from warp_kelvin import BrushModel, Simulator
    from warp_kelvin.apps.bench_families import MATERIAL, STEP_TIME, family_brushes, family_points
    from warp_kelvin.kernels import grab
    from warp_kelvin.kernels.grab import MIXED_FAMILIES

    x = family_points(n)
    sim = Simulator(BrushModel(family_brushes(family, b), material=MATERIAL, vertex_count=n), precision="float32",
                    device=device, threads=1)
    segment = sim.segments.at(STEP_TIME)
    a, bb = sim.state(x), sim.state(x)
    tau = STEP_TIME - segment.start  # the kernels' clock counts from the segment start
    clock = wp.array([tau, tau + 0.5 / 96, tau + 1 / 96, 1 / 96], dtype=wp.float32, device=device)
    row0 = wp.zeros(0, dtype=wp.vec4f, device=device)
    if segment.grabs is not None:
        mixed = (segment.grabs, row0, row0, row0, row0, row0)
    else:
        mixed = tuple(row0 if r is None else r for r in segment.mixed)
    present = _families_of(mixed)
    stages = [r for rows in mixed for r in (rows,) * 3]
    blocks = (n + VARIANT_SHAPE[0] - 1) // VARIANT_SHAPE[0]
    threads = (blocks + VARIANT_SHAPE[1] - 1) // VARIANT_SHAPE[1]
    zero = wp.types.matrix(shape=(3, VARIANT_SHAPE[0]), dtype=wp.float32)()
    layout = [zero, 1, blocks, threads] if device.is_cuda else [zero, VARIANT_SHAPE[0], 1, threads]
    variants = {
        "mixed (every family)": _pair(_kernel(MIXED_FAMILIES, VARIANT_SHAPE), [*stages, clock, 0, *layout], a, bb,
                                      threads, device),
        f"mixed ({', '.join(present)} only)": _pair(_kernel(present, VARIANT_SHAPE), [*stages, clock, 0, *layout],
                                                    a, bb, threads, device)}
    if segment.grabs is not None:
        variants["grab lane kernel"] = _pair(grab._LANE_KERNELS[VARIANT_SHAPE][0],
                                             [*(segment.grabs,) * 3, clock, 0, *layout], a, bb, threads, device)
    return sim, variants


def run_variants(n, b, rounds, repeats, device="cuda:0", families=STATIC):
    import warp as wp

    from warp_kelvin.apps.bench_families import FAMILIES

    device = wp.get_device(device)
    rows = []
    shape = f"{VARIANT_SHAPE[0]}x{VARIANT_SHAPE[1]}"
    for family in families:
        sim, variants = _family_variants(family, n, b, device)
        evaluations = 4.0 * n * b * FAMILIES[family][1]
        for name, launch in variants.items():
            rates = [evaluations / m for m in _time_graph(launch, device, rounds, repeats)]
            rows.append({"part": "variant", "family": family, "kernel": name, "shape": shape, "vertices": n,
                         "brushes": b, "evals_per_s": statistics.median(rates), "evals_per_s_min": min(rates),
                         "evals_per_s_max": max(rates), "device": device.name})
            print(f"variant {family:24s} {name:32s} {statistics.median(rates) / 1e9:8.1f} G", flush=True)
        sim.close()
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json")
    parser.add_argument("--prebuild", metavar="CACHE_DIR")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", help="--prebuild: only the modules whose name holds one of these (comma-separated)")
    parser.add_argument("--parts", default="variant,shape,dynamic")
    parser.add_argument("--device", default="cuda:0", help="cpu: the variant part only, to try the tool")
    parser.add_argument("--families", default=",".join(STATIC), help="the variant part's families")
    parser.add_argument("--shapes", help="the shape part's shapes (e.g. 4x4,4x2; default: SHAPES)")
    parser.add_argument("--dynamic-shapes", help="the dynamic part's shapes (default: DYNAMIC_SHAPES)")
    args = parser.parse_args(argv)
    bad = [part for part in args.parts.split(",") if part not in ("variant", "shape", "dynamic")]
    if bad:
        parser.error(f"key '--parts' = {','.join(bad)!r}: unknown part (allowed: variant, shape, dynamic)")
    bad = [f for f in args.families.split(",") if f not in STATIC]
    if bad:
        parser.error(f"key '--families' = {','.join(bad)!r}: unknown family (allowed: {', '.join(STATIC)})")
    for key, text in (("--shapes", args.shapes), ("--dynamic-shapes", args.dynamic_shapes)):
        for shape in (text or "").split(",") if text else ():
            lanes, _, chunks = shape.partition("x")
            if not (lanes.isdigit() and chunks.isdigit() and int(lanes) > 0 and int(chunks) > 0):
                parser.error(f"key '{key}' = {shape!r}: a shape is LANESxCHUNKS, two positive integers (e.g. 4x4)")
    if args.prebuild:
        prebuild(args.prebuild, args.only.split(",") if args.only else None)
        return 0
    import warp as wp

    wp.init()
    if args.device != "cpu" and not wp.is_cuda_available():
        print("no CUDA device", file=sys.stderr)
        return 2
    define_modules()
    n, b = (20_000, 4) if args.quick else (1_000_000, 16)
    rounds, repeats = (1, 2) if args.quick else (3, 5)
    parts = args.parts.split(",")
    rows = []

    def save():  # after each part, so that a run cut short keeps what it measured
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"device": wp.get_device(args.device).name, "vertices": n, "brushes": b, "rows": rows}, f,
                          indent=1)

    if "variant" in parts:
        rows += run_variants(n, b, rounds, repeats, args.device, args.families.split(","))
        save()
    chosen = {part: tuple(tuple(int(v) for v in shape.split("x")) for shape in text.split(","))
              for part, text in (("shape", args.shapes), ("dynamic", args.dynamic_shapes)) if text}
    for part in ("shape", "dynamic"):
        if args.device != "cpu" and part in parts:
            rows += run_shapes(n, b, rounds, repeats, (part,), chosen)
            save()
    return 0


if __name__ == "__main__":
    sys.exit(main())
