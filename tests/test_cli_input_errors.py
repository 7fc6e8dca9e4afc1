"""Bad input to the CLI is exit 2 with one message line, never a traceback (issue 15, defect 6)."""

import sys

import pytest

from warp_kelvin.apps.cli import main

from .helpers import write_scene

SCENE = {"scene": {"fps": 24.0, "frame_end": 3, "substeps": 1},
         "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.25, 0.25], "resolution": [4, 2, 2]}],
         "brush": [{"type": "kelvinlet.grab", "center": [0.5, 0, 0], "radius": 0.2, "displacement": [0, 0.1, 0]}]}
CORRUPT = {"text.usda": b'#usda 1.0\ndef Xform "World" (((\n', "crate.usdc": b"PXR-USDC" + b"\x00\x01" * 50,
           "noise.usd": b"\x00\x01garbage\xff" * 20}


def one_error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warp-kelvin: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize("name", CORRUPT)
def test_corrupt_usd_to_preview_exits_2(tmp_path, capsys, name):
    pytest.importorskip("pyvista")
    path = tmp_path / name
    path.write_bytes(CORRUPT[name])
    assert main(["preview", str(path), "--screenshot", str(tmp_path / "x.png")]) == 2
    line = one_error_line(capsys)
    assert str(path) in line and "cannot open USD file" in line
    assert not (tmp_path / "x.png").exists()


def test_preview_without_the_extra_gives_the_install_hint(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyvista", None)  # import pyvista raises ImportError
    scene = write_scene(tmp_path / "s.toml", SCENE)
    assert main(["preview", str(scene), "--screenshot", str(tmp_path / "x.png")]) == 2
    line = one_error_line(capsys)
    assert 'pip install "warp-kelvin[preview]"' in line


@pytest.mark.parametrize("name", CORRUPT)
def test_corrupt_usd_as_a_mesh_exits_2(tmp_path, capsys, name):
    (tmp_path / name).write_bytes(CORRUPT[name])
    scene = write_scene(tmp_path / "s.toml", SCENE | {"mesh": [{"name": "m", "path": name}]})
    assert main(["bake", str(scene), "-o", str(tmp_path / "out.usdc")]) == 2
    line = one_error_line(capsys)
    assert name in line and "path" in line and "cannot open USD file" in line
    assert not (tmp_path / "out.usdc").exists()


@pytest.mark.parametrize("command", ["bake", "preview"])
@pytest.mark.parametrize("gpu", [False, True], ids=["cpu-machine", "gpu-machine"])
def test_bad_device_text_names_the_option(tmp_path, capsys, monkeypatch, command, gpu):
    import warp as wp

    if gpu:  # what a one-GPU machine reports (the ordinal text is checked before any CUDA call)
        monkeypatch.setattr(wp, "is_cuda_available", lambda: True)
        monkeypatch.setattr(wp, "get_cuda_device_count", lambda: 1)
    scene = write_scene(tmp_path / "s.toml", SCENE)
    out = ["-o", str(tmp_path / "o.usdc")] if command == "bake" else ["--screenshot", str(tmp_path / "o.png")]
    assert main([command, str(scene), "--device", "cuda:x", *out]) == 2
    line = one_error_line(capsys)
    assert "--device" in line and "cuda:x" in line


def test_an_unknown_option_is_named_by_its_subcommand_with_its_own_suggestions(capsys):
    for argv, expected in ((["bake", "--frams", "1:2"], "did you mean '--frames'?"),
                           (["demo", "--fast"], None)):  # demo has no --frames to suggest
        with pytest.raises(SystemExit) as stop:
            main(argv)
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert stop.value.code == 2 and line.startswith(f"warp-kelvin {argv[0]}: error: unrecognized arguments")
        assert (expected in line) if expected else ("did you mean" not in line)
