"""Sculpting in the pyvista window: pick a surface point, drag, and the stroke is recorded into a scene.

``Sculptor`` owns the window and a :class:`~warp_kelvin.io.sculpt_session.SculptSession`. Its
interactor style handles the mouse and the keys: a left drag that starts on the surface is a stroke
of the current brush (shown live as the stroke's generator added to the committed shape); on
release the stroke is committed by simulating it exactly as a bake would; a left drag off the
surface turns the camera. The scripted methods (``press``, ``move``, ``release``, ``key``,
``wheel``) send the same VTK events a mouse and a keyboard send, through the same interactor.
"""

import copy
import time
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ..errors import BrushError, SceneError
from .preview import VIEW_DIRECTIONS, colour_map, font_file, polydata, require_pyvista
from .sculpt_session import SculptSession

# (label, brush type); the number keys 1–8 choose them in this order, Tab cycles.
BRUSHES = (
    ("grab", "kelvinlet.grab"),
    ("twist", "kelvinlet.twist"),
    ("scale", "kelvinlet.scale"),
    ("pinch", "kelvinlet.pinch"),
    ("classic grab", "classic.grab"),
    ("field translate", "field.translate"),
    ("field rotate", "field.rotate"),
    ("dynamic grab", "dynamic.grab"),
)
KEYS = (
    ("left drag on the surface", "apply the current brush (drag: grab; sideways: twist/rotate; up/down: scale; "
                                 "along the pinch direction: pinch)"),
    ("left drag off the surface", "turn the camera (middle drag: pan; wheel: zoom)"),
    ("1 … 8, Tab", "brush: " + ", ".join(f"{i + 1} {label}" for i, (label, _) in enumerate(BRUSHES))),
    ("m", "number of scales of the Kelvinlet brushes (1, 2, 3)"),
    ("[ and ], Ctrl + wheel", "radius ÷ or × 1.15"),
    ("p", "pin mode on/off: a left click adds a pin (or removes the one under the cursor)"),
    ("c", "clear the pins"),
    ("u or Ctrl+Z", "undo the last stroke"),
    ("y or Ctrl+Y", "redo"),
    ("s", "save the scene (every stroke a [[brush]] event)"),
    ("r", "reset the camera"),
    ("q", "close the window"),
)
MIN_DRAG_PIXELS = 2.0
RING_COLOUR, PIN_COLOUR = "#1f77b4", "#1f4e9c"


class Sculptor:
    """The sculpting window.

    Args:
        source: a scene file (TOML; sculpting starts from its last frame) or a mesh file.
        output: where ``s`` saves the scene (default: ``<source stem>_sculpted.toml`` in the current folder).
        window_size: (width, height) in pixels.
        off_screen: render without a window (scripted sessions, tests).
        stroke_frames: frames each stroke lasts in the saved scene.
        radius: the starting brush radius (default: 12 % of the largest side of the bounding box).
    """

    def __init__(self, source: str | Path, *, output: str | Path | None = None,
                 window_size: Sequence[int] = (800, 600), off_screen: bool = False, stroke_frames: int = 6,
                 radius: float | None = None) -> None:
        pv = require_pyvista()
        self.session = SculptSession(source, stroke_frames=stroke_frames)
        self.output = Path(output) if output is not None else Path.cwd() / f"{Path(source).stem}_sculpted.toml"
        self.rest = self.session.rest
        self.size = float(np.ptp(self.rest, axis=0).max()) or 1.0
        self.radius = float(radius) if radius is not None else 0.12 * self.size
        self.brush_index, self.scales, self.pin_mode = 0, 1, False
        self.message = ""
        self.latencies: list[dict[str, float]] = []  # per stroke move: {"compute", "upload", "render"} seconds
        self._stroke: dict[str, Any] | None = None
        theme = copy.deepcopy(pv.global_theme)
        theme.multi_samples = 1  # MSAA costs 3× the frame time in a software renderer
        self.plotter = pv.Plotter(off_screen=off_screen, window_size=list(window_size), theme=theme)
        self.plotter.set_background("white", top="#e3e8ef")
        self._build_mesh(pv)
        self._build_overlays(pv)
        self._frame_camera()
        self._install_style()
        self._update_status()

    # -- scene objects ------------------------------------------------------------------------------

    def _build_mesh(self, pv: ModuleType) -> None:
        import vtk

        counts: list[np.ndarray] = []
        indices: list[np.ndarray] = []
        offset = 0
        for m in self.session.scene.meshes:
            counts.append(np.asarray(m.face_vertex_counts))
            indices.append(np.asarray(m.face_vertex_indices) + offset)
            offset += m.vertex_count
        self.mesh = polydata(self.session.points, np.concatenate(counts), np.concatenate(indices))
        self.mesh.point_data["displacement"] = np.linalg.norm(self.session.points - self.rest, axis=1)
        self.mesh.set_active_scalars("displacement")
        self._normals = vtk.vtkPolyDataNormals()  # smooth shading: point normals recomputed each frame
        self._normals.SetInputData(self.mesh)
        for off in (self._normals.SplittingOff, self._normals.ConsistencyOff, self._normals.ComputeCellNormalsOff,
                    self._normals.AutoOrientNormalsOff):
            off()
        self._normals.Update()
        self.display = pv.wrap(self._normals.GetOutput())
        self._clim = max(float(self.mesh.point_data["displacement"].max()), 1e-3 * self.size)
        self.actor = self.plotter.add_mesh(self.display, scalars="displacement", cmap=colour_map("displacement"),
                                           clim=(0.0, self._clim), show_scalar_bar=False, specular=0.2,
                                           ambient=0.15, smooth_shading=False)
        self.actor.prop.interpolation = "gouraud"
        self.locator = vtk.vtkStaticCellLocator()
        self.picker = vtk.vtkCellPicker()
        self.picker.SetTolerance(0.0)
        self.picker.PickFromListOn()
        self.picker.AddPickList(self.actor)
        self.picker.AddLocator(self.locator)
        self._rebuild_locator()

    def _build_overlays(self, pv: ModuleType) -> None:
        self.ring = pv.PolyData(np.zeros((65, 3)), lines=np.concatenate([[65], np.arange(65)]))
        self.ring_actor = self.plotter.add_mesh(self.ring, color=RING_COLOUR, line_width=2, pickable=False)
        self.ring_actor.visibility = False
        self.pin_cloud = pv.PolyData(np.zeros((1, 3)))
        self.pin_actor = self.plotter.add_points(self.pin_cloud, color=PIN_COLOUR, point_size=10,
                                                 render_points_as_spheres=True, pickable=False)
        self.pin_actor.visibility = False
        font = font_file()
        self.status = self.plotter.add_text("", position=(10, window_height(self) - 62), font_size=9,
                                            color="black", font_file=font)
        self.help = self.plotter.add_text("1–8 brush · m scales · [ ] radius · p pins · u/y undo/redo · s save",
                                          position=(10, 8), font_size=7, color="#333333", font_file=font)

    def _frame_camera(self) -> None:
        direction, up = VIEW_DIRECTIONS["Z" if self.session.scene.settings.up_axis == "Z" else "Y"]
        lo, hi = self.rest.min(axis=0), self.rest.max(axis=0)
        centre = 0.5 * (lo + hi)
        camera = self.plotter.camera
        camera.focal_point = tuple(centre)
        camera.position = tuple(centre + np.asarray(direction) / np.linalg.norm(direction))
        camera.up = up
        self.plotter.reset_camera(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]))

    def _rebuild_locator(self) -> None:
        self.locator.SetDataSet(self.display)
        self.locator.BuildLocator()

    # -- the interactor style: the mouse and the keys --------------------------------------------------

    def _install_style(self) -> None:
        import vtk

        self.style = vtk.vtkInteractorStyleTrackballCamera()
        for event, handler in (("LeftButtonPressEvent", self._on_press), ("LeftButtonReleaseEvent", self._on_release),
                               ("MouseMoveEvent", self._on_move), ("MouseWheelForwardEvent", self._on_wheel),
                               ("MouseWheelBackwardEvent", self._on_wheel), ("KeyPressEvent", self._on_key),
                               ("CharEvent", lambda *_: None)):  # no VTK default keys (w, e, 3, …)
            self.style.AddObserver(event, handler)
        self.iren = self.plotter.iren.interactor
        self.plotter.iren.clear_key_event_callbacks()
        self.iren.SetInteractorStyle(self.style)
        self.style.SetCurrentRenderer(self.plotter.renderer)

    def _position(self) -> tuple[int, int]:
        return self.iren.GetEventPosition()

    def _pick(self, x: float, y: float) -> np.ndarray | None:
        """The surface point (3,) under display pixel (x, y), or None."""
        if not self.picker.Pick(x, y, 0.0, self.plotter.renderer):
            return None
        return np.array(self.picker.GetPickPosition(), np.float64)

    def _on_press(self, *_: object) -> None:
        x, y = self._position()
        hit = self._pick(x, y)
        if hit is None:
            self.style.OnLeftButtonDown()
            return
        if self.pin_mode:
            added = self.session.toggle_pin(hit, tolerance=0.25 * self.radius)
            self.message = "pin added" if added else "pin removed"
            self._show_pins()
            self._update_status()
            self.render()
            return
        renderer = self.plotter.renderer
        renderer.SetWorldPoint(*hit, 1.0)
        renderer.WorldToDisplay()
        depth = renderer.GetDisplayPoint()[2]
        self._stroke = {"centre": hit, "press": np.array([x, y], np.float64), "depth": depth,
                        "pixel": np.linalg.norm(self._world(x + 1.0, y, depth) - hit)}

    def _world(self, x: float, y: float, depth: float) -> np.ndarray:
        renderer = self.plotter.renderer
        renderer.SetDisplayPoint(x, y, depth)
        renderer.DisplayToWorld()
        w = np.array(renderer.GetWorldPoint(), np.float64)
        return w[:3] / w[3]

    def _on_move(self, *_: object) -> None:
        x, y = self._position()
        if self._stroke is None:
            self.style.OnMouseMove()  # turns the camera while a camera drag is on
            if self.style.GetState() == 0:  # hovering: the ring follows the surface under the cursor
                hit = self._pick(x, y)
                self._show_ring(hit)
                self.render()
            return
        started = time.perf_counter()
        table, tip = self._table(x, y)
        if table is None:
            return
        try:
            points = self.session.preview(table)
        except (BrushError, SceneError) as err:
            self.message = f"cannot make this stroke: {err}"
            self._update_status()
            self.render()
            return
        computed = time.perf_counter()
        self._show(points)
        self._show_ring(tip)
        uploaded = time.perf_counter()
        self.render()
        self.latencies.append({"compute": computed - started, "upload": uploaded - computed,
                               "render": time.perf_counter() - uploaded})

    def _on_release(self, *_: object) -> None:
        if self._stroke is None:
            self.style.OnLeftButtonUp()
            return
        x, y = self._position()
        table, _tip = self._table(x, y)
        self._stroke = None
        if table is not None:
            label = self._label()
            started = time.perf_counter()
            try:
                self.session.commit(table)
                self.message = f"stroke {len(self.session.strokes)}: {label} ({time.perf_counter() - started:.2f} s)"
            except (BrushError, SceneError) as err:
                self.message = f"stroke dropped: {err}"
        self._show(self.session.points)
        self._rebuild_locator()
        self._update_status()
        self.render()

    def _on_wheel(self, obj: object, event: str) -> None:
        if self.iren.GetControlKey():
            self.set_radius(self.radius * (1.15 if event == "MouseWheelForwardEvent" else 1 / 1.15))
        elif event == "MouseWheelForwardEvent":
            self.style.OnMouseWheelForward()
        else:
            self.style.OnMouseWheelBackward()

    def _on_key(self, *_: object) -> None:
        key, ctrl = self.iren.GetKeySym(), bool(self.iren.GetControlKey())
        if key is None:
            return
        lower = key.lower()
        if key.isdigit() and 1 <= int(key) <= len(BRUSHES):
            self.brush_index = int(key) - 1
        elif key == "Tab":
            self.brush_index = (self.brush_index + 1) % len(BRUSHES)
        elif key == "m":
            self.scales = self.scales % 3 + 1
        elif key in ("bracketleft", "bracketright"):
            self.set_radius(self.radius * (1.15 if key == "bracketright" else 1 / 1.15))
            return
        elif key == "p":
            self.pin_mode = not self.pin_mode
            self.message = "pin mode: click the surface to add or remove a pin" if self.pin_mode else ""
        elif key == "c":
            self.session.pins.clear()
            self._show_pins()
        elif lower == "u" or (ctrl and lower == "z" and not self.iren.GetShiftKey()):
            self.message = "undone" if self.session.undo() else "nothing to undo"
            self._after_history()
        elif lower == "y" or (ctrl and lower == "z"):
            self.message = "redone" if self.session.redo() else "nothing to redo"
            self._after_history()
        elif key == "s":
            self.save()
        elif key == "r":
            self._frame_camera()
        elif key == "q":
            self.plotter.iren.terminate_app()
            return
        else:
            return
        self._update_status()
        self.render()

    def _after_history(self) -> None:
        self._show(self.session.points)
        self._rebuild_locator()

    # -- strokes ------------------------------------------------------------------------------------

    def _label(self) -> str:
        return BRUSHES[self.brush_index][0]

    def _table(self, x: float, y: float) -> tuple[dict[str, Any], np.ndarray] | tuple[None, None]:
        """(the stroke's brush table, where to draw the ring) for the cursor at (x, y); (None, None)
        while the drag is shorter than MIN_DRAG_PIXELS."""
        s = self._stroke
        assert s is not None  # only while a stroke is on
        drag = np.array([x, y], np.float64) - s["press"]
        length = float(np.linalg.norm(drag))
        if length < MIN_DRAG_PIXELS:
            return None, None
        centre, r = s["centre"], self.radius
        delta = self._world(x, y, s["depth"]) - centre  # the drag in the view plane, world units
        view = -np.asarray(self.plotter.camera.direction, np.float64)  # towards the viewer
        radius_px = r / s["pixel"]
        kind = BRUSHES[self.brush_index][1]
        base = {"type": kind, "center": [float(c) for c in centre]}
        turn = float(drag[0] / radius_px)  # 1 radian per radius dragged sideways
        extra: dict[str, Any]
        if kind in ("kelvinlet.grab", "classic.grab", "field.translate", "dynamic.grab"):
            extra = {"displacement": [float(d) for d in delta]}
            tip = centre + delta
        elif kind in ("kelvinlet.twist", "field.rotate"):
            extra, tip = {"axis": [float(a) for a in view], "angle": -turn}, centre
        elif kind == "kelvinlet.scale":
            extra, tip = {"factor": max(-0.8, float(0.5 * drag[1] / radius_px))}, centre
        else:  # pinch: stretch along the drag, squeeze across it (symmetric, trace-free)
            n = delta / np.linalg.norm(delta)
            m = np.cross(view, n)
            m /= np.linalg.norm(m)
            amount = 0.5 * length / radius_px
            extra = {"matrix": (amount * (np.outer(n, n) - np.outer(m, m))).tolist()}
            tip = centre
        if kind.startswith("kelvinlet."):
            extra |= {"radius": r, "scales": self.scales}
        elif kind.startswith("field."):
            extra |= {"inner_radius": 0.5 * r, "outer_radius": r}
        elif kind == "dynamic.grab":
            extra |= {"radius": r, "evaluation": "advected"}
        else:
            extra |= {"radius": r}
        return base | extra, tip

    # -- drawing ------------------------------------------------------------------------------------

    def _show(self, points: np.ndarray) -> None:
        """Put (N, 3) points on the mesh (colours: |x − X| from the rest pose, normals recomputed)."""
        self.mesh.points[:] = points
        d = np.linalg.norm(points - self.rest, axis=1)
        self.mesh.point_data["displacement"][:] = d
        self.mesh.Modified()
        self._normals.Update()
        high = float(d.max())
        if high > self._clim:
            self._clim = high
            self.actor.mapper.scalar_range = (0.0, high)

    def _show_ring(self, centre: np.ndarray | None) -> None:
        if centre is None:
            self.ring_actor.visibility = False
            return
        camera = self.plotter.camera
        forward, up = np.asarray(camera.direction, np.float64), np.asarray(camera.up, np.float64)
        e1 = np.cross(forward, up)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(e1, forward)
        theta = np.linspace(0.0, 2.0 * np.pi, 65)
        self.ring.points[:] = centre + self.radius * (np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2)
        self.ring.Modified()
        self.ring_actor.visibility = True

    def _show_pins(self) -> None:
        pins = np.asarray(self.session.pins, np.float64).reshape(-1, 3)
        self.pin_actor.visibility = bool(len(pins))
        if len(pins):
            import pyvista as pv

            self.pin_cloud.copy_from(pv.PolyData(pins.copy()))

    def _update_status(self) -> None:
        label, kind = BRUSHES[self.brush_index]
        scales = f" · scales {self.scales}" if kind.startswith("kelvinlet.") else ""
        nu = self.session.scene.material.poisson_ratio
        mode = " · PIN MODE" if self.pin_mode else ""
        line = (f"{label} ({kind}){scales} · radius {self.radius:.3g}\nν = {nu:g} · "
                f"strokes {len(self.session.strokes)} · pins {len(self.session.pins)}{mode}")
        self.status.SetInput(line + (f"\n{self.message}" if self.message else ""))

    def render(self) -> None:
        """Render the window now (and wait until the frame is complete)."""
        self.plotter.ren_win.Render()
        self.plotter.ren_win.WaitForCompletion()

    # -- actions ------------------------------------------------------------------------------------

    def set_radius(self, radius: float) -> None:
        self.radius = float(radius)
        self._update_status()
        if self.ring_actor.visibility:
            self._show_ring(np.asarray(self.ring.points, np.float64)[:-1].mean(axis=0))
        self.render()

    def save(self, output: str | Path | None = None) -> Path:
        """Save the scene with every stroke (``output`` default: ``self.output``); returns the path."""
        path = self.session.save(output if output is not None else self.output)
        self.message = f"saved {len(self.session.strokes)} strokes to {path}"
        self._update_status()
        return path

    @property
    def points(self) -> np.ndarray:
        """(N, 3) float64: the shape in the window once the strokes are committed."""
        return np.asarray(self.mesh.points, np.float64).copy()

    # -- scripted input: the VTK events a mouse and a keyboard send -----------------------------------

    def _send(self, event: str, x: float, y: float, *, ctrl: bool = False, shift: bool = False) -> None:
        self.iren.SetEventInformation(int(round(x)), int(round(y)), int(ctrl), int(shift), "\0", 0, None)
        self.iren.InvokeEvent(event)

    def press(self, x: float, y: float) -> None:
        self._send("LeftButtonPressEvent", x, y)

    def move(self, x: float, y: float) -> None:
        self._send("MouseMoveEvent", x, y)

    def release(self, x: float, y: float) -> None:
        self._send("LeftButtonReleaseEvent", x, y)

    def wheel(self, *, forward: bool, ctrl: bool = False) -> None:
        x, y = self._position()
        self._send("MouseWheelForwardEvent" if forward else "MouseWheelBackwardEvent", x, y, ctrl=ctrl)

    def key(self, keysym: str, *, ctrl: bool = False, shift: bool = False) -> None:
        """Press a key (a VTK key symbol: ``"s"``, ``"2"``, ``"bracketright"``, ``"Tab"``)."""
        code = keysym if len(keysym) == 1 else "\0"
        self.iren.SetKeyEventInformation(int(ctrl), int(shift), code, 0, keysym)
        self.iren.InvokeEvent("KeyPressEvent")
        self.iren.InvokeEvent("CharEvent")

    def drag(self, start: Sequence[float], end: Sequence[float], *, steps: int = 12) -> list[float]:
        """Press at ``start`` (display pixels, origin bottom left), move to ``end`` in ``steps`` moves,
        release; returns the seconds from each move event to the rendered frame."""
        self.press(*start)
        seconds = []
        for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
            x, y = (1 - s) * np.asarray(start, np.float64) + s * np.asarray(end, np.float64)
            began = time.perf_counter()
            self.move(x, y)
            seconds.append(time.perf_counter() - began)
        self.release(*end)
        return seconds

    def project(self, point: Sequence[float] | np.ndarray) -> tuple[float, float]:
        """Display pixel (x, y) of a world point (3,)."""
        renderer = self.plotter.renderer
        renderer.SetWorldPoint(*np.asarray(point, np.float64), 1.0)
        renderer.WorldToDisplay()
        x, y, _ = renderer.GetDisplayPoint()
        return float(x), float(y)

    def screenshot(self, path: str | Path | None = None) -> np.ndarray:
        """The window as an (H, W, 3) uint8 image (also written to ``path`` when given)."""
        self.render()
        return self.plotter.screenshot(str(path) if path is not None else None, return_img=True)

    def show(self) -> None:
        """Open the window and run its event loop until it is closed."""
        self.plotter.show()

    def close(self) -> None:
        self.plotter.close()


def window_height(sculptor: Sculptor) -> int:
    return int(sculptor.plotter.window_size[1])


def sculpt(source: str | Path, *, output: str | Path | None = None, window_size: Sequence[int] = (800, 600),
           stroke_frames: int = 6) -> Sculptor:

    """Open the sculpting window on a scene (its last frame) or a mesh; ``s`` saves to ``output``
    (default ``<source stem>_sculpted.toml`` in the current folder). Returns the ``Sculptor`` once it is closed."""
    sculptor = Sculptor(source, output=output, window_size=window_size, stroke_frames=stroke_frames)
    sculptor.render()
    sculptor.show()
    return sculptor
