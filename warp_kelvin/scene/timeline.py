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
        self._rest = rest
        self._probes = probe_spacing is not None
        self._probe_spacing = probe_spacing
        self.posing = Posing(scene) if any(m.animation is not None for m in scene.meshes) else None
        if self.posing is not None:
            self._posed = self.simulator.state(rest)

    @property
    def closed_form(self) -> bool:
        """True when every brush is a closed-form dynamic brush: nothing is integrated, so any frame can
        be evaluated on its own (``frames`` then skips the frames it is not asked for)."""
        return len(closed_form_brushes(self.scene.brushes)) == len(self.scene.brushes)

    def __iter__(self) -> Iterator[tuple[int, float, wp.array]]:
        return self.frames()

    def frames(self, wanted: "range | None" = None) -> Iterator[tuple[int, float, wp.array]]:
        """``(frame, time, points)`` for each frame of ``wanted`` (default: every frame). With integrated
        brushes every frame before the last wanted one is simulated; without (``closed_form``), only
        the wanted frames are evaluated — with the same result, bit for bit."""
        scene, sim = self.scene, self.simulator
        substeps = scene.settings.substeps
        onsets = self.dynamics.onsets if self.dynamics is not None else []
        wanted = scene.frames if wanted is None else wanted
        skip = self.closed_form
        previous = None
        try:
            for frame in scene.frames:
                if frame > wanted[-1]:
                    break
                if skip and frame not in wanted:
                    continue
                t = scene.time_of(frame)
                if previous is None or skip:
                    for onset in (s for s in onsets if s <= t):
                        assert self.dynamics is not None  # onsets come from it
                        self.dynamics.snapshot(onset, self.state, now=t)
                else:
                    self.state, self._scratch = sim.advance(self.state, self._scratch, previous, t, steps=substeps,
                                                            stops=onsets, on_stop=self._snapshot)
                previous = t
                if frame not in wanted:
                    continue
                out = self.state
                if self.dynamics is not None:
                    self.dynamics.field(self.state, t, self._offset)
                    launch_add_displacement(self.state, self._offset, self._output, device=self.device)
                    out = self._output
                if self.posing is not None:
                    self.posing.pose_on_device(frame, out, self._posed, probes=self._probes)
                    out = self._posed
                yield frame, t, out
        finally:
            sim.close()

    def input_pose(self, frame: float) -> np.ndarray | None:
        """(N, 3) float64 the input's pose at ``frame``: the animation of every animated mesh, the rest
        pose of the others; None when nothing is animated (the input is the rest pose)."""
        if self.posing is None:
            return None
        pose = np.asarray(self.scene.rest_points(), dtype=np.float64).copy()
        for animation, s, _ in self.posing.meshes:
            pose[s] = animation.points(frame)
        return pose

    @property
    def probe_spacing(self) -> float | None:
        return self._probe_spacing

    def volume_ratios(self, points: np.ndarray) -> np.ndarray:
        """(N,) det ∂x/∂X at every vertex from a frame's points with probes (7N rows: the vertices,
        then six probes per vertex at ±h along x, y, z), by central differences. Carried by the
        same rotation as their vertex, the probes measure the brushes' volume change only."""
        if self._probe_spacing is None:
            raise ValueError("volume_ratios needs a Run made with probe_spacing")
        n = len(points) // 7
        probes = np.asarray(points[n:], dtype=np.float64).reshape(n, 6, 3)
        h = self._probe_spacing
        J = np.stack([(probes[:, 2 * k] - probes[:, 2 * k + 1]) / (2 * h) for k in range(3)], axis=2)
        return np.linalg.det(J)

    def _snapshot(self, t: float, state: wp.array) -> None:
        assert self.dynamics is not None  # called only at its onsets
        self.dynamics.snapshot(t, state)

    def velocity(self, t: float, out: wp.array) -> None:
        """Σ v (units/s) at frame time t: the velocity field at the current positions, plus the
        rate of the closed-form dynamic displacement; on animated input, the animation's velocity
        plus that, carried by each vertex's rotation (the rotation's own rate is left out)."""
        self.simulator.velocity(self.state, t, out)
        if self.dynamics is not None:
            self.dynamics.field(self.state, t, self._offset, velocity=True)
            launch_add_displacement(out, self._offset, out, device=self.device)
        if self.posing is not None:
            frame = self.scene.settings.frame_start + t * self.scene.settings.fps
            v = self.posing.velocity(frame, out.numpy().reshape(-1, 3).astype(np.float64))
            out.assign(v.astype(self.simulator.precision.numpy))


class Posing:
    """Animated input: P(t) = A(t) + R(t)·D(t) for every animated mesh, D = the brushes' displacement on
    the rest pose, A the animation and R each vertex's rotation from rest to A(t) (the polar factor of
    its one-ring's deformation gradient). Still meshes are left as they are."""

    def __init__(self, scene: "Scene") -> None:
        from .one_ring import OneRings

        self.fps = scene.settings.fps
        self.meshes = [(m.animation, scene.vertex_slices[m.name],
                        OneRings(m.rest_points, m.face_vertex_counts, m.face_vertex_indices, m.triangles))
                       for m in scene.meshes if m.animation is not None]
        self.vertex_count = scene.vertex_count
        self.still = [m.rest_points for m in scene.meshes if m.animation is None]
        self._device_topologies: list[tuple] | None = None

    def pose_on_device(self, frame: float, simulated: wp.array, out: wp.array, *, probes: bool = False) -> None:
        """``pose`` with Warp kernels (``warp_kelvin.kernels.posing``), from and into device arrays of
        the scene's state (rows of still meshes copied as they are)."""
        from warp_kelvin.kernels.posing import launch_pose

        device = simulated.device
        if self._device_topologies is None:
            self._device_topologies = [rings.device_topology(device) for _, _, rings in self.meshes]
        wp.copy(out, simulated)
        for (animation, s, _), topology in zip(self.meshes, self._device_topologies):
            posed = wp.array(animation.points(frame), dtype=wp.vec3d, device=device)
            launch_pose(topology, posed, simulated, s.start, out, probes=self.vertex_count if probes else None,
                        device=device)

    def pose(self, frame: float, points: np.ndarray, rest: np.ndarray, *, probes: bool = False) -> np.ndarray:
        """The posed points of the rest-pose result ``points`` (N, 3) (with probes: 7N, each vertex's six
        probes after the vertices, carried by that vertex's rotation)."""
        out = points.copy()
        n = self.vertex_count
        D = points - rest
        for animation, s, rings in self.meshes:
            A = animation.points(frame)
            R = rings.rotations(A)
            out[s] = A + np.einsum("nij,nj->ni", R, D[s])
            if probes:
                owners = np.arange(s.start, s.stop)
                probe = n + (owners[:, None] * 6 + np.arange(6)[None]).ravel()
                offsets = (points[probe] - rest[np.repeat(owners, 6)]).reshape(-1, 6, 3)
                out[probe] = (A[:, None, :] + np.einsum("nij,nkj->nki", R, offsets)).reshape(-1, 3)
        return out

    def carry(self, frame: float, points: np.ndarray) -> np.ndarray:
        """Rest-pose points (markers: brush centres, pins) carried onto the animation: each rides with
        the nearest vertex of an animated mesh (A_k + R_k (p − X_k)); points nearer a still mesh stay."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = points.copy()
        if len(points) == 0:
            return out
        best = np.full(len(points), np.inf)
        for rest in self.still:
            best = np.minimum(best, ((points[:, None, :] - rest[None, :, :]) ** 2).sum(axis=2).min(axis=1))
        for animation, _, rings in self.meshes:
            rest = rings.rest
            d = ((points[:, None, :] - rest[None, :, :]) ** 2).sum(axis=2)
            k = d.argmin(axis=1)
            closer = d[np.arange(len(points)), k] < best
            if closer.any():
                A = animation.points(frame, k[closer])
                R = rings.rotations(animation.points(frame))[k[closer]]
                out[closer] = A + np.einsum("nij,nj->ni", R, points[closer] - rest[k[closer]])
                best[closer] = d[np.arange(len(points)), k][closer]
        return out

    def velocity(self, frame: float, velocity: np.ndarray) -> np.ndarray:
        """dA/dt (central difference over 1e-3 frame) + R·v for every animated mesh."""
        out = velocity.copy()
        step = 1e-3
        for animation, s, rings in self.meshes:
            A = animation.points(frame)
            rate = (animation.points(frame + step) - animation.points(frame - step)) * (self.fps / (2 * step))
            out[s] = rate + np.einsum("nij,nj->ni", rings.rotations(A), velocity[s])
        return out


def simulate(scene: "Scene", *,
             device: "str | wp.Device | None" = None) -> Iterator[tuple[int, float, np.ndarray]]:

    """Yield ``(frame, time, points)`` for every frame; points is an (N, 3) NumPy copy, all meshes in scene order.

    frame_start is the rest pose; ``scene.vertex_slices[name]`` picks one mesh.
    """
    for frame, t, state in Run(scene, device=device):
        yield frame, t, state.numpy().reshape(-1, 3).copy()
