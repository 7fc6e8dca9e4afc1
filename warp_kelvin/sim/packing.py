"""Packing brushes into the device records the kernels read (``BrushF32``/``BrushF64``).

Brushes describe their fields as terms (``warp_kelvin.brushes.fields``); one function per family
maps a term to the host-side image of its record (``Packed``), and ``to_device`` uploads them.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, cast

import numpy as np
import warp as wp

from warp_kelvin.kernels import (
    AFFINE_ROWS,
    CLASSIC_ROWS,
    COMPOUND_ROWS,
    CUSP_BILAPLACIAN_CUTOFF,
    FIELD_ROWS,
    GRAB_ROWS,
    SHARP_ROWS,
    BrushF32,
    BrushF64,
)
from warp_kelvin.kernels.constants import AffineVariant, BrushKind, SharpKernel

from ..brushes.fields import ClassicTerm, DynamicTerm, KelvinletTerm, VectorFieldTerm
from ..material import Material


# precision -> (brush record, vec3 type, NumPy dtype, Warp scalar type)
class Precision(NamedTuple):
    """The types of one precision: its name, brush record, vec3, NumPy dtype and Warp scalar."""

    name: str
    record: type
    vec3: type
    numpy: type
    scalar: type


PRECISIONS: dict[str, Precision] = {
    "float32": Precision("float32", BrushF32, wp.vec3f, np.float32, wp.float32),
    "float64": Precision("float64", BrushF64, wp.vec3d, np.float64, wp.float64),
}


@dataclass
class Packed:
    """Host-side float64 image of one packed brush record (see ``kernels/brush.py``)."""

    kind: BrushKind
    vector: np.ndarray = field(default_factory=lambda: np.zeros(3))
    matrix: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kernel: int = 0
    eps: np.ndarray = field(default_factory=lambda: np.ones(3))
    weights: np.ndarray = field(default_factory=lambda: np.zeros(3))
    scale_count: int = 1
    a: float = 0.0
    b: float = 0.0
    falloff: int = 0
    inv_radius: float = 0.0
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    center_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    targeted: bool = False
    fixed: np.ndarray | None = None  # a pin's Kelvinlet: its own fixed centre
    response: int = 0
    pressure: bool = True
    onset: float = 0.0  # absolute time of a dynamic load term's onset (made relative when packed)
    alpha: float = 0.0
    beta: float = 0.0
    density: float = 1.0

    def scaled(self, factor: float) -> "Packed":
        """The record with its field multiplied by ``factor`` (1/duration turns it into a velocity)."""
        self.vector = self.vector * factor
        self.matrix = self.matrix * factor
        return self


def pack_kelvinlet(term: KelvinletTerm) -> Packed:
    """A regularized, compound or sharp Kelvinlet (grab or affine)."""
    common: dict[str, Any] = dict(eps=term.eps, weights=term.weights, scale_count=term.scale_count, a=term.a,
                                  b=term.b, fixed=term.fixed)
    if term.force is not None:
        return Packed(kind=BrushKind.KELVINLET_GRAB, vector=term.force, kernel=int(term.kernel), **common)
    # a term holds a force or a force matrix
    return Packed(kind=BrushKind.KELVINLET_AFFINE, matrix=cast(np.ndarray, term.force_matrix), **common)


def pack_classic(term: ClassicTerm) -> Packed:
    """A classic falloff brush."""
    return Packed(kind=BrushKind.CLASSIC, vector=term.translation, matrix=term.generator, falloff=int(term.falloff),
                  inv_radius=1.0 / term.radius)


def pack_vector_field(term: VectorFieldTerm) -> Packed:
    """A divergence-free vector-field brush (the record's eps holds the inner and outer radius)."""
    return Packed(kind=BrushKind.FIELD_ROTATE if term.rotate else BrushKind.FIELD_TRANSLATE, vector=term.grad_e,
                  direction=term.direction, eps=np.array([term.inner_radius, term.outer_radius, 0.0]))


def pack_dynamic(term: DynamicTerm) -> Packed:
    """One load term of a dynamic Kelvinlet."""
    common: dict[str, Any] = dict(response=int(term.response), pressure=term.pressure, onset=term.onset,
                                  alpha=term.alpha, beta=term.beta, density=term.density,
                                  eps=np.array([term.radius, 0.0, 0.0]), weights=np.array([1.0, 0.0, 0.0]), a=term.a,
                                  b=term.b)
    if term.force is not None:
        return Packed(kind=BrushKind.DYNAMIC_GRAB, vector=term.force, **common)
    # a term holds a force or a force matrix
    return Packed(kind=BrushKind.DYNAMIC_AFFINE, matrix=cast(np.ndarray, term.force_matrix), **common)


# term type -> its family's function
PACKERS: dict[type, Callable[[Any], Packed]] = {KelvinletTerm: pack_kelvinlet, ClassicTerm: pack_classic,
                                               VectorFieldTerm: pack_vector_field, DynamicTerm: pack_dynamic}


def pack_terms(terms: Sequence[object]) -> list[Packed]:
    """Host-side records of a list of field terms, one family function each."""
    return [PACKERS[type(term)](term) for term in terms]


def pack(brush: Any, material: Material, *, time: float, velocity: bool, inside: float | None = None,
         targeted: bool = False) -> list[Packed]:
    """Pack one brush (one or more records) with its centre where it is at absolute ``time``.

    Args:
        velocity: True for the velocity field (generator / duration, moving centre); False for
            the generator itself at a fixed centre (what ``wk.displacement`` returns).
        inside: a time inside the segment, for the stroke velocity (default ``time``; a stage
            at a segment's end passes its midpoint).
    """
    inside = time if inside is None else inside
    center = brush.center_at(time)
    if brush.dynamic:  # load terms at a fixed centre, already velocities when asked for
        records = pack_terms(brush.load_terms(material, velocity=velocity))
        for packed in records:
            packed.targeted = targeted
            packed.center = center
        return records
    records = pack_terms(brush.field_terms(material, center=center, time=inside))
    for packed in records:
        packed.targeted = targeted
        packed.center = center if packed.fixed is None else packed.fixed
        if velocity:
            if packed.fixed is None:
                packed.center_velocity = brush.center_velocity(inside)
            packed.scaled(1.0 / brush.duration)
    return records


def is_plain_grab(p: Packed) -> bool:
    """A record the compact grab kernel can take: single-scale regularized grab on every mesh."""
    return (p.kind == BrushKind.KELVINLET_GRAB and p.scale_count == 1 and p.kernel == SharpKernel.REGULARIZED
            and not p.targeted)


def grabs_to_device(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device") -> wp.array:
    """The compact records of plain grabs (all must be) as a ``wp.array`` of vec4f/vec4d rows,
    GRAB_ROWS per grab: (centre, ε²), (centre velocity, a − b), (force, aε²/2), (b, 0, 0, 0)."""
    rows = np.zeros((len(packed_list), GRAB_ROWS, 4), dtype=np.float64)
    for row, p in zip(rows, packed_list):
        e2 = float(p.eps[0]) ** 2
        row[0] = (*p.center, e2)
        row[1] = (*p.center_velocity, p.a - p.b)
        row[2] = (*p.vector, 0.5 * p.a * e2)
        row[3, 0] = p.b
    dtype, vec4 = (np.float32, wp.vec4f) if precision == "float32" else (np.float64, wp.vec4d)
    return wp.array(rows.reshape(-1, 4).astype(dtype), dtype=vec4, device=device)


def is_plain_affine(p: Packed) -> bool:
    """A record the compact affine lanes can take: a single-scale regularized twist, scale, pinch or
    affine Kelvinlet on every mesh."""
    return (p.kind == BrushKind.KELVINLET_AFFINE and p.scale_count == 1 and p.kernel == SharpKernel.REGULARIZED
            and not p.targeted)


def affine_variant(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, AffineVariant]:
    """(S, w, variant) of a force matrix F = S + W: S = (F + Fᵀ)/2, W r = w × r, and the parts that are
    exactly nonzero (a twist's F is a rotation, a scale's isotropic, a pinch's symmetric)."""
    S = 0.5 * (F + F.T)
    W = 0.5 * (F - F.T)
    w = np.array([W[2, 1], W[0, 2], W[1, 0]])
    if not S.any():
        return S, w, AffineVariant.ROTATION
    if not w.any():
        isotropic = np.array_equal(S, S[0, 0] * np.eye(3))
        return S, w, AffineVariant.ISOTROPIC if isotropic else AffineVariant.SYMMETRIC
    return S, w, AffineVariant.GENERAL


def affines_to_device(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device") -> wp.array:
    """The compact records of plain affine Kelvinlets (all must be) as vec4f/vec4d rows, AFFINE_ROWS
    per record: (centre, ε²), (centre velocity, tr F), (S00, S11, S22, a), (S01, S02, S12, (3/2)aε²),
    (w, b), (variant, 0, 0, 0), with F = S + W split by ``affine_variant``."""
    rows = np.zeros((len(packed_list), AFFINE_ROWS, 4), dtype=np.float64)
    for row, p in zip(rows, packed_list):
        e2 = float(p.eps[0]) ** 2
        F = np.asarray(p.matrix, dtype=np.float64)
        S, w, variant = affine_variant(F)
        row[0] = (*p.center, e2)
        row[1] = (*p.center_velocity, np.trace(F))
        row[2] = (S[0, 0], S[1, 1], S[2, 2], p.a)
        row[3] = (S[0, 1], S[0, 2], S[1, 2], 1.5 * p.a * e2)
        row[4] = (*w, p.b)
        row[5, 0] = int(variant)
    dtype, vec4 = (np.float32, wp.vec4f) if precision == "float32" else (np.float64, wp.vec4d)
    return wp.array(rows.reshape(-1, 4).astype(dtype), dtype=vec4, device=device)


def is_plain_compound(p: Packed) -> bool:
    """A record the compact compound lanes can take: a bi- or tri-scale regularized grab or affine
    Kelvinlet on every mesh."""
    return (p.kind in (BrushKind.KELVINLET_GRAB, BrushKind.KELVINLET_AFFINE) and p.scale_count in (2, 3)
            and p.kernel == SharpKernel.REGULARIZED and not p.targeted)


def compounds_to_device(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device") -> wp.array:
    """The compact records of bi-/tri-scale Kelvinlets (all must be) as vec4f/vec4d rows, COMPOUND_ROWS
    per record: (centre, x0), (centre velocity, x1), (f or F row 0, x2), (F row 1, tr F), (F row 2,
    variant), (k0, k1, k2, k3), with the divided-difference nodes x_i = ε_i² (a repeated node for
    bi-scale), variant = 1 for tri-scale + 2 for affine, and with c = w1(x1 − x2)[(x1 − x3)] the
    constants (c(a − b), ca/2, cb, 0) of a grab or (cb, c(b − a), 1.5ca, 3cb) of an affine record
    (kernels/lanes.py, compound_lanes), all formed in float64."""
    rows = np.zeros((len(packed_list), COMPOUND_ROWS, 4), dtype=np.float64)
    for row, p in zip(rows, packed_list):
        x1, x2 = float(p.eps[0]) ** 2, float(p.eps[1]) ** 2
        tri = p.scale_count == 3
        x3 = float(p.eps[2]) ** 2 if tri else x2
        c = float(p.weights[0]) * (x1 - x2) * ((x1 - x3) if tri else 1.0)
        affine = p.kind == BrushKind.KELVINLET_AFFINE
        F = np.asarray(p.matrix, dtype=np.float64) if affine else np.zeros((3, 3))
        row[0] = (*p.center, x1)
        row[1] = (*p.center_velocity, x2)
        row[2] = (*(F[0] if affine else p.vector), x3)
        row[3] = (*F[1], np.trace(F))
        row[4] = (*F[2], int(tri) + 2 * int(affine))
        a, b = c * p.a, c * p.b
        row[5] = (b, b - a, 1.5 * a, 3.0 * b) if affine else (a - b, 0.5 * a, b, 0.0)
    return _rows(rows, precision, device)


def is_lane_classic(p: Packed) -> bool:
    """A classic falloff brush on every mesh (the compact classic lanes take it)."""
    return p.kind == BrushKind.CLASSIC and not p.targeted


def classics_to_device(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device") -> wp.array:
    """The compact records of classic brushes (all must be) as vec4f/vec4d rows, CLASSIC_ROWS per
    record: (centre, 1/R²), (centre velocity, falloff), (L row i, Δ_i) for i = 0, 1, 2."""
    rows = np.zeros((len(packed_list), CLASSIC_ROWS, 4), dtype=np.float64)
    for row, p in zip(rows, packed_list):
        L = np.asarray(p.matrix, dtype=np.float64)
        row[0] = (*p.center, p.inv_radius ** 2)
        row[1] = (*p.center_velocity, int(p.falloff))
        for i in range(3):
            row[2 + i] = (*L[i], p.vector[i])
    return _rows(rows, precision, device)


def is_lane_field(p: Packed) -> bool:
    """A vector-field brush on every mesh (the compact vector-field lanes take it); a rotation's ∇e
    must be parallel to its axis (∇e = ω a, as ``field.rotate`` makes it)."""
    if p.kind == BrushKind.FIELD_ROTATE:
        g, a = np.asarray(p.vector, np.float64), np.asarray(p.direction, np.float64)
        if np.linalg.norm(np.cross(g, a)) > 1e-12 * np.linalg.norm(g) * np.linalg.norm(a):
            return False
    return p.kind in (BrushKind.FIELD_TRANSLATE, BrushKind.FIELD_ROTATE) and not p.targeted


def fields_to_device(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device") -> wp.array:
    """The compact records of vector-field brushes (all must be) as vec4f/vec4d rows, FIELD_ROWS per
    record: (centre, r_i w), (centre velocity, w), (D = ∇e × ∇f, 0) of a translation or (ω a, |a|²)
    of a rotation, (the axis a, 30 w), w = 1/(r_o − r_i)."""
    rows = np.zeros((len(packed_list), FIELD_ROWS, 4), dtype=np.float64)
    for row, p in zip(rows, packed_list):
        inner, outer = float(p.eps[0]), float(p.eps[1])
        rotate = p.kind == BrushKind.FIELD_ROTATE
        w = 1.0 / (outer - inner)
        row[0] = (*p.center, inner * w)
        row[1] = (*p.center_velocity, w)
        a = np.asarray(p.direction, np.float64)
        row[2] = (*p.vector, a @ a) if rotate else (*np.cross(p.vector, a), 0.0)
        row[3] = (*a, 30.0 * w)
    return _rows(rows, precision, device)


def is_lane_sharp(p: Packed) -> bool:
    """A sharp Kelvinlet grab on every mesh (the compact sharp lanes take it)."""
    return (p.kind == BrushKind.KELVINLET_GRAB and p.scale_count == 1 and p.kernel != SharpKernel.REGULARIZED
            and not p.targeted)


def sharps_to_device(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device") -> wp.array:
    """The compact records of sharp Kelvinlets (all must be) as vec4f/vec4d rows, SHARP_ROWS per
    record: (centre, ε² or the cusp bi-Laplacian's cutoff), (centre velocity, kernel), (f, ε or 1/ε²),
    (k0, k1, k2, k3), the kernel's constants (kernels/lanes.py, sharp_lanes) formed in float64."""
    rows = np.zeros((len(packed_list), SHARP_ROWS, 4), dtype=np.float64)
    for row, p in zip(rows, packed_list):
        e, a, b = float(p.eps[0]), p.a, p.b
        kernel = SharpKernel(p.kernel)
        row[0] = (*p.center, e * e)
        row[1] = (*p.center_velocity, int(kernel))
        row[2] = (*p.vector, e)
        if kernel is SharpKernel.LAPLACIAN:
            row[3] = (b / e ** 3, 7.5 * a / e ** 3, -3.0 * b / e ** 5, 0.0)
        elif kernel is SharpKernel.BILAPLACIAN:
            row[3] = (472.5 * a / e ** 5, -(315.0 * a + 105.0 * b) / e ** 5, 945.0 * b / e ** 7, 0.0)
        elif kernel is SharpKernel.CUSP:
            row[3] = (a, 2.0 * b, 0.0, 0.0)
        else:
            row[0, 3] = CUSP_BILAPLACIAN_CUTOFF[precision]
            row[2, 3] = 1.0 / (e * e)
            row[3] = (9.0 * (a - 0.5 * b) / e ** 5, (21.0 * a + 7.0 * b) / (a - 0.5 * b), 9.0 * b / e ** 7, 1.0 / e)
    return _rows(rows, precision, device)


def _rows(rows: np.ndarray, precision: str, device: "str | wp.Device") -> wp.array:
    """(records, rows, 4) float64 as a wp.array of vec4f/vec4d rows in ``precision``."""
    dtype, vec4 = (np.float32, wp.vec4f) if precision == "float32" else (np.float64, wp.vec4d)
    return wp.array(rows.reshape(-1, 4).astype(dtype), dtype=vec4, device=device)


# compact grab, affine, compound, classic, vector-field and sharp rows (kernels/grab.py, MIXED_FAMILIES)
Mixed = tuple[wp.array, wp.array, wp.array, wp.array, wp.array, wp.array]

# each family of the mixed lane kernel: which records it takes, and its rows
LANE_FAMILIES: tuple[tuple[Callable[[Packed], bool], Callable[..., wp.array]], ...] = (
    (is_plain_grab, grabs_to_device), (is_plain_affine, affines_to_device), (is_plain_compound, compounds_to_device),
    (is_lane_classic, classics_to_device), (is_lane_field, fields_to_device), (is_lane_sharp, sharps_to_device))


# The float32 sharp lanes scale by ε; below this radius their powers (up to 1/ε⁷) leave float32's
# range, and such records take the general kernel, which evaluates sharp kernels in float64.
SHARP_FLOAT32_MIN_RADIUS = 1e-3


def lane_sharps_fit(packed_list: Sequence[Packed], *, precision: str) -> bool:
    """False when a sharp record among ``packed_list`` is too small for the float32 sharp lanes."""
    return precision != "float32" or not any(is_lane_sharp(p) and float(p.eps[0]) < SHARP_FLOAT32_MIN_RADIUS
                                             for p in packed_list)


def compact_mixed(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device") -> Mixed | None:
    """The rows of each family of LANE_FAMILIES when every record belongs to one of them and not all
    are plain grabs (the mixed lane kernels of kernels/grab.py take them), else None."""
    if not lane_sharps_fit(packed_list, precision=precision):
        return None
    families = [[p for p in packed_list if takes(p)] for takes, _ in LANE_FAMILIES]
    if len(families[0]) == len(packed_list) or sum(map(len, families)) != len(packed_list):
        return None
    dtype = wp.vec4f if precision == "float32" else wp.vec4d
    return cast(Mixed, tuple(to_rows(records, precision=precision, device=device) if records else
                             wp.zeros(0, dtype=dtype, device=device)
                             for records, (_, to_rows) in zip(families, LANE_FAMILIES)))


def compact_grabs(packed_list: Sequence[Packed], *, precision: str,
                  device: "str | wp.Device") -> wp.array | None:
    """The compact grab records of ``packed_list`` when every record is a plain grab (the kernels of
    kernels/grab.py take them), else None."""
    if packed_list and all(is_plain_grab(p) for p in packed_list):
        return grabs_to_device(packed_list, precision=precision, device=device)
    return None


def to_device(packed_list: Sequence[Packed], *, precision: str, device: "str | wp.Device",
              segment_start: float = 0.0) -> wp.array:
    """A ``wp.array`` of brush records (one per packed brush) on ``device``; dynamic onsets are
    stored relative to ``segment_start`` (the time the kernels' tau counts from)."""
    p_types = PRECISIONS[precision]
    struct, vec, scalar = p_types.record, p_types.vec3, p_types.scalar
    if not packed_list:
        return wp.zeros(0, dtype=struct, device=device)
    records = []
    for p in packed_list:
        s = struct()
        s.kind = int(p.kind)
        s.falloff = int(p.falloff)
        s.kernel = int(p.kernel)
        s.direction = vec(*p.direction)
        s.scale_count = int(p.scale_count)
        s.targeted = int(p.targeted)
        s.center = vec(*p.center)
        s.center_velocity = vec(*p.center_velocity)
        s.vector = vec(*p.vector)
        s.matrix = type(s.matrix)(*np.asarray(p.matrix, dtype=np.float64).ravel())
        s.eps = wp.vec3d(*p.eps)
        s.weights = wp.vec3d(*p.weights)
        s.a = wp.float64(p.a)
        s.b = wp.float64(p.b)
        s.inv_radius = scalar(p.inv_radius)
        e2 = float(p.eps[0]) ** 2
        s.grab_terms = type(s.grab_terms)(e2, p.a - p.b, 0.5 * p.a * e2, p.b)
        s.response = int(p.response)
        s.pressure = int(p.pressure)
        s.onset = wp.float64(p.onset - segment_start)
        s.alpha = wp.float64(p.alpha)
        s.beta = wp.float64(p.beta)
        s.density = wp.float64(p.density)
        records.append(s)
    return wp.array(records, dtype=struct, device=device)
