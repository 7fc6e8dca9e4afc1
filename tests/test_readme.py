"""The README stands alone: its Python examples run as written, and it sends no one to documents users
do not have."""

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def python_examples():
    readme = (ROOT / "README.md").read_text()
    api = readme[readme.index("## Python API"):]
    api = api[:api.index("\n## ", 1)]
    return re.findall(r"```python\n(.*?)```", api, flags=re.S)


def test_readme_has_python_examples():
    assert len(python_examples()) >= 2


@pytest.mark.parametrize("index", range(len(python_examples())))
def test_readme_python_example_runs_on_its_own(index, tmp_path, monkeypatch):
    """Each block runs in a fresh namespace (every name it uses defined in it), from a folder holding
    the shipped scenes, as from the repository root."""
    (tmp_path / "scenes").symlink_to(ROOT / "scenes")
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__readme__"}
    exec(compile(python_examples()[index], f"README.md python block {index}", "exec"), namespace)
    arrays = [v for v in namespace.values() if isinstance(v, np.ndarray)]
    assert arrays and all(np.isfinite(a).all() for a in arrays if a.dtype.kind == "f")


def test_readme_sends_no_one_to_the_design_documents():
    readme = (ROOT / "README.md").read_text()
    for name in ("DESIGN.md", "MATH.md", "STYLE.md", "ECOSYSTEM.md", "shared docs"):
        assert name not in readme


def scene_examples():
    readme = (ROOT / "README.md").read_text()
    return [b for b in re.findall(r"```toml\n(.*?)```", readme, flags=re.S) if "[[mesh]]" in b]


def test_readme_has_scene_examples():
    assert len(scene_examples()) >= 2


@pytest.mark.parametrize("index", range(len(scene_examples())))
def test_readme_scene_example_bakes(index, tmp_path, capsys):
    """Each whole scene in the README (a block with a mesh) is valid as written and bakes its first
    frames."""
    from pxr import Usd, UsdGeom

    from warp_kelvin.apps.cli import main

    scene = tmp_path / "example.toml"
    scene.write_text(scene_examples()[index])
    out = tmp_path / "example.usdc"
    assert main(["bake", str(scene), "-o", str(out), "--frames", "1:3", "--quiet"]) == 0, capsys.readouterr().err
    stage = Usd.Stage.Open(str(out))
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert meshes and all(np.isfinite(np.asarray(m.GetPointsAttr().Get(3))).all() for m in meshes)
