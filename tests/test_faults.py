"""Faults during a bake: signals at random moments, a full disk, stale temporary files, long bakes."""

import inspect
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import time

import pytest

import warp_kelvin as wk
from warp_kelvin.apps.cli import main
from warp_kelvin.io.bake import HOST
from warp_kelvin.io.writers import WriterUSD

from .helpers import seed, write_scene

PREVIOUS = b"previous bake: must survive byte for byte"


def bar_scene(*, frames, resolution=(40, 10, 10)):
    """A twist that lasts the whole bake, so every frame differs (USD would share equal samples)."""
    return {"scene": {"fps": 24.0, "frame_end": frames, "substeps": 2},
            "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.2, 0.2], "resolution": list(resolution)}],
            "material": {"poisson_ratio": 0.4},
            "brush": [{"type": "kelvinlet.twist", "center": [0.2, 0.0, 0.0], "radius": 0.2, "axis": [1.0, 0.0, 0.0],
                       "angle": 1.0, "duration": frames / 24.0}]}


def error_lines(stderr):
    """stderr without Warp's own start-up notice (no CUDA driver on a CPU machine)."""
    return [line for line in stderr.splitlines() if line.strip() and not line.startswith("Warp CUDA warning")]


# A bake of another branch may estimate the output size first and refuse it on a small disk: the
# faults below are about disks that fill up during the bake, so that check is switched off.
NO_LIMITS = ["--no-limits"] if "limits" in inspect.signature(wk.bake).parameters else []

CHILD = ("import sys\nfrom warp_kelvin.apps.cli import main\nprint('ready', flush=True)\n"
         "sys.exit(main(sys.argv[1:]))\n")


# -- signals -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_at_a_random_moment_removes_the_temp_file_and_keeps_the_output(tmp_path, signum):
    """From the command's start (imports of pxr included) to the last frame: exit 128 + signal, one line."""
    # Much longer than the latest signal (1.85 s): each trial ends at its signal, so this costs nothing.
    scene = write_scene(tmp_path / "s.toml", bar_scene(frames=12000))
    out = tmp_path / "out.usdc"
    out.write_bytes(PREVIOUS)
    rng = random.Random(seed("signal", int(signum)))
    for third in range(3):  # early (imports, loading), middle, late
        delay = rng.uniform(0.05 + 0.6 * third, 0.05 + 0.6 * (third + 1))
        child = subprocess.Popen([sys.executable, "-c", CHILD, "bake", str(scene), "-o", str(out), "--quiet"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert child.stdout.readline().strip() == "ready"
        time.sleep(delay)
        child.send_signal(signum)
        _, stderr = child.communicate(timeout=120)
        assert child.returncode == 128 + signum, (delay, stderr)
        (line,) = error_lines(stderr)
        assert line.startswith(f"warp-kelvin: interrupted ({signal.Signals(signum).name}); ")
        assert "was not written (the existing file is unchanged)" in line or "nothing was written" in line
        assert sorted(os.listdir(tmp_path)) == ["out.usdc", "s.toml"], delay
        assert out.read_bytes() == PREVIOUS


def test_an_interrupt_swallowed_on_the_way_still_stops_the_bake(tmp_path, monkeypatch, capsys):
    """``import pxr`` can swallow a KeyboardInterrupt: the signal is remembered and the bake stops."""
    original = WriterUSD.__init__

    def swallowing_init(self, *args, **kwargs):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the Python-level handler runs here
                pass
        except KeyboardInterrupt:
            pass  # what C++ code between Python calls can do
        original(self, *args, **kwargs)

    monkeypatch.setattr(WriterUSD, "__init__", swallowing_init)
    scene = write_scene(tmp_path / "s.toml", bar_scene(frames=4, resolution=(4, 1, 1)))
    assert main(["bake", str(scene), "-o", str(tmp_path / "out.usdc"), "--quiet"]) == 130
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("warp-kelvin: interrupted (SIGINT);") and "out.usdc was not written" in line
    assert os.listdir(tmp_path) == ["s.toml"]


def test_main_restores_the_signal_handlers(tmp_path):
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    assert main(["check", str(write_scene(tmp_path / "s.toml", bar_scene(frames=2, resolution=(2, 1, 1))))]) == 0
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


# -- stale temporary files -------------------------------------------------------------------------------------


def test_a_bake_removes_stale_temp_files_of_its_output_and_keeps_live_ones(tmp_path):
    gone = subprocess.Popen(["true"])
    gone.wait()
    names = {"dead": f".out.{gone.pid}@{HOST}.0123456789ab.tmp.usdc",
             "live": f".out.{os.getpid()}@{HOST}.0123456789ab.tmp.usdc",
             "other host": f".out.{gone.pid}@another-host.0123456789ab.tmp.usdc",
             "other output": f".other.{gone.pid}@{HOST}.0123456789ab.tmp.usdc"}
    for name in names.values():
        (tmp_path / name).write_bytes(b"partial")
    wk.bake(wk.Scene.from_dict(bar_scene(frames=2, resolution=(2, 1, 1))), tmp_path / "out.usdc")
    left = set(os.listdir(tmp_path))
    assert names["dead"] not in left
    assert {names["live"], names["other host"], names["other output"], "out.usdc"} == left


# -- a full disk -----------------------------------------------------------------------------------------------


def _can_mount_tmpfs(where):
    probe = subprocess.run(["unshare", "-rm", "sh", "-c", 'mount -t tmpfs -o size=64k tmpfs "$0"', str(where)],
                           capture_output=True)
    return probe.returncode == 0


def test_full_disk_exits_1_with_one_line_and_leaves_the_old_output(tmp_path):
    """A 256 KiB tmpfs in a private mount namespace: the bake's first save fills it."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if shutil.which("unshare") is None or not _can_mount_tmpfs(disk):
        pytest.skip("cannot mount a tmpfs in a user namespace here")
    scene = write_scene(tmp_path / "s.toml", bar_scene(frames=100))
    script = ('mount -t tmpfs -o size=256k tmpfs "$0" && printf "%s" "$1" > "$0/out.usdc" || exit 99\n'
              '"$2" -m warp_kelvin bake "$3" -o "$0/out.usdc" --quiet "$4"\n'
              'echo "rc=$?"; ls -A "$0"; cat "$0/out.usdc"\n')
    run = subprocess.run(["unshare", "-rm", "sh", "-c", script, str(disk), PREVIOUS.decode(), sys.executable,
                          str(scene), *(NO_LIMITS or ["--quiet"])], capture_output=True, text=True, timeout=120)
    rc, listing, content = run.stdout.split("\n", 2)
    assert rc == "rc=1", run.stderr
    assert listing == "out.usdc" and content == PREVIOUS.decode()  # no temp file, the old output intact
    (line,) = error_lines(run.stderr)
    assert line.startswith("warp-kelvin: error: the disk is full") and f"{disk}/out.usdc" in line


def test_file_size_limit_exits_1_with_one_line(tmp_path):
    """``ulimit -f`` (RLIMIT_FSIZE), set once the kernels are loaded: EFBIG, reported like a full disk."""
    scene = write_scene(tmp_path / "s.toml", bar_scene(frames=100))
    out = tmp_path / "out.usdc"
    out.write_bytes(PREVIOUS)
    child = ("import resource, sys\nfrom warp_kelvin.apps.farm import warm_kernels\nwarm_kernels()\n"
             f"resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, {resource.RLIM_INFINITY}))\n"
             "from warp_kelvin.apps.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    run = subprocess.run([sys.executable, "-c", child, "bake", str(scene), "-o", str(out), "--quiet", *NO_LIMITS],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    (line,) = error_lines(run.stderr)
    assert line.startswith("warp-kelvin: error: the file size limit (ulimit -f) is exceeded") and str(out) in line
    assert sorted(os.listdir(tmp_path)) == ["out.usdc", "s.toml"] and out.read_bytes() == PREVIOUS


# -- long bakes ------------------------------------------------------------------------------------------------


def test_periodic_saves_do_not_grow_the_file_with_the_square_of_the_frames(tmp_path):
    """74 vertices × 2000 frames: saved as it goes, the file stays within 25 % of one saved once."""
    d = bar_scene(frames=2000)
    d["mesh"] = [{"name": "ball", "primitive": "uv-sphere", "radius": 0.5, "resolution": [8, 10]}]
    scene = wk.Scene.from_dict(d)
    assert scene.vertex_count == 74
    sizes = []

    def progress(done, total):
        sizes.append(sum(p.stat().st_size for p in tmp_path.glob(".periodic.*.tmp.usdc")))

    wk.bake(scene, tmp_path / "periodic.usdc", progress=progress)
    wk.bake(scene, tmp_path / "once.usdc", save_every=10**9)
    periodic, once = ((tmp_path / f"{n}.usdc").stat().st_size for n in ("periodic", "once"))
    assert len(set(sizes)) >= 4  # saved several times on the way (memory stays bounded)
    assert periodic < 1.25 * once, (periodic, once)


@pytest.mark.parametrize("delay", [0.2, 0.35])
def test_ctrl_c_while_the_console_script_starts_is_one_line(tmp_path, delay):
    """A SIGINT while ``warp-kelvin`` is still importing Warp (the first few tenths of a second) exits 130
    with one line and no traceback, like one later in the run."""
    import shutil
    import signal as signal_module
    import subprocess
    import time

    script = shutil.which("warp-kelvin", path=os.path.dirname(sys.executable))
    assert script is not None
    proc = subprocess.Popen([script, "schema"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path,
                            text=True)
    time.sleep(delay)
    proc.send_signal(signal_module.SIGINT)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.splitlines() if "CUDA driver" not in line]
    assert proc.returncode == 130, err
    assert len(lines) == 1 and lines[0].startswith("warp-kelvin: interrupted (SIGINT)") and "Traceback" not in err


def test_a_signal_just_after_the_rename_reports_the_output_as_written(tmp_path, capsys, monkeypatch):
    """SIGINT arriving right after the finished file is renamed into place: the one line says it was
    written (the signal waits until the outcome is known), exit 130, no temporary file."""
    import warp_kelvin.io.bake as bake_module

    path = write_scene(tmp_path / "s.toml", {"scene": {"frame_end": 3, "substeps": 1},
                                            "mesh": [{"name": "bar", "primitive": "box", "resolution": 2}]})
    out = tmp_path / "out.usdc"
    real_replace = os.replace

    import threading

    other = threading.Thread(target=threading.Event().wait, args=(30,), daemon=True)
    other.start()  # the signal goes to another thread, as it may when Warp's or Dask's threads run

    def replace_then_signal(a, b):
        real_replace(a, b)
        signal.pthread_kill(other.ident, signal.SIGINT)

    monkeypatch.setattr(bake_module.os, "replace", replace_then_signal)
    assert main(["bake", str(path), "-o", str(out), "--quiet"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"warp-kelvin: interrupted (SIGINT); {out} was written"]
    assert out.is_file() and [p.name for p in tmp_path.iterdir() if ".tmp" in p.name] == []
