"""Bad brush tables raise BrushError (a ValueError) naming the key, the value and what is allowed."""

import math

import pytest

import warp_kelvin as wk

GRAB = {"type": "kelvinlet.grab", "name": "lift", "center": [0, 0, 0], "radius": 0.5, "displacement": [0, 1, 0]}


@pytest.mark.parametrize(("change", "key", "fragment"), [
    ({"type": "kelvinlet.grabb"}, "type", "kelvinlet.grab, kelvinlet.twist"),
    ({"radious": 0.5}, "radious", "unknown key"),
    ({"radius": -1.0}, "radius", "a length > 0"),
    ({"radius": 0.0}, "radius", "a length > 0"),
    ({"radius": "big"}, "radius", "a number"),
    ({"radius": math.nan}, "radius", "finite"),
    ({"radius": math.inf}, "radius", "finite"),
    ({"scales": 4}, "scales", "1, 2 or 3"),
    ({"scales": 2.0}, "scales", "an integer"),
    ({"scale_ratio": 1.0}, "scale_ratio", "> 1"),
    ({"center": [0, 0]}, "center", "a list of 3 values"),
    ({"center": [0, 0, math.nan]}, "center[2]", "finite"),
    ({"force": [0, 1, 0]}, "force", "exactly one of displacement or path or force"),
    ({"duration": 0.0}, "duration", "> 0"),
    ({"start": -0.1}, "start", ">= 0"),
    ({"kernel": "cusp-laplacian"}, "kernel", "regularized"),
    ({"targets": "bar"}, "targets", "a list"),
])
def test_bad_grab_table(change, key, fragment):
    with pytest.raises(wk.BrushError) as info:
        wk.brush_from_dict({**GRAB, **change})
    assert isinstance(info.value, ValueError)
    assert info.value.key == key
    message = str(info.value).replace("≥", ">=")
    assert fragment in message and "'lift'" in message


def test_missing_radius_is_named():
    table = dict(GRAB)
    del table["radius"]
    with pytest.raises(wk.BrushError, match="'radius'.*missing"):
        wk.brush_from_dict(table)


def test_missing_group_is_named():
    table = {k: v for k, v in GRAB.items() if k != "displacement"}
    with pytest.raises(wk.BrushError, match="exactly one of displacement or path or force"):
        wk.brush_from_dict(table)


@pytest.mark.parametrize(("table", "key", "fragment"), [
    ({"type": "kelvinlet.twist", "axis": [0, 0, 0], "angle": 1.0}, "axis", "zero axis"),
    ({"type": "kelvinlet.twist", "axis": [0, 0, 2], "angle": 1.0}, "axis", "not a unit vector"),
    ({"type": "kelvinlet.twist", "axis": [0, 0, 1], "torque": [0, 0, 1]}, "axis", "contradicts torque"),
    ({"type": "kelvinlet.twist", "angle": 1.0}, "axis", "missing"),
    ({"type": "classic.twist", "axis": [1, 1, 0], "angle": 1.0}, "axis", "not a unit vector"),
    ({"type": "kelvinlet.pinch", "matrix": [[1, 1, 0], [0, -1, 0], [0, 0, 0]]}, "matrix", "symmetric trace-free"),
    ({"type": "kelvinlet.pinch", "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 0]]}, "matrix", "symmetric trace-free"),
    ({"type": "kelvinlet.scale", "factor": -1.0}, "factor", "> -1"),
    ({"type": "kelvinlet.scale", "factor": 0.1, "strength": 1.0}, "strength", "exactly one of factor or strength"),
    ({"type": "classic.grab", "displacement": [0, 1, 0], "falloff": "cubic"}, "falloff", "smooth, linear"),
    ({"type": "kelvinlet.affine", "gradient": [[1, 0], [0, 1]]}, "gradient", "a list of 3 values"),
])
def test_bad_affine_or_classic_table(table, key, fragment):
    with pytest.raises(wk.BrushError) as info:
        wk.brush_from_dict({"center": [0, 0, 0], "radius": 0.5, **table})
    assert info.value.key == key
    assert fragment in str(info.value)


@pytest.mark.parametrize(("path", "key"), [
    ([[0, 0, 0, 0]], "path"),
    ([[0.1, 0, 0, 0], [1.0, 1, 0, 0]], "path[0][0]"),
    ([[0, 0, 0, 0], [0.5, 1, 0, 0]], "path[1][0]"),
    ([[0, 0, 0, 0], [0.6, 1, 0, 0], [0.4, 1, 0, 0], [1.0, 0, 0, 0]], "path[2][0]"),
])
def test_bad_path(path, key):
    with pytest.raises(wk.BrushError) as info:
        wk.brush_from_dict({"type": "kelvinlet.grab", "radius": 0.5, "path": path, "duration": 1.0})
    assert info.value.key == key


def test_center_and_path_contradict():
    with pytest.raises(wk.BrushError, match="exactly one of center or path"):
        wk.brush_from_dict({"type": "classic.scale", "radius": 0.5, "factor": 0.1, "center": [0, 0, 0],
                            "path": [[0, 0, 0, 0], [1, 1, 0, 0]]})


def test_brushes_are_frozen_and_normalised():
    brush = wk.brush_from_dict(GRAB)
    assert brush.center == (0.0, 0.0, 0.0) and isinstance(brush.center[0], float)
    with pytest.raises(AttributeError):
        brush.radius = 2.0


def test_constructor_validates_too():
    with pytest.raises(wk.BrushError, match="radius"):
        wk.KelvinletTwist(center=(0, 0, 0), radius=-1.0, axis=(0, 0, 1), angle=1.0)


@pytest.mark.parametrize(("key", "value"), [("poisson_ratio", 0.6), ("poisson_ratio", -0.1),
                                            ("shear_modulus", 0.0), ("density", math.nan)])
def test_bad_material(key, value):
    with pytest.raises(wk.SceneError, match=f"material.{key}"):
        wk.Material(**{key: value})


@pytest.mark.parametrize(("call", "fragments"), [
    (lambda: wk.KelvinletGrab(displacment=(0, 1, 0), center=(0, 0, 0), radius=0.3),
     ["'displacment'", "did you mean 'displacement'"]),
    (lambda: wk.KelvinletGrab((0, 0, 0)), ["keyword arguments, not 1 positional"]),
    (lambda: wk.KelvinletTwist(center=(0, 0, 0)), ["'radius'", "missing key for kelvinlet.twist"]),
    (lambda: wk.Material(poison_ratio=0.3), ["'material.poison_ratio'", "did you mean 'poisson_ratio'"]),
])
def test_brush_classes_and_the_material_name_a_wrong_keyword(call, fragments):
    # the dataclasses' own TypeError said "unexpected keyword argument" with no key path or suggestion
    with pytest.raises(ValueError) as err:
        call()
    for fragment in fragments:
        assert fragment in str(err.value), str(err.value)
