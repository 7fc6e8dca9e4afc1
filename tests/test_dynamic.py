"""Dynamic Kelvinlets (de Goes & James 2018): reference values, an independent high-precision reference,
physical properties, calibration and the two evaluation modes."""

import math

import numpy as np
import pytest

import warp_kelvin as wk

from . import dynamic_reference as ref
from .helpers import seed

MU, NU, RHO, EPS = 1.0, 0.4, 1.0, 0.5
MATERIAL = wk.Material(shear_modulus=MU, poisson_ratio=NU, density=RHO)
R = [[0.3, 0.2, -0.1]]
F = np.array([[0.2, 0.5, -0.1], [0.0, -0.3, 0.4], [0.1, 0.2, 0.25]])


def grab(profile="step", **keys):
    return wk.DynamicGrab(center=(0, 0, 0), radius=EPS, profile=profile, **({"force": (0, 1.0, 0)} | keys))


@pytest.mark.parametrize(("profile", "t", "expected"), [
    ("impulse", 0.2, (0.0510758378581808, 0.16481038096411, -0.0170252792860603)),
    ("step", 0.2, (0.00404882965157621, 0.0185762182323221, -0.00134960988385874)),
    ("impulse", 1.0, (-0.00217087465079634, 0.0194219359893575, 0.00072362488359878)),
    ("step", 1.0, (0.00858271336131036, 0.116230332437925, -0.00286090445377012)),
])
def test_math_sheet_values(profile, t, expected, device):
    u = wk.displacement(grab(profile), R, material=MATERIAL, time=t, device=device)[0]
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-13)


def test_math_sheet_centre_values():
    pulse = wk.displacement(grab("impulse"), [[0, 0, 0]], material=MATERIAL, time=0.2)[0, 1]
    push = wk.displacement(grab("step"), [[0, 0, 0]], material=MATERIAL, time=1.0)[0, 1]
    assert pulse == pytest.approx(0.408880488734358, abs=1e-13)
    assert push == pytest.approx(0.169566560710735, abs=1e-13)


def sample(rng, n):
    """Points from the centre (where the series is used) out to a few radii, and times."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    radii = EPS * np.concatenate([10 ** rng.uniform(-6, -1, n // 2), rng.uniform(0.1, 4, n - n // 2)])
    return d * radii[:, None], 10 ** rng.uniform(-2, 0.7, n)


RESPONSES = [("impulse", "pulse"), ("step", "push")]


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize(("profile", "response"), RESPONSES)
@pytest.mark.parametrize("nu", [0.4, 0.5])
def test_grab_matches_the_high_precision_reference(profile, response, nu, precision, device):
    rng = np.random.default_rng(seed("grab", profile, nu))
    material = wk.Material(shear_modulus=MU, poisson_ratio=nu, density=RHO)
    pts, times = sample(rng, 16)
    f = np.array([0.3, 1.0, -0.5])
    for t in np.unique(np.round(times, 3)):
        mine = wk.displacement(grab(profile, force=tuple(f)), pts, material=material, time=float(t),
                               device=device, precision=precision)
        theirs = np.array([ref.grab(response, p, f, float(t), EPS, MU, nu, RHO) for p in pts])
        err = np.linalg.norm(mine - theirs, axis=1).max() / np.linalg.norm(theirs, axis=1).max()
        assert err < (1e-9 if precision == "float64" else 1e-5), (t, err)


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize(("profile", "response"), RESPONSES)
def test_affine_matches_the_high_precision_reference(profile, response, precision, device):
    rng = np.random.default_rng(seed("affine", profile))
    pts, times = sample(rng, 12)
    brush = wk.DynamicAffine(center=(0, 0, 0), radius=EPS, profile=profile, force_matrix=F.tolist())
    for t in times[:6]:
        mine = wk.displacement(brush, pts, material=MATERIAL, time=float(t), device=device, precision=precision)
        theirs = np.array([ref.affine(response, p, F, float(t), EPS, MU, NU, RHO) for p in pts])
        err = np.linalg.norm(mine - theirs, axis=1).max() / np.linalg.norm(theirs, axis=1).max()
        assert err < (1e-7 if precision == "float64" else 1e-5), (t, err)


def test_series_and_direct_forms_meet_at_the_switch():
    """Points just inside and outside r = 0.15·S agree with the reference on both sides."""
    for t in (0.05, 1.0):
        S = math.hypot(EPS, math.sqrt(MU / RHO) * t)
        pts = np.array([[0.0, 0.15 * S * (1 - 1e-9), 0.0], [0.0, 0.15 * S * (1 + 1e-9), 0.0]])
        brush = wk.DynamicAffine(center=(0, 0, 0), radius=EPS, force_matrix=F.tolist())
        mine = wk.displacement(brush, pts, material=MATERIAL, time=t)
        theirs = np.array([ref.affine("push", p, F, t, EPS, MU, NU, RHO) for p in pts])
        assert np.abs(mine - theirs).max() / np.abs(theirs).max() < 1e-9


@pytest.mark.parametrize("kind", ["grab", "affine"])
def test_no_nan_or_inf_at_extremes(kind, device):
    pts = np.array([[0, 0, 0], [1e-7 * EPS, 0, 0], [EPS, 0, 0], [0, 1e4 * EPS, 0]])
    for profile in ("impulse", "step"):
        brush = grab(profile) if kind == "grab" else wk.DynamicAffine(center=(0, 0, 0), radius=EPS, profile=profile,
                                                                      force_matrix=F.tolist())
        for nu in (0.0, 0.4, 0.5):
            material = wk.Material(poisson_ratio=nu)
            for t in (1e-9, 1e-3, 1.0, 1e4):
                for precision in ("float32", "float64"):
                    u = wk.displacement(brush, pts, material=material, time=t, device=device, precision=precision)
                    assert np.all(np.isfinite(u)), (profile, nu, t, precision)


def test_zero_before_the_onset():
    for t in (-1.0, 0.0):
        u = wk.displacement(grab("impulse", start=0.5), R, material=MATERIAL, time=0.5 + t)
        assert np.all(u == 0)


def test_pulse_decays():
    u = [np.linalg.norm(wk.displacement(grab("impulse"), R, material=MATERIAL, time=t)) for t in (1, 10, 100)]
    assert u[1] < 1e-4 * u[0] and u[2] < 1e-5 * u[1]


@pytest.mark.parametrize("kind", ["grab", "twist", "scale"])
def test_push_tends_to_the_static_brush(kind):
    pts = np.random.default_rng(4).normal(scale=0.6, size=(30, 3))
    t = 50 * EPS / math.sqrt(MU / RHO)
    if kind == "grab":
        dynamic, static = grab(), wk.KelvinletGrab(center=(0, 0, 0), radius=EPS, force=(0, 1.0, 0))
    elif kind == "twist":
        dynamic = wk.DynamicTwist(center=(0, 0, 0), radius=EPS, axis=(0, 0.6, 0.8), angle=0.7)
        static = wk.KelvinletTwist(center=(0, 0, 0), radius=EPS, axis=(0, 0.6, 0.8), angle=0.7)
    else:
        dynamic = wk.DynamicScale(center=(0, 0, 0), radius=EPS, factor=0.2)
        static = wk.KelvinletScale(center=(0, 0, 0), radius=EPS, factor=0.2)
    u_dyn = wk.displacement(dynamic, pts, material=MATERIAL, time=t)
    u_static = wk.displacement(static, pts, material=MATERIAL)
    assert np.abs(u_dyn - u_static).max() / np.abs(u_static).max() < 1e-6


@pytest.mark.parametrize("kind", ["grab", "affine"])
def test_push_rate_is_the_pulse(kind):
    pts = np.random.default_rng(5).normal(scale=0.6, size=(20, 3))
    make = (lambda p: grab(p)) if kind == "grab" else (
        lambda p: wk.DynamicAffine(center=(0, 0, 0), radius=EPS, profile=p, force_matrix=F.tolist()))
    for t in (0.1, 0.7):
        h = 1e-5
        rate = (wk.displacement(make("step"), pts, material=MATERIAL, time=t + h)
                - wk.displacement(make("step"), pts, material=MATERIAL, time=t - h)) / (2 * h)
        pulse = wk.displacement(make("impulse"), pts, material=MATERIAL, time=t)
        assert np.abs(rate - pulse).max() / np.abs(pulse).max() < 1e-7


def test_initial_velocity_of_the_pulse_is_the_regularized_load():
    """∂t u_pulse(r, 0⁺) = ρ_ε(r) f/ρ with ρ_ε = 15ε⁴/(8π r_e⁷) (ν < ½)."""
    pts = np.random.default_rng(6).normal(scale=0.4, size=(20, 3))
    h = 1e-7
    velocity = wk.displacement(grab("impulse"), pts, material=MATERIAL, time=h) / h
    re = np.sqrt((pts**2).sum(1) + EPS**2)
    expected = (15 * EPS**4 / (8 * math.pi * re**7))[:, None] * np.array([0, 1.0, 0]) / RHO
    np.testing.assert_allclose(velocity, expected, rtol=1e-5, atol=1e-6 * expected.max())


def divergence(brush, pts, material, t, h=1e-5):
    return sum((wk.displacement(brush, pts + h * e, material=material, time=t)[:, j]
                - wk.displacement(brush, pts - h * e, material=material, time=t)[:, j]) / (2 * h)
               for j, e in enumerate(np.eye(3)))


# Two materials with the same pressure wave speed α = √6 (ρ = 1) and different shear speeds β:
SAME_ALPHA = (wk.Material(shear_modulus=1.0, poisson_ratio=0.4), wk.Material(shear_modulus=2.0, poisson_ratio=0.25))
# Two with the same β and different α:
SAME_BETA = (wk.Material(shear_modulus=1.0, poisson_ratio=0.4), wk.Material(shear_modulus=1.0, poisson_ratio=0.1))


def test_grab_divergence_involves_the_pressure_wave_only():
    pts = np.random.default_rng(7).normal(scale=0.6, size=(15, 3))
    for t in (0.1, 0.5):
        d1, d2 = (divergence(grab("impulse"), pts, m, t) for m in SAME_ALPHA)
        u1, u2 = (wk.displacement(grab("impulse"), pts, material=m, time=t) for m in SAME_ALPHA)
        assert np.abs(d1 - d2).max() < 1e-7 * np.abs(d1).max()
        assert np.abs(u1 - u2).max() > 1e-2 * np.abs(u1).max()  # while the displacement differs


def test_twist_is_independent_of_alpha_and_scale_of_beta():
    pts = np.random.default_rng(8).normal(scale=0.6, size=(15, 3))
    twist = wk.DynamicTwist(center=(0, 0, 0), radius=EPS, profile="impulse", torque=(0.1, 0.2, 0.3))
    scale = wk.DynamicScale(center=(0, 0, 0), radius=EPS, profile="impulse", strength=0.5)
    for t in (0.1, 0.6):
        a, b = (wk.displacement(twist, pts, material=m, time=t) for m in SAME_BETA)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(a).max())
        a, b = (wk.displacement(scale, pts, material=m, time=t) for m in SAME_ALPHA)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(a).max())


def test_scale_vanishes_at_incompressibility():
    raw = wk.DynamicScale(center=(0, 0, 0), radius=EPS, strength=0.5)
    pts = np.random.default_rng(9).normal(scale=0.5, size=(10, 3))
    u = wk.displacement(raw, pts, material=wk.Material(poisson_ratio=0.5), time=0.3)
    compressible = wk.displacement(raw, pts, material=wk.Material(poisson_ratio=0.45), time=0.3)
    assert np.abs(u).max() < 1e-14 * np.abs(compressible).max()  # the shear terms cancel to rounding
    calibrated = wk.DynamicScale(center=(0, 0, 0), radius=EPS, factor=0.1)
    with pytest.raises(wk.BrushError, match="incompressible"):
        wk.displacement(calibrated, R, material=wk.Material(poisson_ratio=0.5), time=0.3)


# -- calibration (exact in rest mode) -------------------------------------------------------------


def centre_history(brush, times, material=MATERIAL):
    return np.array([wk.displacement(brush, [[0, 0, 0]], material=material, time=t)[0] for t in times])


@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_step_settles_at_the_displacement(nu):
    delta = (0.0, 0.2, -0.1)
    material = wk.Material(poisson_ratio=nu)
    u = centre_history(wk.DynamicGrab(center=(0, 0, 0), radius=EPS, displacement=delta), [200.0], material)
    np.testing.assert_allclose(u[0], delta, atol=1e-9)


@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_impulse_peaks_exactly_at_the_displacement(nu):
    delta = np.array([0.0, 0.2, 0.0])
    material = wk.Material(poisson_ratio=nu)
    brush = wk.DynamicGrab(center=(0, 0, 0), radius=EPS, profile="impulse", displacement=tuple(delta))
    coarse = np.linspace(1e-3, 2.0, 801)
    peak_t = coarse[np.argmax(centre_history(brush, coarse, material)[:, 1])]
    fine = np.linspace(peak_t - 2.5e-3, peak_t + 2.5e-3, 1001)
    peak = centre_history(brush, fine, material)[:, 1].max()
    assert peak == pytest.approx(0.2, rel=1e-9)


def test_affine_impulse_gradient_norm_peaks_at_the_request():
    G = np.array([[0.0, -0.3, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])  # a twist of 0.3 rad
    brush = wk.DynamicTwist(center=(0, 0, 0), radius=EPS, profile="impulse", axis=(0, 0, 1), angle=0.3)
    h = 1e-6

    def norm(t):
        pts = np.array([[s * h * e for e in np.eye(3)] for s in (1, -1)]).reshape(-1, 3)
        u = wk.displacement(brush, pts, material=MATERIAL, time=t)
        grad = np.stack([(u[j] - u[3 + j]) / (2 * h) for j in range(3)], axis=1)
        return np.linalg.norm(grad)

    times = np.linspace(0.01, 1.5, 300)
    best = times[int(np.argmax([norm(t) for t in times]))]
    peak = max(norm(t) for t in np.linspace(best - 0.01, best + 0.01, 401))
    assert peak == pytest.approx(np.linalg.norm(G), rel=1e-6)


def test_hold_and_keys_profiles():
    pts = np.random.default_rng(10).normal(scale=0.5, size=(10, 3))
    step = grab("step")
    hold = grab("hold", hold=0.3)
    keys = grab("keys", keys=((0.0, 1.0), (0.3, 0.25), (0.5, 0.25), (0.6, 0.0)))
    for t in (0.2, 0.45, 0.9):
        push = lambda s: wk.displacement(step, pts, material=MATERIAL, time=s) if s > 0 else 0  # noqa: E731
        np.testing.assert_allclose(wk.displacement(hold, pts, material=MATERIAL, time=t), push(t) - push(t - 0.3),
                                   atol=1e-14)
        expected = push(t) - 0.75 * push(t - 0.3) - 0.25 * push(t - 0.6)
        np.testing.assert_allclose(wk.displacement(keys, pts, material=MATERIAL, time=t), expected, atol=1e-14)
    assert hold.breakpoints() == [0.0, 0.3] and keys.breakpoints() == [0.0, 0.3, 0.6]


@pytest.mark.parametrize(("table", "key"), [
    ({"profile": "hold"}, "hold"),
    ({"profile": "step", "hold": 1.0}, "hold"),
    ({"profile": "keys", "keys": [[0.5, 1.0], [0.2, 0.0]]}, "keys[1][0]"),
    ({"profile": "wobble"}, "profile"),
    ({"evaluation": "baked"}, "evaluation"),
    ({"scales": 2}, "scales"),
    ({"pins": [[1, 0, 0]]}, "pins"),
    ({"duration": 1.0}, "duration"),
])
def test_bad_dynamic_tables(table, key):
    with pytest.raises(wk.BrushError) as info:
        wk.brush_from_dict({"type": "dynamic.grab", "center": [0, 0, 0], "radius": 0.5, "force": [0, 1, 0], **table})
    assert info.value.key == key


def test_dynamic_brush_needs_a_time():
    with pytest.raises(wk.SceneError, match="time"):
        wk.displacement(grab(), R, material=MATERIAL)


# -- rest and advected evaluation -----------------------------------------------------------------------


def bar_scene(brush, *, frames=24, substeps=8):
    return {"scene": {"fps": 24.0, "frame_end": frames, "substeps": substeps, "precision": "float64"},
            "mesh": [{"name": "bar", "primitive": "box", "size": [2.0, 0.3, 0.3], "resolution": [30, 4, 4]}],
            "material": {"shear_modulus": 1.0, "poisson_ratio": 0.4, "density": 1.0}, "brush": [brush]}


def final_points(brush):
    *_, (_, _, points) = wk.simulate(wk.Scene.from_dict(bar_scene(brush)))
    return points


def test_rest_mode_is_the_closed_form_at_the_rest_positions():
    brush = {"type": "dynamic.grab", "center": [-0.8, 0.0, 0.0], "radius": 0.3, "displacement": [0, 0.2, 0],
             "profile": "hold", "hold": 0.4, "evaluation": "rest", "start": 0.1}
    scene = wk.Scene.from_dict(bar_scene(brush))
    X = scene.rest_points()
    for _frame, t, points in wk.simulate(scene):
        expected = X + wk.displacement(scene.brushes, X, material=scene.material, time=t)
        np.testing.assert_allclose(points, expected, rtol=0, atol=1e-12)


def test_rest_and_advected_agree_to_first_order():
    """Their difference relative to |u| shrinks linearly as the load is scaled down."""
    ratios = []
    for scale in (0.05, 0.025, 0.0125):
        table = {"type": "dynamic.grab", "center": [-0.8, 0.0, 0.0], "radius": 0.3, "displacement": [0, scale, 0],
                 "profile": "step"}
        rest = final_points({**table, "evaluation": "rest"})
        advected = final_points({**table, "evaluation": "advected"})
        X = wk.Scene.from_dict(bar_scene(table)).rest_points()
        ratios.append(np.abs(advected - rest).max() / np.abs(rest - X).max())
    print("advected vs rest, relative difference:", ratios)
    assert ratios[1] == pytest.approx(ratios[0] / 2, rel=0.1)
    assert ratios[2] == pytest.approx(ratios[1] / 2, rel=0.1)


def test_static_and_dynamic_brushes_mix():
    d = bar_scene({"type": "kelvinlet.grab", "center": [0.8, 0, 0], "radius": 0.3, "displacement": [0, 0.1, 0],
                   "duration": 0.5})
    d["brush"].append({"type": "dynamic.twist", "center": [-0.8, 0, 0], "radius": 0.3, "axis": [1, 0, 0],
                       "angle": 0.3, "profile": "impulse", "start": 0.2})
    d["brush"].append({"type": "dynamic.grab", "center": [0.0, 0, 0], "radius": 0.3, "displacement": [0, 0, 0.1],
                       "evaluation": "rest", "start": 0.3})
    frames = list(wk.simulate(wk.Scene.from_dict(d)))
    assert all(np.all(np.isfinite(p)) for _, _, p in frames)
    assert not np.allclose(frames[-1][2], frames[0][2])
