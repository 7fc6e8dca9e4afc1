"""The compact classic, vector-field, sharp and compound records of the mixed lane kernel against
float64 NumPy written here from the formulas (MATH.md §§1, 2, 6–8; no kernel code): random
brushes with moving centres, points at the centre (r = 0), on the falloff and field boundaries,
near and far, in float64 and in float32 (within 1e-5 of the largest displacement, at the points
and centres as float32 holds them); RK4 steps through the Simulator; the same records on the CPU
and on CUDA."""

import mpmath as mp
import numpy as np
import pytest
import warp as wp

import warp_kelvin as wk
from warp_kelvin.kernels import grab, lanes, launch_evaluate_mixed
from warp_kelvin.kernels.constants import BrushKind, Falloff, SharpKernel
from warp_kelvin.sim.packing import LANE_FAMILIES, Packed, pack

from .helpers import seed

MATERIAL = wk.Material(shear_modulus=1.0, poisson_ratio=0.3)
TOLERANCE = {"float64": 1e-12, "float32": 1e-5}


# -- float64 NumPy references -------------------------------------------------------------------

def classic_ref(p: Packed, r):
    d = np.linalg.norm(r, axis=1) * p.inv_radius
    inside = d < 1.0
    falloff = Falloff(p.falloff)
    if falloff is Falloff.SMOOTH:
        w = (1.0 - d * d) ** 3
    elif falloff is Falloff.LINEAR:
        w = 1.0 - d
    elif falloff is Falloff.CONSTANT:
        w = np.ones_like(d)
    else:
        w = (np.exp(-4.5 * d * d) - np.exp(-4.5)) / (1.0 - np.exp(-4.5))
    return np.where(inside, w, 0.0)[:, None] * (p.vector + r @ np.asarray(p.matrix).T)


def field_ref(p: Packed, r):
    """v = ∇p × ∇q with p = (1 − b)e, q = (1 − b)f, the gradients taken term by term."""
    inner, outer = p.eps[0], p.eps[1]
    s = np.linalg.norm(r, axis=1)
    t = np.clip((s - inner) / (outer - inner), 0.0, 1.0)
    blend = t ** 3 * (6 * t * t - 15 * t + 10)
    slope = np.where((t > 0) & (t < 1), 30 * t * t * (1 - t) ** 2 / (outer - inner), 0.0)
    grad_b = (slope / np.where(s > 0, s, 1.0))[:, None] * r
    g = np.asarray(p.vector)
    e, grad_e = r @ g, np.broadcast_to(g, r.shape)
    if p.kind == BrushKind.FIELD_ROTATE:
        a = np.asarray(p.direction)
        f = 0.5 * np.sum(np.cross(a, r) ** 2, axis=1)
        grad_f = r - (r @ a)[:, None] * a
    else:
        f, grad_f = r @ p.direction, np.broadcast_to(p.direction, r.shape)
    keep = (1.0 - blend)[:, None]
    return np.cross(keep * grad_e - e[:, None] * grad_b, keep * grad_f - f[:, None] * grad_b)


def sharp_ref(p: Packed, r):
    """MATH.md §6 as printed (the cusps' B·(r·f) r is 0 at r = 0)."""
    e, a, b, f = p.eps[0], p.a, p.b, np.asarray(p.vector)
    r2 = np.sum(r * r, axis=1)
    s = np.sqrt(r2)
    re = np.sqrt(r2 + e * e)
    safe = np.where(s > 0, s, 1.0)
    kernel = SharpKernel(p.kernel)
    if kernel is SharpKernel.LAPLACIAN:
        A = (b * re ** 2 * (5 * e * e + 2 * r2) - 7.5 * a * e ** 4) / re ** 7
        B = -3 * b * (7 * e * e + 2 * r2) / re ** 7
    elif kernel is SharpKernel.BILAPLACIAN:
        A = 52.5 * e ** 4 * (3 * a * (e * e - 2 * r2) - 2 * b * re ** 2) / re ** 11
        B = 945 * b * e ** 4 / re ** 11
    elif kernel is SharpKernel.CUSP:
        A = (a / e ** 2) * (r2 / re + 3 * re - 4 * s) + (2 * b / e ** 2) * (s - re)
        B = np.where(s > 0, (2 * b / e ** 2) * (1 / safe - 1 / re), 0.0)
    else:
        A, B = np.array([cusp_bilaplacian_AB(si, e, a, b) for si in s]).T
    return A[:, None] * f + (B * (r @ f))[:, None] * r


def cusp_bilaplacian_AB(s, e, a, b):
    """(A, B) of the cusp bi-Laplacian as printed, in mpmath at 40 digits (the printed polynomials
    cancel like R⁹ in the far field); B = 0 at the centre, where B·(r·f) r is."""
    with mp.workdps(40):
        R = mp.mpf(s) / e
        R2 = R * R
        R1 = mp.sqrt(R2 + 1)
        Q = ((((512 * R2 + 2304) * R2 + 4032) * R2 + 3360) * R2 + 1260) * R2 + 105
        S = (((128 * R2 + 448) * R2 + 560) * R2 + 280) * R2 + 35
        P = (((128 * R2 + 576) * R2 + 1008) * R2 + 840) * R2 + 315
        A = 9 * (a * (Q * R1 - 512 * R * R1 ** 10) + 2 * b * (128 * R * R1 ** 10 - S * R1 ** 3)) / (e ** 5 * R1 ** 10)
        B = 18 * b * (128 * R1 ** 9 - P * R) / (e ** 7 * R * R1 ** 9) if s > 0 else 0
        return float(A), float(B)


def kelvinlet_ref(p: Packed, r, eps):
    """One regularized grab (MATH.md §1.1) or affine Kelvinlet (§1.2) of radius eps."""
    a, b = p.a, p.b
    r2 = np.sum(r * r, axis=1)
    re = np.sqrt(r2 + eps * eps)
    if p.kind == BrushKind.KELVINLET_GRAB:
        f = np.asarray(p.vector)
        A = (a - b) / re + a * eps * eps / (2 * re ** 3)
        return A[:, None] * f + (b / re ** 3 * (r @ f))[:, None] * r
    F = np.asarray(p.matrix)
    Fr, FTr = r @ F.T, r @ F
    u = (-a * (1 / re ** 3 + 1.5 * eps * eps / re ** 5))[:, None] * Fr
    u += (b / re ** 3)[:, None] * (Fr + FTr + np.trace(F) * r)
    return u - (3 * b / re ** 5 * np.sum(r * Fr, axis=1))[:, None] * r


def compound_ref(p: Packed, r):
    """Σ_i w_i u_εi (MATH.md §2), the plain sum."""
    return sum(p.weights[i] * kelvinlet_ref(p, r, p.eps[i]) for i in range(p.scale_count))


def reference(p: Packed, x, tau):
    r = x - (p.center + tau * p.center_velocity)
    if p.kind == BrushKind.CLASSIC:
        return classic_ref(p, r)
    if p.kind in (BrushKind.FIELD_TRANSLATE, BrushKind.FIELD_ROTATE):
        return field_ref(p, r)
    if p.kernel != SharpKernel.REGULARIZED:
        return sharp_ref(p, r)
    return compound_ref(p, r)


# -- random brushes ---------------------------------------------------------------------------

def classic_brush(rng, falloff):
    kind = rng.choice(["classic.grab", "classic.twist", "classic.scale", "classic.shear"])
    load = {"classic.grab": lambda: {"displacement": list(rng.normal(size=3) * 0.1)},
            "classic.twist": lambda: {"axis": [0.0, 0.6, 0.8], "angle": float(rng.uniform(-1, 1))},
            "classic.scale": lambda: {"factor": float(rng.uniform(-0.3, 0.5))},
            "classic.shear": lambda: {"matrix": (rng.normal(size=(3, 3)) * 0.2).tolist()}}[kind]()
    return {"type": kind, "radius": float(rng.uniform(0.1, 0.6)), "falloff": falloff} | load


def field_brush(rng, kind):
    inner = float(rng.choice([0.0, rng.uniform(0.02, 0.2)]))
    axis = [0.48 * (1 + 5e-7), 0.6, 0.64]  # a unit vector within the 1e-6 the brush allows
    load = ({"axis": axis, "angle": float(rng.uniform(-1, 1))} if kind == "field.rotate"
            else {"displacement": list(rng.normal(size=3) * 0.1)})
    return {"type": kind, "inner_radius": inner, "outer_radius": inner + float(rng.uniform(0.1, 0.5))} | load


def sharp_brush(rng, kernel):
    radius = float(rng.choice([rng.uniform(0.05, 0.4), 0.002]))  # a tiny radius: large powers of 1/ε
    return {"type": "kelvinlet.grab", "radius": radius, "kernel": kernel,
            "displacement": list(rng.normal(size=3) * 0.1)}


def compound_brush(rng, kind):
    load = {"kelvinlet.grab": lambda: {"displacement": list(rng.normal(size=3) * 0.1)},
            "kelvinlet.twist": lambda: {"axis": [0.0, 0.6, 0.8], "angle": float(rng.uniform(0.2, 1.5))},
            "kelvinlet.scale": lambda: {"factor": float(rng.uniform(-0.3, 0.5))},
            "kelvinlet.affine": lambda: {"gradient": (rng.normal(size=(3, 3)) * 0.2).tolist()}}[kind]()
    return {"type": kind, "radius": float(rng.uniform(0.05, 0.5)), "scales": int(rng.choice([2, 3])),
            "scale_ratio": float(rng.choice([1.1, 1.5, 2.0]))} | load


CASES = ([("classic", f) for f in ("smooth", "linear", "constant", "gaussian")]
         + [("field", k) for k in ("field.translate", "field.rotate")]
         + [("sharp", k.label) for k in SharpKernel if k is not SharpKernel.REGULARIZED]
         + [("compound", k) for k in ("kelvinlet.grab", "kelvinlet.twist", "kelvinlet.scale", "kelvinlet.affine")]
         + [("single", k) for k in ("kelvinlet.grab", "kelvinlet.twist", "kelvinlet.scale", "kelvinlet.pinch",
                                    "kelvinlet.affine")])


def single_brush(rng, kind):
    """A single-scale regularized grab or affine Kelvinlet (the plain grab and affine lanes; every
    variant of the affine record: a twist's rotation, a scale's isotropic, a pinch's symmetric F)."""
    if kind == "kelvinlet.pinch":
        m = rng.normal(size=(3, 3)) * 0.2
        m = 0.5 * (m + m.T)
        load = {"matrix": (m - np.trace(m) / 3 * np.eye(3)).tolist()}
        table = {"type": kind, "radius": float(rng.uniform(0.05, 0.5))} | load
    else:
        table = compound_brush(rng, kind)
    return {k: v for k, v in table.items() if k not in ("scales", "scale_ratio")}


MAKERS = {"classic": classic_brush, "field": field_brush, "sharp": sharp_brush, "compound": compound_brush,
          "single": single_brush}


def boundary_radii(table):
    """Distances from the centre that sit on the brush's boundaries (constant falloff: just inside
    and outside its jump)."""
    if table["type"].startswith("classic."):
        R = table["radius"]
        return [R * (1 - 1e-3), R * (1 + 1e-3)] if table["falloff"] == "constant" else [R, 0.5 * R]
    if table["type"].startswith("field."):
        return [table["inner_radius"], table["outer_radius"]]
    return [table["radius"], 1.1 * table["radius"], 1.21 * table["radius"]]


def sample_points(rng, centre, table):
    size = table.get("radius", table.get("outer_radius"))
    directions = rng.normal(size=(3, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    shell = [centre + d * radius for radius in boundary_radii(table) for d in directions]
    return np.concatenate([[centre], centre + rng.normal(size=(300, 3)) * size, shell,
                           centre + rng.normal(size=(40, 3)) * 40 * size])


def lane_records(table, rng):
    """The brush's host records, its centre moving at a random velocity, both on the brush's own scale
    (float32 resolves positions to 6e-8 of their size: a brush of radius ε far from the origin is
    resolved only to that over ε, whichever kernel evaluates it)."""
    size = min(0.5, 2.0 * table.get("radius", table.get("outer_radius")))
    records = pack(wk.brush_from_dict(table | {"center": list(rng.normal(size=3) * size)}), MATERIAL, time=0.0,
                   velocity=False)
    for p in records:
        p.center_velocity = rng.normal(size=3) * size
    return records


def evaluate_lanes(records, x, tau, *, precision, device, specialized=True, shape=None):
    """Σ of the records' fields from the mixed lane kernel's evaluate (every record lane-capable)."""
    families = []
    for takes, to_rows in LANE_FAMILIES:
        mine = [p for p in records if takes(p)]
        families.append(to_rows(mine, precision=precision, device=device) if mine else None)
    assert sum(len([p for p in records if takes(p)]) for takes, _ in LANE_FAMILIES) == len(records)
    vec = wp.vec3f if precision == "float32" else wp.vec3d
    points = wp.array(x, dtype=vec, device=device)
    out = wp.zeros_like(points)
    grabs, affines, compounds, classics, fields, sharps = families
    launch_evaluate_mixed(grabs, affines, compounds, tau, points, out, device=device, classics=classics,
                          fields=fields, sharps=sharps, specialized=specialized, lanes=shape and shape[0],
                          chunks=shape and shape[1])
    return out.numpy().astype(np.float64)


def _held_in_float32(x, records):
    """The positions float32 holds (its error beside them is the kernel's): x, and the records'
    centres and centre velocities (in place), rounded to float32."""
    for p in records:
        p.center, p.center_velocity = (v.astype(np.float32).astype(np.float64) for v in (p.center, p.center_velocity))
    return x.astype(np.float32).astype(np.float64)


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize(("family", "variant"), CASES)
def test_lane_records_match_numpy(family, variant, precision, device):
    rng = np.random.default_rng(seed("static-lanes", family, variant))
    tau = 0.375  # exact in float32
    for _ in range(3):
        table = MAKERS[family](rng, variant)
        records = lane_records(table, rng)
        centre = records[0].center + tau * records[0].center_velocity
        x = sample_points(rng, centre, table)
        if precision == "float32":
            x = _held_in_float32(x, records)
        expected = sum(reference(p, x, tau) for p in records)
        u = evaluate_lanes(records, x, tau, precision=precision, device=device)
        scale = np.abs(expected).max()
        assert scale > 0
        np.testing.assert_allclose(u, expected, rtol=0, atol=TOLERANCE[precision] * scale)
        # exactly at the centre (r = 0 in either precision), the segment start
        at_centre = records[0].center.astype(np.float32).astype(np.float64)[None]
        for p in records:
            p.center = at_centre[0]
        u0 = evaluate_lanes(records, at_centre, 0.0, precision=precision, device=device)
        np.testing.assert_allclose(u0, sum(reference(p, at_centre, 0.0) for p in records), rtol=0,
                                   atol=TOLERANCE[precision] * scale)


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("kernel", [k.label for k in SharpKernel if k is not SharpKernel.REGULARIZED])
def test_sharp_records_in_cuda_block_shape_match_numpy(kernel, precision, device):
    """CUDA's default block shape (its narrow blocks take the cusp bi-Laplacian's other form, see
    lanes.WIDE_LANES) against the reference, on either device."""
    shape = (grab.CUDA_LANES, grab.CUDA_CHUNKS)
    assert shape[0] < lanes.WIDE_LANES <= grab.CPU_LANES
    rng = np.random.default_rng(seed("static-lanes", "narrow", kernel))
    tau = 0.375
    table = MAKERS["sharp"](rng, kernel)
    records = lane_records(table, rng)
    x = sample_points(rng, records[0].center + tau * records[0].center_velocity, table)
    x = np.concatenate([x, (records[0].center + tau * records[0].center_velocity)[None]])
    if precision == "float32":
        x = _held_in_float32(x, records)
    expected = sum(reference(p, x, tau) for p in records)
    u = evaluate_lanes(records, x, tau, precision=precision, device=device, shape=shape)
    np.testing.assert_allclose(u, expected, rtol=0, atol=TOLERANCE[precision] * np.abs(expected).max())


STROKES = [
    {"type": "classic.grab", "path": [[0, -0.2, 0, 0], [0.4, 0.1, 0.1, 0]], "radius": 0.5, "displacement": None,
     "falloff": "gaussian"},
    {"type": "classic.twist", "center": [0.1, 0.1, 0], "radius": 0.6, "axis": [0, 1, 0], "angle": 0.7,
     "falloff": "smooth"},
    {"type": "classic.shear", "center": [0, 0, 0.1], "radius": 0.5, "matrix": [[0, 0.2, 0], [0, 0, 0.1], [0, 0, 0]],
     "falloff": "linear"},
    {"type": "classic.scale", "center": [0, -0.1, 0], "radius": 0.3, "factor": 0.2, "falloff": "constant"},
    {"type": "field.translate", "path": [[0, 0.1, -0.1, 0], [0.4, 0.1, 0.1, 0.1]], "inner_radius": 0.1,
     "outer_radius": 0.5},
    {"type": "field.rotate", "center": [-0.1, 0, 0], "axis": [0, 0, 1], "angle": 0.6, "inner_radius": 0.0,
     "outer_radius": 0.4},
    {"type": "kelvinlet.grab", "path": [[0, 0.2, 0, 0], [0.4, 0.2, -0.1, 0]], "radius": 0.2, "kernel": "cusp"},
    {"type": "kelvinlet.grab", "center": [-0.2, 0.1, 0], "radius": 0.3, "kernel": "bilaplacian",
     "displacement": [0, 0.05, 0]},
    {"type": "kelvinlet.grab", "center": [0, 0, -0.2], "radius": 0.3, "kernel": "laplacian",
     "displacement": [0.05, 0, 0]},
    {"type": "kelvinlet.grab", "center": [0.2, 0, 0], "radius": 0.3, "kernel": "cusp-bilaplacian",
     "displacement": [0, 0, 0.05]},
    {"type": "kelvinlet.grab", "path": [[0, 0, 0.2, 0], [0.4, 0.1, 0.2, 0]], "radius": 0.2, "scales": 3},
    {"type": "kelvinlet.twist", "center": [0, 0, 0], "radius": 0.3, "axis": [0, 1, 0], "angle": 0.5, "scales": 2},
    {"type": "kelvinlet.grab", "center": [0.1, 0.1, 0.1], "radius": 0.2, "displacement": [0.03, 0, 0]},
]


def strokes():
    brushes = []
    for table in STROKES:
        table = {k: v for k, v in table.items() if v is not None} | {"duration": 0.4}
        brushes.append(wk.brush_from_dict(table))
    return brushes


def numpy_rk4(brushes, x, sim, steps, h):
    """RK4 of the packed velocity fields of every brush, the references evaluated in float64."""
    for k in range(steps):
        t = k * h
        start = sim.segments.at(t + 0.5 * h).start
        records = [p for b in brushes for p in pack(b, MATERIAL, time=start, inside=t + 0.5 * h, velocity=True)]

        def field(y, time, records=records, start=start):
            return sum(reference(p, y, time - start) for p in records)

        k1 = field(x, t)
        k2 = field(x + 0.5 * h * k1, t + 0.5 * h)
        k3 = field(x + 0.5 * h * k2, t + 0.5 * h)
        k4 = field(x + h * k3, t + h)
        x = x + h / 6 * (k1 + 2 * (k2 + k3) + k4)
    return x


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_rk4_steps_of_every_lane_family_match_numpy(precision, device):
    rng = np.random.default_rng(seed("static-lanes", "rk4"))
    points = np.concatenate([rng.normal(size=(501, 3)) * 0.35, [[-0.2, 0, 0], [0.2, 0, 0], [0.1, 0.1, 0.1]]])
    brushes = strokes()
    sim = wk.Simulator(wk.BrushModel(brushes, material=MATERIAL, vertex_count=len(points)), precision=precision,
                       device=device, threads=1)
    a, b = sim.state(points), sim.state(points)
    steps, h = 4, 0.1
    for k in range(steps):
        sim.step(a, b, k * h, h)
        a, b = b, a
    segment = sim.segments.at(0.05)
    assert segment.mixed is not None and segment.grabs is None  # one mixed lane launch a step
    expected = numpy_rk4(brushes, points, sim, steps, h)
    sim.close()
    moved = np.abs(expected - points).max()
    assert moved > 0.03
    tolerance = 1e-12 if precision == "float64" else 1e-5
    np.testing.assert_allclose(a.numpy().astype(np.float64), expected, rtol=0,
                               atol=tolerance * max(moved, np.abs(points).max()))


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("families", [("classic",), ("field",), ("sharp",), ("compound",), ("sharp", "classic")],
                         ids="+".join)
def test_kernels_of_the_families_present_match_every_family(families, precision):
    """A segment of some families only runs kernels compiled for those families: on the CPU (32
    lanes), those kernels against the kernels of every family, and against NumPy."""
    rng = np.random.default_rng(seed("static-lanes", "specialized", *families))
    records = []
    x = rng.normal(size=(515, 3)) * 0.5
    tau = 0.375
    for family in families:
        variant = next(v for f, v in CASES if f == family)
        table = MAKERS[family](rng, variant)
        records += lane_records(table, rng)
    if precision == "float32":  # the positions float32 holds
        x = x.astype(np.float32).astype(np.float64)
        for p in records:
            p.center, p.center_velocity = (v.astype(np.float32).astype(np.float64)
                                           for v in (p.center, p.center_velocity))
    expected = sum(reference(p, x, tau) for p in records)
    specialized = evaluate_lanes(records, x, tau, precision=precision, device="cpu", specialized=True)
    names = tuple(f for f in grab.MIXED_FAMILIES if f.rstrip("s") in families)
    assert (grab.CPU_LANES, grab.CPU_CHUNKS, names) in grab._MIXED_KERNELS  # that set's own kernels ran
    every = evaluate_lanes(records, x, tau, precision=precision, device="cpu", specialized=False)
    scale = np.abs(expected).max()
    assert scale > 0
    same = 1e-15 if precision == "float64" else 1e-6  # the same operations, but for adding the absent families' zeros
    np.testing.assert_allclose(specialized, every, rtol=0, atol=same * scale)
    np.testing.assert_allclose(specialized, expected, rtol=0, atol=TOLERANCE[precision] * scale)


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("shape", [None, (4, 2), (4, 1), (8, 1), (2, 4)],
                         ids=lambda s: "default" if s is None else f"{s[0]}x{s[1]}")
def test_lane_records_agree_on_cpu_and_cuda(precision, shape, device):
    """Every family at once, on CUDA in its default block shape and in the others measured
    (tools/cuda_shape_sweep.py), against the CPU."""
    if device == "cpu":
        pytest.skip("compares a CUDA device with the CPU")
    rng = np.random.default_rng(seed("static-lanes", "devices"))
    records = [p for family, variant in CASES for p in lane_records(MAKERS[family](rng, variant), rng)]
    x = rng.normal(size=(4099, 3)) * 0.6
    on_cpu = evaluate_lanes(records, x, 0.21, precision=precision, device="cpu")
    on_cuda = evaluate_lanes(records, x, 0.21, precision=precision, device=device, shape=shape)
    # each within TOLERANCE of float64 (CUDA's float32 runs with fast math)
    np.testing.assert_allclose(on_cuda, on_cpu, rtol=0, atol=TOLERANCE[precision] * np.abs(on_cpu).max())
