"""The bad-input sweep: every case exits 2 (or raises the documented exception) with one message and writes nothing.

Scene-format, mesh-file and command-line cases run ``main([...])`` in-process on a tiny scene;
each asserts exit status 2, exactly one line on stderr, no traceback, the folder's listing
unchanged and an existing output byte-identical. API cases assert the documented exception type
(SceneError / BrushError, both ValueError) and the argument named in the message.
"""

import math

import numpy as np
import pytest

import warp_kelvin as wk
from warp_kelvin.apps.cli import main

from .helpers import write_scene

EARLIER = b"#usda 1.0\n(doc = \"an earlier bake\")\n"


def base_scene():
    return {
        "scene": {"fps": 24.0, "frame_start": 1, "frame_end": 3, "substeps": 1},
        "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.2, 0.2], "resolution": [2, 1, 1]}],
        "material": {"poisson_ratio": 0.4},
        "brush": [{"type": "kelvinlet.twist", "name": "spin", "center": [0.0, 0.0, 0.0], "radius": 0.2,
                   "axis": [1.0, 0.0, 0.0], "angle": 0.5, "duration": 0.05}],
    }


def run(tmp_path, capsys, args):
    """main(args) in-process -> (exit status, stdout, stderr)."""
    try:
        code = main([str(a) for a in args])
    except SystemExit as exit_:  # argparse
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def listing(folder):
    return {p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


def assert_refused(tmp_path, capsys, args, fragments=(), code=2):
    before = listing(tmp_path)
    status, out, err = run(tmp_path, capsys, args)
    assert status == code, (status, err)
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert "Traceback" not in err and "np.float64" not in err and "function-after" not in err, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    assert listing(tmp_path) == before  # nothing new, the earlier output byte-identical
    return err


def prepare(tmp_path, scene):
    path = write_scene(tmp_path / "shot.toml", scene)
    (tmp_path / "out.usdc").write_bytes(EARLIER)
    return path


# -- scene-format cases: (change of the base scene, fragments of the message) -------------------------


def put(section, index=None, **keys):
    def change(d):
        target = d[section] if index is None else d[section][index]
        target.update(keys)
    return change


def drop(section, key, index=None):
    def change(d):
        target = d[section] if index is None else d[section][index]
        del target[key]
    return change


def brush(**keys):
    """Replace the brush table (type given) or update it."""
    def change(d):
        if "type" in keys:
            d["brush"][0] = {"center": [0.0, 0.0, 0.0]} | keys
        else:
            d["brush"][0].update(keys)
        d["brush"][0] = {k: v for k, v in d["brush"][0].items() if v is not None}
    return change


def whole(**sections):
    def change(d):
        d.update(sections)
    return change


GRAB = {"type": "kelvinlet.grab", "radius": 0.2, "displacement": [0.0, 0.1, 0.0]}

SCENE = {
    # [scene]
    "scene: unknown key fsp": (put("scene", fsp=3), ["'scene.fsp'", "did you mean 'fps'", "allowed:"]),
    "scene: unknown key colour": (put("scene", colour="red"), ["'scene.colour'", "unknown key"]),
    "scene: format 2": (put("scene", format=2), ["'scene.format'", "2"]),
    "scene: fps zero": (put("scene", fps=0.0), ["'scene.fps'", "greater than 0"]),
    "scene: fps negative": (put("scene", fps=-24.0), ["'scene.fps'", "-24.0"]),
    "scene: fps string": (put("scene", fps="24"), ["'scene.fps'", "'24'", "a number"]),
    "scene: fps boolean": (put("scene", fps=True), ["'scene.fps'", "a number"]),
    "scene: fps nan": (put("scene", fps=math.nan), ["'scene.fps'", "not a finite number"]),
    "scene: fps inf": (put("scene", fps=math.inf), ["'scene.fps'"]),
    "scene: fps 1e308": (put("scene", fps=1e308), ["'scene.fps'", "1e+15"]),
    "scene: frame_start float": (put("scene", frame_start=1.5), ["'scene.frame_start'", "1.5", "integer"]),
    "scene: frame_end string": (put("scene", frame_end="48"), ["'scene.frame_end'", "'48'"]),
    "scene: frame order": (put("scene", frame_start=10, frame_end=3), ["'scene.frame_end'", "frame_start"]),
    "scene: frame_end 10**12": (put("scene", frame_end=10**12), ["'scene.frame_end'", "too large", "--no-limits"]),
    "scene: frame_end beyond 2**63": (put("scene", frame_end=2**63 + 5), ["'scene.frame_end'", "9007199254740992"]),
    "scene: frame_start below -2**63": (put("scene", frame_start=-2**64), ["'scene.frame_start'"]),
    "scene: frame range 2**54": (put("scene", frame_start=-2**53, frame_end=2**53), ["too large", "frames"]),
    "scene: substeps zero": (put("scene", substeps=0), ["'scene.substeps'", "0"]),
    "scene: substeps negative": (put("scene", substeps=-4), ["'scene.substeps'", "-4"]),
    "scene: substeps 10**12": (put("scene", substeps=10**12), ["'scene.substeps'", "1000000"]),
    "scene: substeps 10**6 x 10**3 frames": (put("scene", substeps=10**6, frame_end=1000),
                                             ["'scene.substeps'", "integration steps", "--no-limits"]),
    "scene: substeps float": (put("scene", substeps=4.0), ["'scene.substeps'", "integer"]),
    "scene: integrator verlet": (put("scene", integrator="verlet"), ["'scene.integrator'", "'verlet'", "rk4"]),
    "scene: precision float16": (put("scene", precision="float16"), ["'scene.precision'", "float64"]),
    "scene: device gpu": (put("scene", device="gpu"), ["'scene.device'", "'gpu'"]),
    "scene: device cuda:x": (put("scene", device="cuda:x"), ["'scene.device'", "'cuda:x'"]),
    "scene: device number": (put("scene", device=0), ["'scene.device'"]),
    "scene: up_axis X": (put("scene", up_axis="X"), ["'scene.up_axis'", "'X'"]),
    "scene: up_axis lowercase": (put("scene", up_axis="y"), ["'scene.up_axis'"]),
    "scene: meters_per_unit zero": (put("scene", meters_per_unit=0.0), ["'scene.meters_per_unit'"]),
    "scene: name number": (put("scene", name=7), ["'scene.name'", "7"]),
    "top: unknown section materal": (whole(materal={"density": 1.0}), ["'materal'", "did you mean 'material'"]),
    "top: meshes instead of mesh": (lambda d: d.update(meshes=d.pop("mesh")), ["'meshes'", "did you mean 'mesh'"]),
    "top: no mesh": (lambda d: d.pop("mesh"), ["'mesh'", "missing"]),
    # [[mesh]]
    "mesh: unknown key nme": (put("mesh", 0, nme="a"), ["'mesh[0].nme'", "did you mean 'name'"]),
    "mesh: unknown key colour": (put("mesh", 0, colour="red"), ["'mesh[0].colour'", "allowed:"]),
    "mesh: size negative": (put("mesh", 0, size=-1.0), ["'mesh[0].size'", "-1.0", "greater than 0"]),
    "mesh: size component zero": (put("mesh", 0, size=[1.0, 0.0, 1.0]), ["'mesh[0].size", "0.0"]),
    "mesh: size two values for a box": (put("mesh", 0, size=[1.0, 2.0]), ["'mesh[0].size'", "3 values"]),
    "mesh: size string": (put("mesh", 0, size="big"), ["'mesh[0].size'", "'big'"]),
    "mesh: size 1e308": (put("mesh", 0, size=1e308), ["'mesh[0].size'", "1e+15"]),
    "mesh: resolution zero": (put("mesh", 0, resolution=[2, 0, 1]), ["'mesh[0].resolution[1]'", "0"]),
    "mesh: resolution float": (put("mesh", 0, resolution=2.5), ["'mesh[0].resolution'"]),
    "mesh: resolution 10**6": (put("mesh", 0, resolution=10**6), ["'mesh[0].resolution'", "vertices"]),
    "mesh: plane resolution 10**5": (put("mesh", 0, primitive="plane", size=[1.0, 1.0], resolution=10**5),
                                     ["'mesh[0].resolution'", "int32"]),
    "mesh: box resolution 3000": (put("mesh", 0, resolution=3000), ["'mesh[0].resolution'", "memory to build"]),
    "mesh: size key of another primitive": (put("mesh", 0, radius=2.0), ["'mesh[0].radius'", "not a size key of box"]),
    "mesh: unknown primitive": (put("mesh", 0, primitive="cube"), ["'mesh[0].primitive'", "'cube'", "'box'"]),
    "mesh: both path and primitive": (put("mesh", 0, path="bar.obj"),
                                      ["'mesh[0]'", "exactly one of path or primitive"]),
    "mesh: neither path nor primitive": (drop("mesh", "primitive", 0), ["'mesh[0]'", "exactly one"]),
    "mesh: subdivisions 8": (put("mesh", 0, primitive="icosphere", size=None, resolution=None, subdivisions=8),
                             ["'mesh[0].subdivisions'", "8"]),
    "mesh: translate two values": (put("mesh", 0, translate=[0.0, 1.0]), ["'mesh[0].translate'", "too few"]),
    "mesh: translate nan": (put("mesh", 0, translate=[0.0, math.nan, 0.0]),
                            ["'mesh[0].translate[1]'", "not a finite number"]),
    "mesh: rotate string": (put("mesh", 0, rotate="90"), ["'mesh[0].rotate'"]),
    "mesh: scale zero": (put("mesh", 0, scale=0.0), ["'mesh[0].scale'"]),
    "mesh: name with a space": (put("mesh", 0, name="my bar"), ["'mesh[0].name'", "'my bar'", "prim name"]),
    "mesh: name with a leading digit": (put("mesh", 0, name="3bar"), ["'mesh[0].name'", "not starting with a digit"]),
    "mesh: name with a dash": (put("mesh", 0, name="my-bar"), ["'mesh[0].name'", "prim name"]),
    "mesh: name with a dot": (put("mesh", 0, name="bar.001"), ["'mesh[0].name'", "prim name"]),
    "mesh: name with a slash": (put("mesh", 0, name="a/b"), ["'mesh[0].name'"]),
    "mesh: empty name": (put("mesh", 0, name=""), ["'mesh[0].name'"]),
    "mesh: duplicate names": (lambda d: d["mesh"].append(dict(d["mesh"][0])), ["'mesh[1].name'", "unique"]),
    "mesh: prim on a primitive": (put("mesh", 0, prim="/World/bar"), ["'mesh[0].prim'"]),
    # [material]
    "material: unknown key densty": (put("material", densty=2.0), ["'material.densty'", "did you mean 'density'"]),
    "material: poisson ratio 0.7": (put("material", poisson_ratio=0.7), ["'material.poisson_ratio'", "0.7", "0.5"]),
    "material: poisson ratio negative": (put("material", poisson_ratio=-0.1), ["'material.poisson_ratio'"]),
    "material: shear modulus zero": (put("material", shear_modulus=0.0), ["'material.shear_modulus'"]),
    "material: shear modulus string": (put("material", shear_modulus="soft"), ["'material.shear_modulus'", "'soft'"]),
    "material: density negative": (put("material", density=-1.0), ["'material.density'"]),
    "material: density inf": (put("material", density=math.inf), ["'material.density'"]),
    # [[brush]]
    "brush: unknown key colour": (brush(colour="red"), ["brush 0 ('spin')", "'colour'", "unknown key", "allowed:"]),
    "brush: misspelt required radious": (lambda d: d["brush"][0].update(radious=d["brush"][0].pop("radius")),
                                         ["brush 0", "'radious'", "did you mean 'radius'"]),
    "brush: misspelt angel": (lambda d: d["brush"][0].update(angel=d["brush"][0].pop("angle")),
                              ["'angel'", "did you mean 'angle'"]),
    "brush: missing radius": (drop("brush", "radius", 0), ["brush 0", "'radius'", "missing"]),
    "brush: missing type": (drop("brush", "type", 0), ["brush 0", "'type'", "missing"]),
    "brush: unknown type": (brush(type="kelvinlet.smudge"), ["'type'", "'kelvinlet.smudge'", "kelvinlet.grab"]),
    "brush: misspelt type": (brush(type="kelvinlet.twst", radius=0.2, axis=[1.0, 0.0, 0.0], angle=0.5),
                             ["did you mean 'kelvinlet.twist'"]),
    "brush: type not a string": (brush(type=3), ["'type'", "3"]),
    "brush: radius string": (brush(radius="wide"), ["'radius'", "'wide'", "number"]),
    "brush: radius negative": (brush(radius=-0.2), ["'radius'", "-0.2", "> 0"]),
    "brush: radius zero": (brush(radius=0.0), ["'radius'"]),
    "brush: radius 1e308": (brush(radius=1e308), ["'radius'", "1e+15"]),
    "brush: radius inf": (brush(radius=math.inf), ["'radius'"]),
    "brush: radius boolean": (brush(radius=True), ["'radius'"]),
    "brush: angle nan": (brush(angle=math.nan), ["'angle'"]),
    "brush: angle list": (brush(angle=[0.5]), ["'angle'"]),
    "brush: zero axis": (brush(axis=[0.0, 0.0, 0.0]), ["'axis'", "zero axis"]),
    "brush: non-unit axis": (brush(axis=[1.0, 1.0, 0.0]), ["'axis'", "unit vector"]),
    "brush: axis two values": (brush(axis=[1.0, 0.0]), ["'axis'", "3 values"]),
    "brush: axis string component": (brush(axis=[1.0, "y", 0.0]), ["'axis[1]'", "'y'"]),
    "brush: center two values": (brush(center=[0.0, 0.0]), ["'center'"]),
    "brush: center nan": (brush(center=[0.0, math.nan, 0.0]), ["'center[1]'"]),
    "brush: center 1e300": (brush(center=[1e300, 0.0, 0.0]), ["'center[0]'", "1e+15"]),
    "brush: zero duration": (brush(duration=0.0), ["'duration'", "> 0"]),
    "brush: negative duration": (brush(duration=-1.0), ["'duration'"]),
    "brush: negative start": (brush(start=-1.0), ["'start'", "-1.0"]),
    "brush: start string": (brush(start="later"), ["'start'", "'later'"]),
    "brush: scales 4": (brush(scales=4), ["'scales'", "4"]),
    "brush: scales float": (brush(scales=2.0), ["'scales'"]),
    "brush: scale_ratio 1": (brush(scales=2, scale_ratio=1.0), ["'scale_ratio'"]),
    "brush: name number": (brush(name=5), ["'name'", "5"]),
    "brush: angle and torque": (brush(torque=[0.0, 1.0, 0.0]), ["brush 0", "angle", "torque"]),
    "brush: unknown target": (brush(targets=["nose"]), ["'targets'", "'nose'", "bar"]),
    "brush: targets string": (brush(targets="bar"), ["'targets'"]),
    "brush: anchor out of range": (brush(center=None, anchor={"mesh": "bar", "vertex": 100000}),
                                   ["'anchor.vertex'", "100000"]),
    "brush: anchor unknown mesh": (brush(center=None, anchor={"mesh": "nose", "vertex": 0}),
                                   ["'anchor.mesh'", "'nose'"]),
    "brush: anchor misspelt key": (brush(center=None, anchor={"mesh": "bar", "vertx": 0}),
                                   ["'anchor.vertx'", "did you mean 'vertex'"]),
    "brush: anchor negative vertex": (brush(center=None, anchor={"mesh": "bar", "vertex": -1}), ["'anchor.vertex'"]),
    "brush: center and anchor": (brush(anchor={"mesh": "bar", "vertex": 0}), ["center", "anchor"]),
    "brush: grab without displacement": (brush(type="kelvinlet.grab", radius=0.2), ["displacement"]),
    "brush: grab displacement 1e19": (brush(**GRAB | {"displacement": [0.0, 1e19, 0.0]}),
                                      ["'displacement[1]'", "1e+15"]),
    "brush: grab displacement and force": (brush(**GRAB | {"force": [0.0, 1.0, 0.0]}), ["displacement", "force"]),
    "brush: grab unknown kernel": (brush(**GRAB | {"kernel": "sharp"}), ["'kernel'", "'sharp'"]),
    "brush: grab path too short": (brush(**GRAB | {"displacement": None, "center": None,
                                                   "path": [[0.0, 0.0, 0.0, 0.0]]}),
                                   ["'path'"]),
    "brush: grab path bad first time": (brush(**GRAB | {"displacement": None, "center": None,
                                                        "path": [[0.5, 0, 0, 0], [1.0, 0, 0.1, 0]]}), ["'path[0][0]'"]),
    "brush: grab pins not points": (brush(**GRAB | {"pins": [[0.0, 1.0]]}), ["'pins"]),
    "brush: pins_from unknown mesh": (brush(**GRAB | {"pins_from": {"mesh": "nose", "box": [[0, 0, 0], [1, 1, 1]]}}),
                                      ["'pins_from.mesh'", "'nose'"]),
    "brush: pins_from misspelt box": (brush(**GRAB | {"pins_from": {"mesh": "bar", "bx": [[0, 0, 0], [1, 1, 1]]}}),
                                      ["'pins_from.bx'", "did you mean 'box'"]),
    "brush: pins_from empty region": (brush(**GRAB | {"pins_from": {"mesh": "bar", "box": [[5, 5, 5], [6, 6, 6]]}}),
                                      ["'pins_from.box'", "no vertex"]),
    "brush: pinch not trace-free": (brush(type="kelvinlet.pinch", radius=0.2,
                                          matrix=[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0]]), ["'matrix'", "trace-free"]),
    "brush: pinch matrix 2x2": (brush(type="kelvinlet.pinch", radius=0.2, matrix=[[1.0, 0], [0, -1.0]]), ["'matrix"]),
    "brush: scale at nu = 1/2": (lambda d: (d["material"].update(poisson_ratio=0.5),
                                            brush(type="kelvinlet.scale", radius=0.2, factor=0.1)(d)),
                                 ["brush 0", "incompressible"]),
    "brush: affine gradient string": (brush(type="kelvinlet.affine", radius=0.2, gradient="identity"), ["'gradient'"]),
    "brush: classic falloff unknown": (brush(type="classic.grab", radius=0.2, falloff="cubic",
                                             displacement=[0.0, 0.1, 0.0]), ["'falloff'", "'cubic'"]),
    "brush: classic shear matrix nan": (brush(type="classic.shear", radius=0.2,
                                              matrix=[[0.0, math.nan, 0], [0, 0, 0], [0, 0, 0]]), ["'matrix[0][1]'"]),
    "brush: field outer below inner": (brush(type="field.translate", inner_radius=0.3, outer_radius=0.1,
                                             displacement=[0.0, 0.1, 0.0]), ["radius"]),
    "brush: field misspelt inner_radius": (brush(type="field.rotate", iner_radius=0.1, outer_radius=0.3,
                                                 axis=[0.0, 1.0, 0.0], angle=0.3), ["'iner_radius'", "did you mean"]),
    "brush: dynamic unknown profile": (brush(type="dynamic.grab", radius=0.2, force=[0.0, 1.0, 0.0], profile="ramp"),
                                       ["'profile'", "'ramp'"]),
    "brush: dynamic misspelt profil": (brush(type="dynamic.grab", radius=0.2, force=[0.0, 1.0, 0.0], profil="step"),
                                       ["'profil'", "did you mean 'profile'"]),
    "brush: dynamic duration": (brush(type="dynamic.grab", radius=0.2, force=[0.0, 1.0, 0.0], duration=1.0),
                                ["'duration'", "unknown key"]),
    "brush: dynamic unknown evaluation": (brush(type="dynamic.grab", radius=0.2, force=[0.0, 1.0, 0.0],
                                                evaluation="lazy"), ["'evaluation'", "'lazy'"]),
    "brush: dynamic pins": (brush(type="dynamic.grab", radius=0.2, force=[0.0, 1.0, 0.0], pins=[[0.0, 0.0, 0.0]]),
                            ["'pins'"]),
    "brush: dynamic keys not pairs": (brush(type="dynamic.grab", radius=0.2, force=[0.0, 1.0, 0.0], profile="keys",
                                            keys=[[0.0]]), ["'keys"]),
}


RAW = {  # scene files the dict-to-TOML helper cannot write
    "raw: scene not a table": ("scene = 3\n[[mesh]]\nprimitive = \"box\"\n", ["'scene' = 3", "a table"]),
    "raw: material not a table": ("material = [1.0]\n[[mesh]]\nprimitive = \"box\"\n", ["'material'", "a table"]),
    "raw: mesh not a table": ("mesh = 3\n", ["'mesh'"]),
    "raw: empty mesh list": ("mesh = []\n", ["'mesh'", "at least one mesh"]),
    "raw: brush not a table": ("brush = [3]\n[[mesh]]\nprimitive = \"box\"\n", ["'brush[0]'", "a table"]),
    "raw: brush a single table": ("[brush]\ntype = \"kelvinlet.grab\"\n[[mesh]]\nprimitive = \"box\"\n", ["'brush'"]),
    "raw: duplicate key": ("[scene]\nfps = 24.0\nfps = 30.0\n", ["not valid TOML"]),
    "raw: mesh table and mesh list": ("[mesh]\nprimitive = \"box\"\n[[mesh]]\nprimitive = \"box\"\n",
                                      ["not valid TOML"]),
    "raw: integer overflowing int64": ("[scene]\nframe_end = 99999999999999999999999\n[[mesh]]\nprimitive = \"box\"\n",
                                       ["'scene.frame_end'"]),
}
LIMITS = {"scene: frame_end 10**12", "scene: frame range 2**54", "scene: substeps 10**6 x 10**3 frames"}


def _drop_none(d):
    for m in d.get("mesh", []) if isinstance(d.get("mesh"), list) else []:
        for k in [k for k, v in m.items() if v is None]:
            del m[k]
    return d


@pytest.mark.parametrize("case", list(SCENE) + list(RAW))
def test_bad_scene_is_refused_by_check_and_bake(case, tmp_path, capsys):
    if case in RAW:
        text, fragments = RAW[case]
        (tmp_path / "out.usdc").write_bytes(EARLIER)
        path = tmp_path / "shot.toml"
        path.write_text(text)
    else:
        change, fragments = SCENE[case]
        d = base_scene()
        change(d)
        path = prepare(tmp_path, _drop_none(d))
    baked = assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc"], fragments)
    assert "shot.toml" in baked
    if case in LIMITS:  # check validates and reports the estimate; only bake applies the work and size limits
        status, out, _ = run(tmp_path, capsys, ["check", path])
        assert status == 0 and "bake refuses this scene without --no-limits: too large" in out
    else:  # check and bake agree
        assert assert_refused(tmp_path, capsys, ["check", path], fragments) == baked


# -- mesh files: (file name, content, fragments) ---------------------------------------------------------

FILES = {
    "missing OBJ": ("nowhere.obj", None, ["'mesh[0].path'", "nowhere.obj", "not found"]),
    "empty OBJ": ("empty.obj", b"", ["'mesh[0].path'", "empty.obj"]),
    "OBJ with a NaN vertex": ("nan.obj", b"v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n",
                              ["nan.obj", "mesh 'bar'", "not finite", "vertex 1"]),
    "OBJ with an inf vertex": ("inf.obj", b"v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n",
                               ["inf.obj", "mesh 'bar'", "not finite"]),
    "OBJ with a face index out of range": ("far.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", ["far.obj"]),
    "OBJ of text": ("prose.obj", b"this is not a mesh at all\n" * 5, ["prose.obj"]),
    "binary garbage PLY": ("noise.ply", b"\x00\x01garbage\xff" * 20, ["'mesh[0].path'", "noise.ply"]),
    "binary garbage STL": ("noise.stl", b"\x00\x01garbage\xff" * 3, ["noise.stl"]),
    "binary garbage USDC": ("noise.usdc", bytes(range(256)) * 4, ["'mesh[0].path'", "noise.usdc", "cannot open"]),
    "USDA of text": ("prose.usda", b"#usda 1.0\nthis is not usd {\n", ["prose.usda"]),
    "USD without a mesh": ("empty.usda", b"#usda 1.0\ndef Xform \"World\" {}\n", ["empty.usda", "no UsdGeomMesh"]),
    "a folder as the mesh": ("folder.obj", "dir", ["folder.obj"]),
    "unknown suffix": ("bar.xyz", b"1 2 3\n", ["bar.xyz"]),
}


@pytest.mark.parametrize("case", list(FILES))
def test_bad_mesh_file_is_refused(case, tmp_path, capsys):
    name, content, fragments = FILES[case]
    if content == "dir":
        (tmp_path / name).mkdir()
    elif content is not None:
        (tmp_path / name).write_bytes(content)
    d = base_scene()
    d["mesh"][0] = {"name": "bar", "path": name}
    path = prepare(tmp_path, d)
    checked = assert_refused(tmp_path, capsys, ["check", path], fragments)
    assert checked == assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc"], fragments)


def test_missing_usd_prim_lists_the_meshes(tmp_path, capsys):
    d = base_scene()
    d["mesh"][0] = {"name": "bunny", "path": "warp:examples/assets/bunny.usd", "prim": "/root/dragon"}
    path = prepare(tmp_path, d)
    assert_refused(tmp_path, capsys, ["check", path], ["'mesh[0].prim'", "/root/dragon", "/root/bunny"])


# -- command-line flags: (arguments after the scene, fragments) ----------------------------------------------

CLI = {
    "--frames outside": (["bake", "{scene}", "--frames", "2:9"], ["--frames", "1 ≤ A ≤ B ≤ 3"]),
    "--frames reversed": (["bake", "{scene}", "--frames", "3:1"], ["--frames"]),
    "--frames words": (["bake", "{scene}", "--frames", "two"], ["--frames", "'two'"]),
    "--frames one number": (["bake", "{scene}", "--frames", "2"], ["--frames"]),
    "--frames beyond 2**63": (["bake", "{scene}", "--frames", f"1:{2**64}"], ["--frames"]),
    "--frames floats": (["bake", "{scene}", "--frames", "1.0:2.0"], ["--frames"]),
    "--frames missing value": (["bake", "{scene}", "--frames"], ["--frames", "expected one argument"]),
    "-o not USD": (["bake", "{scene}", "-o", "{tmp}/out.obj"], ["must be a USD file"]),
    "-o in a missing folder": (["bake", "{scene}", "-o", "{tmp}/nowhere/out.usdc"], ["folder does not exist"]),
    "-o a folder": (["bake", "{scene}", "-o", "{tmp}/sub.usdc"], ["is a folder"]),
    "--clips beyond any frame count": (["bake", "{scene}", "--clips", "99999999999999999999999", "-o",
                                        "{tmp}/out.usdc"], ["'--clips'", "at most 1,000,000"]),
    "-o a dangling symlink": (["bake", "{scene}", "-o", "{tmp}/dangling.usdc"], ["'output'", "symlink to a missing"]),
    "--overlay on a primitive": (["bake", "{scene}", "--overlay", "-o", "{tmp}/out.usdc"], ["--overlay needs"]),
    "--device gpu": (["bake", "{scene}", "--device", "gpu", "-o", "{tmp}/out.usdc"], ["'--device'", "'gpu'"]),
    "--device cuda:x": (["bake", "{scene}", "--device", "cuda:x", "-o", "{tmp}/out.usdc"], ["'--device'", "'cuda:x'"]),
    "--device empty": (["bake", "{scene}", "--device", "", "-o", "{tmp}/out.usdc"], ["'--device'"]),
    "--device with a missing scene": (["bake", "{tmp}/nope.toml", "--device", "gpu"], ["'--device'"]),
    "unknown flag": (["bake", "{scene}", "--frams", "1:2"], ["--frams", "did you mean '--frames'"]),
    "unknown command": (["baek", "{scene}"], ["invalid choice", "'baek'"]),
    "no command": ([], ["required"]),
    "missing scene file": (["bake", "{tmp}/nope.toml"], ["nope.toml", "not found"]),
    "scene is a folder": (["check", "{tmp}/sub.usdc"], ["sub.usdc"]),
    "scene not UTF-8": (["check", "{tmp}/latin.toml"], ["latin.toml"]),
    "scene not TOML": (["check", "{tmp}/broken.toml"], ["broken.toml", "not valid TOML"]),
    "check without a scene": (["check"], ["required"]),
    "check with two scenes": (["check", "{scene}", "{scene}"], ["unrecognized arguments"]),
    "preview a missing USD file": (["preview", "{tmp}/gone.usdc"], ["gone.usdc", "not found"]),
    "preview window size words": (["preview", "{scene}", "--window-size", "wide", "tall"], ["--window-size"]),
    "preview unknown quantity": (["preview", "{scene}", "--quantity", "speed"], ["--quantity", "'speed'"]),
    "preview negative window": (["preview", "{scene}", "--screenshot", "{tmp}/s.png", "--window-size", "-5", "100"],
                                ["'--window-size'", "16 … 16384"]),
    "preview huge window": (["preview", "{scene}", "--screenshot", "{tmp}/s.png", "--window-size", "100000",
                             "100000"], ["'--window-size'"]),
    "preview zero window": (["preview", "{scene}", "--window-size", "0", "0"], ["'--window-size'"]),
    "preview screenshot .txt": (["preview", "{scene}", "--screenshot", "{tmp}/s.txt"], ["'--screenshot'", ".png"]),
    "preview screenshot over the scene": (["preview", "{scene}", "--screenshot", "{scene}"], ["'--screenshot'"]),
    "preview movie .toml": (["preview", "{scene}", "--movie", "{scene}"], ["'--movie'", ".mp4 .gif"]),
    "preview screenshot in a missing folder": (["preview", "{scene}", "--screenshot", "{tmp}/no/s.png"],
                                               ["'--screenshot'", "does not exist"]),
    "sculpt negative window": (["sculpt", "{scene}", "--screenshot", "{tmp}/s.png", "--window-size", "-5", "100"],
                               ["'--window-size'"]),
    "figures unknown figure": (["figures", "{tmp}/figs", "--only", "nope"], ["'--only'", "'nope'"]),
    "bench unknown workload": (["bench", "--workload", "nope"], ["'--workload'", "'nope'"]),
}


@pytest.mark.parametrize("case", list(CLI))
def test_bad_command_line_is_refused(case, tmp_path, capsys):
    args, fragments = CLI[case]
    path = prepare(tmp_path, base_scene())
    (tmp_path / "sub.usdc").mkdir()
    (tmp_path / "latin.toml").write_bytes("[scene]\nname = \"caf\xe9\"\n".encode("latin-1"))
    (tmp_path / "broken.toml").write_text("[scene\nfps = 24")
    (tmp_path / "dangling.usdc").symlink_to(tmp_path / "nowhere" / "x.usdc")
    args = [a.format(scene=path, tmp=tmp_path) for a in args]
    assert_refused(tmp_path, capsys, args, fragments)


# -- the Python API: (call, documented exception, fragments) ----------------------------------------------

MATERIAL = wk.Material()
POINTS = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])


def grab():
    return wk.brush_from_dict({"type": "kelvinlet.grab", "center": [0, 0, 0], "radius": 0.3,
                               "displacement": [0, 0.1, 0]})


def pulse():
    return wk.DynamicGrab(center=(0, 0, 0), radius=0.3, force=(0, 1, 0))


def displacement(**kw):
    args = {"brushes": grab(), "points": POINTS, "material": MATERIAL} | kw
    return lambda: wk.displacement(args.pop("brushes"), args.pop("points"), **args)


BOX = {"mesh": [{"primitive": "box"}]}


def simulator():
    return wk.Simulator(wk.BrushModel([grab()], material=MATERIAL, vertex_count=len(POINTS)))


def simulator_step(*, h=0.1, state=None):
    sim = simulator()
    a = sim.state(POINTS)
    sim.step(a if state is None else state, sim.state(POINTS), 0.0, h)


def simulator_advance(*, t1=0.5, steps=2):
    sim = simulator()
    sim.advance(sim.state(POINTS), sim.state(POINTS), 0.0, t1, steps=steps)


def integrate(**kw):
    args = {"brushes": grab(), "points": POINTS, "material": MATERIAL} | kw
    return lambda: wk.integrate(args.pop("brushes"), args.pop("points"), **args)


API = {
    "displacement: dict as a brush": (displacement(brushes={"type": "kelvinlet.grab"}), wk.BrushError, ["brushes"]),
    "displacement: None as a brush": (displacement(brushes=None), wk.BrushError, ["brushes", "None"]),
    "displacement: a string in the brush list": (displacement(brushes=[grab(), "grab"]), wk.BrushError,
                                                 ["brushes[1]"]),
    "displacement: dict as a material": (displacement(material={"poisson_ratio": 0.3}), wk.SceneError, ["material"]),
    "displacement: None as a material": (displacement(material=None), wk.SceneError, ["material"]),
    "displacement: bad device": (displacement(device="gpu"), wk.SceneError, ["'device'", "'gpu'"]),
    "displacement: device number": (displacement(device=0), wk.SceneError, ["'device'"]),
    "displacement: string time": (displacement(brushes=pulse(), time="0.1"), wk.SceneError, ["'time'", "'0.1'"]),
    "displacement: nan time": (displacement(brushes=pulse(), time=math.nan), wk.SceneError, ["'time'", "finite"]),
    "displacement: inf time": (displacement(brushes=pulse(), time=math.inf), wk.SceneError, ["'time'"]),
    "displacement: dynamic without time": (displacement(brushes=pulse()), wk.SceneError, ["'time'"]),
    "displacement: complex points": (displacement(points=POINTS + 1j), wk.SceneError, ["'points'", "real"]),
    "displacement: string points": (displacement(points="abc"), wk.SceneError, ["'points'"]),
    "displacement: ragged points": (displacement(points=[[1, 2, 3], [1, 2]]), wk.SceneError, ["'points'"]),
    "displacement: (N, 2) points": (displacement(points=np.zeros((4, 2))), wk.SceneError, ["'points'", "(N, 3)"]),
    "displacement: NaN point": (displacement(points=[[0, math.nan, 0]]), wk.SceneError, ["'points'", "finite"]),
    "displacement: boolean points": (displacement(points=np.ones((2, 3), bool)), wk.SceneError, ["'points'"]),
    "displacement: precision float16": (displacement(precision="float16"), wk.SceneError, ["'precision'"]),
    "integrate: steps 0": (integrate(steps=0), wk.SceneError, ["'steps'", "0"]),
    "BrushModel: vertex_count 2.5": (lambda: wk.BrushModel([], material=MATERIAL, vertex_count=2.5), wk.SceneError,
                                     ["'vertex_count'"]),
    "BrushModel: vertex_count -1": (lambda: wk.BrushModel([], material=MATERIAL, vertex_count=-1), wk.SceneError,
                                    ["'vertex_count'"]),
    "BrushModel: a dict as the material": (lambda: wk.BrushModel([], material={}, vertex_count=2), wk.SceneError,
                                           ["'material'"]),
    "BrushModel: a dict as a brush": (lambda: wk.BrushModel([{"type": "x"}], material=MATERIAL, vertex_count=2),
                                      wk.BrushError, ["brushes"]),
    "Simulator: threads 0": (lambda: wk.Simulator(wk.BrushModel([grab()], material=MATERIAL, vertex_count=2),
                                                  threads=0), wk.SceneError, ["'threads'"]),
    "Simulator: state of the wrong count": (lambda: simulator().state(np.zeros((5, 3))), wk.SceneError,
                                            ["'points'", "(2, 3)"]),
    "Simulator: step h nan": (lambda: simulator_step(h=math.nan), wk.SceneError, ["'h'"]),
    "Simulator: step h negative": (lambda: simulator_step(h=-0.1), wk.SceneError, ["'h'", "h > 0"]),
    "Simulator: step of a foreign state": (lambda: simulator_step(state=wk.Simulator(wk.BrushModel(
        [grab()], material=MATERIAL, vertex_count=3)).state(np.zeros((3, 3)))), wk.SceneError, ["'state'", "(2,)"]),
    "Simulator: advance steps 0": (lambda: simulator_advance(steps=0), wk.SceneError, ["'steps'"]),
    "Simulator: advance t1 before t0": (lambda: simulator_advance(t1=-1.0), wk.SceneError, ["'t1'"]),
    "Simulator: advance t1 inf": (lambda: simulator_advance(t1=math.inf), wk.SceneError, ["'t1'"]),
    "Material: shear_modulus 1e300": (lambda: wk.Material(shear_modulus=1e300), wk.SceneError,
                                      ["'material.shear_modulus'", "[1e-15, 1e+15]"]),
    "Material: density 1e-300": (lambda: wk.Material(density=1e-300), wk.SceneError, ["'material.density'"]),
    "dynamic.follow: shear_modulus 1e-300": (lambda: wk.brush_from_dict(
        {"type": "dynamic.follow", "radius": 0.3, "region": {"mesh": "m", "vertex": 0}, "shear_modulus": 1e-300}),
        wk.BrushError, ["'shear_modulus'", "[1e-15, 1e+15]"]),
    "scene: shear_modulus 1e-300": (lambda: wk.Scene.from_dict(BOX | {"material": {"shear_modulus": 1e-300}},
                                                               file="s.toml"),
                                    wk.SceneError, ["s.toml", "'material.shear_modulus'"]),
    "bake: a number as the scene": (lambda: wk.bake(5, "o.usdc"), wk.SceneError, ["'scene'", "int"]),
    "bake: a number as the output": (lambda: wk.bake(wk.Scene.from_dict(BOX), 5), wk.SceneError, ["'output'"]),
    "bake: bytes as the output": (lambda: wk.bake(wk.Scene.from_dict(BOX), b"o.usdc"), wk.SceneError, ["'output'"]),
    "bake: timings a list": (lambda: wk.bake(wk.Scene.from_dict(BOX), writer=wk.WriterNull(), timings=[]),
                             wk.SceneError, ["'timings'"]),
    "bake: progress a number": (lambda: wk.bake(wk.Scene.from_dict(BOX), writer=wk.WriterNull(), progress=5),
                                wk.SceneError, ["'progress'"]),
    "bake: device a number": (lambda: wk.bake(wk.Scene.from_dict(BOX), writer=wk.WriterNull(), device=0),
                              wk.SceneError, ["'device'"]),
    "bake: save_every 0": (lambda: wk.bake(wk.Scene.from_dict(BOX), writer=wk.WriterNull(), save_every=0),
                           wk.SceneError, ["'save_every'"]),
    "Scene.from_dict: file a number": (lambda: wk.Scene.from_dict(BOX, file=5), wk.SceneError, ["'file'"]),
    "Scene.from_dict: base_dir a number": (lambda: wk.Scene.from_dict(BOX, base_dir=5), wk.SceneError,
                                           ["'base_dir'"]),
    "integrate: a closed-form dynamic brush": (integrate(brushes=[grab(), pulse()]), wk.SceneError,
                                               ["'brushes[1].evaluation'", "'onset'", "closed form", "advected"]),
    "integrate: steps -1": (integrate(steps=-1), wk.SceneError, ["'steps'", "-1"]),
    "integrate: steps 2.5": (integrate(steps=2.5), wk.SceneError, ["'steps'"]),
    "integrate: steps 10**12": (integrate(steps=10**12), wk.SceneError, ["'steps'"]),
    "integrate: t1 nan": (integrate(t1=math.nan), wk.SceneError, ["'t1'", "finite"]),
    "integrate: t0 string": (integrate(t0="0"), wk.SceneError, ["'t0'"]),
    "integrate: t1 before t0": (integrate(t0=1.0, t1=0.0), wk.SceneError, ["'t1'", "t0"]),
    "integrate: unknown integrator": (integrate(integrator="verlet"), wk.SceneError, ["'integrator'"]),
    "integrate: bad device": (integrate(device="tpu"), wk.SceneError, ["'device'"]),
    "integrate: max_iterations 0": (integrate(max_iterations=0), wk.SceneError, ["'max_iterations'"]),
    "integrate: complex points": (integrate(points=POINTS * 1j), wk.SceneError, ["'points'"]),
    "integrate: None as a brush": (integrate(brushes=None), wk.BrushError, ["brushes"]),
    "integrate: dict as a material": (integrate(material={}), wk.SceneError, ["material"]),
    "brush: radius 1e308": (lambda: wk.brush_from_dict({"type": "kelvinlet.grab", "center": [0, 0, 0],
                                                        "radius": 1e308, "displacement": [0, 0.1, 0]}),
                            wk.BrushError, ["'radius'"]),
    "brush: dynamic radius 1e308": (lambda: wk.DynamicGrab(center=(0, 0, 0), radius=1e308, force=(0, 1, 0)),
                                    wk.BrushError, ["'radius'"]),
    "brush: misspelt key": (lambda: wk.brush_from_dict({"type": "kelvinlet.grab", "center": [0, 0, 0], "radious": 0.3,
                                                        "displacement": [0, 0.1, 0]}),
                            wk.BrushError, ["'radious'", "did you mean 'radius'"]),
    "brush: not a table": (lambda: wk.brush_from_dict(["kelvinlet.grab"]), wk.BrushError, ["table"]),
    "material: poisson ratio 0.6": (lambda: wk.Material(poisson_ratio=0.6), wk.SceneError, ["poisson_ratio"]),
    "material: string density": (lambda: wk.Material(density="1"), wk.SceneError, ["density"]),
    "material: np.nan shear modulus": (lambda: wk.Material(shear_modulus=np.float32("nan")), wk.SceneError,
                                       ["shear_modulus", "nan"]),
    "scene: from_dict of a list": (lambda: wk.Scene.from_dict([1, 2]), wk.SceneError, ["table"]),
    "scene: load a missing file": (lambda: wk.load_scene("/nonexistent/shot.toml"), wk.SceneError, ["not found"]),
    "bake: bad device": (lambda: wk.bake(wk.Scene.from_dict(base_scene()), "/tmp/never.usdc", device="gpu"),
                         wk.SceneError, ["'device'", "'gpu'"]),
}


@pytest.mark.parametrize("case", list(API))
def test_api_misuse_raises_the_documented_error(case):
    call, error, fragments = API[case]
    with pytest.raises(error) as info:
        call()
    assert isinstance(info.value, ValueError)
    text = str(info.value)
    assert "\n" not in text and "np.float" not in text
    for fragment in fragments:
        assert fragment in text, (fragment, text)


def test_the_sweep_has_at_least_150_distinct_cases():
    cases = list(SCENE) + list(RAW) + list(FILES) + list(CLI) + [f"api: {case}" for case in API]
    assert len(set(cases)) == len(cases) >= 150


# -- findings beyond the sweep -------------------------------------------------------------------------


def test_a_non_finite_frame_is_an_error_naming_the_brush_and_frame(tmp_path, capsys):
    """A float32 pinch of radius 1e-9 centred on a vertex makes NaN there (1/ε⁵ overflows, times
    r = 0): exit 1, nothing written."""
    d = base_scene()
    d["scene"]["precision"] = "float32"
    d["brush"][0] = {"type": "kelvinlet.pinch", "center": [0.5, 0.1, 0.1], "radius": 1e-9, "name": "pinprick",
                     "matrix": [[0.1, 0.0, 0.0], [0.0, -0.1, 0.0], [0.0, 0.0, 0.0]],
                     "duration": 0.05}
    path = prepare(tmp_path, d)
    err = assert_refused(tmp_path, capsys, ["bake", path, "--quiet", "-o", tmp_path / "out.usdc"],
                         ["shot.toml", "frame 2", "brush 0 ('pinprick')", "not finite"], code=1)
    assert "nothing was written" in err
    scene = wk.load_scene(path)
    with pytest.raises(wk.ConvergenceError) as info:  # NonFiniteError
        wk.bake(scene, tmp_path / "api.usdc")
    assert info.value.frame == 2 and info.value.brushes == [(0, "pinprick")]
    assert not (tmp_path / "api.usdc").exists() and not list(tmp_path.glob(".*tmp*"))


def test_over_a_limit_is_refused_with_the_estimate_unless_no_limits(tmp_path, capsys, monkeypatch):
    from warp_kelvin.scene import limits

    monkeypatch.setattr(limits, "MAX_STEPS", 1)
    path = prepare(tmp_path, base_scene())
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc"],
                   ["'scene.substeps'", "2 integration steps (limit 1)", "--no-limits"])
    code, _, _ = run(tmp_path, capsys, ["bake", path, "--quiet", "--no-limits", "-o", tmp_path / "out.usdc"])
    assert code == 0 and (tmp_path / "out.usdc").read_bytes() != EARLIER
    scene = wk.load_scene(path)
    with pytest.raises(wk.SceneError, match="integration steps"):
        wk.bake(scene, tmp_path / "api.usdc")
    assert wk.bake(scene, tmp_path / "api.usdc", limits=False)["frames"] == [1, 3]


def test_an_output_larger_than_the_free_disk_space_is_refused(tmp_path, capsys, monkeypatch):
    import collections
    import shutil

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda folder: usage(10**6, 10**6 - 100, 100))
    path = prepare(tmp_path, base_scene())
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc"],
                   ["'output'", "out.usdc", "would need ~", "100 B free", "--no-limits"])


def test_check_reports_the_estimate(tmp_path, capsys):
    path = prepare(tmp_path, base_scene())
    code, out, _ = run(tmp_path, capsys, ["check", path])
    assert code == 0 and "estimate: 3 frames, 2 steps" in out and "of output" in out


def test_a_default_name_from_a_file_stem_is_made_a_valid_prim_name(tmp_path, capsys):
    (tmp_path / "my-cube.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n")
    d = base_scene()
    d["mesh"] = [{"path": "my-cube.obj"}]
    path = prepare(tmp_path, d)
    code, out, _ = run(tmp_path, capsys, ["check", path])
    assert code == 0 and "mesh 'my_cube'" in out
    assert "note: mesh[0]: named 'my_cube' (from the file name 'my-cube.obj'" in out
    code, _, err = run(tmp_path, capsys, ["bake", path, "--quiet", "-o", tmp_path / "new.usdc"])
    assert code == 0, err
    from .helpers import open_stage

    assert open_stage(tmp_path / "new.usdc").GetPrimAtPath("/World/my_cube").IsValid()


def test_a_default_primitive_name_is_a_valid_prim_name(tmp_path, capsys):
    d = base_scene()
    d["mesh"] = [{"primitive": "uv-sphere", "resolution": [4, 3]}]
    path = prepare(tmp_path, d)
    code, _, err = run(tmp_path, capsys, ["bake", path, "--quiet", "-o", tmp_path / "new.usdc"])
    assert code == 0, err
    from .helpers import open_stage

    assert open_stage(tmp_path / "new.usdc").GetPrimAtPath("/World/uv_sphere").IsValid()


def test_material_takes_numpy_scalars_of_either_precision():
    for kind in (np.float32, np.float64, np.int64):
        m = wk.Material(shear_modulus=kind(2), poisson_ratio=kind(0.25) if kind is not np.int64 else 0.25)
        assert m.shear_modulus == 2.0 and type(m.shear_modulus) is float
    with pytest.raises(wk.SceneError) as info:
        wk.Material(poisson_ratio=np.float64(0.7))
    assert "np.float64" not in str(info.value) and "= 0.7" in str(info.value)


def test_values_print_as_written_and_key_paths_as_the_user_reads_them(tmp_path, capsys):
    d = base_scene()
    d["mesh"][0]["size"] = [1.0, -2.0, 1.0]
    err = assert_refused(tmp_path, capsys, ["check", prepare(tmp_path, d)], ["key 'mesh[0].size[1]' = -2.0"])
    assert "list[" not in err and "MeshSection" not in err


def test_an_output_folder_that_takes_no_new_file_is_refused_before_the_work(tmp_path, capsys, monkeypatch):
    # a read-only or immutable folder (as root, only chattr +i makes one): pxr's traceback came at the end
    import tempfile

    real_mkstemp = tempfile.mkstemp

    def refusing_mkstemp(*args, **kwargs):
        if str(kwargs.get("suffix", "")).endswith(".probe.tmp"):
            raise PermissionError(1, "Operation not permitted")
        return real_mkstemp(*args, **kwargs)

    path = prepare(tmp_path, base_scene())
    monkeypatch.setattr(tempfile, "mkstemp", refusing_mkstemp)
    assert_refused(tmp_path, capsys, ["bake", str(path), "-o", str(tmp_path / "out.usdc")],
                   ["'output'", "cannot write in the output's folder: Operation not permitted"])


def test_a_row_of_too_many_values_says_so_in_words():
    # pydantic's own text leaked: "Tuple should have at most 4 items after validation, not 5"
    with pytest.raises(wk.SceneError, match=r"translate\[0\]' = \[1, 0, 0, 0, 5\]: has 5 values \(allowed: at most 4"):
        wk.Scene.from_dict({"mesh": [{"primitive": "box", "keys": {"translate": [[1, 0, 0, 0, 5]]}}]})


def test_numpy_values_in_a_scene_table_validate_as_the_file_would():
    # np.float32(0.3) was refused as "= 0.30000001192092896: invalid value (allowed: a number)"
    scene = wk.Scene.from_dict({"scene": {"frame_end": np.int64(4)}, "material": {"poisson_ratio": np.float32(0.3)},
                                "mesh": [{"primitive": "box", "resolution": np.array([2, 2, 2])}]})
    assert scene.settings.frame_end == 4 and scene.material.poisson_ratio == float(np.float32(0.3))
    plain = wk.Scene.from_dict({"mesh": [{"primitive": "box", "resolution": [2, 2, 2]}]})
    assert scene.vertex_count == plain.vertex_count
    brush = wk.brush_from_dict({"type": "kelvinlet.grab", "center": np.zeros(3), "radius": np.array(0.3),
                                "displacement": [0, 0.1, 0]})
    assert brush.radius == 0.3 and brush.center == (0.0, 0.0, 0.0)
    with pytest.raises(wk.BrushError, match="radius"):  # still checked: a NumPy NaN is refused like a TOML nan
        wk.brush_from_dict({"type": "kelvinlet.grab", "center": [0, 0, 0], "radius": np.float64("nan"),
                            "displacement": [0, 0.1, 0]})


def test_a_brush_model_takes_any_iterable_of_brushes_and_integrate_no_points():
    model = wk.BrushModel((b for b in [grab()]), material=MATERIAL, vertex_count=2)
    assert len(model.brushes) == 1 and len(wk.BrushModel({0: grab()}.values(), material=MATERIAL,
                                                         vertex_count=2).brushes) == 1
    assert wk.integrate([grab()], np.zeros((0, 3)), material=MATERIAL).shape == (0, 3)
