"""The state of a sculpting session, without a window: strokes on a timeline, committed the way a bake is.

A stroke is a ``[[brush]]`` table. Strokes are laid one after the other on the scene's timeline,
each ``stroke_frames`` frames long and starting on a frame boundary, after the scene's own
animation. Committing a stroke simulates it exactly as ``wk.bake``/``wk.simulate`` would: a
``Simulator`` over the scene's brushes and every committed stroke, with the scene's integrator,
substeps, precision and device, advanced frame by frame from the previous committed state over
the new stroke's frames (the same ``advance`` calls ``Run`` makes). A scene with closed-form
dynamic brushes (``onset`` or ``rest``) is re-run from its first frame instead. So the committed
points are the points the saved scene bakes to.

The preview of a stroke still being dragged is cheaper: the generator of the stroke
(``wk.displacement``, float32) added to the committed points.
"""

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..brushes import brush_from_dict
from ..errors import SceneError
from ..scene.meshes import PACKAGE_PATH, resolve_path
from ..scene.scene import Scene, load_scene
from ..scene.timeline import Run, brush_model, resolve_device
from ..scene.toml_text import to_toml, write_atomic
from ..sim.closed_form import closed_form_brushes
from ..sim.displacement import displacement
from ..sim.packing import pack
from ..sim.simulator import Simulator

if TYPE_CHECKING:
    import warp as wp

    from ..brushes.base import BrushBase

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".usd", ".usda", ".usdc")
# The scene a bare mesh is sculpted in (every other setting takes the scene format's default).
MESH_SCENE = {"fps": 24.0, "frame_start": 1, "substeps": 4}


def _scene_source(path: str | Path) -> tuple[dict[str, Any], Path]:
    """(raw TOML dict, base folder) of a scene file or of a bare mesh file."""
    text, path = str(path), Path(path)
    if path.suffix.lower() in MESH_SUFFIXES:
        packaged = PACKAGE_PATH.fullmatch(text) is not None  # warp:examples/assets/bunny.usd
        if not resolve_path(text, Path.cwd()).is_file():
            raise SceneError("mesh file not found", file=text)
        raw = {"scene": dict(MESH_SCENE, name=path.stem, frame_end=MESH_SCENE["frame_start"]),
               "mesh": [{"path": text if packaged else str(path.resolve())}]}
        return raw, Path.cwd() if packaged else path.resolve().parent
    load_scene(path)  # validate (errors name the file) before anything else
    return tomllib.loads(path.read_text(encoding="utf-8")), path.resolve().parent


class SculptSession:
    """Strokes made on a scene (or a bare mesh), with undo/redo, pins and saving.

    Args:
        source: a scene file (TOML; the session starts from its last frame) or a mesh file.
        stroke_frames: frames each stroke lasts on the timeline (≥ 1).

    Attributes:
        scene: the scene as loaded (its own brushes only).
        strokes: the committed stroke tables, in order (without ``start``/``duration``).
        points: (N, 3) float64, the committed shape (all meshes, scene order).
        pins: world positions pinned for the Kelvinlet strokes made from now on.
    """

    def __init__(self, source: str | Path, *, stroke_frames: int = 6) -> None:
        if not (isinstance(stroke_frames, int) and stroke_frames >= 1):
            raise SceneError("invalid value", key="stroke_frames", value=stroke_frames, allowed="an integer ≥ 1")
        self.source = Path(source)
        self.raw, self.base_dir = _scene_source(self.source)
        self.scene = Scene.from_dict(self.raw, file=self.source if self.source.suffix == ".toml" else None,
                                     base_dir=self.base_dir)
        self.stroke_frames = stroke_frames
        self.fps = float(self.scene.settings.fps)
        self.frame_start = self.scene.settings.frame_start
        self.rest = self.scene.rest_points()
        self.full_rerun = bool(closed_form_brushes(self.scene.brushes))
        self.first_offset = self._first_offset()
        self.strokes: list[dict[str, Any]] = []
        self._redo: list[tuple[dict[str, Any], tuple[np.ndarray, Any]]] = []
        self.pins: list[np.ndarray] = []
        self._commits = [self._initial_state()]  # (points, simulator state or None) after k strokes

    # -- the timeline ------------------------------------------------------------------------------

    def _first_offset(self) -> int:
        """Frames after frame_start where the first stroke starts: after the scene's last frame and
        after every (finite) event end of its own brushes."""
        s = self.scene.settings
        ends = [b.end for b in self.scene.brushes if not b.dynamic and math.isfinite(b.end)]
        return max(s.frame_end - s.frame_start, max((math.ceil(e * self.fps - 1e-9) for e in ends), default=0))

    def timing(self, index: int) -> tuple[float, float]:
        """(start, duration) in seconds of stroke ``index``: on frame boundaries, one after the other."""
        offset = self.first_offset + index * self.stroke_frames
        return offset / self.fps, self.stroke_frames / self.fps

    @property
    def frame_end(self) -> int:
        """The last frame of the saved scene: the end of the last stroke (or the scene's own)."""
        return self.frame_start + self.first_offset + len(self.strokes) * self.stroke_frames

    def timed(self, table: Mapping[str, Any], index: int) -> dict[str, Any]:
        """A stroke table placed on the timeline as stroke ``index`` (``start``, and ``duration`` for a
        static brush)."""
        start, duration = self.timing(index)
        out = dict(table, start=start)
        if not table["type"].startswith("dynamic."):
            out["duration"] = duration
        return out

    # -- committing -------------------------------------------------------------------------------

    def _scene_with(self, tables: Sequence[Mapping[str, Any]]) -> Scene:
        brushes = list(self.scene.brushes) + [brush_from_dict(self.timed(t, i)) for i, t in enumerate(tables)]
        return dataclasses.replace(self.scene, brushes=brushes)

    def _initial_state(self) -> tuple[np.ndarray, "wp.array | None"]:
        """The scene's last frame: (points, the integrated state to continue from)."""
        run = Run(self.scene)
        points, state = None, None
        for _, _, output in run:
            points = output.numpy().reshape(-1, 3).astype(np.float64)
            state = run.state
        assert points is not None and state is not None  # a scene has at least one frame
        return points, (None if self.full_rerun else _copy(state))

    def brush(self, table: Mapping[str, Any], *, index: int | None = None) -> "BrushBase":
        """The validated brush of a stroke table placed as stroke ``index`` (default: the next one);
        raises BrushError (or SceneError) for a stroke that cannot be made, e.g. a pin on the centre."""
        index = len(self.strokes) if index is None else index
        brush = brush_from_dict(self.timed(table, index))
        pack(brush, self.scene.material, time=brush.start, velocity=False)  # singular pins fail here
        return brush

    def preview(self, table: Mapping[str, Any]) -> np.ndarray:
        """(N, 3) float64: the committed points plus the stroke's generator (float32), for the drag."""
        brush = self.brush(table)
        time = brush.start + self.stroke_frames / self.fps if brush.dynamic else None
        u = displacement(brush, self.points, material=self.scene.material, time=time, precision="float32")
        return self.points + u

    def commit(self, table: Mapping[str, Any]) -> np.ndarray:
        """Append a stroke (a ``[[brush]]`` table without start/duration) and simulate it; returns the
        new committed points. Clears the redo stack."""
        table = dict(table)
        if self.pins and _takes_pins(table):
            table["pins"] = [list(map(float, p)) for p in self.pins]
        self.brush(table)
        self._commits.append(self._simulate(self.strokes + [table]))
        self.strokes.append(table)
        self._redo.clear()
        return self.points

    def _simulate(self, tables: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, "wp.array | None"]:
        """(points, state) after the strokes ``tables``, the last one simulated now."""
        scene = self._scene_with(tables)
        settings = scene.settings
        if self.full_rerun:
            settings = dataclasses.replace(settings, frame_end=self._end_of(len(tables)))
            scene = dataclasses.replace(scene, settings=settings)
            points = None
            for _, _, output in Run(scene):
                points = output.numpy().reshape(-1, 3).astype(np.float64)
            assert points is not None  # a stroke lasts at least one frame
            return points, None
        _, previous = self._commits[len(tables) - 1]
        assert previous is not None  # every commit keeps its state unless full_rerun
        sim = Simulator(brush_model(scene), integrator=settings.integrator, precision=settings.precision,
                        device=_device(scene))
        state, scratch = _copy(previous), _copy(previous)
        with sim:
            for frame in range(self._end_of(len(tables) - 1) + 1, self._end_of(len(tables)) + 1):
                state, scratch = sim.advance(state, scratch, scene.time_of(frame - 1), scene.time_of(frame),
                                             steps=settings.substeps)
        return state.numpy().reshape(-1, 3).astype(np.float64), state

    def _end_of(self, count: int) -> int:
        return self.frame_start + self.first_offset + count * self.stroke_frames

    @property
    def points(self) -> np.ndarray:
        return self._commits[len(self.strokes)][0]

    # -- undo, redo, pins -------------------------------------------------------------------------

    def undo(self) -> bool:
        """Remove the last stroke (it can be redone); False when there is none."""
        if not self.strokes:
            return False
        self._redo.append((self.strokes.pop(), self._commits.pop()))
        return True

    def redo(self) -> bool:
        """Put back the last undone stroke; False when there is none."""
        if not self._redo:
            return False
        table, commit = self._redo.pop()
        self.strokes.append(table)
        self._commits.append(commit)
        return True

    def toggle_pin(self, point: Sequence[float] | np.ndarray, *, tolerance: float) -> bool:
        """Add a pin at ``point`` (3,), or remove the pin within ``tolerance`` of it; returns True when added."""
        point = np.asarray(point, np.float64)
        for i, p in enumerate(self.pins):
            if np.linalg.norm(p - point) <= tolerance:
                del self.pins[i]
                return False
        self.pins.append(point)
        return True

    # -- saving -----------------------------------------------------------------------------------

    def scene_dict(self, output: str | Path) -> dict[str, Any]:
        """The scene to save at ``output``: the source's tables (mesh paths made relative to the
        output's folder), frame_end covering every stroke, and one ``[[brush]]`` per stroke."""
        raw: dict[str, Any] = {
            k: (dict(v) if isinstance(v, dict) else [dict(t) for t in v] if isinstance(v, list) else v)
            for k, v in self.raw.items()}
        raw["scene"] = dict(raw.get("scene", {}), frame_end=self.frame_end)
        if "name" not in raw["scene"] and self.source.suffix == ".toml":
            raw["scene"]["name"] = self.scene.name  # the saved file's stem would rename the bake
        folder = Path(output).resolve().parent
        meshes = raw["mesh"] if isinstance(raw["mesh"], list) else [raw["mesh"]]
        for mesh in meshes:
            if "path" in mesh and PACKAGE_PATH.fullmatch(mesh["path"]) is None:
                absolute = (self.base_dir / mesh["path"]).resolve()
                mesh["path"] = Path(os.path.relpath(absolute, folder)).as_posix()
        raw["mesh"] = meshes
        raw["brush"] = list(raw.get("brush", [])) + [self.timed(t, i) for i, t in enumerate(self.strokes)]
        return raw

    def check_output(self, output: str | Path) -> Path:
        """``output`` as a Path if the scene may be saved there: a ``.toml`` file that is none of the
        scene's mesh inputs (a mesh file, or a file a USD mesh reads); else SceneError."""
        output = Path(output)
        if output.suffix.lower() != ".toml":
            raise SceneError("the sculpted scene is saved as TOML", key="output", value=str(output),
                             allowed="a path ending in .toml")
        inputs = [m.file for m in self.scene.meshes if m.file] + [d for m in self.scene.meshes for d in m.dependencies]
        for path in inputs:
            if Path(path) == output.resolve() or (output.exists() and os.path.samefile(path, output)):
                raise SceneError("the output is one of the scene's mesh files; saving never replaces an input",
                                 key="output", value=str(output), allowed="another path")
        return output

    def save(self, output: str | Path) -> Path:
        """Write the scene with every stroke to ``output`` (a ``.toml`` file that is none of the scene's
        mesh inputs: not a mesh file, nor a file a USD mesh reads); returns its path.

        The text is checked to load back first, then written through a fresh temporary file renamed
        into place (``write_atomic``).
        """
        output = self.check_output(output)
        text = to_toml(self.scene_dict(output))
        Scene.from_dict(tomllib.loads(text), file=output, base_dir=output.resolve().parent)  # loads back
        return write_atomic(output, text)


def _takes_pins(table: Mapping[str, Any]) -> bool:
    return table["type"].startswith("kelvinlet.") and table.get("kernel", "regularized") == "regularized"


def _device(scene: Scene) -> "wp.Device":
    return resolve_device(scene.settings.device)


def _copy(state: "wp.array") -> "wp.array":
    import warp as wp

    out = wp.empty_like(state)
    wp.copy(out, state)
    return out
