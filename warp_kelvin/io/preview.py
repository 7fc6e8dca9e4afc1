"""The pyvista preview: a passive writer (same interface as ``WriterUSD``), an interactive player and
headless screenshots and movies.

Colour maps: ``displacement`` (|x − X|) or ``volume`` — the local volume ratio det ∂x/∂X of the
flow at each vertex, from central differences of six probe points per vertex carried through the
same simulation (a diverging map centred on 1).
"""

import os

import numpy as np

QUANTITIES = ("displacement", "volume")


def _pyvista():
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        import pyvista as pv
    except ImportError as err:  # an optional extra
        raise ImportError('the preview needs pyvista: pip install "warp-kelvin[preview]"') from err
    return pv


def polydata(points, counts, indices):
    pv = _pyvista()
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
        markers: (M, 3) brush centres and pins, drawn as small spheres.
        window_size: (width, height) in pixels.
        off_screen: render without a window (screenshots, movies, tests).
        volume_range: the volume map spans 1 ± this.
        up_axis: ``Y`` or ``Z``, for the camera.
    """

    def __init__(self, meshes, *, quantity="displacement", markers=None, window_size=(960, 720), off_screen=False,
                 volume_range=0.1, up_axis="Y"):
        pv = _pyvista()
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be one of {', '.join(QUANTITIES)}, not {quantity!r}")
        self.quantity = quantity
        self.plotter = pv.Plotter(off_screen=off_screen, window_size=list(window_size))
        self.plotter.set_background("white")
        self.meshes = {}
        self.actors = {}
        self.rest = {}
        extent = 0.0
        for name, rest, counts, indices in meshes:
            rest = np.asarray(rest, np.float64)
            ghost = polydata(rest, counts, indices)
            self.plotter.add_mesh(ghost, style="wireframe", color="gray", opacity=0.12)
            live = polydata(rest, counts, indices)
            live.point_data[quantity] = np.ones(len(rest)) if quantity == "volume" else np.zeros(len(rest))
            extent = max(extent, float(np.ptp(rest, axis=0).max()))
            clim = (1.0 - volume_range, 1.0 + volume_range) if quantity == "volume" else None
            self.actors[name] = self.plotter.add_mesh(live, scalars=quantity, cmap="coolwarm" if quantity == "volume" else "viridis",
                                  clim=clim, smooth_shading=True, show_scalar_bar=not self.meshes,
                                  scalar_bar_args={"title": "det ∂x/∂X" if quantity == "volume" else "|x − X|",
                                                   "color": "black"})
            self.meshes[name] = live
            self.rest[name] = rest
        self._clim_max = 1e-12
        if markers is not None and len(markers):
            spheres = pv.PolyData(np.asarray(markers, np.float64)).glyph(geom=pv.Sphere(radius=0.012 * extent),
                                                                         scale=False, orient=False)
            self.plotter.add_mesh(spheres, color="crimson")
        self.plotter.camera_position = "iso"
        self.plotter.camera.up = (0.0, 1.0, 0.0) if up_axis == "Y" else (0.0, 0.0, 1.0)
        if up_axis == "Y":
            self.plotter.camera.position = (1.0, 0.7, 1.6)
            self.plotter.camera.focal_point = (0.0, 0.0, 0.0)
        self.plotter.reset_camera()
        self.text = self.plotter.add_text("", position="upper_left", font_size=10, color="black")

    # -- writer interface --------------------------------------------------------------------------

    def begin_frame(self, frame, time):
        self.text.SetText(2, f"frame {frame}   t = {time:.3f} s")

    def log_mesh(self, name, points, *, volume=None):
        """Update one mesh: (n, 3) points; ``volume`` (n,) det ∂x/∂X when the quantity is volume."""
        live = self.meshes[name]
        live.points[:] = points
        if self.quantity == "displacement":
            d = np.linalg.norm(points - self.rest[name], axis=1)
            live.point_data["displacement"] = d
            self._clim_max = max(self._clim_max, float(d.max()))
            for actor in self.actors.values():
                actor.mapper.scalar_range = (0.0, self._clim_max)
        elif volume is not None:
            live.point_data["volume"] = volume
        live.Modified()

    def end_frame(self):
        self.plotter.render()

    def close(self):
        self.plotter.close()

    def screenshot(self, path):
        return self.plotter.screenshot(str(path), return_img=True)


# -- frame sources ---------------------------------------------------------------------------------------


class SceneFrames:
    """Frames of a scene, simulated on demand (and kept, so the slider can scrub back).

    With ``probes`` each vertex carries six neighbours at ±h along the axes through the same
    simulation, for the volume ratio det ∂x/∂X by central differences.
    """

    def __init__(self, scene, *, device=None, probes=False):
        from ..scene.timeline import Run

        self.scene = scene
        self.frames = list(scene.frames)
        n = scene.vertex_count
        self.h = 1e-3 * max(1e-9, float(np.ptp(scene.rest_points(), axis=0).max())) if probes else None
        run = Run(scene, device=device, probe_spacing=self.h)
        self._iter = iter(run)
        self._cache = {}
        self._n = n

    @property
    def up_axis(self):
        return self.scene.settings["up_axis"]

    def meshes(self):
        return [(m.name, m.rest_points, m.face_vertex_counts, m.face_vertex_indices) for m in self.scene.meshes]

    def markers(self):
        pts = []
        for b in self.scene.brushes:
            if b.center is not None:
                pts.append(b.center)
            pts += list(getattr(b, "pins", None) or ())
        return np.array(pts, np.float64).reshape(-1, 3)

    def get(self, frame):
        """{mesh name: (points, volume or None)} at ``frame`` (simulating up to it if needed)."""
        while frame not in self._cache:
            f, t, state = next(self._iter)
            self._cache[f] = (t, self._split(state.numpy().reshape(-1, 3).astype(np.float64)))
        return self._cache[frame]

    def _split(self, points):
        n = self._n
        out = {}
        volume = None
        if self.h is not None:
            probes = points[n:].reshape(n, 6, 3)
            J = np.stack([(probes[:, 2 * k] - probes[:, 2 * k + 1]) / (2 * self.h) for k in range(3)], axis=2)
            volume = np.linalg.det(J)
        for name, s in self.scene.vertex_slices.items():
            out[name] = (points[s], None if volume is None else volume[s])
        return out


class USDFrames:
    """Frames of a baked USD file (every UsdGeomMesh, points at each time code)."""

    def __init__(self, path):
        from pxr import Usd, UsdGeom

        self.stage = Usd.Stage.Open(str(path))
        if self.stage is None:
            raise ValueError(f"cannot open {path}")
        self.prims = [UsdGeom.Mesh(p) for p in self.stage.Traverse() if p.IsA(UsdGeom.Mesh)]
        self.frames = list(range(int(self.stage.GetStartTimeCode()), int(self.stage.GetEndTimeCode()) + 1))
        self.fps = self.stage.GetTimeCodesPerSecond()
        self.up_axis = UsdGeom.GetStageUpAxis(self.stage)

    def meshes(self):
        out = []
        for m in self.prims:
            rest = np.asarray(m.GetPointsAttr().Get(self.frames[0]), np.float64)
            out.append((m.GetPrim().GetName(), rest, np.asarray(m.GetFaceVertexCountsAttr().Get()),
                        np.asarray(m.GetFaceVertexIndicesAttr().Get())))
        return out

    def markers(self):
        return np.zeros((0, 3))

    def get(self, frame):
        t = (frame - self.frames[0]) / self.fps
        return t, {m.GetPrim().GetName(): (np.asarray(m.GetPointsAttr().Get(frame), np.float64), None)
                   for m in self.prims}


# -- the player -------------------------------------------------------------------------------------------


class Player:
    """Drives a PreviewPyVista from a frame source: show a frame, play/pause, step, scrub."""

    def __init__(self, source, *, quantity="displacement", window_size=(960, 720), off_screen=False):
        self.source = source
        self.view = PreviewPyVista(source.meshes(), quantity=quantity, markers=source.markers(),
                                   window_size=window_size, off_screen=off_screen, up_axis=source.up_axis)
        self.index = 0
        self.playing = False
        self.slider = None

    def show_frame(self, frame):
        t, meshes = self.source.get(frame)
        self.index = self.source.frames.index(frame)
        self.view.begin_frame(frame, t)
        for name, (points, volume) in meshes.items():
            self.view.log_mesh(name, points, volume=volume)
        self.view.end_frame()

    def step(self, delta):
        frames = self.source.frames
        self.show_frame(frames[(self.index + delta) % len(frames)])
        if self.slider is not None:
            self.slider.GetRepresentation().SetValue(frames[self.index])

    def toggle(self):
        self.playing = not self.playing

    def _tick(self, *_):
        if self.playing:
            self.step(1)

    def bind(self):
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

    def interact(self, fps=24.0):
        pl = self.view.plotter
        pl.show(interactive_update=True, auto_close=False)
        pl.add_timer_event(max_steps=10**9, duration=int(1000 / fps), callback=self._tick)
        pl.show()

    def screenshot(self, path, frame):
        self.show_frame(frame)
        return self.view.screenshot(path)

    def movie(self, path):
        pl = self.view.plotter
        if str(path).lower().endswith(".gif"):
            pl.open_gif(str(path))
        else:
            pl.open_movie(str(path), framerate=24)
        for frame in self.source.frames:
            self.show_frame(frame)
            pl.write_frame()
        pl.close()
