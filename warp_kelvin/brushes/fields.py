"""What a brush's field is, family by family: the terms a brush describes itself by.

A brush (static or dynamic) resolves, at a given time and centre, to one or more terms. Each term
is a closed-form field of one family with all of its parameters in float64; ``sim.packing`` maps
every family's terms to the records the kernels read. Terms of static brushes are generators
(the displacement of the whole event), centred where the packer puts them unless ``fixed``.
"""

from dataclasses import dataclass, field

import numpy as np

from warp_kelvin.kernels.constants import Falloff, Response, SharpKernel


def _zeros3() -> np.ndarray:

    return np.zeros(3)


@dataclass
class KelvinletTerm:
    """A regularized (possibly compound) or sharp Kelvinlet (de Goes & James 2017, 2019).

    Attributes:
        force: (3,) grab force f, or None for an affine term.
        force_matrix: (3, 3) force matrix F of an affine term (twist, scale, pinch), or None.
        eps: (3,) scale ladder ε_i (unused scales 0).
        weights: (3,) compound weights w_i.
        scale_count: 1, 2 or 3.
        a, b: 1/(4πμ) and a/(4(1 − ν)).
        kernel: the grab's Kelvinlet (sharp kernels are single-scale grabs).
        fixed: (3,) the term's own centre (a pin's Kelvinlet), or None: the brush's centre.
    """

    eps: np.ndarray
    weights: np.ndarray
    scale_count: int
    a: float
    b: float
    force: np.ndarray | None = None
    force_matrix: np.ndarray | None = None
    kernel: SharpKernel = SharpKernel.REGULARIZED
    fixed: np.ndarray | None = None


@dataclass
class ClassicTerm:
    """A classic falloff brush: w(|r|/radius)·(translation + generator r).

    Attributes:
        translation: (3,) grab translation Δ.
        generator: (3, 3) linear generator L (twist, scale, shear).
        falloff: the falloff w.
        radius: the support radius R.
    """

    falloff: Falloff
    radius: float
    translation: np.ndarray = field(default_factory=_zeros3)
    generator: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))


@dataclass
class VectorFieldTerm:
    """A divergence-free vector-field brush v = ∇p × ∇q (von Funck et al. 2006).

    Attributes:
        rotate: True for a rotation (e = ω a·r, f = ½|a × r|²), False for a translation
            (e = grad_e·r, f = direction·r).
        grad_e: (3,) ∇e: |d| u (translate) or ω a (rotate).
        direction: (3,) w (translate) or the unit axis a (rotate).
        inner_radius, outer_radius: full transformation inside r_i, zero outside r_o.
    """

    rotate: bool
    grad_e: np.ndarray
    direction: np.ndarray
    inner_radius: float
    outer_radius: float


@dataclass
class DynamicTerm:
    """One load term of a dynamic Kelvinlet (de Goes & James 2018): a pulse, push or pulse rate.

    Attributes:
        force: (3,) grab force f, or None for an affine term.
        force_matrix: (3, 3) force matrix F, or None.
        onset: absolute time of the load's onset, seconds.
        response: which response of the load (displacement or its rate).
        radius: ε.
        alpha, beta: pressure and shear wave speeds (alpha 0 without a pressure wave).
        pressure: False at ν = ½ (no pressure wave).
        density: ρ.
        a, b: 1/(4πμ) and a/(4(1 − ν)).
    """

    onset: float
    response: Response
    radius: float
    alpha: float
    beta: float
    pressure: bool
    density: float
    a: float
    b: float
    force: np.ndarray | None = None
    force_matrix: np.ndarray | None = None


FieldTerm = KelvinletTerm | ClassicTerm | VectorFieldTerm | DynamicTerm
