"""One step's launch for each integrator: which kernel runs a segment, and implicit Euler's check."""

from collections.abc import Callable
from enum import StrEnum
from typing import TYPE_CHECKING

import warp as wp

from warp_kelvin.kernels import launch_euler, launch_implicit_euler, launch_rk4, launch_rk4_grabs, launch_rk4_mixed
from warp_kelvin.kernels.dynamic_lanes import STAGE_SPREAD, launch_rk4_dynamic, launch_stage_coefficients
from warp_kelvin.kernels.dynamic_lanes import prepare as prepare_dynamic
from warp_kelvin.kernels.grab import prepare_mixed

from ..errors import ConvergenceError
from .vertex_order import morton_order

if TYPE_CHECKING:
    from .clock import DeviceClock
    from .packing import Precision
    from .segments import Segment
    from .threads import SliceRunner

# launch(state_in, state_out, slot): one step whose times are at clock[slot : slot + 4]
Launch = Callable[[wp.array, wp.array, int], None]


# A span's dynamic coefficient rows are written for at most SPAN_STEPS steps by one launch, and
# for no more steps than keep that launch within STAGE_SPREAD threads (6 a record and step), where
# its CUDA blocks are of one thread: its rows then take at most 3 · STAGE_SPREAD / 6 · ROW float64
# values (1.6 MB) per record array, whatever the record count.
SPAN_STEPS = 16


def span_steps(records: int) -> int:
    """How many steps' coefficient rows one launch writes for ``records`` dynamic load terms of one
    array (1 past STAGE_SPREAD / 6 records: then each step writes its own, as without spans)."""
    return max(1, min(SPAN_STEPS, STAGE_SPREAD // (6 * max(records, 1))))


class Integrator(StrEnum):
    """Time integrators of dx/dt = Σ v(x, t)."""

    EULER = "euler"
    RK4 = "rk4"
    IMPLICIT_EULER = "implicit-euler"


# Implicit Euler stops when a fixed-point update moves a vertex by at most this fraction of the
# scene's size (max |coordinate| of the rest pose, at least 1).
IMPLICIT_RELATIVE_TOLERANCE = {"float32": 1e-6, "float64": 1e-12}


class Stepper:
    """Launches of one step: the plain-grab lane kernel for RK4 over segments of plain grabs, the
    mixed lane kernel over segments of lane-capable records (plain grabs and affine Kelvinlets,
    compounds, classic, vector-field and sharp brushes on every mesh), the dynamic lane kernel over
    segments of advected dynamic terms with any of those, the general RK4,
    Euler or implicit Euler kernel otherwise, run over vertex slices by ``runner``.

    Args:
        integrator: an ``Integrator``.
        precision: a ``Precision`` (packing.PRECISIONS).
        mesh_index: (N,) int32 device array.
        clock: the ``DeviceClock``.
        runner: the ``SliceRunner``.
        scene_size: for implicit Euler's tolerance.
        max_iterations: implicit Euler's cap.
    """

    def __init__(self, integrator: Integrator, *, precision: "Precision", mesh_index: wp.array, clock: "DeviceClock",
                 runner: "SliceRunner", scene_size: float, max_iterations: int) -> None:
        self.integrator = integrator
        self.mesh_index = mesh_index
        self.clock = clock
        self.runner = runner
        self.device = runner.device
        self.max_iterations = max_iterations
        self.max_iterations_used = 0
        self.tolerance = precision.scalar(IMPLICIT_RELATIVE_TOLERANCE[precision.name] * max(1.0, float(scene_size)))
        self.iterations: wp.array | None = None
        self.vertex_order: wp.array | None = None  # CUDA's dynamic lanes: made at their first launch
        self._ordered: tuple[wp.array, wp.array] | None = None  # a state pair in that order (a span's steps)
        if integrator is Integrator.IMPLICIT_EULER:
            self.iterations = wp.zeros(runner.vertex_count, dtype=wp.int32, device=self.device)

    def launch(self, segment: "Segment", records: tuple[wp.array, ...]) -> Launch:
        """``launch(state_in, state_out, slot)`` of one step whose times are at clock[slot : slot + 4]."""
        targets, device, mesh_index, run = segment.targets, self.device, self.mesh_index, self.runner
        if self.integrator is Integrator.IMPLICIT_EULER:
            iterations, cap = self.iterations, self.max_iterations
            assert iterations is not None  # allocated for implicit Euler

            def launch(a: wp.array, b: wp.array, slot: int) -> None:
                run(lambda sl: launch_implicit_euler(records, targets, mesh_index[sl], self.clock.array, slot,
                                                     self.tolerance, cap, a[sl], b[sl], iterations[sl],
                                                     device=device))
        elif self.integrator is Integrator.RK4 and segment.grabs is not None and segment.active is None:
            grabs = (segment.grabs,) * 3

            def launch(a: wp.array, b: wp.array, slot: int) -> None:
                run(lambda sl: launch_rk4_grabs(grabs, self.clock.array, slot, a[sl], b[sl], device=device))
        elif self.integrator is Integrator.RK4 and segment.mixed is not None and segment.active is None:
            grab_rows, affine_rows, compound_rows, classic_rows, field_rows, sharp_rows = (
                (rows,) * 3 for rows in segment.mixed)
            if run.threads > 1:  # the family set's kernels made and loaded here, not by two threads at once
                prepare_mixed((grab_rows, affine_rows, compound_rows, classic_rows, field_rows, sharp_rows), device)

            def launch(a: wp.array, b: wp.array, slot: int) -> None:
                run(lambda sl: launch_rk4_mixed(grab_rows, affine_rows, compound_rows, self.clock.array, slot, a[sl],
                                                b[sl], device=device, classics=classic_rows, fields=field_rows,
                                                sharps=sharp_rows))
        elif self._dynamic(segment):
            return self._dynamic_steps(segment, 1)
        else:
            kernel = launch_rk4 if self.integrator is Integrator.RK4 else launch_euler

            def launch(a: wp.array, b: wp.array, slot: int) -> None:
                run(lambda sl: kernel(records, targets, mesh_index[sl], self.clock.array, slot, a[sl], b[sl],
                                      device=device))
        return launch

    def launch_span(self, segment: "Segment", records: tuple[wp.array, ...], steps: int) -> Launch:
        """``launch(state_in, state_out, slot)`` of ``steps`` steps of one segment whose times are at
        clock[slot + CLOCK_STRIDE·s : …] for s < steps, the states alternating from ``state_in``
        (the last step writes ``state_out`` for an odd count, ``state_in`` for an even one).

        The steps are this segment's ``launch`` one after the other, except that a dynamic
        segment's coefficient rows are written for up to ``span_steps`` steps by one launch before
        those steps: on CUDA that launch's time is one thread's chain of float64 operations, about
        the same for one step's threads as for a span's, so a step no longer waits for its own.
        The rows and the results are the same as step by step. (On CUDA, where the dynamic lanes
        take the vertices in an order, the steps between the first and the last of a dynamic span
        run in a state pair of the stepper's own: the buffer the last step does not write is left
        as it was, not given the span's second-to-last state.)"""
        if self._dynamic(segment):
            return self._dynamic_steps(segment, steps)
        stride = self.clock.stride
        step = self.launch(segment, records)

        def launch(a: wp.array, b: wp.array, slot: int) -> None:
            for s in range(steps):
                step(a, b, slot + s * stride)
                a, b = b, a
        return launch

    def _dynamic(self, segment: "Segment") -> bool:
        """Whether ``segment`` runs the dynamic lane kernel (RK4 over advected dynamic terms, packed once)."""
        return self.integrator is Integrator.RK4 and segment.dynamic is not None and segment.active is None

    def _dynamic_steps(self, segment: "Segment", steps: int) -> Launch:
        """``launch_span`` of a dynamic segment (``launch`` for one step): the coefficient rows of up
        to span_steps steps written by one launch, then each step's RK4 launch reading its own."""
        d = segment.dynamic
        assert d is not None  # checked by _dynamic
        stride, device, run, statics = self.clock.stride, self.device, self.runner, d.statics
        if run.threads > 1:  # the kernels made and loaded here, not by two threads at once
            prepare_dynamic(statics, self.clock.scalar, device)
        chunk = min(steps, span_steps(max(d.dgrabs.shape[0], d.daffines.shape[0])))

        def launch(a: wp.array, b: wp.array, slot: int) -> None:
            self._order_from(a, pair=steps > 1)
            order, ordered = self.vertex_order, self._ordered
            # Step k reads ins[k % 2] (the first reads a) and writes outs[k % 2] (the last writes
            # the buffer the states alternating from a give it), each with its vertex order. In an
            # order, the steps between the first and the last run in the ordered pair, unindexed.
            ins, outs = [(a, order), (b, order)], [(b, order), (a, order)]
            if order is not None and ordered is not None and steps > 1:
                ins, outs = [(ordered[1], None), (ordered[0], None)], [(ordered[0], None), (ordered[1], None)]
            for first in range(0, steps, chunk):
                count = min(chunk, steps - first)
                gc, ac = d.span_coeffs(chunk if count > 1 else 1)  # a shorter last chunk: the first rows
                launch_stage_coefficients(d.dgrabs, gc, d.daffines, ac, self.clock.array, slot + first * stride,
                                          device=device, steps=count)
                for s in range(count):
                    g, f = (gc, ac) if chunk == 1 else (gc[3 * s:3 * s + 3], ac[3 * s:3 * s + 3])
                    k = first + s
                    src = (a, order) if k == 0 else ins[k % 2]
                    dst = ((b, a)[k % 2], order) if k == steps - 1 else outs[k % 2]
                    step(src, dst, g, f, slot + k * stride)

        def step(src: tuple[wp.array, wp.array | None], dst: tuple[wp.array, wp.array | None], gc: wp.array,
                 ac: wp.array, slot: int) -> None:
            (a, order_in), (b, order_out) = src, dst
            run(lambda sl: launch_rk4_dynamic(d.grabs, d.dgrabs, gc, d.daffines, ac, self.clock.array, slot, a[sl],
                                              b[sl], device=device, statics=statics, order_in=order_in,
                                              order_out=order_out))
        return launch

    def _order_from(self, state: wp.array, *, pair: bool) -> None:
        """On CUDA, the first time the dynamic lanes run (not while a graph is captured): the
        vertices' Morton order of ``state``, in which those kernels take the vertices from then on,
        and with ``pair`` (a span of steps) a state pair in that order for the steps inside a span,
        if not yet made (vertex_order.py: fewer warps evaluate both a wave's series and its direct
        forms; a result differs only in its last bits). Not on the CPU, whose 16-lane blocks gained
        little from it and lost to the gathers (200k × 16, in turns, twice: dynamic affine 0.18 →
        0.19 of the plain grab, grab 0.26 → 0.24)."""
        device = self.device
        if self.vertex_order is None and device.is_cuda and not device.is_capturing and state.shape[0] > 1:
            self.vertex_order = wp.array(morton_order(state.numpy()), dtype=wp.int32, device=device)
        if pair and self.vertex_order is not None and self._ordered is None and not device.is_capturing:
            self._ordered = (wp.empty_like(state), wp.empty_like(state))

    def check(self, t: float, h: float) -> None:
        """After an implicit Euler step: raise ConvergenceError if a vertex hit the iteration cap."""
        if self.iterations is None:
            return
        counts = self.iterations.numpy()
        used = int(counts.max()) if len(counts) else 0
        if used > self.max_iterations:
            stuck = int((counts > self.max_iterations).sum())
            raise ConvergenceError(
                f"implicit Euler did not converge for {stuck} vertices in {self.max_iterations} "
                f"iterations at t = {t:.6g} s (h = {h:.3g} s): use more substeps or rk4")
        self.max_iterations_used = max(self.max_iterations_used, used)
