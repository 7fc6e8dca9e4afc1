"""`warp-kelvin farm --clips N` / `wk.bake_many(..., clips=N)`: a closed-form shot baked as one chunk task
per clip layer on a Dask LocalCluster of 2 worker processes, then its manifest; compared, sample for
sample, with the one-process clips bake and the one-file bake of the same shot."""

import contextlib
import filecmp
import json
import os
import subprocess

import numpy as np
import pytest

distributed = pytest.importorskip("distributed", reason="the farm extra is not installed")

from pxr import Sdf, Usd  # noqa: E402

import warp_kelvin as wk  # noqa: E402
from warp_kelvin.apps.cli import main  # noqa: E402
from warp_kelvin.apps.farm import Shot, bake_chunk, clips_up_to_date, staging_folder, up_to_date  # noqa: E402
from warp_kelvin.io.bake import HOST, bake_clip, write_clip_manifest  # noqa: E402

from .helpers import write_scene  # noqa: E402
from .test_bad_input import assert_refused, listing  # noqa: E402
from .test_pipeline_options import TWIST, make_source  # noqa: E402

CLIPS = 3
FRAMES = range(1, 11)  # 10 frames: layers of 3, 3, 3 and 1
LAYERS = ["shot.0001.usdc", "shot.0004.usdc", "shot.0007.usdc", "shot.0010.usdc"]
SAMPLED = {"/World/bar": ("points", "extent"), "/World/thing": ("points", "extent", "normals")}


def closed_form(source, name="shot"):
    """Two meshes — a keyed box whose motion loads a dynamic.follow, and a USD mesh with normals —
    and an impulse dynamic.grab (onset evaluation): every brush closed form."""
    return {"scene": {"name": name, "fps": 24.0, "frame_end": FRAMES[-1], "substeps": 2},
            "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.3, 0.3], "resolution": [8, 2, 2],
                      "keys": {"translate": [[1, 0, 0, 0], [5, 0.3, 0.1, 0], [10, 0.1, 0.3, 0]],
                               "rotate": [[1, 0, 0, 0], [10, 0, 40, 0]]}},
                     {"name": "thing", "path": str(source), "prim": "/Asset/Thing"}],
            "material": {"poisson_ratio": 0.4},
            "brush": [{"type": "dynamic.follow", "radius": 0.2,
                       "region": {"mesh": "bar", "box": [[-0.6, -0.2, -0.2], [0.6, 0.2, 0.2]]}},
                      {"type": "dynamic.grab", "center": [0.1, 0.1, 0.0], "radius": 0.2, "profile": "impulse",
                       "displacement": [0.0, 0.05, 0.0], "start": 0.05}]}


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        with distributed.Client(cluster) as c:
            yield c


@pytest.fixture
def shot(tmp_path):
    """The closed-form shot's scene file, and its one-process bakes: clips (one/shot.usdc) and one file."""
    source, _ = make_source(tmp_path / "src.usda")
    path = write_scene(tmp_path / "shot.toml", closed_form(source))
    scene = wk.load_scene(path)
    (tmp_path / "one").mkdir()
    wk.bake(scene, tmp_path / "one" / "shot.usdc", clips=CLIPS)
    wk.bake(scene, tmp_path / "file.usdc")
    return str(path), scene


def fresh(path):
    """A stage of ``path`` read from disk now: layers of an earlier read are reloaded (clips included)."""
    for layer in Sdf.Layer.GetLoadedLayers():
        if layer.realPath and os.path.commonpath([layer.realPath, os.path.dirname(os.path.abspath(path))]) != "/":
            with contextlib.suppress(Exception):
                layer.Reload(force=True)
    return Usd.Stage.Open(str(path))


def assert_same_samples(stage, reference):
    """Every sampled attribute of every mesh has the reference's time samples and exactly its values,
    at every frame and between frames."""
    for prim_path, names in SAMPLED.items():
        for name in names:
            attr = stage.GetPrimAtPath(prim_path).GetAttribute(name)
            ref = reference.GetPrimAtPath(prim_path).GetAttribute(name)
            assert attr.GetTimeSamples() == ref.GetTimeSamples() == [float(f) for f in FRAMES], (prim_path, name)
            for t in [*FRAMES, 3.5, 9.25]:
                np.testing.assert_array_equal(np.asarray(attr.Get(t)), np.asarray(ref.Get(t)), err_msg=f"{name} {t}")
        for name in ("faceVertexCounts", "faceVertexIndices", "primvars:rest"):
            np.testing.assert_array_equal(np.asarray(stage.GetPrimAtPath(prim_path).GetAttribute(name).Get()),
                                          np.asarray(reference.GetPrimAtPath(prim_path).GetAttribute(name).Get()))


def statuses(row):
    return row["status"], [c["status"] for c in row["chunks"]]


def inodes(folder):
    return {p.name: p.stat().st_ino for p in folder.iterdir()}


def test_a_chunked_farm_bake_equals_the_one_process_clips_bake_and_the_one_file_bake(client, shot, tmp_path):
    path, scene = shot
    out = tmp_path / "farm"
    (row,) = wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    assert statuses(row) == ("baked", ["baked"] * 4), row
    assert [c["frames"] for c in row["chunks"]] == [[1, 3], [4, 6], [7, 9], [10, 10]]
    assert sorted(os.listdir(out)) == ["shot.clips", "shot.usdc"]  # no staging folder, no temporary file left
    stage = fresh(out / "shot.usdc")
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1, 10)
    assert_same_samples(stage, fresh(tmp_path / "one" / "shot.usdc"))
    assert_same_samples(stage, fresh(tmp_path / "file.usdc"))
    # the very files a one-process bake --clips 3 writes: the layers and the clip manifest
    one = tmp_path / "one" / "shot.clips"
    assert sorted(os.listdir(out / "shot.clips")) == sorted(os.listdir(one)) == sorted([*LAYERS, "shot.manifest.usdc"])
    for name in os.listdir(one):
        assert filecmp.cmp(one / name, out / "shot.clips" / name, shallow=False), name
    # the manifest's provenance is the one-process bake's but for the digest, which is over the layers' own
    record = dict(Sdf.Layer.OpenAsAnonymous(str(out / "shot.usdc")).customLayerData["warp_kelvin"])
    reference = dict(Sdf.Layer.OpenAsAnonymous(str(tmp_path / "one" / "shot.usdc")).customLayerData["warp_kelvin"])
    assert record.pop("samples_sha256_of") == "clip layers"
    assert record.pop("samples_sha256") != reference.pop("samples_sha256")
    assert record == reference
    assert up_to_date(out / "shot.usdc", scene, clips=CLIPS)
    assert up_to_date(tmp_path / "one" / "shot.usdc", scene, clips=CLIPS)  # a one-process bake's digest too
    assert not up_to_date(out / "shot.usdc", scene) and not up_to_date(out / "shot.usdc", scene, clips=2)


def test_chunk_layers_are_named_by_their_first_frame_and_sized_by_their_frames(client, shot, tmp_path):
    path, scene = shot
    out = tmp_path / "farm"
    wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    per_frame = sum(m.vertex_count * (12 + 12 * m.has_normals) + 24 for m in scene.meshes)  # points, normals, extent
    for name, frames in zip(LAYERS, ([1, 2, 3], [4, 5, 6], [7, 8, 9], [10])):
        layer = Sdf.Layer.OpenAsAnonymous(str(out / "shot.clips" / name))
        for prim_path, names in SAMPLED.items():
            for attr in names:
                assert layer.ListTimeSamplesForPath(f"{prim_path}.{attr}") == frames, (name, attr)
        record = layer.customLayerData["warp_kelvin"]
        assert (record["frames"], record["bake_frames"], record["frames_per_clip"], record["scene_hash"]) == (
            f"{frames[0]}:{frames[-1]}", "1:10:1", CLIPS, scene.hash)
        size = (out / "shot.clips" / name).stat().st_size
        assert len(frames) * per_frame < size < len(frames) * per_frame + 2048, (name, size)  # samples + 1.6-1.9 kB


def test_a_rerun_skips_every_chunk_and_force_rebakes_them(client, shot, tmp_path):
    path, _ = shot
    out = tmp_path / "farm"
    wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    before = listing(out)
    (row,) = wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    assert statuses(row) == ("skipped", ["skipped"] * 4)
    assert listing(out) == before
    (row,) = wk.bake_many([path], out_dir=out, client=client, clips=CLIPS, force=True)
    assert statuses(row) == ("baked", ["baked"] * 4)
    assert listing(out) == before  # the same bytes again


@pytest.mark.parametrize("damage", ["removed", "truncated", "another shot's"])
def test_a_missing_or_damaged_layer_rebakes_only_its_chunk(client, shot, tmp_path, damage):
    path, scene = shot
    out = tmp_path / "farm"
    wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    complete, kept = listing(out), inodes(out / "shot.clips")
    victim = out / "shot.clips" / LAYERS[1]
    if damage == "removed":
        victim.unlink()
    elif damage == "truncated":
        victim.write_bytes(victim.read_bytes()[:-100])
    else:  # a layer of the same frames, of another scene
        other = wk.Scene.from_dict({**closed_form(tmp_path / "src.usda"), "material": {"poisson_ratio": 0.3}})
        wk.bake(other, tmp_path / "other.usdc", clips=CLIPS)
        os.replace(tmp_path / "other.clips" / "other.0004.usdc", victim)
    assert not up_to_date(out / "shot.usdc", scene, clips=CLIPS)
    (row,) = wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    assert statuses(row) == ("baked", ["skipped", "baked", "skipped", "skipped"])
    assert listing(out) == complete  # the same files, byte for byte
    now = inodes(out / "shot.clips")
    assert [n for n in LAYERS if now[n] == kept[n]] == [LAYERS[0], *LAYERS[2:]]  # linked over, not rewritten
    assert up_to_date(out / "shot.usdc", scene, clips=CLIPS)


def test_a_failed_chunk_leaves_no_partial_layer_and_a_rerun_reuses_the_finished_ones(client, shot, tmp_path):
    path, scene = shot
    out = tmp_path / "farm"
    out.mkdir()
    shot_ = Shot("shot", path)
    for index in (0, 2):  # finished before the farm was killed
        assert bake_chunk(shot_, out, index, clips=CLIPS, force=False)["status"] == "baked"
    staging = staging_folder(out / "shot.usdc")

    class Stop(Exception):
        pass

    def stop(done, total):
        if done == 2:
            raise Stop

    with pytest.raises(Stop):  # a chunk failing mid-layer
        bake_clip(scene, out / "shot.usdc", 1, clips=CLIPS, into=staging, progress=stop)
    assert sorted(os.listdir(staging)) == [LAYERS[0], LAYERS[2]]
    gone = subprocess.Popen(["true"])
    gone.wait()
    killed = staging / f".shot.0010.{gone.pid}@{HOST}.0123456789ab.tmp.clips"  # a chunk killed mid-layer
    killed.mkdir()
    (killed / "shot.0010.usdc").write_bytes(b"partial")
    assert not (out / "shot.usdc").exists()
    (row,) = wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    assert statuses(row) == ("baked", ["skipped", "baked", "skipped", "baked"])
    assert sorted(os.listdir(out)) == ["shot.clips", "shot.usdc"]  # the staging folder is gone, its dead temp too
    assert_same_samples(fresh(out / "shot.usdc"), fresh(tmp_path / "one" / "shot.usdc"))


def test_a_failed_manifest_leaves_the_earlier_output_whole_and_the_layers_staged(client, shot, tmp_path, monkeypatch):
    path, scene = shot
    out = tmp_path / "farm"
    wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    (out / "shot.clips" / LAYERS[3]).unlink()
    shot_ = Shot("shot", path)
    chunks = [bake_chunk(shot_, out, k, clips=CLIPS, force=False) for k in range(4)]
    assert [c["status"] for c in chunks] == ["skipped"] * 3 + ["baked"]
    before = listing(out)
    replace = os.replace

    def failing(src, dst):
        if os.fspath(dst) == os.fspath(out / "shot.usdc"):
            raise PermissionError(13, "Permission denied")
        return replace(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(PermissionError):
        write_clip_manifest(scene, out / "shot.usdc", [c["layer"] for c in chunks], clips=CLIPS)
    assert listing(out) == before  # the earlier manifest and clips as they were, the new layer back in staging
    monkeypatch.setattr(os, "replace", replace)
    write_clip_manifest(scene, out / "shot.usdc", [c["layer"] for c in chunks], clips=CLIPS)
    assert clips_up_to_date(out / "shot.usdc", scene, CLIPS)


def test_a_shot_with_a_static_stroke_is_baked_as_one_task_with_clips(client, tmp_path):
    data = {"scene": {"name": "stroke", "fps": 24.0, "frame_end": 7, "substeps": 2},
            "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.3, 0.3], "resolution": [8, 2, 2]}],
            "material": {"poisson_ratio": 0.4}, "brush": [dict(TWIST)]}
    path = write_scene(tmp_path / "stroke.toml", data)
    (tmp_path / "one").mkdir()
    wk.bake(wk.load_scene(path), tmp_path / "one" / "stroke.usdc", clips=CLIPS)
    out = tmp_path / "farm"
    (row,) = wk.bake_many([str(path)], out_dir=out, client=client, clips=CLIPS)
    assert (row["status"], row["chunks"]) == ("baked", None)
    one = listing(tmp_path / "one")
    assert listing(out) == one  # the one-process bake's files, its manifest included
    (row,) = wk.bake_many([str(path)], out_dir=out, client=client, clips=CLIPS)
    assert (row["status"], row["chunks"]) == ("skipped", None)


def test_the_command_line_bakes_chunks_and_reports_them(shot, tmp_path, capsys):
    path, scene = shot
    code = main(["farm", path, "--workers", "2", "--clips", "4", "--out-dir", str(tmp_path / "o"),
                 "--json", str(tmp_path / "s.json")])
    assert code == 0, capsys.readouterr().err
    (shot_row,) = json.loads((tmp_path / "s.json").read_text())["shots"]
    assert shot_row["status"] == "baked" and [c["frames"] for c in shot_row["chunks"]] == [[1, 4], [5, 8], [9, 10]]
    assert sorted(os.listdir(tmp_path / "o" / "shot.clips")) == ["shot.0001.usdc", "shot.0005.usdc",
                                                                  "shot.0009.usdc", "shot.manifest.usdc"]
    assert up_to_date(tmp_path / "o" / "shot.usdc", scene, clips=4)


@pytest.mark.parametrize(("value", "fragment"), [("0", "at least 1"), ("-2", "at least 1"),
                                                 ("x", "invalid int value"), ("2.5", "invalid int value")])
def test_bad_clip_counts_exit_2_with_one_line(tmp_path, capsys, value, fragment):
    path = write_scene(tmp_path / "s.toml", {"scene": {"name": "s"}, "mesh": [{"primitive": "box"}]})
    assert_refused(tmp_path, capsys, ["farm", path, "--clips", value, "--out-dir", tmp_path / "o"],
                   ["--clips", fragment, value])
    if value.lstrip("-").isdigit():
        with pytest.raises(wk.SceneError, match="--clips"):
            wk.bake_many([str(path)], out_dir=tmp_path / "o", clips=int(value))


def test_ctrl_c_leaves_no_manifest_naming_a_missing_layer(client, shot, tmp_path):
    from warp_kelvin.apps.farm import Interrupted

    path, scene = shot
    source = tmp_path / "src.usda"
    paths = [path] + [str(write_scene(tmp_path / f"s{i}.toml", closed_form(source, name=f"s{i}"))) for i in range(2)]

    def stop_after_the_first(row):
        raise KeyboardInterrupt

    out = tmp_path / "farm"
    with pytest.raises(Interrupted) as info:
        wk.bake_many(paths, out_dir=out, client=client, clips=CLIPS, progress=stop_after_the_first)
    assert info.value.written
    # a task already running on the test's own client goes on after the cancel (Dask cannot stop
    # it), so a manifest may appear after the exception; every manifest there is complete: its
    # layers are all in place (the manifest is renamed into place after them)
    names = {p.stem for p in out.glob("*.usdc")}
    assert set(info.value.written) <= names
    for manifest in out.glob("*.usdc"):
        assert clips_up_to_date(manifest, wk.Scene.from_dict({**closed_form(source, name=manifest.stem)}), CLIPS)


def test_failed_chunks_fail_their_shot_with_the_chunks_message_and_write_no_manifest(client, shot, tmp_path):
    path, _ = shot
    out = tmp_path / "farm"
    (out / "shot.clips").mkdir(parents=True)
    (out / "shot.clips" / "notes.txt").write_text("mine")  # a bake replaces the whole folder: refused
    (row,) = wk.bake_many([path], out_dir=out, client=client, clips=CLIPS)
    assert statuses(row) == ("failed", ["failed"] * 4)
    assert row["error"].startswith("chunk 0 (frames 1–3) failed (and 3 more chunks): ") and "notes.txt" in row["error"]
    assert sorted(os.listdir(out)) == ["shot.clips"] and os.listdir(out / "shot.clips") == ["notes.txt"]


def test_layers_baked_apart_with_velocities_and_displacement_equal_the_one_process_bake(shot, tmp_path):
    from pxr import UsdGeom

    from warp_kelvin.io.bake import clip_count

    _, scene = shot
    options = {"velocities": True, "displacement_primvar": True}
    wk.bake(scene, tmp_path / "one" / "opts.usdc", clips=4, **options)
    (tmp_path / "apart").mkdir()
    out = tmp_path / "apart" / "opts.usdc"
    layers = [bake_clip(scene, out, k, clips=4, into=tmp_path / "staged", **options)["layer"]
              for k in reversed(range(clip_count(scene.frames, 4)))]  # in any order, on any worker
    write_clip_manifest(scene, out, layers[::-1], clips=4, **options)
    assert sorted(os.listdir(tmp_path / "apart")) == ["opts.clips", "opts.usdc"] and not os.listdir(tmp_path / "staged")
    for name in os.listdir(tmp_path / "one" / "opts.clips"):
        assert filecmp.cmp(tmp_path / "one" / "opts.clips" / name, tmp_path / "apart" / "opts.clips" / name,
                           shallow=False), name
    stage, one = fresh(out), fresh(tmp_path / "one" / "opts.usdc")
    for prim_path in SAMPLED:
        for name in ("velocities", "primvars:displacement"):
            a, b = stage.GetPrimAtPath(prim_path).GetAttribute(name), one.GetPrimAtPath(prim_path).GetAttribute(name)
            assert a.GetTimeSamples() == b.GetTimeSamples() == [float(f) for f in FRAMES]
            for t in (*FRAMES, 4.5):
                np.testing.assert_array_equal(np.asarray(a.Get(t)), np.asarray(b.Get(t)))
        primvar = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(prim_path)).GetPrimvar("displacement")
        assert primvar.GetInterpolation() == UsdGeom.Tokens.vertex
    placed = sorted(p for p in (tmp_path / "apart" / "opts.clips").iterdir() if "manifest" not in p.name)
    before = listing(tmp_path / "apart")
    for wrong, message in ((placed[:2], "has 3 clip layers"), (placed[::-1], "is not clip layer 0")):
        with pytest.raises(wk.SceneError, match=message):  # the layers must be this bake's, all, in order
            write_clip_manifest(scene, out, wrong, clips=4, **options)
    assert listing(tmp_path / "apart") == before
