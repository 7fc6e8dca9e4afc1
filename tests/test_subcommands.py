"""Every subcommand of ``warp-kelvin`` runs and succeeds on a small input (exit status 0).

The list of subcommands comes from the parser itself, so a new subcommand without a case here
fails ``test_every_subcommand_has_a_case``.
"""

import argparse
import json
import os

import pytest

from warp_kelvin.apps.cli import build_parser, main

from .helpers import write_scene

pytest.importorskip("pyvista")
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

SCENE = {
    "scene": {"fps": 24.0, "frame_start": 1, "frame_end": 3, "substeps": 1},
    "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.2, 0.2], "resolution": [6, 2, 2]}],
    "brush": [{"type": "kelvinlet.twist", "center": [0.0, 0.0, 0.0], "radius": 0.2, "axis": [1.0, 0.0, 0.0],
               "angle": 0.5, "duration": 0.05}],
}


def _scene(tmp_path):
    return str(write_scene(tmp_path / "shot.toml", SCENE))


def _fit_inputs(tmp):
    """A rest box and the same box twisted: two OBJ files with the same vertices."""
    import warp_kelvin as wk
    from warp_kelvin.scene.primitives import PRIMITIVES

    builder, _ = PRIMITIVES["box"]
    points, counts, indices = builder(size=[1.0, 0.4, 0.4], resolution=[4, 2, 2])
    brush = wk.KelvinletTwist(center=(0.3, 0.0, 0.0), radius=0.3, torque=(0.05, 0.0, 0.0))
    target = wk.integrate([brush], points, material=wk.Material(), t0=0.0, t1=1.0, steps=4)
    faces, k = [], 0
    for c in counts:
        faces.append("f " + " ".join(str(i + 1) for i in indices[k:k + c]))
        k += c
    for name, pts in (("rest", points), ("target", target)):
        lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in pts.tolist()]
        (tmp / f"{name}.obj").write_text("\n".join(lines + faces) + "\n")
    return [str(tmp / "rest.obj"), str(tmp / "target.obj")]


CASES = {
    "bake": lambda tmp: (["bake", _scene(tmp), "-o", str(tmp / "out.usdc"), "--quiet"], [tmp / "out.usdc"]),
    "check": lambda tmp: (["check", _scene(tmp)], []),
    "schema": lambda tmp: (["schema"], []),
    "preview": lambda tmp: (["preview", _scene(tmp), "--screenshot", str(tmp / "shot.png"),
                             "--window-size", "160", "128"], [tmp / "shot.png"]),
    "figures": lambda tmp: (["figures", str(tmp / "figs"), "--only", "convergence"],
                            [tmp / "figs" / "convergence.png"]),
    "farm": lambda tmp: (["farm", _scene(tmp), "--workers", "1", "--out-dir", str(tmp), "--quiet"],
                         [tmp / "shot.usdc"]),
    "bench": lambda tmp: (["bench", "--quick", "--workload", "field", "--backend", "numpy,warp-cpu",
                           "--json", str(tmp / "bench.json")], [tmp / "bench.json"]),
    "demo": lambda tmp: (["demo"], []),
    "fit": lambda tmp: (["fit", *_fit_inputs(tmp), "-o", str(tmp / "fitted.toml"), "--count", "1",
                         "--types", "twist", "--quiet"], [tmp / "fitted.toml"]),
    "sculpt": lambda tmp: (["sculpt", _scene(tmp), "--screenshot", str(tmp / "sculpt.png"),
                            "--window-size", "160", "128"], [tmp / "sculpt.png"]),
}


def subcommands():
    parser = build_parser()
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sorted(action.choices)


def test_every_subcommand_has_a_case():
    assert subcommands() == sorted(CASES)


@pytest.mark.parametrize("command", sorted(CASES))
def test_subcommand_runs(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv, outputs = CASES[command](tmp_path)
    if command == "farm":
        pytest.importorskip("distributed")
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    for path in outputs:
        assert path.is_file() and path.stat().st_size > 0, path
    if command == "schema":
        assert "properties" in json.loads(captured.out)
    if command == "demo":
        assert "rk4   × 4: 0.99999" in captured.out  # a calibrated 45° twist keeps its volume under RK4
