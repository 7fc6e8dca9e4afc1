"""The command line: bad input exits 2 with one message and touches no file; good input bakes."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from warp_kelvin.apps.cli import main

from .helpers import open_stage, to_toml, write_scene


def base_scene():
    return {
        "scene": {"fps": 24.0, "frame_start": 1, "frame_end": 3, "substeps": 1},
        "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.2, 0.2], "resolution": [6, 2, 2]}],
        "material": {"poisson_ratio": 0.4},
        "brush": [{"type": "kelvinlet.twist", "name": "spin", "center": [0.0, 0.0, 0.0], "radius": 0.2,
                   "axis": [1.0, 0.0, 0.0], "angle": 0.5, "duration": 0.05}],
    }


def brush_change(**keys):
    def change(d):
        d["brush"][0].update(keys)
    return change


def section_change(section, **keys):
    def change(d):
        target = d[section][0] if isinstance(d[section], list) else d[section]
        target.update(keys)
    return change


def remove(section, key):
    def change(d):
        target = d[section][0] if isinstance(d[section], list) else d[section]
        del target[key]
    return change


def mesh_file(name, content):
    def change(d, tmp_path):
        if content is not None:
            (tmp_path / name).write_bytes(content)
        d["mesh"][0] = {"name": "bar", "path": name}
    return change


BAD = {
    "unknown key": (brush_change(colour="red"), ["brush 0 ('spin')", "'colour'", "unknown key"]),
    "misspelled key": (brush_change(radious=0.2), ["brush 0", "'radious'", "unknown key"]),
    "missing key": (remove("brush", "radius"), ["brush 0", "'radius'", "missing"]),
    "wrong type": (brush_change(radius="wide"), ["brush 0", "'radius'", "'wide'", "number"]),
    "nan": (brush_change(angle=math.nan), ["brush 0", "'angle'"]),
    "infinity": (brush_change(radius=math.inf), ["brush 0", "'radius'"]),
    "poisson ratio": (section_change("material", poisson_ratio=0.7), ["material.poisson_ratio", "0.7", "0.5"]),
    "negative radius": (brush_change(radius=-0.2), ["brush 0", "'radius'", "-0.2", "> 0"]),
    "zero duration": (brush_change(duration=0.0), ["brush 0", "'duration'", "> 0"]),
    "negative start": (brush_change(start=-1.0), ["brush 0", "'start'", "-1.0"]),
    "zero fps": (section_change("scene", fps=0.0), ["scene.fps", "0.0", "greater than 0"]),
    "frame order": (section_change("scene", frame_start=10, frame_end=3), ["scene.frame_end", "frame_start"]),
    "zero axis": (brush_change(axis=[0.0, 0.0, 0.0]), ["brush 0", "'axis'", "zero axis"]),
    "non-unit axis": (brush_change(axis=[1.0, 1.0, 0.0]), ["brush 0", "'axis'", "unit vector"]),
    "pinch not trace-free": (
        brush_change(type="kelvinlet.pinch", axis=None, angle=None, matrix=[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0]]),
        ["brush 0", "'matrix'", "symmetric trace-free"]),
    "unknown brush type": (brush_change(type="kelvinlet.smudge"), ["brush 0", "'type'", "kelvinlet.grab"]),
    "unknown integrator": (section_change("scene", integrator="verlet"), ["scene.integrator", "'verlet'", "rk4"]),
    "scale at nu = 1/2": (
        lambda d: (d["material"].update(poisson_ratio=0.5),
                   d["brush"][0].update(type="kelvinlet.scale", axis=None, angle=None, factor=0.1)),
        ["brush 0", "incompressible"]),
    "unknown target": (brush_change(targets=["nose"]), ["brush 0", "'targets'", "'nose'", "bar"]),
    "anchor out of range": (brush_change(center=None, anchor={"mesh": "bar", "vertex": 100000}),
                            ["brush 0", "anchor.vertex", "100000"]),
    "cuda without a GPU": (section_change("scene", device="cuda"), ["scene.device", "'cuda'", "no CUDA device"]),
    "primitive size key": (section_change("mesh", radius=2.0), ["mesh[0].radius", "not a size key of box"]),
}
FILE_BAD = {
    "missing mesh file": (mesh_file("nowhere.obj", None), ["mesh[0].path", "nowhere.obj", "not found"]),
    "empty mesh file": (mesh_file("empty.obj", b""), ["mesh[0].path", "empty.obj"]),
    "not a mesh": (mesh_file("noise.ply", b"\x00\x01garbage\xff" * 20), ["mesh[0].path", "noise.ply"]),
    "missing USD prim": (
        lambda d, tmp_path: d["mesh"].__setitem__(0, {"name": "bunny", "path": "warp:examples/assets/bunny.usd",
                                                      "prim": "/root/dragon"}),
        ["mesh[0].prim", "/root/dragon", "/root/bunny"]),
}


def run_cli(tmp_path, capsys, *args):
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_untouched(tmp_path, before):
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before


@pytest.mark.parametrize("case", list(BAD))
def test_bad_scene_exits_2_and_touches_nothing(case, tmp_path, capsys):
    change, fragments = BAD[case]
    d = base_scene()
    change(d)
    d["brush"] = [{k: v for k, v in b.items() if v is not None} for b in d["brush"]]
    path = write_scene(tmp_path / "shot.toml", d)
    (tmp_path / "out.usdc").write_bytes(b"earlier bake")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    code, out, err = run_cli(tmp_path, capsys, "bake", str(path), "-o", str(tmp_path / "out.usdc"))
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "shot.toml" in err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    assert_untouched(tmp_path, before)


@pytest.mark.parametrize("case", list(FILE_BAD))
def test_bad_mesh_exits_2_and_touches_nothing(case, tmp_path, capsys):
    change, fragments = FILE_BAD[case]
    d = base_scene()
    change(d, tmp_path)
    path = write_scene(tmp_path / "shot.toml", d)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    code, _, err = run_cli(tmp_path, capsys, "bake", str(path), "-o", str(tmp_path / "out.usdc"))
    assert code == 2 and err.count("\n") == 1
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    assert_untouched(tmp_path, before)


@pytest.mark.parametrize(("args", "fragment"), [
    (["--frames", "2:9"], "--frames"),
    (["--frames", "two"], "--frames"),
    (["--frames", "1:1_0"], "--frames"),  # int() would read 10
    (["--frames", " 1:2"], "--frames"),
    (["--frames", "\u0661:2"], "--frames"),  # an Arabic-Indic one
    (["-o", "out.obj"], "must be a USD file"),
    (["--overlay"], "--overlay needs exactly one mesh, read from a USD file"),
])
def test_bad_options_exit_2(args, fragment, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = write_scene(tmp_path / "shot.toml", base_scene())
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    code, _, err = run_cli(tmp_path, capsys, "bake", str(path), *args)
    assert code == 2 and fragment in err
    assert_untouched(tmp_path, before)


def test_invalid_toml_exits_2(tmp_path, capsys):
    path = tmp_path / "shot.toml"
    path.write_text("[scene\nfps = 24")
    code, _, err = run_cli(tmp_path, capsys, "check", str(path))
    assert code == 2 and "not valid TOML" in err and "shot.toml" in err


def test_missing_scene_file_exits_2(tmp_path, capsys):
    code, _, err = run_cli(tmp_path, capsys, "bake", str(tmp_path / "nope.toml"))
    assert code == 2 and "not found" in err


def test_bake_prints_plain_progress_in_a_pipe(tmp_path, capsys):
    path = write_scene(tmp_path / "shot.toml", base_scene())
    code, out, err = run_cli(tmp_path, capsys, "bake", str(path), "-o", str(tmp_path / "shot.usdc"))
    assert code == 0
    assert err.splitlines()[-3:] == ["frame 1/3", "frame 2/3", "frame 3/3"]
    assert "shot.usdc" in out


def test_quiet_prints_nothing(tmp_path, capsys):
    path = write_scene(tmp_path / "shot.toml", base_scene())
    code, out, err = run_cli(tmp_path, capsys, "bake", str(path), "--quiet", "-o", str(tmp_path / "x.usdc"))
    assert code == 0 and out == "" and err == ""


def test_default_output_is_named_after_the_scene(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    d = base_scene()
    d["scene"]["name"] = "twirl"
    path = write_scene(tmp_path / "shot.toml", d)
    assert run_cli(tmp_path, capsys, "bake", str(path), "--quiet")[0] == 0
    assert (tmp_path / "twirl.usdc").is_file()


def test_check_describes_the_scene(tmp_path, capsys):
    path = write_scene(tmp_path / "shot.toml", base_scene())
    code, out, _ = run_cli(tmp_path, capsys, "check", str(path))
    assert code == 0 and "brush 0 ('spin'): kelvinlet.twist" in out and "mesh 'bar'" in out
    assert not list(tmp_path.glob("*.usd*"))


def test_schema_is_json_with_every_brush_type(tmp_path, capsys):
    code, out, _ = run_cli(tmp_path, capsys, "schema")
    schema = json.loads(out)
    assert code == 0 and schema["title"] == "warp-kelvin scene"
    text = json.dumps(schema)
    for kind in ("kelvinlet.grab", "kelvinlet.affine", "classic.shear"):
        assert kind in text


def test_showcase_bakes_with_no_scene_from_any_directory(tmp_path):
    """`python -m warp_kelvin bake` with no scene writes ./showcase.usdc (subprocess, as a user runs it)."""
    env = {**os.environ, "PYTHONPATH": ""}
    result = subprocess.run([sys.executable, "-m", "warp_kelvin", "bake", "--frames", "1:12"], cwd=tmp_path,
                            capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stderr
    assert "showcase.usdc" in result.stdout
    stage = open_stage(tmp_path / "showcase.usdc")
    from pxr import UsdGeom

    pts = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath("/World/bunny")).GetPointsAttr().Get(12))
    assert len(pts) == 6102 and np.all(np.isfinite(pts))


def test_a_reader_that_stops_early_ends_the_command_quietly_with_sigpipes_status():
    """`warp-kelvin schema | head`: once the reader has gone, the command stops with 141 (128 +
    SIGPIPE, as a tool that SIGPIPE ends) and says nothing on stderr, not an error about output."""
    env = {**os.environ, "PYTHONPATH": ""}
    command = [sys.executable, "-m", "warp_kelvin", "schema"]
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env) as proc:
        assert proc.stdout is not None and proc.stderr is not None
        assert proc.stdout.read(10)  # the first bytes, then the reader goes
        proc.stdout.close()
        err = proc.stderr.read().decode()
        code = proc.wait(timeout=120)
    assert code == 141, err
    assert "error" not in err and "Traceback" not in err


def test_the_source_tree_runs_from_its_root(tmp_path):
    """Python started in a checkout's root imports the checkout's warp_kelvin/ (ahead of any installed
    copy), whose kernels are the top-level kernels/ folder: they are found there."""
    import shutil

    root = Path(__file__).resolve().parents[1]
    for name in ("warp_kelvin", "kernels"):
        shutil.copytree(root / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__", "kernels"))
    code = "import warp_kelvin.kernels as k, warp_kelvin.sim.simulator; print(k.__file__)"
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                            env={**os.environ, "PYTHONPATH": ""})
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()) == tmp_path / "kernels" / "__init__.py"


def test_toml_helper_round_trips():
    import tomllib

    assert tomllib.loads(to_toml(base_scene()))["brush"][0]["axis"] == [1.0, 0.0, 0.0]


@pytest.mark.parametrize("command", [["bench", "--quick", "--workload", "family"], ["farm", "no-such.toml"]])
def test_a_json_report_into_a_missing_folder_or_onto_a_folder_is_refused_before_the_work(command, tmp_path, capsys):
    """`--json` names its key and value and exits 2 before any work (the bench used to run first and
    then fail to write, exit 1); nothing is written."""
    for target, reason in ((tmp_path / "missing" / "r.json", "folder does not exist"), (tmp_path, "is a folder")):
        before = sorted(tmp_path.rglob("*"))
        assert main([*command, "--json", str(target)]) == 2
        captured = capsys.readouterr()
        assert "--json" in captured.err and str(target) in captured.err and reason in captured.err
        assert "G evals/s" not in captured.out  # no bench ran
        assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.parametrize("entry", ["launcher", "module"])
def test_a_signal_after_the_command_finished_keeps_its_exit_status(entry):
    # a Ctrl-C or SIGTERM during the interpreter's shutdown, once the output is in place, exited 130
    # (or 143) with no message: a script would take the replaced file for the old one
    finish = ("import warp_kelvin_cli as m; code = m._finished(0)" if entry == "launcher" else
              "import runpy, sys; sys.argv = ['warp-kelvin', 'schema']\n"
              "try:\n    runpy.run_module('warp_kelvin', run_name='__main__')\n"
              "except SystemExit as e:\n    code = e.code")
    script = (finish + "\nimport os, signal, time\n"
              "os.kill(os.getpid(), signal.SIGINT); os.kill(os.getpid(), signal.SIGTERM); time.sleep(0.2)\n"
              "raise SystemExit(code)\n")
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run([sys.executable, "-c", script], cwd=root, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
