"""Baking a scene to USD, atomically: a temporary file beside the target, renamed when complete."""

import contextlib
import errno
import glob
import os
import re
import signal
import socket
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import warp as wp

from ..errors import SceneError
from ..scene.limits import check_bake, check_finite_frame, estimate
from ..scene.timeline import Run
from .writers import Writer, WriterUSD

if TYPE_CHECKING:
    from ..scene.scene import Scene

USD_OUTPUT_SUFFIXES = (".usd", ".usda", ".usdc")
HOST = re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:64] or "host"
FILE_SYSTEM_ERRORS = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is exceeded",
                      errno.EFBIG: "the file size limit (ulimit -f) is exceeded", errno.EROFS: "the disk is read-only"}


class WriteError(OSError):
    """Writing the output failed in the file system (a full disk, a quota, a file size limit).

    ``errno`` is the cause; the message is one line naming the cause and the output.
    """

    def __str__(self) -> str:
        return self.strerror or super().__str__()  # always made with (errno, message)


def parse_frames(text: str, scene: "Scene") -> range:
    """``A:B`` or ``A:B:S`` (inclusive; every S-th frame from A) within the scene's frame range -> range.

    The range ends at the last frame written (A + kS ≤ B), so ``range.stop - 1`` is that frame.
    """
    first, last = scene.frames.start, scene.frames.stop - 1
    allowed = f"A:B or A:B:S with {first} ≤ A ≤ B ≤ {last} and a step S ≥ 1"
    parts = text.split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        a, b, step = (int(v) for v in parts + ["1"] * (3 - len(parts)))
    except ValueError:
        raise SceneError("must be A:B or A:B:S with integer frames and step", key="--frames", value=text,
                         allowed=allowed) from None
    if step < 1:
        raise SceneError("the step must be at least 1", key="--frames", value=text, allowed=allowed)
    if not first <= a <= b <= last:
        raise SceneError("outside the scene's frames", key="--frames", value=text, allowed=allowed)
    return range(a, a + (b - a) // step * step + 1, step)


def _check_frames(frames: object, scene: "Scene") -> range:
    """``frames`` for ``bake``: a non-empty range of step ≥ 1 within the scene's frames."""
    scene_frames = scene.frames
    if (not isinstance(frames, range) or len(frames) == 0 or frames.step < 1 or frames[0] < scene_frames.start
            or frames[-1] >= scene_frames.stop):
        raise SceneError("must be a non-empty range of the scene's frames, step ≥ 1", key="frames",
                         value=repr(frames), allowed=f"range(A, B + 1, S) with {scene_frames.start} ≤ A ≤ B ≤ "
                                                     f"{scene_frames.stop - 1}, S ≥ 1")
    return frames


def _check_output(output: str | Path, scene: "Scene", *, overlay: bool) -> Path:
    output = Path(output)
    if output.suffix.lower() not in USD_OUTPUT_SUFFIXES:
        raise SceneError("the output must be a USD file", key="output", value=str(output),
                         allowed=", ".join(USD_OUTPUT_SUFFIXES))
    if not output.parent.is_dir():
        raise SceneError("the output's folder does not exist", key="output", value=str(output))
    if output.is_dir():
        raise SceneError("the output is a folder", key="output", value=str(output))
    if overlay:
        transformed = [m for m in scene.resolved["mesh"]
                       if m.get("translate", (0, 0, 0)) != [0, 0, 0] or m.get("rotate", (0, 0, 0)) != [0, 0, 0]
                       or m.get("scale", 1.0) != 1.0]
        if len(scene.meshes) != 1 or scene.meshes[0].source is None or transformed:
            raise SceneError("--overlay needs exactly one mesh, read from a USD file, with no object transform",
                             key="--overlay", value=[m.name for m in scene.meshes])
        if Path(scene.meshes[0].source[0]) == output.resolve():
            raise SceneError("the overlay cannot replace its own source", key="output", value=str(output))
    for mesh in scene.meshes:
        if mesh.file is not None and (Path(mesh.file) == output.resolve() or _same_file(mesh.file, output)):
            raise SceneError(f"the output is the file mesh {mesh.name!r} is read from; a bake never replaces its "
                             "input", key="output", value=str(output), allowed="another path")
        for dependency in mesh.dependencies:
            if Path(dependency) == output.resolve() or _same_file(dependency, output):
                via = Path(mesh.file or "").name
                raise SceneError(f"the output is a file that mesh {mesh.name!r} reads (through {via}: a sublayer, "
                                 "reference or payload); a bake never replaces its input", key="output",
                                 value=str(output), allowed="another path")
    return output


def _same_file(a: str | Path, b: str | Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # b does not exist yet
        return False


def temp_path(output: Path) -> Path:
    """``.<stem>.<pid>@<host>.<random>.tmp<suffix>`` beside ``output``: its owner is in its name."""
    return output.with_name(f".{output.stem}.{os.getpid()}@{HOST}.{uuid.uuid4().hex[:12]}.tmp{output.suffix}")


def remove_stale_temps(output: str | Path) -> list[Path]:
    """Remove the temporary files of ``output`` whose owner (a process of this host) is gone.

    A bake killed outright (SIGKILL, a power cut) cannot clean up; a live bake's file, and files
    made on other hosts (a shared folder), are left alone. Returns the removed paths.
    """
    output = Path(output)
    name = re.compile(rf"\.{re.escape(output.stem)}\.(\d+)@([A-Za-z0-9-]+)\.[0-9a-f]{{12}}"
                      rf"\.tmp{re.escape(output.suffix)}")
    removed: list[Path] = []
    for tmp in output.parent.glob(f".{glob.escape(output.stem)}.*.tmp{glob.escape(output.suffix)}"):
        match = name.fullmatch(tmp.name)
        if match and match.group(2) == HOST and not _alive(int(match.group(1))):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def _alive(pid: int) -> bool:
    if pid <= 0:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _file_system_error(err: BaseException, output: Path) -> "WriteError | None":
    """A one-line WriteError for a USD write the file system refused (pxr reports it as text), else None."""
    if not type(err).__module__.startswith("pxr"):
        return None
    text = str(err)
    for code, reason in FILE_SYSTEM_ERRORS.items():
        if os.strerror(code) in text:
            return WriteError(code, f"{reason} ({os.strerror(code)}): cannot write {output.absolute()}")
    return None


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back until the block ends, then pass the first one held to the handler
    that was in place. Python runs signal handlers in the main thread, whichever thread the signal
    reached, so swapping the handlers (not the thread's signal mask) is what holds them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[signal.Signals] = []

    def hold(signum: int, frame: object) -> None:
        held.append(signal.Signals(signum))

    previous = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if held:
            handler = previous[held[0]]
            if callable(handler):
                handler(held[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(held[0])


def bake(scene: "Scene", output: str | Path | None = None, *, writer: Writer | None = None,
         device: str | wp.Device | None = None, frames: range | None = None, overlay: bool = False,
         velocities: bool = False, progress: Callable[[int, int], object] | None = None, save_every: int = 32,
         timings: dict[str, float] | None = None, limits: bool = True,
         on_written: Callable[[Path], object] | None = None, rest: bool = True, displacement_primvar: bool = False,
         normals: bool = True) -> dict[str, Any]:
    """Simulate ``scene`` and write it to ``output`` (USD), never leaving a partial file; or hand
    its frames to ``writer``.

    Args:
        scene: a ``Scene``.
        output: target path (``.usdc`` recommended); or None with ``writer``.
        writer: any ``Writer`` (``WriterUSD``, ``WriterNull``, the preview's ``PreviewPyVista``)
            to drive frame by frame instead of writing a file; it is left open (close it yourself).
        device: overrides the scene's device (``cpu``, ``cuda``, ``cuda:N``, ``auto``).
        frames: ``range`` of frames to write (default: all), any step ≥ 1 (``range(1, 101, 4)``
            writes 1, 5, …, 97); the simulation starts at frame_start and runs every frame.
        overlay: write an overlay layer over the single USD source (see the README's USD output).
        velocities: also sample ``velocities`` (units per second).
        progress: optional ``callable(done, total)`` called after each written frame.
        save_every: save the stage every this many frames.
        timings: optional dict that receives seconds spent in ``kernels`` (stepping, including the
            device sync) and in ``usd`` (the writer).
        limits: refuse (SceneError) a bake whose estimated frames, steps, brush evaluations,
            output size or memory exceed the limits (``warp_kelvin.scene.limits``); False bakes it anyway.
        on_written: called with the output path right after the finished file is renamed into
            place, with SIGINT and SIGTERM held back from the rename until it returns (so whoever
            reports an interruption knows whether the output was replaced).
        rest: author the rest points once as ``primvars:rest`` (vertex interpolation; on by
            default, Houdini's Pref). ``--no-rest``.
        displacement_primvar: also sample ``primvars:displacement`` = |x − X| per vertex.
            ``--displacement-primvar``.
        normals: write the recomputed normals where the source had them; False writes none.
            ``--no-normals``.
        (With ``writer``, give these three to the writer: passing other than their defaults here
        is a SceneError.)

    Raises:
        SceneError: bad output path, frames or device, or over a limit; nothing is written.
        NonFiniteError: a frame's points are not finite; nothing is written.

    Returns:
        dict summary: output (None with ``writer``), scene, scene_hash, frames (the first and last
        written), step, vertices, seconds, device, precision, pin_residuals.
    """
    if (output is None) == (writer is None):
        raise SceneError("give exactly one of output and writer", key="output" if output is None else "writer",
                         allowed="an output path, or a writer (wk.WriterUSD, wk.WriterNull, a preview window)")
    if writer is not None and not isinstance(writer, Writer):
        raise SceneError("not a writer", key="writer", value=type(writer).__name__,
                         allowed="an object with begin_frame, log_mesh, end_frame and close")
    if writer is not None and (not rest or displacement_primvar or not normals):
        raise SceneError("rest, displacement_primvar and normals are options of the USD output; give them to "
                         "the writer", key="writer", value=type(writer).__name__,
                         allowed="wk.WriterUSD(..., rest=, displacement=, normals=)")
    frames = scene.frames if frames is None else _check_frames(frames, scene)
    if output is not None:
        output = _check_output(output, scene, overlay=overlay)
    if limits:
        check_bake(scene, estimate(scene, frames, device=device or scene.settings.device, velocities=velocities,
                                   normals=normals, rest=rest, displacement=displacement_primvar), output)
    run = Run(scene, device=device)
    precision = scene.settings.precision
    started = time.perf_counter()
    clock = {"kernels": 0.0, "usd": 0.0}
    if writer is not None:
        _write_frames(run, frames, writer, velocities=velocities, progress=progress, clock=clock)
    else:
        assert output is not None  # exactly one of output and writer
        remove_stale_temps(output)
        tmp = temp_path(output)
        try:
            t0 = time.perf_counter()
            usd = WriterUSD(tmp, scene, frames=frames, overlay=overlay, save_every=save_every,
                            provenance=scene.provenance(device=run.device, precision=precision), rest=rest,
                            displacement=displacement_primvar, normals=normals)
            clock["usd"] += time.perf_counter() - t0
            _write_frames(run, frames, usd, velocities=velocities, progress=progress, clock=clock)
            t0 = time.perf_counter()
            usd.close()
            del usd
            with _signals_held():
                os.replace(tmp, output)
                if on_written is not None:
                    on_written(output)
            clock["usd"] += time.perf_counter() - t0
        except BaseException as err:
            tmp.unlink(missing_ok=True)
            written = _file_system_error(err, output)
            if written is not None:
                raise written from None
            raise
    wp.synchronize_device(run.device)
    if timings is not None:
        timings.update(clock)
    return {
        "output": None if output is None else str(output),
        "scene": scene.name,
        "scene_hash": scene.hash,
        "frames": [frames[0], frames[-1]],
        "step": frames.step,
        "vertices": scene.vertex_count,
        "seconds": time.perf_counter() - started,
        "device": str(run.device),
        "precision": precision,
        "pin_residuals": dict(run.simulator.pin_residuals),
    }


def _write_frames(run: Run, frames: range, writer: Writer, *, velocities: bool,
                  progress: Callable[[int, int], object] | None, clock: dict[str, float]) -> None:
    """Simulate up to the last of ``frames`` and hand each of them to ``writer`` (every frame's points
    checked finite first); ``clock`` accumulates seconds in ``kernels`` and ``usd`` (the writer)."""
    scene = run.scene
    velocity = run.simulator.state(np.zeros((scene.vertex_count, 3))) if velocities else None
    frames_iter = iter(run)
    try:
        _drive(frames_iter, scene, frames, writer, velocity, run, progress, clock)
    finally:  # closing the generator stops the simulator's threads now, not at garbage collection
        close = getattr(frames_iter, "close", None)
        if close is not None:
            close()


def _drive(frames_iter: Iterator[tuple[int, float, "wp.array"]], scene: "Scene", frames: range, writer: Writer,
           velocity: "wp.array | None", run: Run, progress: Callable[[int, int], object] | None,
           clock: dict[str, float]) -> None:
    while True:
        t0 = time.perf_counter()
        step = next(frames_iter, None)
        if step is None:
            break
        frame, t, state = step
        if frame not in frames:
            clock["kernels"] += time.perf_counter() - t0
            continue
        points = state.numpy().reshape(-1, 3)
        check_finite_frame(scene, frame, points)
        if velocity is not None:
            run.velocity(t, velocity)
        v = velocity.numpy().reshape(-1, 3) if velocity is not None else None
        if v is not None:
            check_finite_frame(scene, frame, v, what="velocities")
        t1 = time.perf_counter()
        clock["kernels"] += t1 - t0
        writer.begin_frame(frame, t)
        for mesh in scene.meshes:
            s = scene.vertex_slices[mesh.name]
            writer.log_mesh(mesh, points[s], velocities=None if v is None else v[s])
        writer.end_frame()
        clock["usd"] += time.perf_counter() - t1
        if progress is not None:
            progress(frames.index(frame) + 1, len(frames))
        if frame == frames[-1]:
            break
