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
