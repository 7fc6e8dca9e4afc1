"""Linearity and superposition of the static fields, as properties over random brushes and points.

Kelvinlets solve a linear PDE, and the classic and vector-field brushes are linear in their load
for a fixed centre: the field of k·load is k times the field of load, and the field of several
brushes is the sum of their fields. Checked in float64 against the kernels' own single-brush
results, on brushes and points drawn by hypothesis.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import warp_kelvin as wk

MATERIAL = wk.Material(shear_modulus=1.3, poisson_ratio=0.37)
finite = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite)
radius = st.floats(min_value=0.05, max_value=1.0)
scales = st.integers(min_value=1, max_value=3)


@st.composite
def raw_kelvinlet(draw):
    """A raw (linear in its load) regularized Kelvinlet of any family and scale count."""
    common = {"center": draw(vec3), "radius": draw(radius), "scales": draw(scales)}
    kind = draw(st.sampled_from(["grab", "twist", "scale", "affine"]))
    if kind == "grab":
        return {"type": "kelvinlet.grab", "force": draw(vec3), **common}
    if kind == "twist":
        return {"type": "kelvinlet.twist", "torque": draw(vec3), **common}
    if kind == "scale":
        return {"type": "kelvinlet.scale", "strength": draw(finite), **common}
    return {"type": "kelvinlet.affine", "force_matrix": [list(draw(vec3)) for _ in range(3)], **common}


LOAD_KEYS = ("force", "torque", "strength", "force_matrix")


def scaled(table, k):
    out = dict(table)
    for key in LOAD_KEYS:
        if key in out:
            out[key] = (np.asarray(out[key], dtype=np.float64) * k).tolist()
    return out


def field(tables, points):
    return wk.displacement([wk.brush_from_dict(t) for t in tables], points, material=MATERIAL)


def magnitude(tables, points):
    """The size of the terms the fields are sums of: the single-scale field at the points and one
    radius from the centre along each axis (a tri-scale sum cancels by orders of magnitude in the far
    field, and a twist vanishes on its axis, so the result itself is no scale for rounding errors)."""
    sizes = [1e-300]
    for t in tables:
        probes = np.asarray(t["center"]) + t["radius"] * np.vstack([np.eye(3), -np.eye(3)])
        sizes.append(np.abs(field([{**t, "scales": 1}], np.vstack([points, probes]))).max())
    return max(sizes)


points = st.lists(vec3, min_size=1, max_size=40).map(lambda p: np.asarray(p, dtype=np.float64))


@settings(max_examples=40, deadline=None)
@given(table=raw_kelvinlet(), k=st.floats(min_value=-4.0, max_value=4.0), pts=points)
def test_a_raw_kelvinlet_is_linear_in_its_load(table, k, pts):
    u = field([table], pts)
    ku = field([scaled(table, k)], pts)
    np.testing.assert_allclose(ku, k * u, rtol=0, atol=1e-12 * magnitude([table], pts) * max(1.0, abs(k)))


@settings(max_examples=40, deadline=None)
@given(tables=st.lists(raw_kelvinlet(), min_size=2, max_size=5), pts=points)
def test_brushes_superpose(tables, pts):
    together = field(tables, pts)
    parts = [field([t], pts) for t in tables]
    np.testing.assert_allclose(together, np.sum(parts, axis=0), rtol=0, atol=1e-12 * magnitude(tables, pts))


@settings(max_examples=30, deadline=None)
@given(center=vec3, delta=vec3, k=st.floats(min_value=0.1, max_value=3.0), r=radius,
       falloff=st.sampled_from(["smooth", "linear", "constant", "gaussian"]), pts=points)
def test_classic_and_vector_field_translations_scale_with_the_stroke(center, delta, k, r, falloff, pts):
    """A classic grab is linear in Δ; a vector-field translation's generator is too (v = |d| ∇(u·r) × ∇(w·r)
    with u, w fixed by the direction)."""
    grab = {"type": "classic.grab", "center": center, "radius": r, "falloff": falloff, "displacement": delta}
    np.testing.assert_allclose(field([scaled_delta(grab, k)], pts), k * field([grab], pts), rtol=0,
                               atol=1e-12 * max(1.0, np.abs(delta).max()) * k)
    translate = {"type": "field.translate", "center": center, "inner_radius": 0.5 * r, "outer_radius": r,
                 "displacement": delta}
    np.testing.assert_allclose(field([scaled_delta(translate, k)], pts), k * field([translate], pts), rtol=0,
                               atol=1e-12 * max(1.0, np.abs(delta).max()) * k)


def scaled_delta(table, k):
    return {**table, "displacement": [k * c for c in table["displacement"]]}
