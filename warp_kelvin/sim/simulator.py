"""The simulator: advances vertex positions through the brushes' velocity fields.

It is composed of small parts, each in its own module: the pure ``Schedule`` (breakpoints and
substeps), the ``Events`` (anchors and pin regions resolved when their events start), the packed
``Segments``, the ``DeviceClock`` the step kernels read their times from, the ``Stepper`` (which
kernel steps a segment), the ``SliceRunner`` (CPU threads) and the ``GraphCache`` (CUDA graphs).
"""

from collections.abc import Callable, Sequence
from typing import Self

import numpy as np
import warp as wp

from warp_kelvin.kernels import launch_evaluate

from ..errors import SceneError
from ..material import Material
from .arguments import check_brushes, check_count, check_device, check_material, check_points, check_steps, check_time
from .clock import DeviceClock
from .closed_form import closed_form_brushes
from .displacement import _as_points, check_precision
from .events import Events
from .graphs import GraphCache
from .model import BrushModel
from .packing import PRECISIONS
from .schedule import Schedule
from .segments import Packer, Segments, entry
from .stepping import Integrator, Stepper
from .threads import SliceRunner

MAX_THREADS = 65_536  # CPU launches split over at most this many Python threads


class Simulator:
    """Steps the vertices of a ``BrushModel`` through the velocity fields of its brushes.

    Use it as a context manager (or call ``close()``) to shut its CPU threads down.

    Args:
        model: the ``BrushModel``.
        integrator: ``"euler"``, ``"rk4"`` (default) or ``"implicit-euler"``.
        precision: ``"float32"`` (default) or ``"float64"``.
        device: Warp device.
        max_iterations: iteration cap of implicit Euler; hitting it raises ConvergenceError.
        threads: CPU launches split over this many Python threads (disjoint vertex slices).
        graphs: on CUDA, replay each frame's substeps as one captured CUDA graph (see ``advance``).
    """

    def __init__(self, model: BrushModel, *, integrator: str = "rk4", precision: str = "float32",
                 device: "str | wp.Device" = "cpu", max_iterations: int = 100, threads: int = 1,
                 graphs: bool = True) -> None:
        check_precision(precision)
        try:
            self.integrator = Integrator(integrator)
        except ValueError:
            raise SceneError("unknown integrator", key="integrator", value=integrator,
                             allowed=", ".join(i.value for i in Integrator)) from None
        if not isinstance(model, BrushModel):
            raise SceneError("the simulator takes a BrushModel", key="model", value=type(model).__name__,
                             allowed="wk.BrushModel(brushes=..., material=..., vertex_count=...)")
        threads = check_count(threads, key="threads", high=MAX_THREADS)
        max_iterations = check_count(max_iterations, key="max_iterations")
        self.model = model
        self.precision = PRECISIONS[precision]
        self.device = wp.get_device(device)
        self.vertex_count = model.vertex_count
        self.mesh_index = wp.array(model.mesh_index, dtype=wp.int32, device=self.device)
        self.schedule = Schedule(model.brushes)
        self.events = Events(model)
        packer = Packer(model.material, model.mesh_names, precision=precision, device=self.device)
        self.segments = Segments(self.events, self.schedule, packer)
        self.clock = DeviceClock(self.precision.scalar, self.device)
        self.runner = SliceRunner(model.vertex_count, threads=threads, device=self.device)
        self.stepper = Stepper(self.integrator, precision=self.precision, mesh_index=self.mesh_index,
                               clock=self.clock, runner=self.runner, scene_size=model.scene_size,
                               max_iterations=max_iterations)
        self.graphs = bool(graphs)
        self.graph_cache = GraphCache(self.device)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Shut down the CPU thread pool (the simulator stays usable; a later step starts a new one)."""
        self.runner.close()

    @property
    def pin_residuals(self) -> dict[str, float]:
        """Brush name -> max |u| over its ``pins_from`` region relative to the brush's scale."""
        return self.events.pin_residuals

    def state(self, points: np.ndarray) -> wp.array:
        """A device array (N,) of vec3 holding ``points`` ((N, 3), scene units)."""
        points = check_points(points)
        if len(points) != self.vertex_count:
            raise SceneError("one point per vertex of the model is needed", key="points", value=points.shape,
                             allowed=f"({self.vertex_count}, 3)")
        return wp.array(_as_points(points, self.precision.name), dtype=self.precision.vec3, device=self.device)

    def _check_states(self, *states: object) -> None:
        """State arrays this simulator made (``state``): its vertex count, precision and device."""
        for state in states:
            if not isinstance(state, wp.array) or state.shape != (self.vertex_count,) or \
                    state.dtype is not self.precision.vec3 or state.device != self.device:
                what = (f"a {type(state).__name__}" if not isinstance(state, wp.array) else
                        f"an array of shape {state.shape}, {getattr(state.dtype, '__name__', state.dtype)} on "
                        f"{state.device}")
                raise SceneError(f"not a state of this simulator ({what})", key="state",
                                 allowed=f"sim.state(points): ({self.vertex_count},) {self.precision.vec3.__name__} "
                                         f"on {self.device}")

    def resolve(self, state: wp.array, t: float) -> None:
        """Resolve the events starting by time t (anchors, pin regions) from the positions in ``state``."""
        if self.events.resolve(state, t):
            self.segments.clear()
            self.graph_cache.clear()

    def _write_clock(self, entries: Sequence[Sequence[float]]) -> None:
        if self.clock.write(entries):
            self.graph_cache.clear()

    def step(self, state_in: wp.array, state_out: wp.array, t: float, h: float) -> None:
        """One step from absolute time t to t + h, written to ``state_out`` (the caller swaps).

        The step must not straddle a breakpoint (``advance`` splits steps so that none does).
        """
        t, h = check_time(t, key="t"), check_time(h, key="h")
        if not h > 0.0:
            raise SceneError("the step must be longer than zero", key="h", value=h, allowed="h > 0")
        self._check_states(state_in, state_out)
        self._step(state_in, state_out, t, h)

    def _step(self, state_in: wp.array, state_out: wp.array, t: float, h: float) -> None:
        """``step`` of checked arguments (``advance`` checks its own once, not every substep)."""
        self.resolve(state_in, t + 0.5 * h)
        if self.segments.settle(state_in, t):
            self.graph_cache.clear()
        segment, records, clock_entry = self.segments.stages(t, h)
        launch = self.stepper.launch(segment, records)
        self._write_clock([clock_entry])
        launch(state_in, state_out, 0)
        self.stepper.check(t, h)

    def advance(self, state: wp.array, scratch: wp.array, t0: float, t1: float, *, steps: int,
                stops: Sequence[float] = (),
                on_stop: Callable[[float, wp.array], object] | None = None) -> tuple[wp.array, wp.array]:
        """Integrate from t0 to t1 in ``steps`` substeps; returns (state, scratch) after swapping.

        ``on_stop(t, state)`` is called once for each distinct time of ``stops`` inside (t0, t1], with
        the state at that time (the steps are cut there).

        On CUDA (with ``graphs``), a span with no stops whose substeps all lie in one segment packed
        once (no per-stage pin solves) is launched as a CUDA graph: the second time such a span
        comes (same segment, substep count and buffers) its launches are captured, and from then
        on every such span is one clock upload and one graph launch. Same kernels, same clock
        values: the result is bitwise that of the step-by-step launches.
        """
        t0, t1, steps = check_time(t0, key="t0"), check_time(t1, key="t1"), check_steps(steps)
        if t1 < t0:
            raise SceneError("t1 is before t0", key="t1", value=t1, allowed=f"a time ≥ t0 ({t0:g})")
        self._check_states(state, scratch)
        pending = sorted({float(s) for s in stops if t0 < s <= t1})
        plan = self.schedule.substeps(t0, t1, steps, cuts=pending)
        if pending and on_stop is None:
            raise TypeError("advance(): stops inside (t0, t1] need on_stop")
        if not pending and self.graphs and self.device.is_cuda and plan and \
                self.integrator is not Integrator.IMPLICIT_EULER and self._advance_graph(state, scratch, plan):
            return (state, scratch) if len(plan) % 2 == 0 else (scratch, state)
        for t, h in plan:
            while pending and t >= pending[0] - 1e-12 * max(1.0, abs(pending[0])):
                assert on_stop is not None  # checked above
                on_stop(pending.pop(0), state)
            self._step(state, scratch, t, h)
            state, scratch = scratch, state
        for s in pending:
            assert on_stop is not None  # checked above
            on_stop(s, state)
        return state, scratch

    def _advance_graph(self, state: wp.array, scratch: wp.array, plan: list[tuple[float, float]]) -> bool:
        """advance() as a CUDA graph; False when the span does not qualify."""
        first, last = (t + 0.5 * h for t, h in (plan[0], plan[-1]))
        self.resolve(state, first)
        if self.segments.settle(state, plan[0][0]):
            self.graph_cache.clear()
        k = self.schedule.segment_index(first)
        segment = self.segments.at(first)
        if self.schedule.segment_index(last) != k or segment.active is not None:
            return False
        self._write_clock([entry(segment, t, h) for t, h in plan])

        def launch_all() -> None:  # called only until the span is captured: a replay needs no launch
            steps = [self.segments.stages(t, h)[:2] for t, h in plan]
            if all(seg is steps[0][0] for seg, _ in steps):
                self.stepper.launch_span(*steps[0], len(plan))(state, scratch, 0)
                return
            a, b = state, scratch
            for s, (seg, records) in enumerate(steps):
                self.stepper.launch(seg, records)(a, b, s * self.clock.stride)
                a, b = b, a

        self.graph_cache.run((self.segments.key(first), len(plan), state.ptr, scratch.ptr), launch_all)
        return True

    def velocity(self, state: wp.array, t: float, out: wp.array) -> None:
        """Write Σ v(x, t) (units/s) at the positions in ``state`` to ``out`` (right-continuous in t)."""
        self.resolve(state, t)
        segment, records, clock_entry = self.segments.stages(t, 0.0)
        launch_evaluate(records[0], segment.targets, self.mesh_index, self.precision.scalar(clock_entry[0]), state,
                        out, device=self.device)


def integrate(brushes: object, points: object, *, material: Material, t0: float = 0.0, t1: float | None = None,
              steps: int = 1, integrator: str = "rk4", precision: str = "float64", device: "str | wp.Device" = "cpu",
              max_iterations: int = 100) -> np.ndarray:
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
    if len(pts) == 0:  # no points: nothing moves
        return pts.astype(np.float64 if precision == "float64" else np.float32)
    closed = closed_form_brushes(brushes)
    if closed:
        i = closed[0]
        raise SceneError(f"brush {i} ({brushes[i].type}) is evaluated in closed form (evaluation = "
                         f"{brushes[i].evaluation!r}): it has no velocity field to integrate; take it with "
                         "wk.displacement(..., time=t), bake it in a scene (wk.bake), or make it "
                         "evaluation = 'advected'", key=f"brushes[{i}].evaluation", value=brushes[i].evaluation,
                         allowed="'advected' for a dynamic brush in wk.integrate")
    if t1 is None:
        t1 = max((b.end for b in brushes), default=t0)
    model = BrushModel(brushes, material=material, vertex_count=len(pts),
                       scene_size=float(np.abs(pts).max(initial=0.0)))
    with Simulator(model, integrator=integrator, precision=precision, device=device,
                   max_iterations=max_iterations) as sim:
        state, scratch = sim.state(pts), sim.state(pts)
        state, _ = sim.advance(state, scratch, t0, t1, steps=steps)
    return state.numpy().reshape(-1, 3).copy()
