"""`warp-kelvin farm` / `wk.bake_many` on a Dask LocalCluster of 2 worker processes."""

import json
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed", reason="the farm extra is not installed")

import warp_kelvin as wk  # noqa: E402
from warp_kelvin.apps.cli import main  # noqa: E402
from warp_kelvin.apps.farm import apply_override, expand, parse_sweep  # noqa: E402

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
    code = main(["farm", *paths, "--workers", "1", "--out-dir", str(tmp_path / "o"), "--json", str(tmp_path / "s.json")])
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
