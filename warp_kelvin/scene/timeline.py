"""Running a scene's timeline: frames, substeps, the device chosen once."""

from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
import warp as wp

from warp_kelvin.kernels import launch_add_displacement

from ..sim.arguments import check_device
from ..sim.closed_form import ClosedFormDynamics, closed_form_brushes
from ..sim.model import BrushModel
from ..sim.simulator import Simulator

if TYPE_CHECKING:
    from .scene import Scene


def resolve_device(name: "str | wp.Device", *, key: str = "scene.device") -> wp.Device:
    """A Warp device for ``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA if present, else CPU); errors name ``key``."""
    return check_device(name, key=key)


def brush_model(scene: "Scene", *, rest: np.ndarray | None = None, mesh_index: np.ndarray | None = None) -> BrushModel:
    """The ``BrushModel`` of a scene (optionally over extra points, such as volume probes)."""
    rest = scene.rest_points() if rest is None else rest
    return BrushModel(scene.brushes, material=scene.material, vertex_count=len(rest),
                      mesh_index=scene.mesh_index() if mesh_index is None else mesh_index,
                      mesh_names=tuple(m.name for m in scene.meshes),
                      mesh_offsets={name: s.start for name, s in scene.vertex_slices.items()},
                      pin_regions=scene.pin_regions or {}, scene_size=float(np.abs(rest).max(initial=0.0)))


class Run:
    """One pass over a scene's frames; iterate it for ``(frame, time, points)`` with points on the device.

    The points are the integrated state, plus the closed-form displacement of the dynamic brushes
    evaluated at their onset (or rest) positions. With ``probe_spacing`` h, six points at ±h along
    the axes follow each vertex (appended after the vertices, in the order +x, −x, +y, −y, +z, −z).
    """

    def __init__(self, scene: "Scene", *, device: "str | wp.Device | None" = None,
                 probe_spacing: float | None = None) -> None:
        self.scene = scene
        self.device = resolve_device(device, key="device") if device else resolve_device(scene.settings.device)
        rest = scene.rest_points()
        mesh_index = scene.mesh_index()
        if probe_spacing is not None:
            offsets = probe_spacing * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
            rest = np.concatenate([rest, (rest[:, None, :] + offsets[None]).reshape(-1, 3)])
            mesh_index = np.concatenate([mesh_index, np.repeat(mesh_index, 6)])
        settings = scene.settings
        self.simulator = Simulator(brush_model(scene, rest=rest, mesh_index=mesh_index),
                                   integrator=settings.integrator, precision=settings.precision,
                                   device=self.device)
        self.state = self.simulator.state(rest)
        self._scratch = self.simulator.state(rest)
        self.dynamics = None
        if closed_form_brushes(scene.brushes):
            self.dynamics = ClosedFormDynamics(self.simulator, self.simulator.state(rest))
            self._offset = self.simulator.state(rest)
            self._output = self.simulator.state(rest)

    def __iter__(self) -> Iterator[tuple[int, float, wp.array]]:
        scene, sim = self.scene, self.simulator
        substeps = scene.settings.substeps
        onsets = self.dynamics.onsets if self.dynamics is not None else []
        previous = None
        try:
            for frame in scene.frames:
                t = scene.time_of(frame)
                if previous is None:
                    for onset in (s for s in onsets if s <= t):
                        assert self.dynamics is not None  # onsets come from it
                        self.dynamics.snapshot(onset, self.state)
                else:
                    self.state, self._scratch = sim.advance(self.state, self._scratch, previous, t, steps=substeps,
                                                            stops=onsets, on_stop=self._snapshot)
                previous = t
                if self.dynamics is None:
                    yield frame, t, self.state
                else:
                    self.dynamics.field(self.state, t, self._offset)
                    launch_add_displacement(self.state, self._offset, self._output, device=self.device)
                    yield frame, t, self._output
        finally:
            sim.close()

    def _snapshot(self, t: float, state: wp.array) -> None:
        assert self.dynamics is not None  # called only at its onsets
        self.dynamics.snapshot(t, state)

    def velocity(self, t: float, out: wp.array) -> None:
        """Σ v (units/s) at frame time t: the velocity field at the current positions, plus the
        rate of the closed-form dynamic displacement."""
        self.simulator.velocity(self.state, t, out)
        if self.dynamics is not None:
            self.dynamics.field(self.state, t, self._offset, velocity=True)
            launch_add_displacement(out, self._offset, out, device=self.device)


def simulate(scene: "Scene", *,
             device: "str | wp.Device | None" = None) -> Iterator[tuple[int, float, np.ndarray]]:

    """Yield ``(frame, time, points)`` for every frame; points is an (N, 3) NumPy copy, all meshes in scene order.

    frame_start is the rest pose; ``scene.vertex_slices[name]`` picks one mesh.
    """
    for frame, t, state in Run(scene, device=device):
        yield frame, t, state.numpy().reshape(-1, 3).copy()
