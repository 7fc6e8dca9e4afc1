"""Every Warp ``@wp.func``/``@wp.kernel`` of warp-kelvin (installed as ``warp_kelvin.kernels``)."""

from .brush import BrushF32, BrushF64
from .dynamic_records import launch_evaluate_dynamic
from .grab import (
    AFFINE_ROWS,
    GRAB_ROWS,
    launch_evaluate_grabs,
    launch_evaluate_mixed,
    launch_rk4_grabs,
    launch_rk4_mixed,
)
from .integrators import (
    euler_step,
    evaluate_field,
    implicit_euler_step,
    launch_add_displacement,
    launch_add_soft_limited,
    launch_add_soft_limited_rate,
    launch_euler,
    launch_evaluate,
    launch_implicit_euler,
    launch_rk4,
    rk4_step,
)
from .lanes import CLASSIC_ROWS, COMPOUND_ROWS, CUSP_BILAPLACIAN_CUTOFF, FIELD_ROWS, SHARP_ROWS
from .shading import launch_vertex_shading

__all__ = [
    "BrushF32",
    "BrushF64",
    "AFFINE_ROWS",
    "CLASSIC_ROWS",
    "COMPOUND_ROWS",
    "CUSP_BILAPLACIAN_CUTOFF",
    "FIELD_ROWS",
    "GRAB_ROWS",
    "SHARP_ROWS",
    "euler_step",
    "evaluate_field",
    "implicit_euler_step",
    "launch_add_displacement",
    "launch_add_soft_limited",
    "launch_add_soft_limited_rate",
    "launch_euler",
    "launch_evaluate",
    "launch_evaluate_dynamic",
    "launch_evaluate_grabs",
    "launch_evaluate_mixed",
    "launch_implicit_euler",
    "launch_rk4",
    "launch_rk4_grabs",
    "launch_rk4_mixed",
    "launch_vertex_shading",
    "rk4_step",
]
