"""The writer process (``bake(writer_process=True)``): the serial writer's files, byte for byte and
sample by sample; no partial output on any failure; the child never outlives the parent."""

import errno
import os
import pickle
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import warp as wp

import warp_kelvin as wk
import warp_kelvin.io.bake as bake_module
from warp_kelvin.apps.cli import main
from warp_kelvin.io.bake import WriteError, remove_stale_temps, use_writer_process
from warp_kelvin.io.writer_process import WriterProcess, _portable
from warp_kelvin.io.writers import clip_folder

from .helpers import open_stage, write_scene
from .test_bake import GRAB, make_source, usd_scene
from .test_faults import CHILD, PREVIOUS, bar_scene, error_lines

LINUX = sys.platform.startswith("linux")


def twist_scene(frames=6, **mesh_keys):
    d = bar_scene(frames=frames, resolution=(6, 2, 2))
    d["mesh"][0].update(mesh_keys)
    d["mesh"].append({"name": "cap", "primitive": "uv-sphere", "radius": 0.1, "resolution": [6, 8],
                      "translate": [0.6, 0.0, 0.0]})
    return d


def files(folder):
    """Every file under ``folder`` (relative path -> bytes)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def assert_same_stages(a, b):
    """Every prim, attribute, default value, time sample and metadatum of two stages, and their root layers'
    custom data (provenance and samples_sha256)."""
    sa, sb = open_stage(a), open_stage(b)
    assert dict(sa.GetRootLayer().customLayerData) == dict(sb.GetRootLayer().customLayerData)
    assert (sa.GetStartTimeCode(), sa.GetEndTimeCode()) == (sb.GetStartTimeCode(), sb.GetEndTimeCode())
    prims = [p.GetPath() for p in sa.Traverse()]
    assert prims == [p.GetPath() for p in sb.Traverse()]
    for path in prims:
        pa, pb = sa.GetPrimAtPath(path), sb.GetPrimAtPath(path)
        assert pa.GetAllMetadata() == pb.GetAllMetadata()
        assert [x.GetName() for x in pa.GetAttributes()] == [x.GetName() for x in pb.GetAttributes()]
        for attr in pa.GetAttributes():
            other = pb.GetAttribute(attr.GetName())
            times = attr.GetTimeSamples()
            assert times == other.GetTimeSamples(), (path, attr.GetName())
            assert attr.GetAllMetadata() == other.GetAllMetadata()
            for t in [None, *times]:
                va, vb = (x.Get() if t is None else x.Get(t) for x in (attr, other))
                if hasattr(va, "__len__") and not isinstance(va, str):
                    np.testing.assert_array_equal(np.asarray(va), np.asarray(vb), err_msg=f"{attr.GetPath()} {t}")
                else:
                    assert va == vb, (path, attr.GetName(), t)


def bake_both(tmp_path, scene, name="out.usdc", **kwargs):
    """The same bake with the serial writer (in serial/) and the writer process (in process/)."""
    outs = []
    for folder, in_process in (("serial", False), ("process", True)):
        (tmp_path / folder).mkdir()
        out = tmp_path / folder / name
        summary = wk.bake(scene, out, writer_process=in_process, **kwargs)
        assert summary["writer_process"] is in_process
        outs.append(out)
    return outs


# -- the same files --------------------------------------------------------------------------------------------


def test_plain_bake_is_the_serial_writers_file_byte_for_byte(tmp_path):
    scene = wk.Scene.from_dict(twist_scene())
    serial, process = bake_both(tmp_path, scene)
    assert process.read_bytes() == serial.read_bytes()
    assert_same_stages(serial, process)
    assert files(tmp_path / "process") == {"out.usdc": serial.read_bytes()}


def test_velocities_primvars_and_animated_input_in_float64(tmp_path):
    """Velocities, the displacement and volume primvars, a keyed (animated) mesh — its input pose goes to the
    child too — and float64 points, over a stepped frame range."""
    d = twist_scene(frames=9, keys={"translate": [[1, 0, 0, 0], [9, 0.3, 0.1, 0]]})
    d["scene"]["precision"] = "float64"
    scene = wk.Scene.from_dict(d)
    serial, process = bake_both(tmp_path, scene, velocities=True, displacement_primvar=True, volume_primvar=True,
                                frames=range(2, 10, 3), save_every=1)
    assert process.read_bytes() == serial.read_bytes()
    assert_same_stages(serial, process)


def test_a_usd_source_with_normals_materials_and_an_overlay(tmp_path):
    source = make_source(tmp_path / "src.usda")
    scene = wk.Scene.from_dict(usd_scene(source, [GRAB]))
    serial, process = bake_both(tmp_path, scene)
    assert process.read_bytes() == serial.read_bytes()
    assert_same_stages(serial, process)
    serial, process = bake_both(tmp_path / "serial", scene, name="over.usda", overlay=True,
                                overlay_source="absolute")
    assert process.read_text() == serial.read_text()


def test_clips_are_the_serial_writers_manifest_and_layers(tmp_path):
    scene = wk.Scene.from_dict(twist_scene(frames=7))
    serial, process = bake_both(tmp_path, scene, clips=3, velocities=True)
    assert files(tmp_path / "process") == files(tmp_path / "serial")
    assert len(list(clip_folder(process).iterdir())) == 4  # three layers and the clip manifest
    assert_same_stages(serial, process)


def test_the_command_line_flags(tmp_path, capsys):
    path = write_scene(tmp_path / "s.toml", twist_scene(frames=3))
    for flag in ("--writer-process", "--no-writer-process"):
        assert main(["bake", str(path), "-o", str(tmp_path / f"{flag}.usdc"), "--quiet", flag]) == 0
    assert (tmp_path / "--writer-process.usdc").read_bytes() == (tmp_path / "--no-writer-process.usdc").read_bytes()


# -- when it is used -------------------------------------------------------------------------------------------


def test_the_default_uses_the_process_only_for_large_bakes_on_cuda(monkeypatch):
    scene = wk.Scene.from_dict(twist_scene(frames=6))
    cuda = "cuda:0"  # the decision reads the device's name only
    assert not use_writer_process(scene, scene.frames, cuda)
    assert not use_writer_process(scene, scene.frames, wp.get_device("cpu"))
    monkeypatch.setattr(bake_module, "WRITER_PROCESS_MIN_BYTES", 1000)
    assert bake_module.sampled_bytes(scene, scene.frames) >= 1000
    assert use_writer_process(scene, scene.frames, cuda) == ((os.cpu_count() or 1) >= 2 and os.name == "posix")
    assert not use_writer_process(scene, scene.frames, wp.get_device("cpu"))  # the CPU simulation needs the cores
    assert wk.bake(scene, writer=wk.WriterNull())["writer_process"] is False


def test_writer_process_is_an_option_of_the_usd_output():
    scene = wk.Scene.from_dict(twist_scene(frames=2))
    with pytest.raises(wk.SceneError, match="writer_process"):
        wk.bake(scene, writer=wk.WriterNull(), writer_process=True)


# -- failures --------------------------------------------------------------------------------------------------


@pytest.fixture
def children(monkeypatch):
    """The writer processes the bakes of a test start."""
    made = []

    class Recorded(WriterProcess):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self._process)

    monkeypatch.setattr(bake_module, "WriterProcess", Recorded)
    return made


def assert_gone(process):
    assert process.returncode is not None  # reaped
    with pytest.raises(ProcessLookupError):
        os.kill(process.pid, 0)


@pytest.mark.parametrize("failure", [RuntimeError("boom"), KeyboardInterrupt(),
                                     OSError(errno.ENOSPC, "No space left on device")],
                         ids=["exception", "ctrl-c", "enospc"])
def test_a_failure_in_the_simulation_kills_the_child_and_leaves_no_file(tmp_path, monkeypatch, children, failure):
    out = tmp_path / "out.usdc"
    out.write_bytes(PREVIOUS)
    real = bake_module.check_finite_frame
    seen = []

    def failing(scene, frame, points, **kwargs):
        seen.append(frame)
        if len(seen) == 4:  # the child has frames in flight
            raise failure
        return real(scene, frame, points, **kwargs)

    monkeypatch.setattr(bake_module, "check_finite_frame", failing)
    with pytest.raises(type(failure)) as caught:
        wk.bake(wk.Scene.from_dict(twist_scene(frames=8)), out, writer_process=True)
    assert caught.value is failure
    (child,) = children
    assert_gone(child)
    assert sorted(os.listdir(tmp_path)) == ["out.usdc"] and out.read_bytes() == PREVIOUS


def test_an_error_in_the_child_is_raised_in_the_parent_as_it_was(tmp_path):
    """A writer made with volume=True given no volume ratio: the child's ValueError, same message."""
    scene = wk.Scene.from_dict(twist_scene(frames=3))
    writer = WriterProcess(tmp_path / "w.usdc", scene, frames=scene.frames, provenance={}, volume=True)
    child = writer._process
    with pytest.raises(ValueError) as caught:
        for frame in scene.frames:
            writer.begin_frame(frame, 0.0)
            for mesh in scene.meshes:
                writer.log_mesh(mesh, mesh.rest_points)
            writer.end_frame()
        writer.close()
    assert str(caught.value) == "a writer made with volume=True needs the volume ratio of every mesh"
    assert_gone(child)
    writer.abort()  # again: nothing happens


def test_a_pxr_error_crosses_with_its_type_and_message():
    from pxr import Tf

    err = Tf.ErrorException("Error occurred writing file: No space left on device")
    again = pickle.loads(_portable(err))
    assert type(again) is Tf.ErrorException and str(again) == str(err)
    failure = bake_module._file_system_error(again, bake_module.Path("/x/out.usdc"))
    assert isinstance(failure, WriteError) and failure.errno == errno.ENOSPC

    class Odd(Exception):
        def __init__(self, a, b):
            super().__init__(a + b)

    assert str(pickle.loads(_portable(Odd(1, 2)))).endswith("Odd: 3")


def test_a_full_disk_in_the_child_is_the_same_one_line(tmp_path):
    """``ulimit -f`` (inherited by the child, which writes): exit 1 with the serial writer's one line."""
    scene = write_scene(tmp_path / "s.toml", bar_scene(frames=100))
    out = tmp_path / "out.usdc"
    out.write_bytes(PREVIOUS)
    child = ("import resource, sys\nfrom warp_kelvin.apps.farm import warm_kernels\nwarm_kernels()\n"
             "resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, resource.RLIM_INFINITY))\n"
             "from warp_kelvin.apps.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    run = subprocess.run([sys.executable, "-c", child, "bake", str(scene), "-o", str(out), "--quiet", "--no-limits",
                          "--writer-process"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1, run.stderr
    (line,) = error_lines(run.stderr)
    assert line.startswith("warp-kelvin: error: the file size limit (ulimit -f) is exceeded") and str(out) in line
    assert sorted(os.listdir(tmp_path)) == ["out.usdc", "s.toml"] and out.read_bytes() == PREVIOUS


def test_a_child_killed_from_outside_fails_the_bake_and_one_interrupted_is_ignored(tmp_path, children):
    scene = wk.Scene.from_dict(twist_scene(frames=10))

    def at(frame, signum):
        def progress(done, total):
            if done == frame:
                os.kill(children[-1].pid, signum)
                time.sleep(0.2)
        return progress

    out = tmp_path / "out.usdc"
    wk.bake(scene, out, writer_process=True, progress=at(2, signal.SIGINT))  # a Ctrl-C meant for the parent
    wk.bake(scene, tmp_path / "serial.usdc", writer_process=False)
    assert out.read_bytes() == (tmp_path / "serial.usdc").read_bytes()
    with pytest.raises(ChildProcessError, match=r"ended unexpectedly \(killed by SIGKILL\)"):
        wk.bake(scene, tmp_path / "killed.usdc", writer_process=True, progress=at(2, signal.SIGKILL))
    assert_gone(children[-1])
    assert sorted(os.listdir(tmp_path)) == ["out.usdc", "serial.usdc"]


def child_pids(parent):
    """The processes whose parent is ``parent`` (Linux /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == parent and fields[0] != "Z":
                out.append(int(entry))
    return out


def alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def start_bake(tmp_path, out):
    """A long command-line bake with the writer process, once its child is writing: (process, child pid)."""
    scene = write_scene(tmp_path / "s.toml", bar_scene(frames=12000, resolution=(8, 2, 2)))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, "bake", str(scene), "-o", str(out), "--quiet",
                             "--writer-process"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        pids = child_pids(proc.pid)
        if pids and list(tmp_path.glob(".out.*.tmp.usdc")):
            return proc, pids[0]
        time.sleep(0.02)
    proc.kill()
    raise AssertionError("the writer process did not start")


@pytest.mark.skipif(not LINUX, reason="reads /proc")
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_to_the_parent_stops_the_child_and_leaves_no_file(tmp_path, signum):
    out = tmp_path / "out.usdc"
    out.write_bytes(PREVIOUS)
    proc, child = start_bake(tmp_path, out)
    time.sleep(0.3)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, stderr
    (line,) = error_lines(stderr)
    assert line == f"warp-kelvin: interrupted ({signal.Signals(signum).name}); {out} was not written " \
                   "(the existing file is unchanged)"
    assert not alive(child)
    assert sorted(os.listdir(tmp_path)) == ["out.usdc", "s.toml"] and out.read_bytes() == PREVIOUS


@pytest.mark.skipif(not LINUX, reason="PR_SET_PDEATHSIG and /proc")
def test_the_child_dies_with_a_parent_killed_outright(tmp_path):
    """SIGKILL to the parent: the child goes too (it cannot clean up; the next bake removes its temporary file)."""
    out = tmp_path / "out.usdc"
    out.write_bytes(PREVIOUS)
    proc, child = start_bake(tmp_path, out)
    proc.kill()
    proc.communicate(timeout=60)
    deadline = time.monotonic() + 10
    while alive(child) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not alive(child)
    assert out.read_bytes() == PREVIOUS
    (stale,) = tmp_path.glob(".out.*.tmp.usdc")
    assert remove_stale_temps(out) == [stale]
    assert sorted(os.listdir(tmp_path)) == ["out.usdc", "s.toml"]


def test_without_shared_memory_the_frames_go_through_the_connection(tmp_path, monkeypatch):
    """A file size limit counts memory files too: where the slots (and the start-up file) cannot be
    written, the same file still, through the connection."""
    import warp_kelvin.io.writer_process as module

    (tmp_path / "read-only").write_bytes(b"")
    monkeypatch.setattr(module, "_anonymous_file", lambda: os.open(tmp_path / "read-only", os.O_RDONLY))
    scene = wk.Scene.from_dict(twist_scene(frames=4))
    wk.bake(scene, tmp_path / "serial.usdc", writer_process=False)
    wk.bake(scene, tmp_path / "process.usdc", writer_process=True)
    assert (tmp_path / "process.usdc").read_bytes() == (tmp_path / "serial.usdc").read_bytes()
