"""Gradients of scene brushes with respect to the parameters users write, against central differences.

Every static family the differentiable scene kernels take (kernels/differentiable.py, ``SceneBake``):
calibrated and raw Kelvinlets (grab ``displacement``/``force``, twist ``axis``+``angle``/``torque``, scale
``factor``/``strength``, pinch ``matrix``/``force_matrix``, affine ``gradient``/``force_matrix``; single-, bi-
and tri-scale), the sharp Kelvinlets, the classic brushes (grab, twist, scale, shear × four falloffs) and the
vector-field brushes. Each parameter — centre, radii, load, and for Kelvinlets ν and μ (through a and b: the
calibration's dependence on them included) — is checked through the static field, one RK4 step and 8 RK4
steps. The reference is a central difference of the production forward path (``wk.displacement`` /
``wk.integrate`` of the brush rebuilt from perturbed parameters), which shares no code with the differentiable
kernels. Points whose RK4 stages come near a kink of the field (a classic falloff at d = 1, linear's at 0, a
vector field's radii, the cusp's centre) are left out: a central difference across a kink is not a derivative.
"""

import dataclasses

import numpy as np
import pytest

import warp_kelvin as wk
from warp_kelvin.kernels.differentiable import Calibration, SceneKind
from warp_kelvin.sim.gradients import SceneArrays, SceneBake, SceneBrush

from .helpers import seed

MATERIAL = wk.Material(poisson_ratio=0.4, shear_modulus=1.3)
TOLERANCE = 1e-5
MODES = ("field", 1, 8)  # the static field, one RK4 step, 8 RK4 steps
STF_BASIS = [np.array(m, np.float64) for m in (
    [[0, 1, 0], [1, 0, 0], [0, 0, 0]], [[0, 0, 1], [0, 0, 0], [1, 0, 0]], [[0, 0, 0], [0, 0, 1], [0, 1, 0]],
    [[1, 0, 0], [0, -1, 0], [0, 0, 0]], [[0, 0, 0], [0, 1, 0], [0, 0, -1]])]


def _tuple(a):
    a = np.asarray(a, np.float64)
    return tuple(map(float, a)) if a.ndim == 1 else tuple(tuple(map(float, row)) for row in a)


def _axis(rng):
    v = rng.normal(size=3)
    return _tuple(v / np.linalg.norm(v))


def _stf(rng, size):
    G = rng.normal(size=(3, 3)) * size
    return 0.5 * (G + G.T) - np.trace(G) / 3.0 * np.eye(3)


def _kelvinlet(name, rng, scales):
    """A Kelvinlet of one parameterization, radius 0.3, of a deformation comparable to a tenth of the radius."""
    common = dict(center=tuple(rng.uniform(-0.05, 0.05, 3)), radius=0.3, scales=scales, scale_ratio=1.3)
    gain = (1.0, 4.0, 15.0)[scales - 1]  # raw loads of compounds cancel: stronger loads
    if name == "grab.displacement":
        return wk.KelvinletGrab(displacement=_tuple(rng.normal(size=3) * 0.06), **common)
    if name == "grab.force":
        return wk.KelvinletGrab(force=_tuple(rng.normal(size=3) * 0.2 * gain), **common)
    if name == "twist.angle":
        return wk.KelvinletTwist(axis=_axis(rng), angle=float(rng.uniform(0.3, 0.7)), **common)
    if name == "twist.torque":
        return wk.KelvinletTwist(torque=_tuple(rng.normal(size=3) * 0.02 * gain), **common)
    if name == "scale.factor":
        return wk.KelvinletScale(factor=float(rng.uniform(0.1, 0.3)), **common)
    if name == "scale.strength":
        return wk.KelvinletScale(strength=float(rng.uniform(0.01, 0.03) * gain), **common)
    if name == "pinch.matrix":
        return wk.KelvinletPinch(matrix=_tuple(_stf(rng, 0.2)), **common)
    if name == "pinch.force_matrix":
        return wk.KelvinletPinch(force_matrix=_tuple(_stf(rng, 0.02 * gain)), **common)
    if name == "affine.gradient":
        return wk.KelvinletAffine(gradient=_tuple(rng.normal(size=(3, 3)) * 0.15), **common)
    return wk.KelvinletAffine(force_matrix=_tuple(rng.normal(size=(3, 3)) * 0.02 * gain), **common)


def _sharp(kernel, load, rng):
    common = dict(center=tuple(rng.uniform(-0.05, 0.05, 3)), radius=0.3, kernel=kernel)
    if load == "displacement":
        return wk.KelvinletGrab(displacement=_tuple(rng.normal(size=3) * 0.06), **common)
    f = wk.KelvinletGrab(force=(1.0, 0.0, 0.0), **common)  # a raw force moving the centre by about 0.06
    coefficient = f.center_coefficient(MATERIAL)
    return wk.KelvinletGrab(force=_tuple(rng.normal(size=3) * 0.06 / coefficient), **common)


def _classic(name, falloff, rng):
    common = dict(center=tuple(rng.uniform(-0.05, 0.05, 3)), radius=0.5, falloff=falloff)
    if name == "grab":
        return wk.ClassicGrab(displacement=_tuple(rng.normal(size=3) * 0.06), **common)
    if name == "twist":
        return wk.ClassicTwist(axis=_axis(rng), angle=float(rng.uniform(0.3, 0.7)), **common)
    if name == "scale":
        return wk.ClassicScale(factor=float(rng.uniform(0.1, 0.3)), **common)
    return wk.ClassicShear(matrix=_tuple(rng.normal(size=(3, 3)) * 0.15), **common)


def _vector_field(name, rng):
    common = dict(center=tuple(rng.uniform(-0.05, 0.05, 3)), inner_radius=0.15, outer_radius=0.45)
    if name == "translate":
        return wk.FieldTranslate(displacement=_tuple(rng.normal(size=3) * 0.06), **common)
    return wk.FieldRotate(axis=_axis(rng), angle=float(rng.uniform(0.3, 0.7)), **common)


KELVINLETS = ("grab.displacement", "grab.force", "twist.angle", "twist.torque", "scale.factor", "scale.strength",
              "pinch.matrix", "pinch.force_matrix", "affine.gradient", "affine.force_matrix")
CASES = {}
for _name in KELVINLETS:
    for _scales in (1, 2, 3) if not _name.endswith(("force", "torque", "strength", "force_matrix")) else (1,):
        CASES[f"kelvinlet.{_name}.x{_scales}"] = lambda rng, n=_name, s=_scales: _kelvinlet(n, rng, s)
for _kernel in ("laplacian", "bilaplacian", "cusp", "cusp-bilaplacian"):
    for _load in ("displacement", "force"):
        CASES[f"sharp.{_kernel}.{_load}"] = lambda rng, k=_kernel, ld=_load: _sharp(k, ld, rng)
for _name in ("grab", "twist", "scale", "shear"):
    for _falloff in ("smooth", "linear", "constant", "gaussian"):
        CASES[f"classic.{_name}.{_falloff}"] = lambda rng, n=_name, f=_falloff: _classic(n, f, rng)
for _name in ("translate", "rotate"):
    CASES[f"field.{_name}"] = lambda rng, n=_name: _vector_field(n, rng)


# -- the production forward path -------------------------------------------------------------------------------


def _production(brushes, pts, mode, material=MATERIAL, integrator="rk4"):
    if mode == "field":
        return wk.displacement(brushes, pts, material=material)
    return wk.integrate(brushes, pts, material=material, t0=0.0, t1=1.0, steps=mode, integrator=integrator)


def _loss(brushes, pts, weights, mode, material=MATERIAL, integrator="rk4"):
    return float(np.sum(weights * (_production(brushes, pts, mode, material, integrator) - pts)))


def _moved(g, tau):
    """The brush with its centre where a drag stroke has it at time tau."""
    if g.calibration is Calibration.DISPLACEMENT:
        return dataclasses.replace(g.brush, center=_tuple(g.center + tau * g.vector))
    return g.brush


def _stages(g, pts, mode):
    """[(points, tau)] where the production path evaluates the field (RK4 stages, by wk.displacement)."""
    if mode == "field":
        return [(pts, 0.0)]
    h, x, out = 1.0 / mode, pts, []
    for k in range(mode):
        t = k * h
        v = lambda y, tau: (out.append((y, tau)), wk.displacement([_moved(g, tau)], y, material=MATERIAL))[1]  # noqa: E731
        k1 = v(x, t)
        k2 = v(x + 0.5 * h * k1, t + 0.5 * h)
        k3 = v(x + 0.5 * h * k2, t + 0.5 * h)
        k4 = v(x + h * k3, t + h)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return out


def _kinks(g):
    """Distances from the centre (scene units) where the field is not smooth, for the kink filter."""
    if g.kind is SceneKind.CLASSIC:
        return [0.0, g.radius] if g.brush.falloff == "linear" else [g.radius]
    if g.kind in (SceneKind.FIELD_TRANSLATE, SceneKind.FIELD_ROTATE):
        return [g.radius, g.outer]
    if g.kind is SceneKind.SHARP_GRAB and g.brush.kernel == "cusp":
        return [0.0]
    return []


def _points(g, rng, mode, count=30, margin=2e-3):
    """``count`` random points whose RK4 stages stay ``margin``·scale away from every kink."""
    pts = rng.uniform(-0.4, 0.4, size=(3 * count, 3))
    kinks = _kinks(g)
    if kinks:
        scale = max(kinks)
        keep = np.ones(len(pts), bool)
        for y, tau in _stages(g, pts, mode):
            s = np.linalg.norm(y - (g.center + (tau * g.vector if g.calibration is Calibration.DISPLACEMENT else 0)),
                               axis=1)
            for kink in kinks:
                keep &= np.abs(s - kink) > margin * scale
        pts = pts[keep]
    assert len(pts) >= count
    return pts[:count]


# -- the check ---------------------------------------------------------------------------------------------------


def _directions(g, name):
    """Perturbation directions of one parameter (pinches stay symmetric trace-free)."""
    value = g.values()[name]
    if value.ndim == 0:
        return [np.array(1.0)]
    if value.ndim == 1:
        return list(np.eye(3))
    if type(g.brush) is wk.KelvinletPinch:
        return STF_BASIS
    return [np.eye(9)[k].reshape(3, 3) for k in range(9)]


def _step(name, g):
    """1e-6 of the parameter's size (raw sharp forces are tiny); an axis must stay unit within 1e-6 (the
    brush's check): 1e-7 along it."""
    if g.keys[name] == "axis":
        return 1e-7
    size = float(np.abs(g.values()[name]).max())
    return 1e-6 * (size if name not in ("center", "radius", "outer") and size > 0 else 1.0)


def _material_losses(brush, pts, weights, mode, key, h, integrator):
    values = dataclasses.asdict(MATERIAL)
    plus = wk.Material(**{**values, key: values[key] + h})
    minus = wk.Material(**{**values, key: values[key] - h})
    return (_loss([brush], pts, weights, mode, plus, integrator)
            - _loss([brush], pts, weights, mode, minus, integrator)) / (2 * h)


def gradient_errors(case, mode, integrator="rk4"):
    """{parameter group: (relative error, max |central difference|)} for one case and mode."""
    rng = np.random.default_rng(seed("scene-gradient", case, mode))
    brush = CASES[case](rng)
    g = SceneBrush.from_brush(brush)
    pts = _points(g, rng, mode)
    weights = rng.normal(size=pts.shape)
    params = SceneArrays([g], MATERIAL)
    bake = SceneBake(params, pts, integrator=integrator, steps=1 if mode == "field" else mode, checkpoint_every=3)
    if mode == "field":
        moved = bake.field().numpy()
        bake.field_backward(weights)
    else:
        moved = bake.forward().numpy() - pts
        bake.backward(weights)
    np.testing.assert_allclose(moved + (0 if mode == "field" else pts), _production([brush], pts, mode,
                                                                                    integrator=integrator),
                               rtol=0, atol=1e-13)
    assert np.abs(moved).max() > 1e-3  # a real deformation
    grads = params.gradients()
    errors = {}
    for name in g.keys:
        h = _step(name, g)
        value = g.values()[name]
        analytic, numeric = [], []
        for E in _directions(g, name):
            analytic.append(float(np.sum(grads[name][0] * E)))
            plus = _loss([g.to_brush(**{name: value + h * E})], pts, weights, mode, integrator=integrator)
            minus = _loss([g.to_brush(**{name: value - h * E})], pts, weights, mode, integrator=integrator)
            numeric.append((plus - minus) / (2 * h))
        errors[g.keys[name]] = _relative(analytic, numeric)
    if g.kind in (SceneKind.CLASSIC, SceneKind.FIELD_TRANSLATE, SceneKind.FIELD_ROTATE):
        assert not grads["a"].any() and not grads["b"].any()  # no material in these fields
    else:
        material = params.material_gradients(MATERIAL)
        for key in ("poisson_ratio", "shear_modulus"):
            numeric = _material_losses(brush, pts, weights, mode, key, 1e-5, integrator)
            errors[key] = _relative([material[key]], [numeric])
    return errors


def _relative(analytic, numeric):
    analytic, numeric = np.asarray(analytic), np.asarray(numeric)
    scale = np.abs(numeric).max()
    # A parameter the field does not depend on (a constant falloff's radius, a calibrated brush's μ): both ~0.
    if scale < 1e-9:
        return (float(np.abs(analytic).max()), float(scale))
    return (float(np.abs(analytic - numeric).max() / scale), float(scale))


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m if m == "field" else f"rk4x{m}")
@pytest.mark.parametrize("case", list(CASES))
def test_scene_gradient_matches_central_differences_of_the_production_path(case, mode):
    for key, (error, scale) in gradient_errors(case, mode).items():
        if scale < 1e-9:
            assert error < 1e-9, key
        else:
            assert error <= TOLERANCE, (key, error)


@pytest.mark.parametrize("case", ["kelvinlet.grab.displacement.x2", "kelvinlet.affine.gradient.x3",
                                  "sharp.cusp.displacement", "classic.grab.gaussian", "field.translate"])
def test_scene_gradient_through_8_euler_steps(case):
    for key, (error, scale) in gradient_errors(case, 8, integrator="euler").items():
        assert error < 1e-9 if scale < 1e-9 else error <= TOLERANCE, (key, error)


def test_mixed_scene_directional_derivative_through_8_steps():
    """Several families at once (the sum over brushes): one directional derivative in every parameter."""
    rng = np.random.default_rng(seed("scene-mixed"))
    brushes = [CASES[c](rng) for c in ("kelvinlet.grab.displacement.x2", "kelvinlet.twist.angle.x1",
                                       "sharp.bilaplacian.displacement", "classic.shear.smooth", "field.rotate")]
    scene = [SceneBrush.from_brush(b) for b in brushes]
    pts = rng.uniform(-0.4, 0.4, size=(40, 3))
    pts = pts[np.all([np.abs(np.linalg.norm(pts - g.center, axis=1) - k) > 0.02 for g in scene
                      for k in _kinks(g)], axis=0)]
    weights = rng.normal(size=pts.shape)
    params = SceneArrays(scene, MATERIAL)
    bake = SceneBake(params, pts, steps=8, checkpoint_every=3)
    bake.forward()
    bake.backward(weights)
    grads = params.gradients()
    h = 1e-7
    directions = [{name: rng.normal(size=np.shape(v)) for name, v in g.values().items()} for g in scene]
    analytic = sum(float(np.sum(grads[name][k] * d)) for k, ds in enumerate(directions) for name, d in ds.items())
    perturbed = [[g.to_brush(**{n: g.values()[n] + sign * h * d for n, d in ds.items()})
                  for g, ds in zip(scene, directions)] for sign in (1, -1)]
    numeric = (_loss(perturbed[0], pts, weights, 8) - _loss(perturbed[1], pts, weights, 8)) / (2 * h)
    assert abs(analytic - numeric) <= TOLERANCE * abs(numeric)


def test_scene_brush_refuses_what_it_cannot_differentiate():
    with pytest.raises(wk.SceneError):
        SceneBrush.from_brush(wk.KelvinletGrab(center=(0, 0, 0), radius=0.3, force=(0, 1, 0), duration=2.0))
    with pytest.raises(wk.SceneError):
        SceneBrush.from_brush(wk.KelvinletGrab(radius=0.3, path=((0, 0, 0, 0), (1, 0, 0, 1))))
    with pytest.raises(wk.SceneError):
        SceneBrush.from_brush(wk.KelvinletGrab(center=(0, 0, 0), radius=0.3, force=(0, 1, 0), pins=((1, 0, 0),)))
