"""The closed categories shared by the host and the kernels: one definition each.

Each category is an ``IntEnum`` that the host uses by name; the kernels read the same values as
``wp.constant``s made from its members (``KIND_CLASSIC = wp.constant(int(BrushKind.CLASSIC))``),
so no number is written twice.
"""

from enum import IntEnum

import warp as wp


class BrushKind(IntEnum):
    """Field families of a packed brush record."""

    KELVINLET_GRAB = 0
    KELVINLET_AFFINE = 1
    CLASSIC = 2
    FIELD_TRANSLATE = 3
    FIELD_ROTATE = 4
    DYNAMIC_GRAB = 5
    DYNAMIC_AFFINE = 6


class Falloff(IntEnum):
    """Classic falloffs of d = |x − c|/radius, all 0 for d ≥ 1."""

    SMOOTH = 0  # (1 − d²)³
    LINEAR = 1  # 1 − d
    CONSTANT = 2  # 1
    GAUSSIAN = 3  # (e^(−4.5d²) − e^(−4.5))/(1 − e^(−4.5))


class SharpKernel(IntEnum):
    """The Kelvinlet of a grab: regularized, or one of the sharp Kelvinlets (de Goes & James 2019)."""

    REGULARIZED = 0
    LAPLACIAN = 1
    BILAPLACIAN = 2
    CUSP = 3
    CUSP_BILAPLACIAN = 4

    @property
    def label(self) -> str:
        """The scene file's name of the kernel (``cusp-bilaplacian``)."""
        return self.name.lower().replace("_", "-")


class AffineVariant(IntEnum):
    """Which parts of F = S + W (symmetric, skew) a compact affine lane record has."""

    GENERAL = 0  # both
    ROTATION = 1  # W only, tr F = 0 (a twist)
    ISOTROPIC = 2  # S = sI only (a scale)
    SYMMETRIC = 3  # S only (a pinch)


class Response(IntEnum):
    """Dynamic Kelvinlet responses: impulse (pulse), step (push), and ∂t of the pulse."""

    PULSE = 0
    PUSH = 1
    PULSE_RATE = 2


def _constant(member: IntEnum) -> int:
    return wp.constant(int(member))


KIND_KELVINLET_GRAB = _constant(BrushKind.KELVINLET_GRAB)
KIND_KELVINLET_AFFINE = _constant(BrushKind.KELVINLET_AFFINE)
KIND_CLASSIC = _constant(BrushKind.CLASSIC)
KIND_FIELD_TRANSLATE = _constant(BrushKind.FIELD_TRANSLATE)
KIND_FIELD_ROTATE = _constant(BrushKind.FIELD_ROTATE)
KIND_DYNAMIC_GRAB = _constant(BrushKind.DYNAMIC_GRAB)
KIND_DYNAMIC_AFFINE = _constant(BrushKind.DYNAMIC_AFFINE)

FALLOFF_SMOOTH = _constant(Falloff.SMOOTH)
FALLOFF_LINEAR = _constant(Falloff.LINEAR)
FALLOFF_CONSTANT = _constant(Falloff.CONSTANT)
FALLOFF_GAUSSIAN = _constant(Falloff.GAUSSIAN)

SHARP_REGULARIZED = _constant(SharpKernel.REGULARIZED)
SHARP_LAPLACIAN = _constant(SharpKernel.LAPLACIAN)
SHARP_BILAPLACIAN = _constant(SharpKernel.BILAPLACIAN)
SHARP_CUSP = _constant(SharpKernel.CUSP)
SHARP_CUSP_BILAPLACIAN = _constant(SharpKernel.CUSP_BILAPLACIAN)

AFFINE_ROTATION = _constant(AffineVariant.ROTATION)
AFFINE_ISOTROPIC = _constant(AffineVariant.ISOTROPIC)
AFFINE_SYMMETRIC = _constant(AffineVariant.SYMMETRIC)

RESPONSE_PULSE = _constant(Response.PULSE)
RESPONSE_PUSH = _constant(Response.PUSH)
RESPONSE_PULSE_RATE = _constant(Response.PULSE_RATE)
