"""``--clips N`` (``wk.bake(..., clips=N)``): a manifest stage whose samples live in value-clip layers of
N frames each, read back with pxr and compared with the plain one-file bake of the same scene."""

import os
import shutil
import subprocess

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom

import warp_kelvin as wk
from warp_kelvin.apps.cli import main
from warp_kelvin.io.bake import HOST, remove_stale_temps
from warp_kelvin.scene.limits import estimate

from .helpers import open_stage, write_scene
from .test_bad_input import assert_refused, listing
from .test_pipeline_options import box_scene, make_source, usd_scene

SAMPLED = ("points", "extent", "velocities", "primvars:displacement")
OPTIONS = {"velocities": True, "displacement_primvar": True}


def values(stage, prim_path, name, time):
    return np.asarray(stage.GetPrimAtPath(prim_path).GetAttribute(name).Get(time))


def assert_same_samples(stage, reference, prim_path, names, frames):
    """Every sampled attribute has the reference's time samples and, at every frame and between
    frames, exactly the reference's value."""
    for name in names:
        attr = stage.GetPrimAtPath(prim_path).GetAttribute(name)
        ref = reference.GetPrimAtPath(prim_path).GetAttribute(name)
        assert attr.GetTimeSamples() == ref.GetTimeSamples() == [float(f) for f in frames], name
        for t in [*frames, frames[0] + 0.5, frames[-1] - 0.25]:
            np.testing.assert_array_equal(values(stage, prim_path, name, t), values(reference, prim_path, name, t))


@pytest.fixture()
def baked(tmp_path):
    """A 10-frame bake as one file (one.usdc) and with clips of 3 frames (shot/out.usdc)."""
    scene = wk.Scene.from_dict(box_scene(frame_end=10))
    (tmp_path / "shot").mkdir()
    wk.bake(scene, tmp_path / "one.usdc", **OPTIONS)
    wk.bake(scene, tmp_path / "shot" / "out.usdc", clips=3, **OPTIONS)
    return tmp_path


def test_a_clips_bake_opens_as_one_stage_with_every_sample_of_the_one_file_bake(baked):
    stage, one = Usd.Stage.Open(str(baked / "shot" / "out.usdc")), open_stage(baked / "one.usdc")
    assert_same_samples(stage, one, "/World/bar", SAMPLED, range(1, 11))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1, 10)
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == 24
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/bar"))
    for name in ("faceVertexCounts", "faceVertexIndices", "primvars:rest"):
        np.testing.assert_array_equal(values(stage, "/World/bar", name, Usd.TimeCode.Default()),
                                      values(one, "/World/bar", name, Usd.TimeCode.Default()))
    assert UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displacement").GetInterpolation() == UsdGeom.Tokens.vertex
    assert stage.GetDefaultPrim().GetPath() == "/World"
    record = dict(stage.GetRootLayer().customLayerData["warp_kelvin"])
    reference = dict(one.GetRootLayer().customLayerData["warp_kelvin"])
    assert record.pop("frames_per_clip") == 3
    assert record == reference  # the same provenance, and samples_sha256 of the very same samples
    manifest = Sdf.Layer.OpenAsAnonymous(str(baked / "shot" / "out.usdc"))
    for name in SAMPLED:  # the manifest holds no sample: they are all in the clips
        assert manifest.ListTimeSamplesForPath(f"/World/bar.{name}") == []
    assert manifest.GetAttributeAtPath("/World/bar.primvars:rest").default is not None


def test_clip_layers_hold_n_frames_each_named_by_their_first_frame_with_relative_asset_paths(baked):
    folder = baked / "shot" / "out.clips"
    layers = ["out.0001.usdc", "out.0004.usdc", "out.0007.usdc", "out.0010.usdc"]
    assert sorted(os.listdir(folder)) == sorted([*layers, "out.manifest.usdc"])
    assert sorted(os.listdir(baked / "shot")) == ["out.clips", "out.usdc"]  # no temporary file is left
    for name, frames in zip(layers, ([1, 2, 3], [4, 5, 6], [7, 8, 9], [10])):
        layer = Sdf.Layer.OpenAsAnonymous(str(folder / name))
        for attr in SAMPLED:
            assert layer.ListTimeSamplesForPath(f"/World/bar.{attr}") == frames, (name, attr)
    stage = Usd.Stage.Open(str(baked / "shot" / "out.usdc"))
    clips = Usd.ClipsAPI(stage.GetPrimAtPath("/World/bar"))
    assert [p.path for p in clips.GetClipAssetPaths()] == [f"./out.clips/{n}" for n in layers]
    assert clips.GetClipManifestAssetPath().path == "./out.clips/out.manifest.usdc"
    assert clips.GetClipPrimPath() == "/World/bar"
    # the authored clip manifest declares what pxr's own generator finds in the clip layers
    generated = Usd.ClipsAPI.GenerateClipManifestFromLayers(
        [Sdf.Layer.FindOrOpen(str(folder / n)) for n in layers], "/World/bar")
    authored = Sdf.Layer.FindOrOpen(str(folder / "out.manifest.usdc"))

    def declared(layer):
        return {(str(a.path), str(a.typeName)) for a in layer.GetPrimAtPath("/World/bar").attributes}

    assert declared(authored) == declared(generated) == {(f"/World/bar.{n}", t) for n, t in (
        ("points", "point3f[]"), ("extent", "float3[]"), ("velocities", "vector3f[]"),
        ("primvars:displacement", "float[]"))}


def test_a_moved_clips_bake_still_opens_with_its_samples(baked):
    shutil.move(baked / "shot", baked / "moved")
    stage, one = Usd.Stage.Open(str(baked / "moved" / "out.usdc")), open_stage(baked / "one.usdc")
    assert_same_samples(stage, one, "/World/bar", SAMPLED, range(1, 11))
    used = {Sdf.Layer.FindOrOpen(layer.identifier).realPath for layer in stage.GetUsedLayers()}
    assert str(baked / "moved" / "out.clips" / "out.0004.usdc") in used


def test_the_command_line_writes_clips_of_a_stepped_bake(tmp_path):
    path = write_scene(tmp_path / "s.toml", box_scene(frame_end=10))
    assert main(["bake", str(path), "-o", str(tmp_path / "one.usda"), "--frames", "2:10:2", "--quiet"]) == 0
    assert main(["bake", str(path), "-o", str(tmp_path / "out.usda"), "--frames", "2:10:2", "--clips", "2",
                 "--quiet"]) == 0
    names = ["out.0002.usda", "out.0006.usda", "out.0010.usda"]
    assert sorted(os.listdir(tmp_path / "out.clips")) == sorted([*names, "out.manifest.usda"])
    for name, frames in zip(names, ([2, 4], [6, 8], [10])):
        layer = Sdf.Layer.OpenAsAnonymous(str(tmp_path / "out.clips" / name))
        assert layer.ListTimeSamplesForPath("/World/bar.points") == frames
    stage = Usd.Stage.Open(str(tmp_path / "out.usda"))
    assert_same_samples(stage, open_stage(tmp_path / "one.usda"), "/World/bar", ("points", "extent"), range(2, 11, 2))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (2, 10)


def test_one_clip_of_all_frames_and_one_clip_per_frame(tmp_path):
    scene = wk.Scene.from_dict(box_scene(frame_end=4))
    wk.bake(scene, tmp_path / "one.usdc")
    for n, count in ((10, 1), (1, 4)):
        wk.bake(scene, tmp_path / f"c{n}.usdc", clips=n)
        assert len(os.listdir(tmp_path / f"c{n}.clips")) == count + 1  # and the manifest
        assert_same_samples(Usd.Stage.Open(str(tmp_path / f"c{n}.usdc")), open_stage(tmp_path / "one.usdc"),
                            "/World/bar", ("points", "extent"), range(1, 5))


def test_an_overlay_with_clips_composes_over_its_source(tmp_path):
    source, _ = make_source(tmp_path / "src.usda")
    scene = wk.Scene.from_dict(usd_scene(source))
    wk.bake(scene, tmp_path / "one.usda", overlay=True)
    wk.bake(scene, tmp_path / "clips.usda", overlay=True, clips=3)
    stage = Usd.Stage.Open(str(tmp_path / "clips.usda"))
    assert list(stage.GetRootLayer().subLayerPaths) == ["src.usda"]
    assert_same_samples(stage, open_stage(tmp_path / "one.usda"), "/Asset/Thing", ("points", "extent", "normals"),
                        range(1, 5))
    assert sorted(os.listdir(tmp_path / "clips.clips")) == ["clips.0001.usda", "clips.0004.usda",
                                                            "clips.manifest.usda"]


def test_a_rebake_replaces_the_whole_clip_folder(baked):
    out = baked / "shot" / "out.usdc"
    wk.bake(wk.Scene.from_dict(box_scene(frame_end=10)), out, clips=5, **OPTIONS)
    assert sorted(os.listdir(baked / "shot" / "out.clips")) == ["out.0001.usdc", "out.0006.usdc", "out.manifest.usdc"]
    assert sorted(os.listdir(baked / "shot")) == ["out.clips", "out.usdc"]
    assert_same_samples(open_stage(out), open_stage(baked / "one.usdc"), "/World/bar", SAMPLED, range(1, 11))


# -- refusals and failures leave nothing ------------------------------------------------------------------------


@pytest.mark.parametrize(("value", "fragments"), [("0", ["--clips", "= 0", "at least 1"]),
                                                  ("-3", ["--clips", "= -3", "at least 1"]),
                                                  ("x", ["--clips", "invalid int value"]),
                                                  ("2.5", ["--clips", "invalid int value"])])
def test_bad_clip_counts_exit_2_with_one_line_and_leave_nothing(tmp_path, capsys, value, fragments):
    path = write_scene(tmp_path / "s.toml", box_scene())
    assert_refused(tmp_path, capsys, ["bake", path, "-o", tmp_path / "out.usdc", "--clips", value], fragments)


@pytest.mark.parametrize("clips", [0, -1, True, 2.5, "3"])
def test_bad_clip_counts_in_the_api_are_scene_errors(tmp_path, clips):
    with pytest.raises(wk.SceneError, match="--clips"):
        wk.bake(wk.Scene.from_dict(box_scene()), tmp_path / "out.usdc", clips=clips)
    assert os.listdir(tmp_path) == []


def test_a_clip_folder_holding_other_files_is_refused(baked, capsys):
    (baked / "shot" / "out.clips" / "notes.txt").write_text("mine")
    path = write_scene(baked / "s.toml", box_scene(frame_end=10))
    assert_refused(baked, capsys, ["bake", path, "-o", baked / "shot" / "out.usdc", "--clips", "2"],
                   ["--clips", "notes.txt", "replaces the whole folder"])
    (baked / "shot" / "in.clips").write_text("a file")
    assert_refused(baked, capsys, ["bake", path, "-o", baked / "shot" / "in.usdc", "--clips", "2"],
                   ["--clips", "in.clips", "not a folder"])


class Stop(Exception):
    pass


@pytest.mark.parametrize("error", [Stop, KeyboardInterrupt])
def test_a_failed_clips_bake_leaves_nothing_and_the_earlier_output_as_it_was(baked, error):
    before = listing(baked)

    def progress(done, total):
        if done == 5:  # the first clip layer is saved, the second is being written
            raise error

    with pytest.raises(error):
        wk.bake(wk.Scene.from_dict(box_scene(frame_end=10)), baked / "shot" / "out.usdc", clips=3, progress=progress)
    with pytest.raises(error):
        wk.bake(wk.Scene.from_dict(box_scene(frame_end=10)), baked / "new.usdc", clips=3, progress=progress)
    assert listing(baked) == before


def test_a_failed_final_rename_puts_the_earlier_clip_folder_back(baked, monkeypatch):
    before = listing(baked)
    out = baked / "shot" / "out.usdc"
    replace = os.replace

    def failing(src, dst):
        if os.fspath(dst) == os.fspath(out):
            raise PermissionError(13, "Permission denied")
        return replace(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(PermissionError):
        wk.bake(wk.Scene.from_dict(box_scene(frame_end=10)), out, clips=5)
    assert listing(baked) == before  # the earlier clips back in place, no temporary file or folder


def test_stale_clip_folders_of_dead_bakes_are_cleaned_up_or_put_back(baked):
    gone = subprocess.Popen(["true"])
    gone.wait()
    shot = baked / "shot"
    stale = shot / f".out.{gone.pid}@{HOST}.0123456789ab.tmp.clips"
    stale.mkdir()
    (stale / "out.0001.usdc").write_bytes(b"partial")
    # killed between moving the earlier clips aside and renaming its manifest into place:
    aside = shot / f".out.{gone.pid}@{HOST}.aaaaaaaaaaaa.old.clips"
    os.rename(shot / "out.clips", aside)
    (shot / f".out.{gone.pid}@{HOST}.aaaaaaaaaaaa.tmp.usdc").write_bytes(b"unfinished")
    (shot / "out.clips").mkdir()
    (shot / "out.clips" / "out.0001.usdc").write_bytes(b"the dead bake's")
    # a bake of another output in the same folder leaves them alone; one of this output cleans up
    wk.bake(wk.Scene.from_dict(box_scene()), shot / "other.usdc")
    assert stale.exists() and aside.exists()
    assert stale in remove_stale_temps(shot / "out.usdc")
    assert sorted(os.listdir(shot)) == ["other.usdc", "out.clips", "out.usdc"]
    assert_same_samples(open_stage(shot / "out.usdc"), open_stage(baked / "one.usdc"), "/World/bar", SAMPLED,
                        range(1, 11))  # the earlier bake whole again
    # killed after its manifest was in place, while removing the earlier clips: those go
    finished = shot / f".out.{gone.pid}@{HOST}.bbbbbbbbbbbb.old.clips"
    finished.mkdir()
    (finished / "out.0001.usdc").write_bytes(b"earlier")
    assert finished in remove_stale_temps(shot / "out.usdc")
    assert sorted(os.listdir(shot)) == ["other.usdc", "out.clips", "out.usdc"]


def test_the_size_estimate_counts_the_clip_layers(tmp_path):
    scene = wk.Scene.from_dict(box_scene(frame_end=96))
    wk.bake(scene, tmp_path / "one.usdc")
    wk.bake(scene, tmp_path / "c1.usdc", clips=1)  # 96 layers of one frame: the overhead shows
    on_disk = os.path.getsize(tmp_path / "c1.usdc") + sum(p.stat().st_size for p in (tmp_path / "c1.clips").iterdir())
    one_file, with_clips = estimate(scene, scene.frames)["output_bytes"], estimate(scene, scene.frames, clips=1)
    assert on_disk > 1.5 * os.path.getsize(tmp_path / "one.usdc") and one_file < 0.7 * on_disk
    assert with_clips["output_bytes"] == pytest.approx(on_disk, rel=0.25)
