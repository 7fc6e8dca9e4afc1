"""Time integration of the vertices through the brushes' velocity fields.

The timeline is cut into *segments* at every time where a field is discontinuous (event start
and end, path knots). Inside a segment the set of active brushes is fixed and every centre moves
linearly, so the brushes are packed once per segment (cached) and a step is one kernel launch.
"""

from enum import Enum

import numpy as np
import warp as wp
from warp_kelvin.kernels import (
    launch_add_displacement,
    launch_euler,
    launch_evaluate,
    launch_implicit_euler,
    launch_rk4,
    launch_rk4_grabs,
)
from warp_kelvin.kernels.grab import CPU_LANES
from warp_kelvin.kernels.integrators import CLOCK_STRIDE

from ..errors import ConvergenceError, SceneError
from .arguments import check_brushes, check_count, check_device, check_material, check_points, check_steps, check_time
from .displacement import _as_points, check_precision
from .packing import PRECISIONS, compact_grabs, pack, to_device


class Integrator(str, Enum):
    """Time integrators of dx/dt = Σ v(x, t)."""

    EULER = "euler"
    RK4 = "rk4"
    IMPLICIT_EULER = "implicit-euler"


# Implicit Euler stops when a fixed-point update moves a vertex by at most this fraction of the
# scene's size (max |coordinate| of the rest pose, at least 1).
IMPLICIT_RELATIVE_TOLERANCE = {"float32": 1e-6, "float64": 1e-12}


class Segment:
    """Active brushes of one time segment, packed on the device."""

    def __init__(self, start, records, targets, active=None, grabs=None):
        self.start = start  # absolute time of the segment start, seconds
        self.records = records  # wp.array of BrushF32/BrushF64
        self.targets = targets  # wp.array2d uint8 (records, meshes)
        self.active = active  # the active brushes, when they must be packed per stage time
        self.grabs = grabs  # compact grab rows (packing.grabs_to_device) when every record is a plain grab


class Simulator:
    """Advances vertex positions through the velocity fields of a list of static brushes.

    Args:
        brushes: sequence of brushes.
        material: ``wk.Material``.
        mesh_index: (N,) int array, the mesh each vertex belongs to (default: all mesh 0).
        vertex_count: number of vertices N.
        mesh_names: names of the meshes, in index order, to resolve brush ``targets``.
        mesh_offsets: mesh name -> index of its first vertex, to resolve brush ``anchor``s.
        pin_regions: brush index -> global vertex indices of its ``pins_from`` region.
        integrator: ``"euler"``, ``"rk4"`` (default) or ``"implicit-euler"``.
        precision: ``"float32"`` (default) or ``"float64"``.
        device: Warp device.
        max_iterations: iteration cap of implicit Euler; hitting it raises ConvergenceError.
        threads: CPU launches split over this many Python threads (disjoint vertex slices).
        graphs: on CUDA, replay each frame's substeps as one captured CUDA graph (see ``advance``).
    """

    def __init__(self, brushes, *, material, vertex_count, mesh_index=None, mesh_names=("mesh",),
                 mesh_offsets=None, pin_regions=None, integrator="rk4", precision="float32", device="cpu",
                 scene_size=1.0, max_iterations=100, threads=1, graphs=True):
        check_precision(precision)
        try:
            self.integrator = Integrator(integrator)
        except ValueError:
            raise SceneError("unknown integrator", key="integrator", value=integrator,
                             allowed=", ".join(i.value for i in Integrator)) from None
        self.brushes = list(brushes)
        self.material = material
        self.precision = precision
        self.device = wp.get_device(device)
        self.mesh_names = list(mesh_names)
        self.mesh_offsets = dict(mesh_offsets or {name: 0 for name in self.mesh_names})
        self.pin_regions = dict(pin_regions or {})
        self.pin_residuals = {}
        self.vertex_count = vertex_count
        if mesh_index is None:
            mesh_index = np.zeros(vertex_count, dtype=np.int32)
        self.mesh_index = wp.array(np.asarray(mesh_index, dtype=np.int32), dtype=wp.int32, device=self.device)
        self.tolerance = IMPLICIT_RELATIVE_TOLERANCE[precision] * max(1.0, float(scene_size))
        self.max_iterations = max_iterations
        self.max_iterations_used = 0
        self.threads = int(threads)
        self._pool = None
        if self.threads > 1 and not self.device.is_cuda:
            wp.load_module("warp_kelvin.kernels", device=self.device, recursive=True)  # before any thread
        self._vec = PRECISIONS[precision][1]
        self._scalar = PRECISIONS[precision][3]
        self._iterations = None
        self._segments = {}
        self._clock = None  # device scalars (tau_a, tau_b, tau_c, h) per step of a launch sequence
        self.graphs = bool(graphs)
        self._graphs = {}  # (segment, steps, state ptr, scratch ptr) -> wp.Graph, or None once seen
        times = {t for b in self.brushes for t in b.breakpoints()}
        self.breakpoints = np.array(sorted(times), dtype=np.float64)

    # -- states ---------------------------------------------------------------------------------

    def state(self, points):
        """A device array (N,) of vec3 holding ``points`` ((N, 3), scene units)."""
        pts = _as_points(points, self.precision)
        return wp.array(pts, dtype=self._vec, device=self.device)

    # -- segments ---------------------------------------------------------------------------------

    def _pack(self, active, *, time, inside):
        """Device records of the active brushes, the brush each record belongs to, and the compact
        grab records when every record is a plain grab (None otherwise)."""
        records, owners = [], []
        for b in active:
            mine = pack(b, self.material, time=time, inside=inside, velocity=True, targeted=b.targets is not None)
            records += mine
            owners += [b] * len(mine)
        grabs = compact_grabs(records, precision=self.precision, device=self.device)
        return to_device(records, precision=self.precision, device=self.device, segment_start=time), owners, grabs

    def _target_table(self, owners):
        """(records, meshes) uint8 on the device: 1 where the record's brush acts on the mesh (one row
        per record: a pinned or keyed brush packs several)."""
        table = np.ones((len(owners), len(self.mesh_names)), dtype=np.uint8)
        for row, b in zip(table, owners):
            if b.targets is not None:
                row[:] = [name in b.targets for name in self.mesh_names]
        return wp.array(table.reshape(len(owners), len(self.mesh_names)), dtype=wp.uint8, device=self.device)

    def _segment_index(self, t_mid):
        return int(np.searchsorted(self.breakpoints, t_mid, side="right")) - 1

    def _segment(self, t_mid):
        k = self._segment_index(t_mid)
        if k not in self._segments:
            start = float(self.breakpoints[k]) if k >= 0 else 0.0
            active = [b for b in self.brushes if b.start <= t_mid < b.end]
            device_records, owners, grabs = self._pack(active, time=start, inside=t_mid)
            # A pinned stroke with a moving centre re-solves its pins at every stage time.
            moving = [b for b in active if getattr(b, "pins", None) and np.any(b.center_velocity(t_mid) != 0)]
            self._segments[k] = Segment(start, device_records, self._target_table(owners),
                                        active=active if moving else None, grabs=grabs)
        return self._segments[k]

    def _stages(self, t, h):
        """The segment of one step, its brush arrays at t, t + h/2, t + h, and the step's clock
        entry (tau_a, tau_b, tau_c, h)."""
        mid = t + 0.5 * h
        segment = self._segment(mid)
        if segment.active is None:
            return segment, (segment.records,) * 3, self._entry(segment, t, h)
        records = tuple(self._pack(segment.active, time=s, inside=mid)[0] for s in (t, mid, t + h))
        return segment, records, (0.0, 0.0, 0.0, h)

    @staticmethod
    def _entry(segment, t, h):
        """The clock entry of a step inside a segment packed once: its stage times since the
        segment start, and h."""
        return t - segment.start, t + 0.5 * h - segment.start, t + h - segment.start, h

    def _write_clock(self, entries):
        """clock[4 s : 4 s + 4] = entries[s] (grown as needed; growing drops the captured graphs).

        On CUDA the values go through a pinned host buffer with an asynchronous upload; before the
        buffer is rewritten, the previous upload is waited for (it has long finished in practice).
        """
        values = np.asarray(entries, dtype=np.float64).reshape(-1)
        if self._clock is None or self._clock.shape[0] < len(values):
            size = max(len(values), 4 * CLOCK_STRIDE)
            self._clock = wp.zeros(size, dtype=self._scalar, device=self.device)
            self._clock_host = wp.zeros(size, dtype=self._scalar, device="cpu", pinned=self.device.is_cuda)
            self._clock_view = self._clock.numpy() if not self.device.is_cuda else self._clock_host.numpy()
            self._clock_uploaded = None
            self._graphs.clear()
        if not self.device.is_cuda:
            self._clock_view[: len(values)] = values
            return
        if self._clock_uploaded is not None:
            wp.synchronize_event(self._clock_uploaded)
        self._clock_view[: len(values)] = values
        wp.copy(self._clock, self._clock_host, count=len(values))
        self._clock_uploaded = self.device.stream.record_event()

    def is_idle(self, t0, t1):
        """True when no brush is active anywhere in [t0, t1)."""
        return not any(b.start < t1 and b.end > t0 for b in self.brushes)

    # -- stepping ---------------------------------------------------------------------------------

    def _resolve_pending(self, state, t):
        """Brushes starting by time t: fix anchored centres and ``pins_from`` regions to where the
        vertices are now (pins thinned to about the radius; the residual over the region is kept)."""
        due = [i for i, b in enumerate(self.brushes)
               if b.start <= t and (b.anchor is not None or getattr(b, "pins_from", None) is not None)]
        if not due:
            return
        points = state.numpy().astype(np.float64)
        for i in due:
            brush = self.brushes[i]
            if brush.anchor is not None:
                brush = brush.anchored(points[self.mesh_offsets[brush.anchor.mesh] + brush.anchor.vertex])
            if getattr(brush, "pins_from", None) is not None:
                from ..brushes.pins import thin

                region = points[self.pin_regions[i]]
                brush = brush.with_pins(thin(region, 0.5 * brush.radius))
                self.pin_residuals[brush.name or f"brush {i}"] = brush.pin_residual(self.material, region,
                                                                                    time=brush.start)
            self.brushes[i] = brush
        self._segments.clear()
        self._graphs.clear()

    def step(self, state_in, state_out, t, h):
        """One step from absolute time t to t + h, written to ``state_out`` (the caller swaps).

        The step must not straddle a breakpoint (``advance`` splits steps so that none does).
        """
        self._resolve_pending(state_in, t + 0.5 * h)
        launch, entry, _ = self._step_launch(t, h)
        self._write_clock([entry])
        launch(state_in, state_out, 0)
        if self.integrator is Integrator.IMPLICIT_EULER:
            used = int(self._iterations.numpy().max()) if self.vertex_count else 0
            if used > self.max_iterations:
                stuck = int((self._iterations.numpy() > self.max_iterations).sum())
                raise ConvergenceError(
                    f"implicit Euler did not converge for {stuck} vertices in {self.max_iterations} "
                    f"iterations at t = {t:.6g} s (h = {h:.3g} s): use more substeps or rk4")
            self.max_iterations_used = max(self.max_iterations_used, used)

    def _step_launch(self, t, h):
        """(launch(state_in, state_out, slot), clock entry, segment) for the step from t to t + h;
        the launch reads its times from clock[slot : slot + 4]."""
        segment, records, entry = self._stages(t, h)
        targets, device = segment.targets, self.device
        if self.integrator is Integrator.IMPLICIT_EULER:
            if self._iterations is None:
                self._iterations = wp.zeros(self.vertex_count, dtype=wp.int32, device=device)
            tolerance = self._scalar(self.tolerance)

            def launch(a, b, slot):
                self._over_slices(lambda sl: launch_implicit_euler(
                    records, targets, self.mesh_index[sl], self._clock, slot, tolerance, self.max_iterations,
                    a[sl], b[sl], self._iterations[sl], device=device))
        elif self.integrator is Integrator.RK4 and segment.grabs is not None and segment.active is None:
            grabs = (segment.grabs,) * 3

            def launch(a, b, slot):
                self._over_slices(lambda sl: launch_rk4_grabs(grabs, self._clock, slot, a[sl], b[sl], device=device))
        else:
            kernel = launch_rk4 if self.integrator is Integrator.RK4 else launch_euler

            def launch(a, b, slot):
                self._over_slices(lambda sl: kernel(records, targets, self.mesh_index[sl], self._clock, slot, a[sl],
                                                    b[sl], device=device))
        return launch, entry, segment

    def _over_slices(self, launch):
        """Run ``launch(slice)`` over the vertex array: whole, or on the CPU in ``threads`` disjoint
        slices from Python threads (Warp releases the GIL during CPU launches; every vertex is
        independent, so the result is bitwise the same)."""
        if self.threads <= 1 or self.device.is_cuda or self.vertex_count < self.threads * CPU_LANES:
            launch(slice(0, self.vertex_count))
            return
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="warp-kelvin")
        # Slice edges on multiples of the CPU kernels' lane blocks: every vertex keeps its SIMD lane.
        edges = np.linspace(0, self.vertex_count // CPU_LANES, self.threads + 1).astype(int) * CPU_LANES
        edges[-1] = self.vertex_count
        futures = [self._pool.submit(launch, slice(int(a), int(b))) for a, b in zip(edges[:-1], edges[1:])]
        for f in futures:
            f.result()

    # -- rest-mode dynamic brushes ------------------------------------------------------------------

    @property
    def has_rest_dynamics(self) -> bool:
        return any(b.dynamic and b.evaluation == "rest" for b in self.brushes)

    def _rest_records(self, *, velocity):
        key = ("rest", velocity)
        if key not in self._segments:
            rest = [b for b in self.brushes if b.dynamic and b.evaluation == "rest"]
            records, owners = [], []
            for b in rest:
                mine = pack(b, self.material, time=b.start, velocity=velocity, targeted=b.targets is not None)
                records += mine
                owners += [b] * len(mine)
            self._segments[key] = (to_device(records, precision=self.precision, device=self.device),
                                   self._target_table(owners))
        return self._segments[key]

    def rest_field(self, state, rest, t, out, *, velocity=False):
        """Σ u_k(X, t) (or its time derivative) of the rest-mode dynamic brushes at the rest positions."""
        self._resolve_pending(state, t)
        records, targets = self._rest_records(velocity=velocity)
        launch_evaluate(records, targets, self.mesh_index, self._scalar(t), rest, out, device=self.device)

    def add(self, points, u, out):
        """out = points + u on the device."""
        launch_add_displacement(points, u, out, device=self.device)

    def velocity(self, state, t, out):
        """Write Σ v(x, t) (units/s) at the positions in ``state`` to ``out`` (right-continuous in t)."""
        self._resolve_pending(state, t)
        segment, records, entry = self._stages(t, 0.0)
        launch_evaluate(records[0], segment.targets, self.mesh_index, self._scalar(entry[0]), state, out,
                        device=self.device)

    def substeps(self, t0, t1, steps):
        """The (t, h) steps covering [t0, t1]: ``steps`` equal steps, each cut at every breakpoint."""
        edges = np.linspace(t0, t1, steps + 1)
        inside = self.breakpoints[(self.breakpoints > t0) & (self.breakpoints < t1)]
        cuts = np.union1d(edges, inside)
        out = []
        for a, b in zip(cuts[:-1], cuts[1:]):
            if b - a > 1e-12 * max(1.0, abs(b)) and not self.is_idle(a, b):
                out.append((float(a), float(b - a)))
        return out

    def advance(self, state, scratch, t0, t1, *, steps):
        """Integrate from t0 to t1 in ``steps`` substeps; returns (state, scratch) after swapping.

        On CUDA (with ``graphs``), a span whose substeps all lie in one segment whose brushes are
        packed once (no per-stage pin solves) is launched as a CUDA graph: the second time such a
        span comes (same segment, substep count and buffers) its launches are captured, and from
        then on every such span is one clock upload and one graph launch. Same kernels, same
        clock values: the result is bitwise that of the step-by-step launches.
        """
        plan = self.substeps(t0, t1, steps)
        if self.graphs and self.device.is_cuda and plan and self.integrator is not Integrator.IMPLICIT_EULER:
            done = self._advance_graph(state, scratch, plan)
            if done is not None:
                return done
        for t, h in plan:
            self.step(state, scratch, t, h)
            state, scratch = scratch, state
        return state, scratch

    def _advance_graph(self, state, scratch, plan):
        """advance() as a CUDA graph, or None when the span does not qualify."""
        first, last = (t + 0.5 * h for t, h in (plan[0], plan[-1]))
        self._resolve_pending(state, first)
        k = self._segment_index(first)
        segment = self._segment(first)
        if self._segment_index(last) != k or segment.active is not None:  # segments follow time
            return None
        self._write_clock([self._entry(segment, t, h) for t, h in plan])
        key = (k, len(plan), state.ptr, scratch.ptr)
        graph = self._graphs.get(key, False)
        if graph is False:  # the first time, launch eagerly (loads the modules, packs)
            self._graphs[key] = None
            self._launch_all([self._step_launch(t, h) for t, h in plan], state, scratch)
        else:
            if graph is None:
                launches = [self._step_launch(t, h) for t, h in plan]
                with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                    self._launch_all(launches, state, scratch)
                graph = self._graphs[key] = capture.graph
            wp.capture_launch(graph)
        return (state, scratch) if len(plan) % 2 == 0 else (scratch, state)

    @staticmethod
    def _launch_all(launches, state, scratch):
        for s, (launch, _, _) in enumerate(launches):
            launch(state, scratch, s * CLOCK_STRIDE)
            state, scratch = scratch, state


def integrate(brushes, points, *, material, t0=0.0, t1=None, steps=1, integrator="rk4",
              precision="float64", device="cpu", max_iterations=100):
    """Move ``points`` through the brushes' velocity fields from t0 to t1 (default: the last event end).

    Returns:
        (N, 3) NumPy array of the final positions, in ``precision``.
    """
    brushes, material, pts = check_brushes(brushes), check_material(material), check_points(points)
    t0, t1 = check_time(t0, key="t0"), check_time(t1, key="t1", optional=True)
    steps, max_iterations = check_steps(steps), check_count(max_iterations, key="max_iterations")
    check_precision(precision)
    device = check_device(device)
    if t1 is not None and t1 < t0:
        raise SceneError("t1 is before t0", key="t1", value=t1, allowed=f"a time ≥ t0 ({t0:g})")
    if t1 is None:
        t1 = max((b.end for b in brushes), default=t0)
    sim = Simulator(brushes, material=material, vertex_count=len(pts), integrator=integrator,
                    precision=precision, device=device, scene_size=float(np.abs(pts).max(initial=0.0)),
                    max_iterations=max_iterations)
    state, scratch = sim.state(pts), sim.state(pts)
    state, _ = sim.advance(state, scratch, t0, t1, steps=steps)
    return state.numpy().reshape(-1, 3).copy()
