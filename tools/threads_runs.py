"""Two threads against one, run after run: the threads target's measurement.

    python tools/threads_runs.py [--runs 10] [--vertices 1000000] [--brushes 16] [--steps 5] [--json OUT]

One RK4 step of the field workload of ``warp-kelvin bench`` (plain grabs, float32,
``Simulator.step`` on the CPU), a one-thread simulator and a two-thread one built once. Each run
times the median of ``--steps`` steps of each, one thread's then two threads', and prints their
ratio; the runs follow one another with nothing between them. Both simulators' results are
checked bitwise equal. Needs numpy, warp-lang and this package.
"""

import argparse
import json
import statistics
import sys
import time

import numpy as np
import warp as wp

from warp_kelvin.apps import bench
from warp_kelvin.apps.bench import machine_info, versions


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not at least 1")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=_positive, default=10)
    parser.add_argument("--vertices", type=_positive, default=1_000_000)
    parser.add_argument("--brushes", type=_positive, default=16)
    parser.add_argument("--steps", type=_positive, default=5, help="steps a run of each (the median is kept)")
    parser.add_argument("--json", help="write the runs here")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    x, centers, forces = bench._problem(args.vertices, args.brushes)
    brushes = bench._field_brushes(centers, forces)
    steps = {}
    for threads in (1, 2):
        run, read = bench._warp_step(brushes, x, device="cpu", precision="float32", threads=threads, t=0.5)
        run()  # compile and warm
        steps[threads] = (run, read)
    if not np.array_equal(steps[1][1](), steps[2][1]()):
        print("error: one and two threads differ", file=sys.stderr)
        return 1

    def median_ms(run) -> float:
        times = []
        for _ in range(args.steps):
            t0 = time.perf_counter()
            run()
            times.append(time.perf_counter() - t0)
        return statistics.median(times) * 1e3

    runs = []
    for i in range(args.runs):
        one = median_ms(steps[1][0])
        two = median_ms(steps[2][0])
        runs.append({"run": i, "one_thread_ms": round(one, 2), "two_threads_ms": round(two, 2),
                     "ratio": round(one / two, 3)})
        print(f"run {i}: one thread {one:.1f} ms, two threads {two:.1f} ms, {one / two:.2f}x", flush=True)
    ratios = [r["ratio"] for r in runs]
    held = sum(r >= 1.7 for r in ratios)
    print(f"{min(ratios):.2f}-{max(ratios):.2f}x, {held} of {len(ratios)} runs at 1.7x or more")
    if args.json:
        out = {"tool": "tools/threads_runs.py", "machine": machine_info(), "versions": versions(),
               "workload": (f"one RK4 step, {args.vertices:,} vertices x {args.brushes} grab, float32, Simulator.step, "
                            f"median of {args.steps} steps per run, one- and two-thread steps in turns"),
               "ratio_min": min(ratios), "ratio_max": max(ratios), "runs_at_1_7": held, "runs": runs}
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
