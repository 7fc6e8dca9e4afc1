"""Running a scene's timeline: frames, substeps, the device chosen once."""

import numpy as np
import warp as wp

from ..sim.arguments import check_device
from ..sim.simulator import Simulator


def resolve_device(name, *, key="scene.device"):
    """A Warp device for ``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA if present, else CPU); errors name ``key``."""
    return check_device(name, key=key)


def simulator_for(scene, device, *, rest=None, mesh_index=None):
    rest = scene.rest_points() if rest is None else rest
    mesh_index = scene.mesh_index() if mesh_index is None else mesh_index
    return Simulator(scene.brushes, material=scene.material, vertex_count=len(rest), mesh_index=mesh_index,
                     mesh_names=[m.name for m in scene.meshes],
                     mesh_offsets={name: s.start for name, s in scene.vertex_slices.items()},
                     pin_regions=scene.pin_regions,
                     integrator=scene.settings["integrator"], precision=scene.settings["precision"], device=device,
                     scene_size=float(np.abs(rest).max(initial=0.0)))


class Run:
    """One pass over a scene's frames; iterate it for ``(frame, time, points)`` with points on the device.

    The points are the integrated state, plus the rest-mode dynamic displacement when the scene
    has rest-mode dynamic brushes. With ``probe_spacing`` h, six points at ±h along the axes
    follow each vertex (appended after the vertices, in the order +x, −x, +y, −y, +z, −z).
    """

    def __init__(self, scene, *, device=None, probe_spacing=None):
        self.scene = scene
        self.device = resolve_device(device, key="device") if device else resolve_device(scene.settings["device"])
        rest = scene.rest_points()
        mesh_index = scene.mesh_index()
        if probe_spacing is not None:
            offsets = probe_spacing * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
            rest = np.concatenate([rest, (rest[:, None, :] + offsets[None]).reshape(-1, 3)])
            mesh_index = np.concatenate([mesh_index, np.repeat(mesh_index, 6)])
        self.simulator = simulator_for(scene, self.device, rest=rest, mesh_index=mesh_index)
        self.state = self.simulator.state(rest)
        self._scratch = self.simulator.state(rest)
        self._rest = self.simulator.state(rest) if self.simulator.has_rest_dynamics else None
        self._offset = self.simulator.state(rest) if self._rest is not None else None
        self._output = self.simulator.state(rest) if self._rest is not None else None

    def __iter__(self):
        scene, sim = self.scene, self.simulator
        substeps = scene.settings["substeps"]
        previous = None
        for frame in scene.frames:
            t = scene.time_of(frame)
            if previous is not None:
                self.state, self._scratch = sim.advance(self.state, self._scratch, previous, t, steps=substeps)
            previous = t
            if self._rest is None:
                yield frame, t, self.state
            else:
                sim.rest_field(self.state, self._rest, t, self._offset)
                sim.add(self.state, self._offset, self._output)
                yield frame, t, self._output

    def velocity(self, t, out):
        """Σ v (units/s) at frame time t: the velocity field at the current positions, plus the
        rate of the rest-mode dynamic displacement."""
        self.simulator.velocity(self.state, t, out)
        if self._rest is not None:
            self.simulator.rest_field(self.state, self._rest, t, self._offset, velocity=True)
            self.simulator.add(out, self._offset, out)


def simulate(scene, *, device=None):
    """Yield ``(frame, time, points)`` for every frame; points is an (N, 3) NumPy copy, all meshes in scene order.

    frame_start is the rest pose; ``scene.vertex_slices[name]`` picks one mesh.
    """
    for frame, t, state in Run(scene, device=device):
        yield frame, t, state.numpy().reshape(-1, 3).copy()
