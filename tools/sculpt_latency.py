"""Responsiveness of the sculpting window: mouse-move event to the rendered frame, over a scripted drag.

    python tools/sculpt_latency.py [--json benchmarks/sculpt_cpu_2core.json] [--moves 40] [--repeat 3]

For each mesh size (a UV sphere of about 20k and 100k vertices) a Sculptor opens off-screen
(800×600, the default window) and one single-scale ``kelvinlet.grab`` is dragged across the
sphere in ``--moves`` mouse-move events sent through the interactor. Each move's time is from
before the event is sent to after the frame is rendered (``Render`` + ``WaitForCompletion``),
with its parts: the preview field (the stroke's generator, float32), putting the points, colours
and normals on the mesh, and the render; and the CPU time the process spent on it (every thread:
the renderer's too), which the other processes on a shared machine change less than the wall time.
The commit (the exact simulation of the released stroke) and the gap between the last preview and
the committed shape are recorded too. ``--repeat`` runs the sizes in turn that many times (a fresh
window each); the statistics pool every move of every run, and each run's median and the 1-minute
load average when it started are listed.
"""

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

SIZES = {"20k": (200, 100), "100k": (448, 224)}  # uv-sphere (segments, rings): 19,802 and 100,130 vertices


def scene_text(resolution):
    return f"""[scene]
fps = 24.0
frame_start = 1
frame_end = 1
substeps = 4

[[mesh]]
name = "ball"
primitive = "uv-sphere"
radius = 0.5
resolution = [{resolution[0]}, {resolution[1]}]

[material]
poisson_ratio = 0.45
"""


def stats(values):
    ms = np.asarray(values) * 1e3
    return {"median_ms": float(np.median(ms)), "p10_ms": float(np.percentile(ms, 10)),
            "p90_ms": float(np.percentile(ms, 90)), "min_ms": float(ms.min()), "max_ms": float(ms.max()),
            "count": int(len(ms))}


def run_once(label, resolution, moves, folder, *, cull=True):
    """One window, one drag: the raw per-move seconds (``cull=False``: drawn as an open mesh is)."""
    from warp_kelvin.io.sculpt import Sculptor

    path = Path(folder) / f"ball_{label}.toml"
    path.write_text(scene_text(resolution))
    load = os.getloadavg()[0]
    sculptor = Sculptor(path, output=Path(folder) / f"out_{label}.toml", off_screen=True)
    sculptor.surface.closed = sculptor.surface.closed and cull
    sculptor.render()
    w, h = sculptor.plotter.window_size
    sculptor.drag((w / 2, h / 2), (w / 2 + 20, h / 2 + 10), steps=4)  # warm-up: kernels loaded, buffers sized
    sculptor.session.undo()
    sculptor.latencies.clear()
    start, end = (w / 2 - 30, h / 2 - 20), (w / 2 + 50, h / 2 + 40)
    sculptor.press(*start)
    event_to_frame, cpu = [], []
    for s in np.linspace(0.0, 1.0, moves + 1)[1:]:
        x, y = (1 - s) * np.asarray(start) + s * np.asarray(end)
        began, began_cpu = time.perf_counter(), time.process_time()
        sculptor.move(x, y)
        event_to_frame.append(time.perf_counter() - began)
        cpu.append(time.process_time() - began_cpu)
    culled = bool(sculptor.actor.GetProperty().GetBackfaceCulling())
    lights = int(sculptor.plotter.renderer.GetLights().GetNumberOfItems())
    preview = sculptor.points
    began = time.perf_counter()
    sculptor.release(*end)
    release = time.perf_counter() - began
    gap = float(np.linalg.norm(sculptor.points - preview, axis=1).max() / sculptor.size)
    parts = {k: [m[k] for m in sculptor.latencies] for k in ("compute", "upload", "render")}
    sculptor.close()
    return {"vertices": int(len(sculptor.rest)), "window": [int(w), int(h)], "event_to_frame": event_to_frame,
            "cpu": cpu, "parts": parts, "release_s": release, "gap": gap, "load": load, "culled": culled,
            "lights": lights}


def summary(runs, moves):
    first = runs[0]
    pooled = {k: [t for r in runs for t in r["parts"][k]] for k in ("compute", "upload", "render")}
    return {"vertices": first["vertices"], "window": first["window"], "moves": moves, "repeats": len(runs),
            "event_to_frame": stats([t for r in runs for t in r["event_to_frame"]]),
            "run_medians_ms": [float(np.median(r["event_to_frame"]) * 1e3) for r in runs],
            "cpu_per_move": stats([t for r in runs for t in r["cpu"]]),
            "parts": {k: stats(v) for k, v in pooled.items()},
            "load_average_1min": [r["load"] for r in runs],
            "release_s": float(np.median([r["release_s"] for r in runs])),
            "preview_gap_over_bbox": float(np.median([r["gap"] for r in runs])),
            "back_faces_culled": first["culled"], "lights": first["lights"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the results here")
    parser.add_argument("--moves", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=3, help="runs of every size, in turn (default 3)")
    parser.add_argument("--no-cull", action="store_true",
                        help="draw the back faces too, as for an open mesh (the sphere is closed: culled by default)")
    args = parser.parse_args()
    import pyvista as pv

    report = {"machine": f"{platform.machine()}, {os.cpu_count()} cores (shared)",
              "renderer": pv.GPUInfo().renderer, "results": {}}
    runs = {label: [] for label in SIZES}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeat):
            for label, resolution in SIZES.items():
                r = run_once(label, resolution, args.moves, folder, cull=not args.no_cull)
                runs[label].append(r)
                print(f"{label}: median {np.median(r['event_to_frame']) * 1e3:.1f} ms "
                      f"(load {r['load']:.2f})", flush=True)
    for label in SIZES:
        r = report["results"][label] = summary(runs[label], args.moves)
        e, p, c = r["event_to_frame"], r["parts"], r["cpu_per_move"]
        print(f"{label}: {r['vertices']} vertices, move → frame median {e['median_ms']:.1f} ms "
              f"(p10 {e['p10_ms']:.1f}, p90 {e['p90_ms']:.1f}; run medians "
              f"{', '.join(f'{m:.1f}' for m in r['run_medians_ms'])}); CPU {c['median_ms']:.1f} ms; "
              f"preview field {p['compute']['median_ms']:.1f}, mesh update {p['upload']['median_ms']:.1f}, "
              f"render {p['render']['median_ms']:.1f} ms; release (commit) {r['release_s']:.2f} s; "
              f"preview gap {r['preview_gap_over_bbox']:.3g} of the bbox", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
