"""Vector-field brushes (von Funck et al. 2006): v = ∇p × ∇q is divergence-free, C¹ and compactly supported."""

import numpy as np
import pytest

import warp_kelvin as wk
from warp_kelvin.scene.meshes import enclosed_volume

from .reference import field_velocity

MATERIAL = wk.Material()
CENTER = np.array([0.1, -0.2, 0.3])
INNER, OUTER = 0.2, 0.5
BRUSHES = {
    "translate": wk.FieldTranslate(center=tuple(CENTER), inner_radius=INNER, outer_radius=OUTER,
                                   displacement=(0.1, 0.3, -0.2)),
    "rotate": wk.FieldRotate(center=tuple(CENTER), inner_radius=INNER, outer_radius=OUTER, axis=(0.0, 0.6, 0.8),
                             angle=0.9),
}


def shell_points(rng, n=300):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return CENTER + d * rng.uniform(0, 1.2 * OUTER, size=(n, 1))


def jacobian(brush, pts, h=1e-5):
    cols = [(wk.displacement(brush, pts + h * e, material=MATERIAL)
             - wk.displacement(brush, pts - h * e, material=MATERIAL)) / (2 * h) for e in np.eye(3)]
    return np.stack(cols, axis=-1)  # (N, i, j) = ∂v_i/∂x_j


@pytest.mark.parametrize("kind", list(BRUSHES))
def test_matches_the_reference_field(kind, device):
    pts = shell_points(np.random.default_rng(1))
    brush = BRUSHES[kind]
    load = np.array(brush.displacement) if kind == "translate" else brush.angle
    ref = field_velocity(kind, pts, CENTER, INNER, OUTER, load, axis=getattr(brush, "axis", None))
    for precision, tol in (("float64", 1e-8), ("float32", 1e-5)):
        u = wk.displacement(brush, pts, material=MATERIAL, device=device, precision=precision)
        assert np.abs(u - ref).max() / np.abs(ref).max() < tol


@pytest.mark.parametrize("kind", list(BRUSHES))
def test_divergence_is_zero_everywhere(kind):
    pts = shell_points(np.random.default_rng(2))
    J = jacobian(BRUSHES[kind], pts)
    divergence = np.trace(J, axis1=1, axis2=2)
    assert np.abs(divergence).max() <= 1e-8 * np.abs(J).max()


@pytest.mark.parametrize("radius", [INNER, OUTER])
@pytest.mark.parametrize("kind", list(BRUSHES))
def test_velocity_is_c1_across_the_radii(kind, radius):
    direction = np.array([0.48, -0.6, 0.64])
    jumps = []
    for delta in (1e-3, 1e-4):
        inside, outside = CENTER + (radius - delta) * direction, CENTER + (radius + delta) * direction
        v = wk.displacement(BRUSHES[kind], [inside, outside], material=MATERIAL)
        J = jacobian(BRUSHES[kind], np.array([inside, outside]), h=1e-7)
        jumps.append((np.abs(v[0] - v[1]).max(), np.abs(J[0] - J[1]).max()))
    # Value and Jacobian jumps vanish with the gap (they would stay finite for a C⁰ blend).
    assert jumps[1][0] < 0.2 * jumps[0][0] + 1e-12
    assert jumps[1][1] < 0.2 * jumps[0][1] + 1e-9


@pytest.mark.parametrize("kind", list(BRUSHES))
def test_exactly_zero_outside_the_outer_radius(kind):
    d = np.random.default_rng(3).normal(size=(100, 3))
    pts = CENTER + d / np.linalg.norm(d, axis=1, keepdims=True) * np.linspace(OUTER, 3, 100)[:, None]
    assert np.all(wk.displacement(BRUSHES[kind], pts, material=MATERIAL) == 0)


def test_inside_the_inner_radius_it_is_the_rigid_motion():
    pts = CENTER + np.random.default_rng(4).normal(scale=0.05, size=(20, 3))
    u = wk.displacement(BRUSHES["translate"], pts, material=MATERIAL)
    np.testing.assert_allclose(u, np.broadcast_to([0.1, 0.3, -0.2], u.shape), atol=1e-15)
    r = wk.displacement(BRUSHES["rotate"], pts, material=MATERIAL)
    np.testing.assert_allclose(r, np.cross(0.9 * np.array([0, 0.6, 0.8]), pts - CENTER), atol=1e-15)


def volume_after(brush_table, subdivisions):
    d = {"scene": {"fps": 24.0, "frame_end": 25, "substeps": 4, "precision": "float64"},
         "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": subdivisions}],
         "brush": [brush_table]}
    scene = wk.Scene.from_dict(d)
    mesh = scene.meshes[0]
    *_, (_, _, points) = wk.simulate(scene)
    return enclosed_volume(points, mesh.triangles) / enclosed_volume(mesh.rest_points, mesh.triangles) - 1


def test_field_translate_keeps_a_closed_mesh_volume_where_classic_grab_does_not():
    """RK4 bake of an icosphere (40,962 vertices): the flow keeps the volume; the polygon's own
    discretization error (it shrinks 4× per subdivision) is what remains."""
    drag = {"center": [0.0, 0.45, 0.0], "displacement": [0.0, 0.25, 0.1], "duration": 1.0}
    field_table = {"type": "field.translate", "inner_radius": 0.1, "outer_radius": 0.35, **drag}
    field = volume_after(field_table, 6)
    coarser = volume_after(field_table, 5)
    classic = volume_after({"type": "classic.grab", "radius": 0.35, **drag}, 6)
    print(f"volume change: field.translate {field:.2e} (subdivisions 5: {coarser:.2e}), classic.grab {classic:.2e}")
    assert abs(field) < 1e-4
    assert 3.0 < coarser / field < 5.0  # O(h²) mesh error, not the integration
    assert abs(classic) > 1e-2
