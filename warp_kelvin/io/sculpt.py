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
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import warp as wp

from warp_kelvin.kernels import launch_evaluate, launch_evaluate_grabs, launch_vertex_shading

from ..errors import BrushError, SceneError
from ..scene.meshes import enclosed_volume, fan_triangles
from ..sim.packing import PRECISIONS, compact_grabs, pack, to_device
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
RING = tuple(f(np.linspace(0.0, 2.0 * np.pi, 65))[:, None] for f in (np.cos, np.sin))  # the ring's polyline

class PreviewField:
    """The live preview's field: a stroke's generator at the committed points, float32 on the CPU.

    The same records and kernels as ``wk.displacement(brush, points, precision="float32")`` (so the
    same numbers), but the committed points stay on the device between moves (copied once per
    committed state) and the output buffer is reused: a move costs the brush's packing and one kernel.
    """

    def __init__(self, session: SculptSession) -> None:
        self.session = session
        self._key: object = None
        self.points32 = np.empty((0, 3), np.float32)  # the committed points, float32
        self._points = self._out = self._mesh_index = wp.empty(0, dtype=wp.vec3, device="cpu")

    def committed(self) -> np.ndarray:
        """(N, 3) float32: the committed points as the kernels see them (refreshed after a commit,
        an undo or a redo)."""
        commit = self.session.points  # the same array object until the committed state changes
        if commit is not self._key:
            self.points32 = np.ascontiguousarray(commit, dtype=np.float32)
            self._points = wp.array(self.points32, dtype=wp.vec3, device="cpu")
            self._out = wp.zeros(len(self.points32), dtype=wp.vec3, device="cpu")
            self._mesh_index = wp.zeros(len(self.points32), dtype=wp.int32, device="cpu")
            self._key = commit
        return self.points32

    def __call__(self, table: Mapping[str, Any]) -> np.ndarray:
        """(N, 3) float32: the stroke's displacement at the committed points; a view of a buffer that
        the next call overwrites. Raises BrushError or SceneError for a stroke that cannot be made."""
        s = self.session
        brush = s.brush(table)
        self.committed()
        time = brush.start + s.stroke_frames / s.fps if brush.dynamic else 0.0
        packed = pack(brush, s.scene.material, time=brush.start, velocity=False)
        grabs = compact_grabs(packed, precision="float32", device="cpu")
        if grabs is not None:  # plain grabs are static: the time does not enter
            launch_evaluate_grabs(grabs, 0.0, self._points, self._out, device="cpu")
        else:
            records = to_device(packed, precision="float32", device="cpu")
            targets = wp.zeros((len(packed), 1), dtype=wp.uint8, device="cpu")
            launch_evaluate(records, targets, self._mesh_index, PRECISIONS["float32"].scalar(time), self._points,
                            self._out, device="cpu")
        return self._out.numpy().reshape(-1, 3)


class Surface:
    """The drawn mesh, written in place: float32 points, unit vertex normals (area-weighted over the
    triangle fans the renderer draws) and |x − X| for the colours, through NumPy and Warp views of
    the VTK arrays (no VTK filter runs on a move, no array is reallocated).

    ``closed``: every mesh of the scene is closed, consistently wound and encloses a positive volume
    (outward normals); then no back face can be seen from outside and the renderer culls them.
    """

    def __init__(self, points: np.ndarray, rest: np.ndarray, counts: np.ndarray, indices: np.ndarray,
                 vertex_counts: Sequence[int]) -> None:
        from vtkmodules.util.numpy_support import vtk_to_numpy

        self.mesh = polydata(points, counts, indices)
        self.mesh.points = np.ascontiguousarray(points, dtype=np.float32)
        n = len(points)
        self.mesh.point_data["Normals"] = np.zeros((n, 3), np.float32)
        self.mesh.point_data["displacement"] = np.zeros(n, np.float32)
        data = self.mesh.GetPointData()
        data.SetNormals(data.GetArray("Normals"))
        data.SetActiveScalars("displacement")
        self._vtk = (self.mesh.GetPoints().GetData(), data.GetArray("Normals"), data.GetArray("displacement"))
        self.points, self.normals, self.distance = (vtk_to_numpy(a) for a in self._vtk)  # views, not copies
        triangles = fan_triangles(counts, indices).astype(np.int32)
        self._triangles = wp.array(triangles, dtype=wp.vec3i, device="cpu")
        self._rest = wp.array(np.ascontiguousarray(rest, dtype=np.float32), dtype=wp.vec3, device="cpu")
        self._views = tuple(wp.array(a, dtype=dtype, device="cpu", copy=False) for a, dtype in
                            ((self.points, wp.vec3), (self.normals, wp.vec3), (self.distance, wp.float32)))
        for view, array in zip(self._views, (self.points, self.normals, self.distance)):
            assert view.ptr == array.ctypes.data  # Warp writes the VTK arrays themselves
        self.closed = closed_outward(triangles, vertex_counts, rest)

    def update(self, points: np.ndarray | None = None, *, base: np.ndarray | None = None,
               delta: np.ndarray | None = None) -> float:
        """Put (N, 3) ``points`` (or ``base + delta``, added in float32 into the VTK array) on the mesh,
        with their normals and colours; returns the largest |x − X|."""
        if points is not None:
            self.points[:] = points
        else:
            assert base is not None and delta is not None
            np.add(base, delta, out=self.points)
        pts, normals, distance = self._views
        # The CPU runs the triangles in order: the normals are the same on every move.
        launch_vertex_shading(pts, self._triangles, self._rest, normals, distance, device="cpu")
        for array in self._vtk:
            array.Modified()
        return float(self.distance.max()) if len(self.distance) else 0.0


def closed_outward(triangles: np.ndarray, vertex_counts: Sequence[int], points: np.ndarray) -> bool:
    """True when the triangles (T, 3) over the meshes' vertex ranges (``vertex_counts``, in order) are
    closed and consistently wound (every directed edge once, and its reverse once) and each mesh
    encloses a positive volume with them (outward normals)."""
    if not len(triangles):
        return False
    a, b = triangles.ravel(), triangles[:, [1, 2, 0]].ravel()
    n = np.int64(len(points))
    forward, backward = np.sort(a * n + b), np.sort(b * n + a)
    if not (np.array_equal(forward, backward) and np.all(np.diff(forward) > 0)):
        return False
    owner = np.searchsorted(np.cumsum(vertex_counts), triangles[:, 0], side="right")
    return all(enclosed_volume(points, triangles[owner == k]) > 0.0 for k in range(len(vertex_counts)))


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
        self.session.check_output(self.output)  # refused before the window opens, not at the first save
        self.rest = self.session.rest
        self.size = float(np.ptp(self.rest, axis=0).max()) or 1.0
        self.radius = float(radius) if radius is not None else 0.12 * self.size
        self.brush_index, self.scales, self.pin_mode = 0, 1, False
        self.message = ""
        self.latencies: list[dict[str, float]] = []  # per stroke move: {"compute", "upload", "render"} seconds
        self._stroke: dict[str, Any] | None = None
        self.field = PreviewField(self.session)
        self._preview: np.ndarray | None = None  # the stroke's displacement on screen while dragging
        theme = copy.deepcopy(pv.global_theme)
        theme.multi_samples = 1  # MSAA costs 3× the frame time in a software renderer
        # One headlight (with the material's ambient term): pyvista's default light kit is five lights
        # in every fragment, a third of the frame in a software renderer.
        self.plotter = pv.Plotter(off_screen=off_screen, window_size=list(window_size), theme=theme, lighting="none")
        self.plotter.add_light(pv.Light(light_type="headlight"))
        self.plotter.renderer.GetCullers().RemoveAllItems()  # one mesh: frustum culling only recomputes its bounds
        self.plotter.set_background("#eef1f5")  # plain: a gradient is one more full-window pass (4 ms here)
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
        self.surface = Surface(self.session.points, self.rest, np.concatenate(counts), np.concatenate(indices),
                               [m.vertex_count for m in self.session.scene.meshes])
        self.mesh = self.display = self.surface.mesh
        self._clim = max(self.surface.update(self.session.points), 1e-3 * self.size)
        self.actor = self.plotter.add_mesh(self.mesh, scalars="displacement", cmap=colour_map("displacement"),
                                           clim=(0.0, self._clim), show_scalar_bar=False, specular=0.2,
                                           ambient=0.15, smooth_shading=False)
        self.actor.prop.interpolation = "gouraud"  # with the point normals the Surface writes
        self.locator = vtk.vtkStaticCellLocator()
        self.picker = vtk.vtkCellPicker()
        self.picker.SetTolerance(0.0)
        self.picker.PickFromListOn()
        self.picker.AddPickList(self.actor)
        self.picker.AddLocator(self.locator)
        self._rebuild_locator()

    def _build_overlays(self, pv: ModuleType) -> None:
        self.ring = pv.PolyData(np.zeros((len(RING[0]), 3)), lines=np.concatenate([[len(RING[0])],
                                                                                   np.arange(len(RING[0]))]))
        self._ring_points = self.ring.points  # a view of the VTK array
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
        lo, hi = self.session.points.min(axis=0), self.session.points.max(axis=0)
        pad = 0.25 * self.size  # the preview may reach out of the committed bounds
        self._bounds = (lo - pad, hi + pad)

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
            delta = self.field(table)
        except (BrushError, SceneError) as err:
            self.message = f"cannot make this stroke: {err}"
            self._update_status()
            self.render()
            return
        computed = time.perf_counter()
        self._preview = delta
        self._set_clim(self.surface.update(base=self.field.committed(), delta=delta))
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
        self._preview = None
        self._set_clim(self.surface.update(points))

    def _set_clim(self, high: float) -> None:
        if high > self._clim:
            self._clim = high
            self.actor.mapper.scalar_range = (0.0, high)

    def _show_ring(self, centre: np.ndarray | None) -> None:
        if centre is None:
            self.ring_actor.visibility = False
            return
        camera = self.plotter.renderer.GetActiveCamera()
        forward, up = np.array(camera.GetDirectionOfProjection()), np.array(camera.GetViewUp())
        e1 = np.cross(forward, up)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(e1, forward)
        cos, sin = RING
        self._ring_points[:] = centre + self.radius * (cos * e1 + sin * e2)
        self.ring.GetPoints().Modified()
        self.ring_actor.visibility = True

    def _cull(self) -> None:
        """Cull back faces when the mesh is closed with outward normals and the camera is outside its
        bounds (padded): from outside, the first surface along every ray is a front face, so the
        picture is the same, and the rasterizer skips about half of the triangles."""
        camera = np.asarray(self.plotter.camera.position, np.float64)
        lo, hi = self._bounds
        outside = bool(np.any(camera < lo) or np.any(camera > hi))
        self.actor.GetProperty().SetBackfaceCulling(self.surface.closed and outside)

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
        self._cull()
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
        """(N, 3) float64: the shape in the window: the committed points, plus the stroke's
        displacement while a stroke is being dragged (the window draws them in float32)."""
        if self._preview is not None:
            return self.session.points + self._preview
        return self.session.points.copy()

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
