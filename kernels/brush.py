"""The packed brush record shared by every field kernel, in both precisions.

Records differ only in the precision of positions and loads. One record describes one active brush over one timeline segment: its centre at the segment
start and the centre's constant velocity inside the segment, plus the parameters of its family.
The host fills these (``warp_kelvin.packing``); kernels only read them.
"""

import warp as wp

# Brush families (mirrors warp_kelvin.packing.BrushKind).
KIND_KELVINLET_GRAB = wp.constant(0)
KIND_KELVINLET_AFFINE = wp.constant(1)
KIND_CLASSIC = wp.constant(2)
KIND_FIELD_TRANSLATE = wp.constant(3)
KIND_FIELD_ROTATE = wp.constant(4)
KIND_DYNAMIC_GRAB = wp.constant(5)
KIND_DYNAMIC_AFFINE = wp.constant(6)

# Classic falloffs (mirrors warp_kelvin.brushes.Falloff).
FALLOFF_SMOOTH = wp.constant(0)
FALLOFF_LINEAR = wp.constant(1)
FALLOFF_CONSTANT = wp.constant(2)
FALLOFF_GAUSSIAN = wp.constant(3)


@wp.struct
class BrushF32:
    kind: wp.int32
    falloff: wp.int32  # classic brushes
    kernel: wp.int32  # Kelvinlet grab: 0 regularized, 1 laplacian, 2 bilaplacian, 3 cusp, 4 cusp-bilaplacian
    scale_count: wp.int32  # Kelvinlets: 1, 2 or 3
    targeted: wp.int32  # 1: consult the target table, 0: acts on every mesh
    center: wp.vec3f  # at the segment start
    center_velocity: wp.vec3f  # constant inside the segment
    vector: wp.vec3f  # grab force f (Kelvinlet) or translation (classic), per second
    matrix: wp.mat33f  # force matrix F (Kelvinlet affine) or generator L (classic), per second
    direction: wp.vec3f  # vector fields: w (translate) or the unit axis a (rotate)
    # The ladder is float64 in both records: compounds are summed in float64 (see field.py).
    eps: wp.vec3d  # scale ladder ε_i (vector fields: inner, outer radius)
    weights: wp.vec3d  # compound weights w_i
    a: wp.float64  # 1/(4πμ)
    b: wp.float64  # a/(4(1−ν))
    inv_radius: wp.float32  # classic brushes
    grab_terms: wp.vec4f  # single-scale regularized grab: (ε², a − b, aε²/2, b), the hot path
    # Dynamic Kelvinlets (float64 in both records: evaluated in float64)
    response: wp.int32  # 0 pulse, 1 push, 2 ∂t pulse
    pressure: wp.int32  # 0 at ν = ½ (no pressure wave)
    onset: wp.float64  # when this load term starts, seconds after the segment start
    alpha: wp.float64  # pressure wave speed
    beta: wp.float64  # shear wave speed
    density: wp.float64


@wp.struct
class BrushF64:
    kind: wp.int32
    falloff: wp.int32
    kernel: wp.int32
    scale_count: wp.int32
    targeted: wp.int32
    center: wp.vec3d
    center_velocity: wp.vec3d
    vector: wp.vec3d
    matrix: wp.mat33d
    direction: wp.vec3d
    eps: wp.vec3d
    weights: wp.vec3d
    a: wp.float64
    b: wp.float64
    inv_radius: wp.float64
    grab_terms: wp.vec4d
    response: wp.int32
    pressure: wp.int32
    onset: wp.float64
    alpha: wp.float64
    beta: wp.float64
    density: wp.float64
