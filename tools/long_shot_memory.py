"""The long shot's last frame (``warp-kelvin bench --workload long-shot``) for a growing number of
past loads: does the step's time follow the loads still ringing, and is the peak memory flat in the
number of loads that came before?

    python tools/long_shot_memory.py [--vertices 100000] [--impulses 125,250,500,1000,2000]
                                     [--frames-per-load 4.8] [--device cpu] [--json OUT]

For each count, the bench's long shot (impulses and steps, grabs and affines, onsets spread over the
frames) with that many loads over count × frames-per-load frames (the bench's 500 loads over 2,400
frames by default: the same rate of onsets, so about as many loads ring at any time, and a longer
shot has more loads in its past), closed-form and advected, each in a fresh process: the last frame
with every load against the same frame with only the loads still ringing (``vs_ringing``), and the
process's peak resident memory after each. A snapshot of the positions is 24 bytes a vertex, so at
100k vertices a closed-form bake that kept one for every past onset would grow by 2.4 MB a load.
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from warp_kelvin.apps.bench import machine_info, versions  # noqa: E402
from warp_kelvin.apps.bench_families import run_long_shot  # noqa: E402


def counts(text: str) -> list[int]:
    """``125,250,500`` -> [125, 250, 500] (each at least 1), for argparse."""
    try:
        values = [int(c) for c in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of integers: {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"each count must be at least 1: {text!r}")
    return values


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vertices", type=lambda t: counts(t)[0], default=100_000)
    parser.add_argument("--impulses", type=counts, default=[125, 250, 500, 1000, 2000])
    parser.add_argument("--frames-per-load", type=float, default=2400 / 500)  # > 0: checked below
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    fpl = args.frames_per_load
    if not (0 < fpl < 1e6) or round(min(args.impulses) * fpl) < 2:
        parser.error(f"argument --frames-per-load: {fpl} (allowed: 0 … 1e6, giving at least 2 frames for "
                     f"{min(args.impulses)} loads)")
    backend = "warp-cuda" if args.device == "cuda" else "warp-cpu"
    results = []
    print(f"{'loads':>6} {'frames':>6} {'evaluation':<12} {'ringing':>7} {'all (ms)':>9} {'ringing (ms)':>12} "
          f"{'ratio':>6} {'peak all (MiB)':>14} {'peak ringing (MiB)':>18}")
    for count in args.impulses:
        frames = round(count * args.frames_per_load)
        rows = run_long_shot(backend, args.vertices, count, frames)
        for every, still in zip(rows[::2], rows[1::2]):
            print(f"{count:>6} {frames:>6} {every['evaluation']:<12} {every['ringing']:>7} "
                  f"{every['median_s'] * 1e3:>9.2f} {still['median_s'] * 1e3:>12.2f} {every['vs_ringing']:>6.2f} "
                  f"{every['peak_rss_bytes'] / 2**20:>14.0f} {still['peak_rss_bytes'] / 2**20:>18.0f}", flush=True)
        results += rows
    if args.json:
        args.json.write_text(json.dumps({"machine": machine_info(), "versions": versions(), "results": results},
                                        indent=1))


if __name__ == "__main__":
    main()
