"""``warp-kelvin figures OUTDIR``: the README's pictures (pyvista, off-screen) and plots (matplotlib)."""

import math
from collections.abc import Callable, Collection
from pathlib import Path
from types import ModuleType
from typing import Any, cast

import numpy as np

from ..brushes import KelvinletTwist
from ..material import Material
from ..scene.meshes import enclosed_volume
from ..sim.simulator import integrate


def _render(scene_dict: dict[str, Any], *, quantity: str = "displacement", frame: int | None = None,
            size: tuple[int, int] = (640, 480), view: tuple[float, float, float] | None = None) -> np.ndarray:
    """One frame off-screen; the camera looks along ``view`` and is framed on every frame's bounds."""
    from ..io.preview import Player, SceneFrames
    from ..scene.scene import Scene

    scene = Scene.from_dict(scene_dict)
    source = SceneFrames(scene, probes=quantity == "volume")
    player = Player(source, quantity=quantity, window_size=size, off_screen=True, view=view)
    player.view.plotter.set_background("white")  # plain: smaller files than the preview's gradient
    player.show_frame(source.frames[-1] if frame is None else frame)
    player.view.text.SetText(2, "")
    image = player.view.plotter.screenshot(return_img=True)
    player.view.close()
    return image


def _save(path: Path, image: np.ndarray) -> None:
    import imageio.v3 as iio

    iio.imwrite(path, image, optimize=True)


def _label(image: np.ndarray, text: str) -> np.ndarray:
    """Burn a caption into the top of an image (matplotlib text, no extra dependency)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    h, w = image.shape[:2]
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    fig.figimage(image, 0, 0)
    fig.text(0.5, 0.95, text, ha="center", va="top", fontsize=13)
    canvas = cast(FigureCanvasAgg, fig.canvas)  # the Agg backend, chosen above
    canvas.draw()
    out = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return out


def _sheet(name: str, resolution: int = 48) -> dict[str, Any]:
    return {"name": name, "primitive": "plane", "size": [1.0, 1.0], "resolution": [resolution, resolution]}


def grab_comparison(out: Path) -> None:
    """Classic grab vs regularized Kelvinlet vs tri-scale Kelvinlet, same drag, same sheet."""
    drag = {"center": [0.0, 0.0, 0.0], "radius": 0.3, "displacement": [0.0, 0.35, 0.0], "duration": 1.0}
    panels = [("classic.grab (smooth falloff)", {"type": "classic.grab", **drag}),
              ("kelvinlet.grab", {"type": "kelvinlet.grab", **drag}),
              ("kelvinlet.grab, tri-scale", {"type": "kelvinlet.grab", "scales": 3, "scale_ratio": 1.6, **drag})]
    images = []
    for caption, brush in panels:
        d = {"scene": {"fps": 24.0, "frame_end": 25, "substeps": 2}, "mesh": [_sheet("sheet")],
             "material": {"poisson_ratio": 0.45}, "brush": [brush]}
        images.append(_label(_render(d, size=(480, 400), view=(1.6, 0.8, 1.6)), caption))
    _save(out / "grab_comparison.png", np.hstack(images))


def twist_volume(out: Path) -> None:
    """The local volume ratio of the same 45°-per-step twist, explicit Euler vs RK4 (one step a frame)."""
    twist = {"type": "kelvinlet.twist", "center": [0.0, 0.0, 0.0], "radius": 0.25, "axis": [1.0, 0.0, 0.0],
             "angle": math.pi / 2, "duration": 2 / 24}
    images = []
    for integrator in ("euler", "rk4"):
        d = {"scene": {"fps": 24.0, "frame_end": 3, "substeps": 1, "integrator": integrator, "precision": "float64"},
             "mesh": [{"name": "bar", "primitive": "box", "size": [1.6, 0.3, 0.3], "resolution": [48, 8, 8]}],
             "material": {"poisson_ratio": 0.5}, "brush": [twist]}
        image = _render(d, quantity="volume", size=(560, 400), view=(1.3, 0.9, 1.5))
        images.append(_label(image, f"{integrator}: det ∂x/∂X (1 = volume kept)"))
    _save(out / "twist_volume.png", np.hstack(images))


def _exact_twist(pts: np.ndarray, center: np.ndarray, eps: float, angle: float) -> np.ndarray:
    """Exact flow of a calibrated single-scale twist about x (MATH.md §1.2, §4)."""
    r = pts - center
    re = np.sqrt((r * r).sum(1) + eps * eps)
    phi = angle * 0.4 * (eps**3 / re**3 + 1.5 * eps**5 / re**5)
    c, s = np.cos(phi), np.sin(phi)
    return center + np.stack([r[:, 0], c * r[:, 1] - s * r[:, 2], s * r[:, 1] + c * r[:, 2]], axis=1)


def _plt() -> ModuleType:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def convergence(out: Path) -> None:
    """Error vs step size on the exact twist flow: Euler slope 1, RK4 slope 4 (log-log)."""
    plt = _plt()
    material = Material(poisson_ratio=0.4)
    center, eps, angle = np.zeros(3), 0.5, 1.5
    brush = KelvinletTwist(center=(0, 0, 0), radius=eps, axis=(1, 0, 0), angle=angle)
    pts = np.random.default_rng(8).normal(scale=0.3, size=(40, 3))
    exact = _exact_twist(pts, center, eps, angle)
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    for integrator, steps, style in (("euler", [4, 8, 16, 32, 64, 128, 256], "o-"),
                                     ("implicit-euler", [4, 8, 16, 32, 64, 128, 256], "s--"),
                                     ("rk4", [2, 4, 8, 16, 32, 64], "^-")):
        errors = [np.abs(integrate(brush, pts, material=material, steps=n, integrator=integrator) - exact).max()
                  for n in steps]
        h = 1.0 / np.array(steps)
        slope = np.polyfit(np.log(h[-4:]), np.log(errors[-4:]), 1)[0]
        ax.loglog(h, errors, style, label=f"{integrator} (slope {slope:.2f})")
    ax.set_xlabel("step size h (s)")
    ax.set_ylabel("max position error")
    ax.set_title("Convergence on the exact twist flow")
    ax.grid(visible=True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "convergence.png")
    plt.close(fig)


def volume_drift(out: Path) -> None:
    """Enclosed volume of a closed sphere over a drag: classic grab vs Kelvinlet grab at ν = ½.

    The drag and the mesh are the accuracy table's (tests/test_vector_fields.py): classic.grab ends
    at +4.0 % (it pushes the cap out), the Kelvinlet and the vector field keep the volume."""
    from ..scene.scene import Scene
    from ..scene.timeline import Run

    plt = _plt()
    drag = {"center": [0.0, 0.45, 0.0], "radius": 0.35, "displacement": [0.0, 0.25, 0.1], "duration": 1.0}
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    for label, brush in (("classic.grab", {"type": "classic.grab", **drag}),
                         ("kelvinlet.grab, ν = 0.5", {"type": "kelvinlet.grab", **drag}),
                         ("field.translate", {"type": "field.translate", "inner_radius": 0.1, "outer_radius": 0.35,
                                              **{k: v for k, v in drag.items() if k != "radius"}})):
        d = {"scene": {"fps": 24.0, "frame_end": 31, "substeps": 4, "precision": "float64"},
             "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 6}],
             "material": {"poisson_ratio": 0.5}, "brush": [brush]}
        scene = Scene.from_dict(d)
        tri = scene.meshes[0].triangles
        v0 = enclosed_volume(scene.rest_points(), tri)
        times, drift = [], []
        for _, t, state in Run(scene):
            times.append(t)
            drift.append(enclosed_volume(state.numpy().reshape(-1, 3), tri) / v0 - 1)
        ax.plot(times, 100 * np.array(drift), label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("enclosed volume change (%)")
    ax.set_title("Volume over a drag (icosphere, 40,962 vertices, RK4)")
    ax.grid(visible=True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "volume_drift.png")
    plt.close(fig)


def dynamic_wave(out: Path) -> None:
    """Frames of the poke wave (a dynamic Kelvinlet impulse) running along a bar, with a colour legend."""
    from ..io.preview import Player, SceneFrames, colour_map
    from ..scene.scene import Scene

    d = {"scene": {"fps": 48.0, "frame_end": 61, "substeps": 2},
         "mesh": [{"name": "bar", "primitive": "box", "size": [3.0, 0.25, 0.25], "resolution": [90, 6, 6]}],
         "material": {"shear_modulus": 1.0, "poisson_ratio": 0.4, "density": 1.0},
         "brush": [{"type": "dynamic.grab", "center": [-1.4, 0.0, 0.0], "radius": 0.25, "displacement": [0, 0.2, 0],
                    "profile": "impulse", "evaluation": "rest", "start": 0.1}]}
    source = SceneFrames(Scene.from_dict(d))
    player = Player(source, window_size=(960, 176), off_screen=True, scalar_bar=False)
    player.view.plotter.set_background("white")
    player.view.plotter.camera_position = [(0, 0.35, 1.75), (0, 0, 0), (0, 1, 0)]
    player.view.set_colour_range(0.12)
    rows, times = [], []
    for frame in (11, 21, 37, 61):
        player.show_frame(frame)
        player.view.text.SetText(2, "")
        player.view.plotter.render()
        rows.append(player.view.plotter.screenshot(return_img=True))
        times.append(source.get(frame)[0])
    player.view.close()
    plt = _plt()
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig = plt.figure(figsize=(9.6, 8.0), dpi=100)  # four 960 × 176 rows (0.22 of the height each), then the legend
    for k, (image, t) in enumerate(zip(rows, times)):
        ax = fig.add_axes((0.0, 1.0 - 0.22 * (k + 1), 1.0, 0.22))
        ax.imshow(image)
        ax.set_axis_off()
        ax.text(0.01, 0.92, f"t = {t:.3f} s (impulse at 0.1 s)", transform=ax.transAxes, va="top", fontsize=11)
    bar = fig.add_axes((0.25, 0.07, 0.5, 0.03))
    fig.colorbar(ScalarMappable(Normalize(0.0, 0.12), colour_map("displacement")), cax=bar, orientation="horizontal",
                 label="displacement |x − X| (scene units)", extend="max")
    fig.savefig(out / "dynamic_wave.png")
    plt.close(fig)


FIGURES: dict[str, Callable[[Path], None]] = {
    "grab_comparison": grab_comparison, "twist_volume": twist_volume, "convergence": convergence,
    "volume_drift": volume_drift, "dynamic_wave": dynamic_wave}


def make_all(outdir: str | Path, *, only: Collection[str] | None = None,
             out: Callable[[str], object] = print) -> None:
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    for name, make in FIGURES.items():
        if only and name not in only:
            continue
        make(outdir)
        path = outdir / f"{name}.png"
        out(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB)")
