"""A scene file never runs code, never writes outside the folder the user named, never replaces its input."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import warp_kelvin as wk
from warp_kelvin.apps.cli import main
from warp_kelvin.scene.meshes import resolve_path

from .helpers import write_scene

EVIL = "from pathlib import Path\nPath({marker!r}).write_text('ran')\nprint('EVIL MODULE RAN')\n"


def scene_dict(**settings):
    return {"scene": {"fps": 24.0, "frame_end": 3, "substeps": 1, **settings},
            "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.2, 0.2], "resolution": [4, 1, 1]}],
            "material": {"poisson_ratio": 0.4},
            "brush": [{"type": "kelvinlet.twist", "center": [0.0, 0.0, 0.0], "radius": 0.2, "axis": [1.0, 0.0, 0.0],
                       "angle": 0.5, "duration": 0.05}]}


def mesh_scene(path):
    d = scene_dict()
    d["mesh"] = [{"name": "thing", "path": str(path)}]
    return d


def stderr_lines(err):
    return [line for line in err.splitlines() if not line.startswith("Warp CUDA warning")]


# -- 1. package: paths import nothing ---------------------------------------------------------------------


def test_package_path_does_not_import_an_importable_module(tmp_path, monkeypatch):
    marker = tmp_path / "marker"
    (tmp_path / "evilmod.py").write_text(EVIL.format(marker=str(marker)))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(wk.SceneError, match="'evilmod' is not an installed package"):
        wk.Scene.from_dict(mesh_scene("evilmod:x.obj"), base_dir=tmp_path)
    assert not marker.exists() and "evilmod" not in sys.modules


def test_package_path_does_not_import_a_standard_module(tmp_path, monkeypatch, capsys):
    monkeypatch.delitem(sys.modules, "this", raising=False)
    with pytest.raises(wk.SceneError, match="mesh file not found"):
        wk.Scene.from_dict(mesh_scene("this:x.obj"), base_dir=tmp_path)
    assert "this" not in sys.modules
    assert "Zen of Python" not in capsys.readouterr().out


def test_check_in_a_folder_holding_the_named_module_runs_nothing(tmp_path):
    """``python -m`` puts the working folder on sys.path: the module there must still not run."""
    marker = tmp_path / "marker"
    (tmp_path / "evilmod.py").write_text(EVIL.format(marker=str(marker)))
    write_scene(tmp_path / "s.toml", mesh_scene("evilmod:x.obj"))
    out = subprocess.run([sys.executable, "-m", "warp_kelvin", "check", "s.toml"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert not marker.exists() and "EVIL" not in out.stdout + out.stderr
    (line,) = stderr_lines(out.stderr)
    assert "evilmod:x.obj" in line and "not an installed package" in line


def test_installed_package_paths_resolve_plain_and_dotted(tmp_path):
    plain = resolve_path("warp:examples/assets/bunny.usd", tmp_path)
    dotted = resolve_path("warp.examples:assets/bunny.usd", tmp_path)
    assert plain.is_file() and plain == dotted
    assert plain.parts[-4:] == ("warp", "examples", "assets", "bunny.usd")


# -- 2. the scene name is a plain file name ---------------------------------------------------------------


@pytest.mark.parametrize("name", ["../escaped", "/tmp/absolute", "sub/dir", "back\\slash", "..", ".", "", "nul\0"])
def test_scene_names_that_are_not_plain_file_names_are_refused(tmp_path, name):
    path = tmp_path / "s.toml"
    path.write_text("")  # the error names the file
    with pytest.raises(wk.SceneError) as info:
        wk.Scene.from_dict(scene_dict(name=name), file=path)
    text = str(info.value)
    assert str(path) in text and "'scene.name'" in text and repr(name) in text and "allowed:" in text


def test_bake_with_an_escaping_name_writes_nothing(tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    scene = write_scene(work / "s.toml", scene_dict(name="../escaped"))
    assert main(["bake", str(scene), "--quiet"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "scene.name" in line and "../escaped" in line
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["s.toml", "work"]


def test_a_plain_name_still_names_the_default_output(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scene = write_scene(tmp_path / "s.toml", scene_dict(name="my shot.v2"))
    assert main(["bake", str(scene), "--quiet"]) == 0
    assert (tmp_path / "my shot.v2.usdc").is_file()


# -- 3. a bake never replaces its own mesh source -----------------------------------------------------------


def make_usd_mesh(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    mesh = UsdGeom.Mesh.Define(stage, "/Thing")
    mesh.CreatePointsAttr([(0, 0, 0), (0.2, 0, 0), (0.2, 0.2, 0), (0, 0.2, 0)])
    mesh.CreateFaceVertexCountsAttr([4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    stage.Save()
    return path


@pytest.mark.parametrize("how", ["same path", "scene reads a symlink", "output is a symlink", "relative output"])
def test_bake_refuses_to_overwrite_its_mesh_source(tmp_path, monkeypatch, capsys, how):
    source = make_usd_mesh(tmp_path / "m.usda")
    before = source.read_bytes()
    read, output = source, source
    if how == "scene reads a symlink":
        read = tmp_path / "link.usda"
        read.symlink_to(source)
    elif how == "output is a symlink":
        output = tmp_path / "out.usda"
        output.symlink_to(source)
    elif how == "relative output":
        monkeypatch.chdir(tmp_path)
        output = Path("sub/../m.usda")
        (tmp_path / "sub").mkdir()
    scene = write_scene(tmp_path / "s.toml", mesh_scene(read.name))
    listing = sorted(os.listdir(tmp_path))
    assert main(["bake", str(scene), "-o", str(output), "--quiet"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "'thing'" in line and "never replaces its input" in line
    assert source.read_bytes() == before and sorted(os.listdir(tmp_path)) == listing


def test_api_bake_refuses_its_source_and_writes_beside_it(tmp_path):
    """Only the mesh files themselves are protected: another USD file beside them may be written."""
    source = make_usd_mesh(tmp_path / "m.usda")
    scene = wk.Scene.from_dict(mesh_scene(source), base_dir=tmp_path)
    with pytest.raises(wk.SceneError, match="never replaces its input"):
        wk.bake(scene, tmp_path / "m.usda")
    wk.bake(scene, tmp_path / "other.usda")
    assert (tmp_path / "other.usda").is_file()


def test_bake_refuses_to_overwrite_a_layer_its_usd_mesh_reads(tmp_path, capsys):
    """A USD mesh that references (or sublayers) another file: that file is an input too."""
    from pxr import Usd, UsdGeom

    inner = tmp_path / "in.usda"
    stage = Usd.Stage.CreateNew(str(inner))
    mesh = UsdGeom.Mesh.Define(stage, "/Geo")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
    stage.SetDefaultPrim(mesh.GetPrim())
    stage.Save()
    wrap = Usd.Stage.CreateNew(str(tmp_path / "wrap.usda"))
    wrap.DefinePrim("/Wrapped").GetReferences().AddReference("./in.usda")
    wrap.GetRootLayer().Save()
    (tmp_path / "side.usda").write_text("#usda 1.0\n")
    sub = Usd.Stage.CreateNew(str(tmp_path / "sub.usda"))
    sub.GetRootLayer().subLayerPaths.append("./in.usda")
    sub.GetRootLayer().Save()
    before = inner.read_bytes()
    for source in ("wrap.usda", "sub.usda"):
        scene = write_scene(tmp_path / "s.toml", {"mesh": [{"name": "m", "path": source}],
                                                  "scene": {"frame_end": 2, "substeps": 1}})
        assert main(["bake", str(scene), "-o", str(inner)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "never replaces its input" in err and "in.usda" in err
        assert inner.read_bytes() == before


@pytest.mark.parametrize("name", [".hidden", ".x.999999@host.0123456789ab.tmp"])
def test_a_scene_name_may_not_start_with_a_dot(name):
    """A hidden name could match another output's temporary-file pattern (and be removed as stale)."""
    with pytest.raises(wk.SceneError, match="not starting with '.'"):
        wk.Scene.from_dict({"scene": {"name": name}, "mesh": [{"primitive": "box"}]})
