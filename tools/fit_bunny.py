"""Fit ≤ 8 Kelvinlets to the Stanford bunny deformed by a classic brush stroke (a family the fit does not use).

Writes benchmarks/fit_bunny_cpu_2core.json (residual, time) and gallery/fit_bunny.png (target, fit,
per-vertex error). Run from the repository root: ``python tools/fit_bunny.py``.
"""

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import warp_kelvin as wk

ROOT = Path(__file__).resolve().parent.parent


def bunny_target():
    scene = wk.Scene.from_dict({"mesh": [{"path": "warp:examples/assets/bunny.usd"}]})
    mesh = scene.meshes[0]
    rest = mesh.rest_points
    diag = float(np.linalg.norm(np.ptp(rest, axis=0)))
    top = rest[np.argmax(rest[:, 1])]
    # A smooth-falloff drag of the ears: forward and up by a tenth of the bounding-box diagonal.
    stroke = wk.ClassicGrab(center=tuple(top), radius=0.35 * diag, falloff="smooth",
                            displacement=(0.1 * diag, 0.05 * diag, 0.0))
    target = wk.integrate([stroke], rest, material=wk.Material(), steps=8)
    return mesh, rest, target, stroke


def render(mesh, rest, target, fitted, error, diag, path):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    faces = np.hstack([np.full((len(mesh.triangles), 1), 3), mesh.triangles]).ravel()
    moved = float(np.linalg.norm(target - rest, axis=1).max())
    plotter = pv.Plotter(shape=(1, 3), off_screen=True, window_size=(1536, 560), border=False)
    panels = [(target, np.linalg.norm(target - rest, axis=1), "target: classic.grab stroke", "displacement", (0, moved),
               "viridis"),
              (fitted, np.linalg.norm(fitted - rest, axis=1), "fit: 8 Kelvinlets", "displacement ", (0, moved),
               "viridis"),
              (fitted, 100 * error / diag, "per-vertex error: fit vs target", "error, % of bbox diagonal", None,
               "magma")]
    for k, (points, scalars, title, bar, clim, cmap) in enumerate(panels):
        plotter.subplot(0, k)
        surf = pv.PolyData(points, faces)
        surf.point_data[bar] = scalars
        plotter.add_mesh(surf, scalars=bar, clim=clim, cmap=cmap, smooth_shading=True,
                         scalar_bar_args={"title": bar, "vertical": False, "position_x": 0.2, "width": 0.6,
                                          "title_font_size": 16, "label_font_size": 14, "fmt": "%.3g",
                                          "n_labels": 3, "position_y": 0.04})
        plotter.add_text(title, font_size=12)
        plotter.camera_position = [(0.4, 1.2, 5.5), (-0.1, 0.8, 0.05), (0, 1, 0)]
    plotter.screenshot(str(path))
    plotter.close()


def main():
    mesh, rest, target, stroke = bunny_target()
    diag = float(np.linalg.norm(np.ptp(target, axis=0)))
    started = time.perf_counter()
    result = wk.fit(rest, target, count=8, steps=4, max_iterations=25)
    seconds = time.perf_counter() - started
    error = result.error
    report = {
        "mesh": "warp:examples/assets/bunny.usd", "vertex_count": int(len(rest)),
        "stroke": {"type": stroke.type, "radius": stroke.radius, "falloff": stroke.falloff,
                   "displacement": list(stroke.displacement), "integrator": "rk4", "steps": 8},
        "max_stroke_displacement_relative": float(np.linalg.norm(target - rest, axis=1).max() / diag),
        "fit": {"count": len(result.brushes), "types": sorted({b.type for b in result.brushes}), "steps": result.steps,
                "max_iterations": 25, "iterations": len(result.history)},
        "max_error_relative": result.max_error, "rms_error_relative": result.rms_error,
        "seconds": round(seconds, 2),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared)",
        "warp": __import__("warp").__version__,
    }
    out = ROOT / "benchmarks" / "fit_bunny_cpu_2core.json"
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    render(mesh, rest, target, result.points, error, diag, ROOT / "gallery" / "fit_bunny.png")


if __name__ == "__main__":
    main()
