"""The pyvista preview: a passive writer (same interface as ``WriterUSD``), an interactive player and
headless screenshots and movies.

Colour maps: ``displacement`` (|x − X|) or ``volume`` — the local volume ratio det ∂x/∂X of the
flow at each vertex, from central differences of six probe points per vertex carried through the
same simulation (a diverging map centred on 1).

The camera is framed on the bounds of every frame (and the markers), so nothing deformed leaves
the picture; the colour bar stands at the right edge, beside the mesh. Brush centres (red) follow
the strokes and the anchor vertices over time; pins (blue) stay where they hold.
"""

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import SceneError

if TYPE_CHECKING:
    import warp as wp
    from pxr import Usd

    from ..brushes.base import Brush, BrushBase
    from ..brushes.dynamic import DynamicBrush
    from ..scene.meshes import MeshData
    from ..scene.scene import Scene

MeshTuple = tuple[str, np.ndarray, np.ndarray, np.ndarray]  # name, rest points, face vertex counts and indices
# mesh name -> (points, volume ratio or None, the input's pose (animated input) or None: the rest pose)
FrameMeshes = dict[str, tuple[np.ndarray, np.ndarray | None, np.ndarray | None]]

QUANTITIES = ("displacement", "volume")
INSTALL_HINT = 'the preview needs pyvista: pip install "warp-kelvin[preview]"'
# Displacement: light clay at rest (the shape reads under the lights), through amber to a deep red.
DISPLACEMENT_COLOURS = ("#d3d7dd", "#f1c46a", "#e8743b", "#b8234a", "#5a0f52")
# VTK's text renderer takes "|" for a column separator (it vanishes) and its own fonts have no
# bar glyph: the titles use U+2223 (∣) in DejaVu Sans, which matplotlib (in the extra) ships.
TITLES = {"displacement": "displacement\n∣x − X∣", "volume": "volume ratio\ndet ∂x/∂X"}
BRUSH_COLOUR, PIN_COLOUR = "#d62728", "#1f4e9c"
VIEW_DIRECTIONS = {"Y": ((1.0, 0.7, 1.6), (0.0, 1.0, 0.0)), "Z": ((1.6, -1.0, 0.7), (0.0, 0.0, 1.0))}


def require_pyvista() -> ModuleType:
    """The pyvista module (EGL off-screen rendering unless a window system is chosen); ImportError
    with the install hint when the ``preview`` extra is missing."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        import pyvista as pv
    except ImportError as err:  # an optional extra
        raise ImportError(INSTALL_HINT) from err
    return pv



def font_file() -> str:
    """DejaVu Sans from matplotlib (VTK's built-in fonts lack ∂-style and bar glyphs)."""
    from matplotlib import font_manager

    return font_manager.findfont("DejaVu Sans")


def _use_font(prop: Any, size: int | None = None) -> None:
    """Render a vtkTextProperty in DejaVu Sans."""
    prop.SetFontFamily(4)  # VTK_FONT_FILE
    prop.SetFontFile(font_file())
    if size is not None:
        prop.SetFontSize(size)


def colour_map(quantity: str) -> Any:
    """The matplotlib colour map of a quantity."""
    if quantity == "volume":
        return "coolwarm"
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("kelvin_displacement", DISPLACEMENT_COLOURS)


def polydata(points: np.ndarray, counts: np.ndarray, indices: np.ndarray) -> Any:
    pv = require_pyvista()
    faces = np.empty(len(counts) + len(indices), dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pos = starts + np.arange(len(counts))
    faces[pos] = counts
    mask = np.ones(len(faces), bool)
    mask[pos] = False
    faces[mask] = indices
    return pv.PolyData(np.array(points, np.float64), faces)  # a copy: pyvista would wrap the array


class PreviewPyVista:
    """A pyvista scene fed frame by frame through the writer interface.

    Args:
        meshes: ``[(name, rest_points, face_vertex_counts, face_vertex_indices)]``.
        quantity: ``displacement`` or ``volume``.
        markers: ``{"brushes": (M, 3), "pins": (P, 3)}`` at the first frame: brush centres and pins,
            drawn as red and blue dots (``log_markers`` moves the brush centres).
        window_size: (width, height) in pixels.
        off_screen: render without a window (screenshots, movies, tests).
        volume_range: the volume map spans 1 ± this.
        up_axis: ``Y`` or ``Z``, for the camera.
        bounds: (2, 3) lower and upper corners of every frame's points (default: the rest pose);
            the camera is framed on it.
        view: the camera direction (from the focal point), default an isometric-like view.
        scalar_bar: draw the colour bar.
    """

    def __init__(self, meshes: Sequence[MeshTuple], *, quantity: str = "displacement",
                 markers: Mapping[str, np.ndarray] | None = None, window_size: Sequence[int] = (960, 720),
                 off_screen: bool = False, volume_range: float = 0.1, up_axis: str = "Y",
                 bounds: np.ndarray | None = None, view: Sequence[float] | None = None,
                 scalar_bar: bool = True) -> None:
        pv = require_pyvista()
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be one of {', '.join(QUANTITIES)}, not {quantity!r}")
        self.quantity = quantity
        self.plotter = pv.Plotter(off_screen=off_screen, window_size=list(window_size))
        self.plotter.set_background("white", top="#e3e8ef")
        self.plotter.enable_lightkit()
        self.meshes: dict[str, Any] = {}
        self.actors: dict[str, Any] = {}
        self.rest: dict[str, np.ndarray] = {}
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for name, rest, counts, indices in meshes:
            rest = np.asarray(rest, np.float64)
            lo, hi = np.minimum(lo, rest.min(axis=0)), np.maximum(hi, rest.max(axis=0))
            ghost = polydata(rest, counts, indices)
            self.plotter.add_mesh(ghost, style="wireframe", color="gray", opacity=0.06)
            live = polydata(rest, counts, indices)
            live.point_data[quantity] = np.ones(len(rest)) if quantity == "volume" else np.zeros(len(rest))
            clim = (1.0 - volume_range, 1.0 + volume_range) if quantity == "volume" else (0.0, 1e-12)
            self.actors[name] = self.plotter.add_mesh(live, scalars=quantity, cmap=colour_map(quantity), clim=clim,
                                                      smooth_shading=True, show_scalar_bar=False,
                                                      specular=0.2, ambient=0.15)
            self.meshes[name] = live
            self.rest[name] = rest
        self.bounds = np.array([lo, hi]) if bounds is None else np.asarray(bounds, np.float64)
        self._clim_max = 1e-12
        self._range_fixed = False
        self.scalar_bar: Any = None
        if scalar_bar and self.actors:
            self.scalar_bar = self.plotter.add_scalar_bar(
                TITLES[quantity], mapper=next(iter(self.actors.values())).mapper, vertical=True, color="black",
                position_x=0.84, position_y=0.22, width=0.04, height=0.56, n_labels=5, fmt="%.3g")
            self.scalar_bar.UnconstrainedFontSizeOn()  # sizes in points, not stretched to the bar
            _use_font(self.scalar_bar.GetTitleTextProperty(), 15)
            _use_font(self.scalar_bar.GetLabelTextProperty(), 13)
            self.scalar_bar.GetTitleTextProperty().SetJustificationToCentered()
            self.scalar_bar.SetVerticalTitleSeparation(10)
        self.marker_points: dict[str, Any] = {}
        for kind, colour, size in (("brushes", BRUSH_COLOUR, 14), ("pins", PIN_COLOUR, 9)):
            pts = np.asarray((markers or {}).get(kind, np.zeros((0, 3))), np.float64).reshape(-1, 3)
            if len(pts):
                cloud = pv.PolyData(pts.copy())
                self.plotter.add_points(cloud, color=colour, point_size=size, render_points_as_spheres=True)
                self.marker_points[kind] = cloud
        self.frame_camera(view=view, up_axis=up_axis)
        self.text = self.plotter.add_text("", position="upper_left", font_size=10, color="black", font_file=font_file())

    def frame_camera(self, *, view: Sequence[float] | None = None, up_axis: str = "Y") -> None:
        """Point the camera along ``view`` at the centre of ``self.bounds`` and fit them in the
        part of the window left of the colour bar."""
        default, up = VIEW_DIRECTIONS["Z" if up_axis == "Z" else "Y"]
        direction = np.asarray(view if view is not None else default, np.float64)
        centre = self.bounds.mean(axis=0)
        camera = self.plotter.camera
        camera.focal_point = tuple(centre)
        camera.position = tuple(centre + direction / np.linalg.norm(direction))
        camera.up = up
        lo, hi = self.bounds
        self.plotter.reset_camera(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]))
        if self.scalar_bar is not None:
            camera.SetWindowCenter(0.1, 0.0)  # the picture's centre moves left of the colour bar
            camera.zoom(0.95)

    # -- writer interface --------------------------------------------------------------------------

    def begin_frame(self, frame: int, time: float) -> None:
        self.text.SetText(2, f"frame {frame}   t = {time:.3f} s")

    def log_mesh(self, mesh: "MeshData | str", points: np.ndarray, *, velocities: np.ndarray | None = None,
                 volume: np.ndarray | None = None, reference: np.ndarray | None = None) -> None:
        """Update one mesh (a ``MeshData`` or its name): (n, 3) points; ``volume`` (n,) det ∂x/∂X when
        the quantity is volume; ``reference`` the input's pose this frame (animated input: the colours
        show the brushes' displacement from it; default the rest pose); ``velocities`` are not drawn."""
        name = mesh if isinstance(mesh, str) else mesh.name
        live = self.meshes[name]
        live.points[:] = points
        if self.quantity == "displacement":
            d = np.linalg.norm(points - (self.rest[name] if reference is None else reference), axis=1)
            live.point_data["displacement"] = d
            if not self._range_fixed:  # a running maximum until the range is fixed
                self._clim_max = max(self._clim_max, float(d.max()))
                for actor in self.actors.values():
                    actor.mapper.scalar_range = (0.0, self._clim_max)
        elif volume is not None:
            live.point_data["volume"] = volume
        live.Modified()

    def log_markers(self, brushes: np.ndarray) -> None:
        """Move the brush-centre markers: (M, 3), in the order given at construction."""
        cloud = self.marker_points.get("brushes")
        if cloud is not None and len(brushes) == cloud.n_points:
            cloud.points[:] = np.asarray(brushes, np.float64)
            cloud.Modified()

    def set_colour_range(self, high: float) -> None:
        """Fix the displacement colour range to [0, high] (the largest |x − X| of the frames shown)."""
        self._clim_max = max(float(high), 1e-12)
        self._range_fixed = True
        for actor in self.actors.values():
            actor.mapper.scalar_range = (0.0, self._clim_max)

    def end_frame(self) -> None:
        self.plotter.render()

    def close(self) -> None:
        self.plotter.close()

    def screenshot(self, path: str | Path) -> np.ndarray:
        return self.plotter.screenshot(str(path), return_img=True)


# -- frame sources ---------------------------------------------------------------------------------------


def _extent(source: "SceneFrames | USDFrames", quantity: str) -> tuple[np.ndarray, float]:
    """((2, 3) bounds of every frame's points and markers, largest |x − X|) over all frames of a source."""
    rest = {name: np.asarray(r, np.float64) for name, r, _, _ in source.meshes()}
    lo, hi, high = np.full(3, np.inf), np.full(3, -np.inf), 0.0
    for frame in source.frames:
        _, meshes = source.get(frame)
        markers = source.markers(frame)
        for name, (points, _, reference) in meshes.items():
            lo, hi = np.minimum(lo, points.min(axis=0)), np.maximum(hi, points.max(axis=0))
            base = rest[name] if reference is None else reference
            high = max(high, float(np.linalg.norm(points - base, axis=1).max()))
        for pts in markers.values():
            if len(pts):
                lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
    return np.array([lo, hi]), high


class SceneFrames:
    """Frames of a scene, simulated on demand (and kept, so the slider can scrub back).

    With ``probes`` each vertex carries six neighbours at ±h along the axes through the same
    simulation, for the volume ratio det ∂x/∂X by central differences.
    """

    def __init__(self, scene: "Scene", *, device: "str | wp.Device | None" = None, probes: bool = False) -> None:
        from ..scene.timeline import Run

        self.scene = scene
        self.frames = list(scene.frames)
        self.fps = float(scene.settings.fps)
        n = scene.vertex_count
        self.h = 1e-3 * max(1e-9, float(np.ptp(scene.rest_points(), axis=0).max())) if probes else None
        run = Run(scene, device=device, probe_spacing=self.h)
        self._run = run
        self._iter = iter(run)
        self._cache: dict[int, tuple[float, FrameMeshes]] = {}
        self._points: dict[int, np.ndarray] = {}
        self._n = n
        self._pins = self._pin_markers()

    @property
    def up_axis(self) -> str:
        return self.scene.settings.up_axis

    def meshes(self) -> list[MeshTuple]:
        return [(m.name, m.rest_points, m.face_vertex_counts, m.face_vertex_indices) for m in self.scene.meshes]

    def _pin_markers(self) -> np.ndarray:
        rest = self.scene.rest_points()
        pts = []
        for i, b in enumerate(self.scene.brushes):
            pins = list(getattr(b, "pins", None) or ())
            if not pins and self.scene.pin_regions and i in self.scene.pin_regions:
                pins = list(rest[self.scene.pin_regions[i]])
            pts += pins
        return np.array(pts, np.float64).reshape(-1, 3)

    def _anchor_vertex(self, brush: "BrushBase") -> int:
        assert brush.anchor is not None
        return self.scene.vertex_slices[brush.anchor.mesh].start + brush.anchor.vertex

    def _brush_centre(self, brush: "Brush | DynamicBrush", frame: int, t: float) -> np.ndarray | None:
        """Where a brush acts at ``frame`` (time t): its stroke centre, or its anchor vertex (a dynamic
        brush's anchor is fixed where the vertex was at its start)."""
        if brush.anchor is not None:
            vertex = self._anchor_vertex(brush)
            if brush.dynamic and t > brush.start:  # frames up to ``frame`` are cached by now
                at_start = [f for f in self.frames if f <= frame and self.get(f)[0] <= brush.start]
                return self._points[at_start[-1] if at_start else self.frames[0]][vertex]
            self.get(frame)
            return self._points[frame][vertex]
        try:
            return brush.center_at(t)
        except (AttributeError, TypeError, ValueError):
            return None if brush.center is None else np.asarray(brush.center, np.float64)

    def markers(self, frame: int) -> dict[str, np.ndarray]:
        """{"brushes": (M, 3) centres at ``frame``, "pins": (P, 3)}."""
        t, _ = self.get(frame)
        centres = [self._brush_centre(b, frame, t) for b in self.scene.brushes]
        brushes = np.array([c for c in centres if c is not None], np.float64).reshape(-1, 3)
        posing = self._run.posing
        if posing is None:
            return {"brushes": brushes, "pins": self._pins}
        return {"brushes": posing.carry(frame, brushes), "pins": posing.carry(frame, self._pins)}  # ride along

    def get(self, frame: int) -> tuple[float, FrameMeshes]:
        """(time, {mesh name: (points, volume or None)}) at ``frame`` (simulating up to it if needed)."""
        while frame not in self._cache:
            f, t, state = next(self._iter)
            points = state.numpy().reshape(-1, 3).astype(np.float64)
            self._points[f] = points[: self._n]
            self._cache[f] = (t, self._split(points, self._run.input_pose(f)))
        return self._cache[frame]

    def _split(self, points: np.ndarray, pose: np.ndarray | None) -> FrameMeshes:
        out: FrameMeshes = {}
        volume = self._run.volume_ratios(points) if self.h is not None else None
        for name, s in self.scene.vertex_slices.items():
            out[name] = (points[s], None if volume is None else volume[s], None if pose is None else pose[s])
        return out


def open_usd(path: str | Path) -> "Usd.Stage":
    """A USD stage; SceneError naming the file (and pxr's reason) for a corrupt or foreign one."""
    from pxr import Usd

    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as err:  # pxr.Tf.ErrorException carries the parser's message
        reasons = re.findall(r": '([^']*)'", str(err))
        raise SceneError(f"cannot open USD file ({reasons[0] if reasons else 'not a USD file'})",
                         file=str(path)) from None
    if stage is None:
        raise SceneError("cannot open USD file", file=str(path))
    return stage


class USDFrames:
    """Frames of a baked USD file (every UsdGeomMesh, points at each time code)."""

    def __init__(self, path: str | Path) -> None:
        from pxr import UsdGeom

        self.path = Path(path)
        self.stage = open_usd(path)
        self.prims = [UsdGeom.Mesh(p) for p in self.stage.Traverse() if p.IsA(UsdGeom.Mesh)]
        self.counts: dict[str, int] = {}  # points of each mesh at the first frame (meshes())
        if not self.prims:
            raise SceneError("the USD file holds no UsdGeomMesh", file=str(path))
        self.frames = list(range(int(self.stage.GetStartTimeCode()), int(self.stage.GetEndTimeCode()) + 1))
        self.time_codes_per_second = self.stage.GetTimeCodesPerSecond()
        self.fps = self.stage.GetFramesPerSecond()
        self.up_axis = UsdGeom.GetStageUpAxis(self.stage)

    def meshes(self) -> list[MeshTuple]:
        """Each mesh's name, first-frame points and faces, refused (SceneError) where the faces would
        index outside the points: the renderer reads them unchecked."""
        from ..scene.meshes import check_topology

        out = []
        for m in self.prims:
            where = f"{self.path}:{m.GetPath()}"
            try:
                rest = np.asarray(m.GetPointsAttr().Get(self.frames[0]), np.float64).reshape(-1, 3)
                counts = np.asarray(m.GetFaceVertexCountsAttr().Get(), np.int64).reshape(-1)
                indices = np.asarray(m.GetFaceVertexIndicesAttr().Get(), np.int64).reshape(-1)
            except (TypeError, ValueError, OverflowError):
                raise SceneError("a mesh's points or faces are not arrays of their types", file=str(self.path),
                                 value=where) from None
            check_topology(len(rest), counts, indices, key="mesh", where=where)
            self.counts[m.GetPrim().GetName()] = len(rest)
            out.append((m.GetPrim().GetName(), rest, counts.astype(np.int32), indices.astype(np.int32)))
        return out

    def markers(self, frame: int) -> dict[str, np.ndarray]:
        return {"brushes": np.zeros((0, 3)), "pins": np.zeros((0, 3))}

    def get(self, frame: int) -> tuple[float, FrameMeshes]:
        t = (frame - self.frames[0]) / self.time_codes_per_second
        out: FrameMeshes = {}
        for m in self.prims:
            name = m.GetPrim().GetName()
            points = np.asarray(m.GetPointsAttr().Get(frame), np.float64)
            if points.size != 3 * self.counts.get(name, points.size // 3):
                raise SceneError(f"mesh {name!r} has {points.size // 3} points at time code {frame}, "
                                 f"{self.counts[name]} at the first frame", file=str(self.path))
            out[name] = (points.reshape(-1, 3), None, None)
        return t, out


# -- the player -------------------------------------------------------------------------------------------


class Player:
    """Drives a PreviewPyVista from a frame source: show a frame, play/pause, step, scrub.

    Every frame is read (or simulated) first, so the camera is framed on all of them and the
    displacement colours mean the same in every frame.
    """

    def __init__(self, source: "SceneFrames | USDFrames", *, quantity: str = "displacement",
                 window_size: Sequence[int] = (960, 720), off_screen: bool = False,
                 view: Sequence[float] | None = None, scalar_bar: bool = True) -> None:
        self.source = source
        bounds, high = _extent(source, quantity)
        self.view = PreviewPyVista(source.meshes(), quantity=quantity, markers=source.markers(source.frames[0]),
                                   window_size=window_size, off_screen=off_screen, up_axis=source.up_axis,
                                   bounds=bounds, view=view, scalar_bar=scalar_bar)
        if quantity == "displacement":
            self.view.set_colour_range(high)
        self.index = 0
        self.playing = False
        self.slider: Any = None

    def show_frame(self, frame: int) -> None:
        t, meshes = self.source.get(frame)
        self.index = self.source.frames.index(frame)
        self.view.begin_frame(frame, t)
        for name, (points, volume, reference) in meshes.items():
            self.view.log_mesh(name, points, volume=volume, reference=reference)
        self.view.log_markers(self.source.markers(frame)["brushes"])
        self.view.end_frame()

    def step(self, delta: int) -> None:
        frames = self.source.frames
        self.show_frame(frames[(self.index + delta) % len(frames)])
        if self.slider is not None:
            self.slider.GetRepresentation().SetValue(frames[self.index])

    def toggle(self) -> None:
        self.playing = not self.playing

    def _tick(self, *_: object) -> None:
        if self.playing:
            self.step(1)

    def bind(self) -> "Player":
        """Keys (space: play/pause, Right/Left: step) and a frame slider; a timer drives playback."""
        pl = self.view.plotter
        frames = self.source.frames
        pl.add_key_event("space", self.toggle)
        pl.add_key_event("Right", lambda: self.step(1))
        pl.add_key_event("Left", lambda: self.step(-1))
        self.slider = pl.add_slider_widget(lambda v: self.show_frame(int(round(v))), [frames[0], frames[-1]],
                                           value=frames[0], title="frame", fmt="%.0f", pointa=(0.25, 0.08),
                                           pointb=(0.75, 0.08), color="black")
        return self

    def interact(self, fps: float | None = None) -> None:
        """Play in a window at ``fps`` (default: the source's)."""
        pl = self.view.plotter
        pl.show(interactive_update=True, auto_close=False)
        pl.add_timer_event(max_steps=10**9, duration=int(1000 / (fps or self.source.fps)), callback=self._tick)
        pl.show()

    def screenshot(self, path: str | Path, frame: int) -> np.ndarray:
        self.show_frame(frame)
        return self.view.screenshot(path)

    def movie(self, path: str | Path) -> None:

        """Every frame into a GIF or an MP4 that plays at the source's fps (a GIF stores frame
        durations in hundredths of a second: 24 fps is written as 0.04 s a frame)."""
        pl = self.view.plotter
        if str(path).lower().endswith(".gif"):
            pl.open_gif(str(path), fps=self.source.fps)
        else:
            # frames as rendered (ffmpeg's default pads them to multiples of 16 pixels; yuv420p needs even sizes)
            pl.open_movie(str(path), framerate=self.source.fps, macro_block_size=2)
        for frame in self.source.frames:
            self.show_frame(frame)
            pl.write_frame()
        pl.close()
