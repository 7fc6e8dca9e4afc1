"""`warp-kelvin farm` / `wk.bake_many` on a Dask LocalCluster of 2 worker processes."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed", reason="the farm extra is not installed")

import warp_kelvin as wk  # noqa: E402
from warp_kelvin.apps.cli import main  # noqa: E402
from warp_kelvin.apps.farm import apply_override, expand, parse_sweep, up_to_date  # noqa: E402

from .helpers import open_stage, write_scene  # noqa: E402


def shot_scene(name, angle):
    return {"scene": {"name": name, "fps": 24.0, "frame_end": 6, "substeps": 2},
            "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.2, 0.2], "resolution": [12, 3, 3]}],
            "material": {"poisson_ratio": 0.4},
            "brush": [{"type": "kelvinlet.twist", "center": [0.2, 0, 0], "radius": 0.2, "axis": [1, 0, 0],
                       "angle": angle, "duration": 0.2}]}


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        with distributed.Client(cluster) as c:
            yield c


@pytest.fixture
def scenes(tmp_path):
    return [str(write_scene(tmp_path / f"s{i}.toml", shot_scene(f"shot{i}", 0.5 + i))) for i in range(3)]


def points(path):
    from pxr import UsdGeom

    stage = open_stage(path)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/bar"))
    return [np.asarray(mesh.GetPointsAttr().Get(f)) for f in range(1, 7)], stage


def test_three_shots_match_serial_bakes_then_skip_then_force(client, scenes, tmp_path):
    out = tmp_path / "farm"
    rows = wk.bake_many(scenes, out_dir=out, client=client)
    assert [r["status"] for r in rows] == ["baked"] * 3
    for i, path in enumerate(scenes):
        serial = tmp_path / f"serial{i}.usdc"
        wk.bake(wk.load_scene(path), serial)
        farm_points, farm_stage = points(out / f"shot{i}.usdc")
        serial_points, serial_stage = points(serial)
        assert all(np.array_equal(a, b) for a, b in zip(farm_points, serial_points))
        assert (farm_stage.GetRootLayer().customLayerData["warp_kelvin"]["scene_hash"]
                == serial_stage.GetRootLayer().customLayerData["warp_kelvin"]["scene_hash"])
    assert [r["status"] for r in wk.bake_many(scenes, out_dir=out, client=client)] == ["skipped"] * 3
    assert [r["status"] for r in wk.bake_many(scenes, out_dir=out, client=client, force=True)] == ["baked"] * 3


def test_a_bad_shot_is_reported_and_the_others_bake(client, scenes, tmp_path):
    bad = shot_scene("broken", 1.0)
    bad["brush"][0]["radius"] = -1.0
    paths = scenes[:2] + [str(write_scene(tmp_path / "bad.toml", bad))]
    rows = wk.bake_many(paths, out_dir=tmp_path / "out", client=client)
    assert [r["status"] for r in rows] == ["baked", "baked", "failed"]
    assert "radius" in rows[2]["error"] and "bad.toml" in rows[2]["error"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["shot0.usdc", "shot1.usdc"]


def test_sweep_of_two_by_two_gives_four_named_shots(client, scenes, tmp_path):
    sweeps = [parse_sweep("material.poisson_ratio=0.3,0.45"), parse_sweep("brush.0.radius=0.15,0.25")]
    rows = wk.bake_many(scenes[:1], out_dir=tmp_path / "sweep", client=client, sweeps=sweeps)
    names = [r["shot"] for r in rows]
    assert len(set(names)) == 4 and all(r["status"] == "baked" for r in rows)
    seen = set()
    for name in names:
        stage = open_stage(tmp_path / "sweep" / f"{name}.usdc")  # keep it: its layer lives as long
        record = stage.GetRootLayer().customLayerData["warp_kelvin"]
        resolved = json.loads(record["scene"])
        seen.add((resolved["material"]["poisson_ratio"], resolved["brush"][0]["radius"]))
    assert seen == {(0.3, 0.15), (0.3, 0.25), (0.45, 0.15), (0.45, 0.25)}


def test_cli_exit_status_and_json(scenes, tmp_path, capsys):
    bad = shot_scene("broken", 1.0)
    bad["material"]["poisson_ratio"] = 0.9
    paths = scenes[:1] + [str(write_scene(tmp_path / "bad.toml", bad))]
    code = main(["farm", *paths, "--workers", "1", "--out-dir", str(tmp_path / "o"),
                 "--json", str(tmp_path / "s.json")])
    assert code == 1
    summary = json.loads((tmp_path / "s.json").read_text())
    assert [s["status"] for s in summary["shots"]] == ["baked", "failed"]
    assert "poisson_ratio" in capsys.readouterr().out


def test_sweep_parsing_and_paths(tmp_path):
    assert parse_sweep("brush.0.axis=[1,0,0],[0,1,0]") == ("brush.0.axis", [[1, 0, 0], [0, 1, 0]])
    assert parse_sweep("scene.integrator=euler,rk4") == ("scene.integrator", ["euler", "rk4"])
    d = shot_scene("x", 1.0)
    apply_override(d, "brush.0.radius", 0.3)
    assert d["brush"][0]["radius"] == 0.3
    with pytest.raises(wk.SceneError, match="nothing at this path"):
        apply_override(d, "brush.5.radius", 0.3)
    path = write_scene(tmp_path / "x.toml", shot_scene("x", 1.0))
    with pytest.raises(wk.SceneError):
        expand([str(path)], [parse_sweep("mesh.3.scale=2.0")])


def test_bad_sweep_exits_2(tmp_path, capsys):
    path = write_scene(tmp_path / "x.toml", shot_scene("x", 1.0))
    assert main(["farm", str(path), "--sweep", "novalue"]) == 2
    assert main(["farm", str(path), "--sweep", "brush.7.radius=1"]) == 2
    assert not list(Path(tmp_path).glob("*.usdc"))


# -- the up-to-date check trusts only complete outputs -----------------------------------------------------


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """One complete bake of a shot scene, and the scene as the farm resolves it."""
    folder = tmp_path_factory.mktemp("baked")
    scene = wk.load_scene(write_scene(folder / "shot.toml", shot_scene("shot", 1.0)))
    wk.bake(scene, folder / "shot.usdc")
    return scene, (folder / "shot.usdc").read_bytes()


def zeroed(data, eighth):
    n = len(data)
    a, b = eighth * n // 8, (eighth + 1) * n // 8
    return data[:a] + bytes(b - a) + data[b:]


CORRUPTIONS = {
    "empty": lambda data: b"",
    "truncated": lambda data: data[: len(data) // 2],
    "one byte short": lambda data: data[:-1],
    "garbage": lambda data: np.random.default_rng(len(data)).integers(0, 256, len(data), np.uint8).tobytes(),
    **{f"zeroed eighth {k}": (lambda data, k=k: zeroed(data, k)) for k in range(8)},
}


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
def test_a_broken_output_is_not_up_to_date(baked, tmp_path, corruption):
    scene, data = baked
    path = tmp_path / "shot.usdc"
    path.write_bytes(data)
    assert up_to_date(path, scene)
    path.write_bytes(CORRUPTIONS[corruption](data))
    assert not up_to_date(path, scene)


def test_a_partial_frame_range_or_another_scene_is_not_up_to_date(baked, tmp_path):
    scene, _ = baked
    wk.bake(scene, tmp_path / "part.usdc", frames=range(1, 4))
    assert not up_to_date(tmp_path / "part.usdc", scene)
    other = wk.Scene.from_dict(shot_scene("shot", 1.5))
    wk.bake(other, tmp_path / "other.usdc")
    assert not up_to_date(tmp_path / "other.usdc", scene) and not up_to_date(tmp_path / "missing.usdc", scene)


def test_broken_and_partial_outputs_are_rebaked(client, scenes, tmp_path):
    out = tmp_path / "farm"
    assert [r["status"] for r in wk.bake_many(scenes, out_dir=out, client=client)] == ["baked"] * 3
    complete = (out / "shot0.usdc").read_bytes()
    (out / "shot0.usdc").write_bytes(complete[: len(complete) // 3])
    (out / "shot1.usdc").write_bytes(zeroed((out / "shot1.usdc").read_bytes(), 4))
    wk.bake(wk.load_scene(scenes[2]), out / "shot2.usdc", frames=range(1, 4))  # same scene hash, 3 of 6 frames
    rows = wk.bake_many(scenes, out_dir=out, client=client)
    assert [r["status"] for r in rows] == ["baked"] * 3, [r["error"] for r in rows]
    for i, path in enumerate(scenes):
        assert up_to_date(out / f"shot{i}.usdc", wk.load_scene(path))
    assert (out / "shot0.usdc").read_bytes() == complete  # bakes are deterministic


# -- faults: bad shots, other farms, bad options, Ctrl-C ----------------------------------------------------


def test_missing_and_malformed_scenes_fail_as_their_shots(client, scenes, tmp_path):
    (tmp_path / "malformed.toml").write_text("[scene\nfps = ")
    paths = [scenes[0], str(tmp_path / "missing.toml"), str(tmp_path / "malformed.toml"), scenes[1]]
    rows = wk.bake_many(paths, out_dir=tmp_path / "out", client=client)
    assert [(r["shot"], r["status"]) for r in rows] == [("shot0", "baked"), ("missing", "failed"),
                                                        ("malformed", "failed"), ("shot1", "baked")]
    assert "missing.toml" in rows[1]["error"] and "not found" in rows[1]["error"]
    assert "malformed.toml" in rows[2]["error"] and "TOML" in rows[2]["error"]


def test_a_scene_name_outside_the_out_dir_fails_its_shot(client, tmp_path):
    (tmp_path / "deep" / "er").mkdir(parents=True)
    path = write_scene(tmp_path / "deep" / "er" / "s.toml", shot_scene("../../escaped", 1.0))
    (row,) = wk.bake_many([str(path)], out_dir=tmp_path / "deep" / "er" / "out", client=client)
    assert row["status"] == "failed" and "scene.name" in row["error"]
    assert not list(tmp_path.rglob("*.usdc"))


def test_only_temp_files_of_gone_processes_are_removed(tmp_path):
    import subprocess

    from warp_kelvin.apps.farm import Shot, _remove_orphans
    from warp_kelvin.io.bake import HOST

    gone = subprocess.Popen(["true"])
    gone.wait()
    live = tmp_path / f".shot0.{os.getpid()}@{HOST}.0123456789ab.tmp.usdc"  # another farm's bake, running
    dead = tmp_path / f".shot0.{gone.pid}@{HOST}.0123456789ab.tmp.usdc"
    for p in (live, dead):
        p.write_bytes(b"partial")
    _remove_orphans(tmp_path, [Shot("shot0", "s.toml")])
    assert live.exists() and not dead.exists()


@pytest.mark.parametrize("option", [["--workers", "0"], ["--workers", "-1"], ["--out-dir", "FILE"]])
def test_bad_farm_options_exit_2_with_one_message(scenes, tmp_path, capsys, option):
    (tmp_path / "FILE").write_text("not a folder")
    option = [str(tmp_path / "FILE") if o == "FILE" else o for o in option]
    listing = sorted(os.listdir(tmp_path))
    out_dir = ["--out-dir", str(tmp_path / "o")] if "--out-dir" not in option else []
    assert main(["farm", scenes[0], *option, *out_dir]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert option[0] in line and option[1] in line
    assert sorted(os.listdir(tmp_path)) == listing


def test_ctrl_c_names_the_shots_that_were_written(client, scenes, tmp_path):
    from warp_kelvin.apps.farm import Interrupted

    def stop_after_the_first(row):
        raise KeyboardInterrupt

    out = tmp_path / "out"
    with pytest.raises(Interrupted) as info:
        wk.bake_many(scenes, out_dir=out, client=client, progress=stop_after_the_first)
    written = info.value.written
    assert written and all((out / f"{name}.usdc").is_file() for name in written)
    assert not list(out.glob(".*.tmp.usdc")) or all(  # a cancelled shot may still be running on a worker
        p.name.split(".")[1] not in written for p in out.glob(".*.tmp.usdc"))


def test_cli_farm_ctrl_c_says_which_shots_were_written(scenes, tmp_path, monkeypatch, capsys):
    from warp_kelvin.apps import farm

    def interrupted(*args, **kwargs):
        raise farm.Interrupted(["shot0", "shot2"])

    monkeypatch.setattr(farm, "bake_many", interrupted)
    assert main(["farm", *scenes, "--workers", "1", "--out-dir", str(tmp_path / "o")]) == 130
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == (f"warp-kelvin: interrupted (SIGINT); shots written to {tmp_path / 'o'}: shot0, shot2; "
                    "the others were not")
