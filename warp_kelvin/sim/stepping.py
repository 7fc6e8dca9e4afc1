"""One step's launch for each integrator: which kernel runs a segment, and implicit Euler's check."""

from collections.abc import Callable
from enum import StrEnum
from typing import TYPE_CHECKING

import warp as wp

from warp_kelvin.kernels import launch_euler, launch_implicit_euler, launch_rk4, launch_rk4_grabs, launch_rk4_mixed
from warp_kelvin.kernels.dynamic_lanes import launch_rk4_dynamic, launch_stage_coefficients
from warp_kelvin.kernels.dynamic_lanes import prepare as prepare_dynamic
from warp_kelvin.kernels.grab import prepare_mixed

from ..errors import ConvergenceError

if TYPE_CHECKING:
    from .clock import DeviceClock
    from .packing import Precision
    from .segments import Segment
    from .threads import SliceRunner

# launch(state_in, state_out, slot): one step whose times are at clock[slot : slot + 4]
Launch = Callable[[wp.array, wp.array, int], None]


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
        elif self.integrator is Integrator.RK4 and segment.dynamic is not None and segment.active is None:
            d = segment.dynamic
            if run.threads > 1:
                prepare_dynamic(d.statics, self.clock.scalar, device)

            def launch(a: wp.array, b: wp.array, slot: int) -> None:
                launch_stage_coefficients(d.dgrabs, d.dgrab_coeffs, d.daffines, d.daffine_coeffs, self.clock.array,
                                          slot, device=device)
                run(lambda sl: launch_rk4_dynamic(d.grabs, d.dgrabs, d.dgrab_coeffs, d.daffines, d.daffine_coeffs,
                                                  self.clock.array, slot, a[sl], b[sl], device=device,
                                                  statics=d.statics))
        else:
            kernel = launch_rk4 if self.integrator is Integrator.RK4 else launch_euler

            def launch(a: wp.array, b: wp.array, slot: int) -> None:
                run(lambda sl: kernel(records, targets, mesh_index[sl], self.clock.array, slot, a[sl], b[sl],
                                      device=device))
        return launch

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
