"""The packed brush record shared by every field kernel, in both precisions.

One record describes one active brush over one timeline segment: its centre at the segment start
and the centre's constant velocity inside the segment, plus the parameters of its family. Both
records (``BrushF32``, ``BrushF64``) are generated from the one field list below; they differ only
in the precision of positions and loads. The host fills them (``warp_kelvin.sim.packing``);
kernels only read them.
"""

import warp as wp

# (name, type, meaning). Types in capitals follow the record's precision: SCALAR, VEC3, MAT33, VEC4.
# The ladder and the dynamic parameters are float64 in both records: a compound's nodes and
# weight are formed in float64 (then evaluated in the record's precision, see field.py), and
# sharp and dynamic Kelvinlets are evaluated in float64.
RECORD_FIELDS = (
    ("kind", wp.int32, "BrushKind"),
    ("falloff", wp.int32, "Falloff (classic brushes)"),
    ("kernel", wp.int32, "SharpKernel (Kelvinlet grabs)"),
    ("scale_count", wp.int32, "Kelvinlets: 1, 2 or 3"),
    ("targeted", wp.int32, "1: consult the target table, 0: acts on every mesh"),
    ("center", "VEC3", "at the segment start"),
    ("center_velocity", "VEC3", "constant inside the segment"),
    ("vector", "VEC3", "grab force f (Kelvinlet) or translation (classic), per second"),
    ("matrix", "MAT33", "force matrix F (Kelvinlet affine) or generator L (classic), per second"),
    ("direction", "VEC3", "vector fields: w (translate) or the unit axis a (rotate)"),
    ("eps", wp.vec3d, "scale ladder ε_i (vector fields: inner, outer radius)"),
    ("weights", wp.vec3d, "compound weights w_i"),
    ("a", wp.float64, "1/(4πμ)"),
    ("b", wp.float64, "a/(4(1−ν))"),
    ("inv_radius", "SCALAR", "classic brushes: 1/radius"),
    ("grab_terms", "VEC4", "single-scale regularized grab: (ε², a − b, aε²/2, b), the hot path"),
    ("response", wp.int32, "Response (dynamic Kelvinlets)"),
    ("pressure", wp.int32, "0 at ν = ½ (no pressure wave)"),
    ("onset", wp.float64, "when this load term starts, seconds after the segment start"),
    ("alpha", wp.float64, "pressure wave speed"),
    ("beta", wp.float64, "shear wave speed"),
    ("density", wp.float64, "ρ"),
)


def _record(name, scalar, vec3, mat33, vec4):
    precision = {"SCALAR": scalar, "VEC3": vec3, "MAT33": mat33, "VEC4": vec4}
    annotations = {field: precision.get(kind, kind) for field, kind, _ in RECORD_FIELDS}
    doc = f"Packed brush record, {scalar.__name__} positions and loads (fields: RECORD_FIELDS)."
    return wp.struct(type(name, (), {"__annotations__": annotations, "__module__": __name__, "__doc__": doc}))


BrushF32 = _record("BrushF32", wp.float32, wp.vec3f, wp.mat33f, wp.vec4f)
BrushF64 = _record("BrushF64", wp.float64, wp.vec3d, wp.mat33d, wp.vec4d)
