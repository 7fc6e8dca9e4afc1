"""Baking a scene to USD, atomically: a temporary file beside the target, renamed when complete
(with ``clips``, a temporary folder of clip layers too, renamed before the manifest)."""

import contextlib
import errno
import filecmp
import glob
import os
import re
import shutil
import signal
import socket
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import warp as wp

from ..errors import SceneError, check_file_target
from ..scene.limits import check_bake, check_finite_frame, estimate
from ..scene.meshes import PACKAGE_PATH, package_folder
from ..scene.timeline import Run
from .writer_process import WriterProcess
from .writers import Writer, WriterUSD, check_clips, clip_file_name, clip_folder, mesh_paths, sampled_attributes

if TYPE_CHECKING:
    from ..scene.scene import Scene

USD_OUTPUT_SUFFIXES = (".usd", ".usda", ".usdc")
OVERLAY_SOURCES = ("relative", "absolute", "copy")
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
        # plain decimal integers only (int() also takes "1_0", " 10" and other scripts' digits)
        if len(parts) not in (2, 3) or not all(re.fullmatch(r"-?[0-9]+", v) for v in parts):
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


def _scene_of(scene: object) -> "Scene":
    """``bake``'s scene: a ``Scene``, or a scene file's path (loaded), or a scene table (``Scene.from_dict``)."""
    from ..scene.scene import Scene, load_scene

    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, (str, os.PathLike)):
        return load_scene(Path(scene))
    if isinstance(scene, dict):
        return Scene.from_dict(scene)
    raise SceneError("not a scene", key="scene", value=type(scene).__name__,
                     allowed="a wk.Scene, a scene file's path, or a scene table (dict)")


def _check_bake_arguments(output: object, *, device: object, progress: object, save_every: object,
                          timings: object, on_written: object) -> None:
    """The types of ``bake``'s plain arguments (a wrong one failed deep inside, or after the work)."""
    from ..sim.arguments import check_count, check_device

    if output is not None and not isinstance(output, (str, os.PathLike)):
        raise SceneError("not a path", key="output", value=type(output).__name__, allowed="a str or a pathlib.Path")
    if device is not None:
        check_device(device)
    for key, value in (("progress", progress), ("on_written", on_written)):
        if value is not None and not callable(value):
            raise SceneError("not callable", key=key, value=type(value).__name__, allowed="a function, or None")
    check_count(save_every, key="save_every")
    if timings is not None and not isinstance(timings, dict):
        raise SceneError("not a dict", key="timings", value=type(timings).__name__,
                         allowed="a dict that receives the seconds, or None")


def _check_output(output: str | Path, scene: "Scene", *, overlay: bool) -> Path:
    output = Path(output)
    if output.suffix.lower() not in USD_OUTPUT_SUFFIXES:
        raise SceneError("the output must be a USD file", key="output", value=str(output),
                         allowed=", ".join(USD_OUTPUT_SUFFIXES))
    check_file_target(output, key="output", what="output", renamed=True)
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


def _clip_names(output: Path) -> "re.Pattern[str]":
    """The names of ``output``'s clip layers and clip manifest inside its clip folder."""
    return re.compile(rf"{re.escape(output.stem)}\.(-?\d+|manifest){re.escape(output.suffix)}")


def _check_clip_folder(output: Path, scene: "Scene", clips: int) -> None:
    """A clips bake replaces ``<stem>.clips`` beside the output as a whole: refuse when it is not a
    folder of this output's clip layers, or when a mesh reads a file inside it."""
    folder = clip_folder(output)
    if os.path.islink(folder) or (os.path.lexists(folder) and not folder.is_dir()):
        raise SceneError(f"{folder.name} beside the output is not a folder of clip layers", key="--clips",
                         value=clips, allowed=f"an output whose {folder.name} is missing or holds only its clips")
    if folder.is_dir():
        names = _clip_names(output)
        strangers = sorted(p.name for p in folder.iterdir() if not (p.is_file() and names.fullmatch(p.name)))
        if strangers:
            raise SceneError(f"{folder} holds {strangers[0]!r}, which is not one of this output's clip layers; "
                             "a bake replaces the whole folder", key="--clips", value=clips,
                             allowed=f"an output whose {folder.name} holds only its clips (move the rest away)")
    inside = folder.resolve()
    for mesh in scene.meshes:
        for used in (mesh.file, *mesh.dependencies):
            if used is not None and Path(used).is_relative_to(inside):
                raise SceneError(f"mesh {mesh.name!r} reads {Path(used).name} in {folder.name}, which the bake "
                                 "replaces; a bake never replaces its input", key="output", value=str(output),
                                 allowed="another path")


def _from_package(text: str) -> bool:
    """A mesh path written ``package:inner/path`` (inside an installed package)."""
    match = PACKAGE_PATH.fullmatch(text)
    return match is not None and package_folder(match.group(1)) is not None


def _overlay_sublayer(scene: "Scene", output: Path, *, overlay: bool,
                      overlay_source: str | None) -> tuple[str | None, Path | None]:
    """(the sublayer path an overlay authors, or None for the source relative to the output; the
    path the source is copied to, or None when nothing is copied) for ``overlay_source``."""
    if overlay_source is not None and overlay_source not in OVERLAY_SOURCES:
        raise SceneError("unknown overlay source", key="--overlay-source", value=overlay_source,
                         allowed=", ".join(OVERLAY_SOURCES))
    if not overlay:
        if overlay_source is not None:
            raise SceneError("is an option of the overlay", key="--overlay-source", value=overlay_source,
                             allowed="with --overlay (overlay=True), or leave it out")
        return None, None
    mesh = scene.meshes[0]
    source = Path(mesh.source[0])
    mode = overlay_source or ("copy" if _from_package(scene.resolved["mesh"][0]["path"]) else "relative")
    if mode == "relative":
        return None, None
    if mode == "absolute":
        return source.as_posix(), None
    if mesh.dependencies:
        used = ", ".join(Path(d).name for d in mesh.dependencies[:3]) + (", …" if len(mesh.dependencies) > 3 else "")
        raise SceneError(f"{source.name} reads other files ({used}: sublayers, references or payloads), which a "
                         "copy beside the output would not find", key="--overlay-source", value="copy",
                         allowed="relative or absolute for a source that reads other files")
    target = output.parent / source.name
    if target.absolute() == output.absolute():
        raise SceneError(f"the copy of the source would be the output itself ({source.name})",
                         key="--overlay-source", value="copy", allowed=f"an output not named {source.name}")
    if _same_file(target, source):  # the source already lies beside the output
        return source.name, None
    if os.path.lexists(target):
        if not (target.is_file() and not target.is_symlink() and filecmp.cmp(target, source, shallow=False)):
            raise SceneError(f"a different {source.name} is already beside the output; the copy never replaces it",
                             key="--overlay-source", value="copy",
                             allowed="relative or absolute, or move that file away")
        return source.name, None  # that very copy is there already
    return source.name, target


def _place_copy(tmp: Path, target: Path) -> bool:
    """Move the finished copy ``tmp`` to ``target`` unless an identical file is there; True if it was moved.

    Raises:
        SceneError: a different file appeared at ``target`` meanwhile (it is left alone).
    """
    def identical_there() -> None:
        if not (target.is_file() and filecmp.cmp(target, tmp, shallow=False)):
            raise SceneError(f"a different {target.name} appeared beside the output while baking; the copy never "
                             "replaces it", key="--overlay-source", value="copy", allowed="relative or absolute")
        tmp.unlink()

    try:
        os.link(tmp, target)  # fails if anything is there: never a replacement
    except FileExistsError:
        identical_there()
        return False
    except OSError:  # no hard links on this file system
        if os.path.lexists(target):
            identical_there()
            return False
        os.replace(tmp, target)
        return True
    tmp.unlink()
    return True


def _commit(output: Path, tmp: Path, clips_tmp: Path | None, copy: tuple[Path, Path] | None) -> None:
    """Rename the finished files into place: the clip folder (an earlier one moved aside, removed once
    the output is in place), the copied overlay source, the output last. A failure undoes them."""
    undo: list[Callable[[], object]] = []
    aside: Path | None = None
    try:
        if clips_tmp is not None:
            final = clip_folder(output)
            if os.path.lexists(final):
                old = aside = _token_path(tmp, output, "old.clips")
                os.rename(final, old)
                undo.append(lambda: os.rename(old, final))
            os.rename(clips_tmp, final)
            undo.append(lambda: os.rename(final, clips_tmp))
        if copy is not None and _place_copy(*copy):
            undo.append(copy[1].unlink)
        os.replace(tmp, output)
    except BaseException:
        for step in reversed(undo):
            with contextlib.suppress(OSError):
                step()
        raise
    if aside is not None:
        _remove_clips(aside, output)


def _remove_clips(folder: Path, output: Path) -> None:
    """Remove a clip folder of ``output``: its clip layers, then the folder if nothing else is in it."""
    names = _clip_names(output)
    for path in folder.iterdir():
        if names.fullmatch(path.name) and path.is_file() and not path.is_symlink():
            path.unlink()
    with contextlib.suppress(OSError):
        folder.rmdir()


def _token_path(tmp: Path, output: Path, kind: str) -> Path:
    """``.<stem>.<pid>@<host>.<random>.<kind>`` beside ``output``, with the owner and random part of ``tmp``."""
    return tmp.with_name(tmp.name.removesuffix(f".tmp{output.suffix}") + f".{kind}")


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
    made on other hosts (a shared folder), are left alone. A clips bake's temporary clip folder goes
    too; an earlier clip folder it had moved aside is removed if its output was renamed into place,
    and else put back (the dead bake's own clip folder removed). Returns the removed paths.
    """
    output = Path(output)
    name = re.compile(rf"\.{re.escape(output.stem)}\.(\d+)@([A-Za-z0-9-]+)\.[0-9a-f]{{12}}"
                      rf"\.(tmp{re.escape(output.suffix)}|tmp\.clips|old\.clips)")
    removed: list[Path] = []
    stale = []
    for tmp in output.parent.glob(f".{glob.escape(output.stem)}.*"):
        match = name.fullmatch(tmp.name)
        if match and match.group(2) == HOST and not _alive(int(match.group(1))):
            stale.append((match.group(3) != "old.clips", tmp))
    for _, tmp in sorted(stale):  # a moved-aside clip folder first, while its temporary output tells the story
        if tmp.name.endswith(".old.clips"):
            final = clip_folder(output)
            unfinished = tmp.with_name(tmp.name.removesuffix(".old.clips") + f".tmp{output.suffix}").exists()
            if unfinished:  # the dead bake's clips (if they got there) make way for the earlier ones
                if final.is_dir() and not final.is_symlink():
                    shutil.rmtree(final, ignore_errors=True)
                    removed.append(final)
                os.rename(tmp, final)
                continue
            _remove_clips(tmp, output)
        elif tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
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


# With the simulation on CUDA, a bake writes USD in a child process by default from this many
# sampled bytes on (frames × the float32 arrays sampled per frame). The child's start-up (a Python,
# NumPy, pxr: 0.87 s wall, 0.59 s of CPU on the 2-core test machine) must be won back by what the
# process hides: the parent's per-frame work (on CUDA a few ns a vertex: the copy to the host, the
# finiteness check at 3.2 ns) and the hashing the child does on a thread (a third of the writer's
# time on that machine, less with SHA instructions), against a writer of about 100-250 ns a
# vertex-frame of points: 1 GiB (about 90 frames of 1M vertices) leaves a margin of seconds.
WRITER_PROCESS_MIN_BYTES = 2**30


def sampled_bytes(scene: "Scene", frames: range, *, velocities: bool = False, displacement: bool = False,
                  volume: bool = False, normals: bool = True) -> int:
    """The bytes of the time samples a bake of ``frames`` writes (points, extent, normals where the
    source had them, velocities, primvars), before USD's own overhead."""
    per_frame = sum(len(m.rest_points) * (12 + 12 * (m.has_normals and normals) + 12 * velocities
                                          + 4 * displacement + 4 * volume) + 24 for m in scene.meshes)
    return len(frames) * per_frame


def use_writer_process(scene: "Scene", frames: range, device: object = None, *, velocities: bool = False,
                       displacement: bool = False, volume: bool = False, normals: bool = True) -> bool:
    """Whether ``bake`` writes the USD in a child process when not told (``writer_process=None``):
    where the simulation runs on CUDA, on Linux or macOS with at least two CPUs and a plain Python
    interpreter (``sys.executable``; not a DCC application embedding Python), for bakes of at
    least ``WRITER_PROCESS_MIN_BYTES`` sampled bytes (``sampled_bytes``). Not for a simulation on
    the CPU: it needs the cores the child would take (on the shared 2-core test machine a 100k-vertex
    bake ran slower with it), so there it is only used when asked for."""
    if os.name != "posix" or (os.cpu_count() or 1) < 2 or not str(device).startswith("cuda") \
            or not Path(sys.executable).name.lower().startswith("python"):  # not in an application's own Python
        return False
    return sampled_bytes(scene, frames, velocities=velocities, displacement=displacement, volume=volume,
                         normals=normals) >= WRITER_PROCESS_MIN_BYTES


def bake(scene: "Scene", output: str | Path | None = None, *, writer: Writer | None = None,
         device: str | wp.Device | None = None, frames: range | None = None, overlay: bool = False,
         velocities: bool = False, progress: Callable[[int, int], object] | None = None, save_every: int = 32,
         timings: dict[str, float] | None = None, limits: bool = True,
         on_written: Callable[[Path], object] | None = None, rest: bool = True, displacement_primvar: bool = False,
         normals: bool = True, clips: int | None = None, keep_paths: bool = False,
         overlay_source: str | None = None, volume_primvar: bool = False,
         writer_process: bool | None = None) -> dict[str, Any]:
    """Simulate ``scene`` and write it to ``output`` (USD), never leaving a partial file; or hand
    its frames to ``writer``.

    Args:
        scene: a ``Scene``.
        output: target path (``.usdc`` recommended); or None with ``writer``.
        writer: any ``Writer`` (``WriterUSD``, ``WriterNull``, the preview's ``PreviewPyVista``)
            to drive frame by frame instead of writing a file; it is left open (close it yourself).
        device: overrides the scene's device (``cpu``, ``cuda``, ``cuda:N``, ``auto``).
        frames: ``range`` of frames to write (default: all), any step ≥ 1 (``range(1, 101, 4)``
            writes 1, 5, …, 97); the simulation starts at frame_start and runs every frame up to the
            last, unless every brush is a closed-form dynamic brush (then only these frames are
            evaluated, with the same result).
        overlay: write an overlay layer over the single USD source (see the README's USD output).
        velocities: also sample ``velocities`` (units per second).
        progress: optional ``callable(done, total)`` called after each written frame.
        save_every: save the stage every this many frames.
        timings: optional dict that receives seconds spent in ``kernels`` (stepping, including the
            device sync) and in ``usd`` (the writer; with the writer process, handing it the frames
            and waiting for it).
        limits: refuse (SceneError) a bake whose estimated frames, steps, brush evaluations,
            output size or memory exceed the limits (``warp_kelvin.scene.limits``); False bakes it anyway.
        on_written: called with the output path right after the finished file is renamed into
            place, with SIGINT and SIGTERM held back from the rename until it returns (so whoever
            reports an interruption knows whether the output was replaced).
        rest: author the rest points once as ``primvars:rest`` (vertex interpolation; on by
            default, Houdini's Pref). ``--no-rest``.
        displacement_primvar: also sample ``primvars:displacement`` = |x − X| per vertex (X: the
            input's pose at that frame for animated input, the rest pose otherwise).
        volume_primvar: also sample ``primvars:volumeRatio``, the local volume ratio det ∂x/∂X of
            the brushes' deformation at each vertex (six probe points per vertex at ±10⁻³ of the
            scene size follow the same simulation: the evaluation costs 7×).
            ``--volume-primvar``.
            ``--displacement-primvar``.
        normals: write the recomputed normals where the source had them; False writes none.
            ``--no-normals``.
        clips: write ``output`` as a manifest whose samples are in value-clip layers of this many
            written frames each, ``<stem>.clips/<stem>.<first frame><suffix>`` beside it (the folder
            is replaced as a whole, renamed into place just before the manifest); None (the
            default) writes one file. ``--clips N``.
        keep_paths: write each mesh read from USD at its source prim path instead of
            ``/World/<name>`` (ancestors as plain Xforms; the points stay in world space).
            ``--keep-paths``.
        overlay_source: how an overlay sublayers its source: ``relative`` (the default for a
            file path), ``absolute``, or ``copy`` (the source copied beside the output and
            sublayered by its bare name; the default for a ``package:`` path). ``--overlay-source``.
        writer_process: write the USD in a child process fed frame by frame through shared memory
            (``WriterProcess``), so the simulation runs while USD writes; the same file. None (the
            default) uses it for large bakes simulated on CUDA (``use_writer_process``); True or
            False forces it either way.
            ``--writer-process`` / ``--no-writer-process``.
        (With ``writer``, give ``rest``, ``displacement_primvar`` (``displacement``), ``normals``,
        ``clips`` and ``keep_paths`` to the writer: passing other than their defaults here, an
        ``overlay_source`` or ``writer_process=True``, is a SceneError.)

    Raises:
        SceneError: bad output path, frames, device, clips or overlay source, meshes that would
            share a prim path (``keep_paths``), or over a limit; nothing is written.
        NonFiniteError: a frame's points are not finite; nothing is written.

    Returns:
        dict summary: output (None with ``writer``), scene, scene_hash, frames (the first and last
        written), step, vertices, seconds, device, precision, pin_residuals, writer_process (whether
        the USD was written in a child process).
    """
    scene = _scene_of(scene)
    _check_bake_arguments(output, device=device, progress=progress, save_every=save_every, timings=timings,
                          on_written=on_written)
    if (output is None) == (writer is None):
        raise SceneError("give exactly one of output and writer", key="output" if output is None else "writer",
                         allowed="an output path, or a writer (wk.WriterUSD, wk.WriterNull, a preview window)")
    if writer is not None and not isinstance(writer, Writer):
        raise SceneError("not a writer", key="writer", value=type(writer).__name__,
                         allowed="an object with begin_frame, log_mesh, end_frame and close")
    if writer is not None and (not rest or displacement_primvar or not normals or clips is not None or keep_paths
                               or overlay_source is not None or volume_primvar or writer_process):
        raise SceneError("rest, displacement_primvar, normals, clips, keep_paths, overlay_source, volume_primvar and "
                         "writer_process are options of the USD output; give them to the writer", key="writer",
                         value=type(writer).__name__,
                         allowed="wk.WriterUSD(..., rest=, displacement=, normals=, clips=, keep_paths=, sublayer=, "
                                 "volume=)")
    frames = scene.frames if frames is None else _check_frames(frames, scene)
    check_clips(clips)
    sublayer, copy_to = None, None
    if output is not None:
        output = _check_output(output, scene, overlay=overlay)
        if clips is not None:
            _check_clip_folder(output, scene, clips)
        mesh_paths(scene, keep_paths=keep_paths and not overlay)  # two meshes on one prim path: refused now
        sublayer, copy_to = _overlay_sublayer(scene, output, overlay=overlay, overlay_source=overlay_source)
    if limits:
        check_bake(scene, estimate(scene, frames, device=device or scene.settings.device, velocities=velocities,
                                   normals=normals, rest=rest, displacement=displacement_primvar, clips=clips,
                                   volume=volume_primvar or bool(getattr(writer, "volume", False))),
                   output)
    probes = volume_primvar or bool(getattr(writer, "volume", False))
    run = Run(scene, device=device, probe_spacing=probe_spacing(scene) if probes else None)
    precision = scene.settings.precision
    started = time.perf_counter()
    clock = {"kernels": 0.0, "usd": 0.0}
    in_process = False
    if writer is not None:
        _write_frames(run, frames, writer, velocities=velocities, progress=progress, clock=clock)
    else:
        assert output is not None  # exactly one of output and writer
        remove_stale_temps(output)
        if copy_to is not None:
            remove_stale_temps(copy_to)
        tmp = temp_path(output)
        clips_tmp = _token_path(tmp, output, "tmp.clips") if clips is not None else None
        copy_tmp = temp_path(copy_to) if copy_to is not None else None
        in_process = use_writer_process(scene, frames, run.device, velocities=velocities,
                                        displacement=displacement_primvar, volume=volume_primvar,
                                        normals=normals) if writer_process is None else bool(writer_process)
        usd: WriterUSD | WriterProcess | None = None
        try:
            t0 = time.perf_counter()
            usd = (WriterProcess if in_process else WriterUSD)(
                tmp, scene, frames=frames, overlay=overlay, save_every=save_every,
                provenance=scene.provenance(device=run.device, precision=precision), rest=rest,
                displacement=displacement_primvar, normals=normals, volume=volume_primvar, clips=clips, target=output,
                clips_into=clips_tmp, keep_paths=keep_paths, sublayer=sublayer)
            clock["usd"] += time.perf_counter() - t0
            _write_frames(run, frames, usd, velocities=velocities, progress=progress, clock=clock)
            t0 = time.perf_counter()
            usd.close()
            usd = None
            if copy_to is not None and copy_tmp is not None:
                shutil.copyfile(scene.meshes[0].source[0], copy_tmp)
            with _signals_held():
                _commit(output, tmp, clips_tmp, None if copy_tmp is None or copy_to is None else (copy_tmp, copy_to))
                if on_written is not None:
                    on_written(output)
            clock["usd"] += time.perf_counter() - t0
        except BaseException as err:
            try:
                if isinstance(usd, WriterProcess):
                    usd.abort()  # killed, it writes nothing more: what it wrote can go
            finally:
                tmp.unlink(missing_ok=True)
                if clips_tmp is not None:
                    shutil.rmtree(clips_tmp, ignore_errors=True)
                if copy_tmp is not None:
                    copy_tmp.unlink(missing_ok=True)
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
        "writer_process": in_process,
    }


def clip_count(frames: range, clips: int) -> int:
    """How many clip layers a ``clips=N`` bake of ``frames`` writes."""
    return -(-len(frames) // clips)


def clip_frames(frames: range, clips: int, index: int) -> range:
    """The frames of the ``index``-th clip layer of a ``clips=N`` bake of ``frames``."""
    return frames[index * clips:(index + 1) * clips]


def bake_clip(scene: "Scene", output: str | Path, index: int, *, clips: int, into: str | Path | None = None,
              frames: range | None = None, device: str | wp.Device | None = None, velocities: bool = False,
              displacement_primvar: bool = False, volume_primvar: bool = False, normals: bool = True,
              limits: bool = True, progress: Callable[[int, int], object] | None = None) -> dict[str, Any]:
    """Bake one clip layer of a clips bake: the ``index``-th layer (frames
    ``frames[index·clips : (index+1)·clips]``) of ``bake(scene, output, clips=clips, frames=frames)``,
    the very file that bake writes (same name, samples and provenance), into the folder ``into``
    (default: the output's clip folder ``<stem>.clips``; created) under a temporary name renamed when
    complete. A failure or an interruption leaves no partial layer. Once every layer is baked,
    ``write_clip_manifest`` writes the manifest and puts them in place.

    Where every brush is a closed-form dynamic brush (``Run.closed_form``) only the layer's frames
    are evaluated, bit for bit as in the whole bake; otherwise the simulation runs every frame from
    frame_start up to the layer's last (correct, but layer k costs k + 1 layers' work).

    Args:
        scene, output, clips, frames, device, velocities, displacement_primvar, volume_primvar,
        normals, limits, progress: as for ``bake`` (the limits are checked for the layer's frames).
        index: which layer, 0 … ``clip_count(frames, clips)`` − 1.
        into: the folder the finished layer is renamed into.

    Raises:
        SceneError: bad output, clips, frames or index, or over a limit; nothing is written.

    Returns:
        dict: layer (its path), frames (its first and last), samples_sha256 (its own digest, also in
        its ``customLayerData``), seconds, device.
    """
    check_clips(clips)
    frames = scene.frames if frames is None else _check_frames(frames, scene)
    count = clip_count(frames, clips)
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < count:
        raise SceneError("no such clip layer", key="index", value=index, allowed=f"0 … {count - 1}")
    output = _check_output(output, scene, overlay=False)
    _check_clip_folder(output, scene, clips)
    mesh_paths(scene)
    part = clip_frames(frames, clips, index)
    if limits:
        check_bake(scene, estimate(scene, part, device=device or scene.settings.device, velocities=velocities,
                                   normals=normals, displacement=displacement_primvar, clips=clips,
                                   volume=volume_primvar), output)
    folder = clip_folder(output) if into is None else Path(into)
    folder.mkdir(exist_ok=True)
    layer = folder / clip_file_name(output.stem, part[0], frames, output.suffix)
    remove_stale_temps(layer)
    private = _token_path(temp_path(layer), layer, "tmp.clips")  # the writer's own folder, renamed out of
    started = time.perf_counter()
    run = Run(scene, device=device, probe_spacing=probe_spacing(scene) if volume_primvar else None)
    try:
        writer = WriterUSD(None, scene, frames=frames,
                           provenance=scene.provenance(device=run.device, precision=scene.settings.precision),
                           normals=normals, displacement=displacement_primvar, volume=volume_primvar, clips=clips,
                           target=output, clips_into=private)
        _write_frames(run, part, writer, velocities=velocities, progress=progress,
                      clock={"kernels": 0.0, "usd": 0.0})
        writer.close()
        (written,) = writer.clip_layers
        os.replace(written["path"], layer)
        private.rmdir()
    except BaseException as err:
        shutil.rmtree(private, ignore_errors=True)
        failure = _file_system_error(err, layer)
        if failure is not None:
            raise failure from None
        raise
    wp.synchronize_device(run.device)
    return {"layer": str(layer), "frames": [part[0], part[-1]], "samples_sha256": written["samples_sha256"],
            "seconds": time.perf_counter() - started, "device": str(run.device)}


def write_clip_manifest(scene: "Scene", output: str | Path, layers: Sequence[str | Path], *, clips: int,
                        frames: range | None = None, rest: bool = True, normals: bool = True, velocities: bool = False,
                        displacement_primvar: bool = False, volume_primvar: bool = False,
                        on_written: Callable[[Path], object] | None = None) -> dict[str, Any]:
    """Finish a clips bake whose layers were baked apart (``bake_clip``): write the manifest of
    ``bake(scene, output, clips=clips, frames=frames)`` and put it and the layers in place.

    ``layers`` are the paths of every layer, in frame order, on the output's file system. The new
    clip folder is assembled as a temporary folder beside the output — layers from elsewhere moved in,
    layers already in the output's clip folder hard-linked (copied where there are no hard links),
    so the earlier output stays whole meanwhile — and renamed into place, then the manifest, as a
    bake commits (a reader never sees a manifest naming a layer that is not there). A failure
    removes what it wrote and moves the layers back. The manifest is the one-process bake's except
    for ``samples_sha256``, which is over the layers' own digests (``WriterUSD.close_from_clips``).
    The options must be the ones the layers were baked with.

    Raises:
        SceneError: bad output, clips or frames; a layer missing, or not that bake's layer (its name,
            or its recorded scene, frames or clip size); nothing is written.

    Returns:
        dict: output, scene, scene_hash, frames (first and last), step, layers, device, seconds.
    """
    from pxr import Sdf

    started = time.perf_counter()
    check_clips(clips)
    frames = scene.frames if frames is None else _check_frames(frames, scene)
    output = _check_output(output, scene, overlay=False)
    _check_clip_folder(output, scene, clips)
    mesh_paths(scene)
    paths = [Path(p) for p in layers]
    count = clip_count(frames, clips)
    if len(paths) != count:
        raise SceneError(f"a bake of {len(frames)} frames in clips of {clips} has {count} clip layers",
                         key="layers", value=len(paths), allowed=f"{count} layer paths, in frame order")
    expected = {m.name: sampled_attributes(m, normals=normals, velocities=velocities,
                                           displacement=displacement_primvar, volume=volume_primvar)
                for m in scene.meshes}
    records = []
    for index, path in enumerate(paths):
        part = clip_frames(frames, clips, index)
        name = clip_file_name(output.stem, part[0], frames, output.suffix)
        layer = Sdf.Layer.OpenAsAnonymous(str(path)) if path.is_file() else None
        record = dict(dict(layer.customLayerData).get("warp_kelvin") or {}) if layer else {}
        prims = {mesh: layer.GetPrimAtPath(f"/World/{mesh}") if layer else None for mesh in expected}
        ours = (path.name == name and record.get("scene_hash") == scene.hash
                and record.get("frames") == f"{part[0]}:{part[-1]}"
                and record.get("bake_frames") == f"{frames[0]}:{frames[-1]}:{frames.step}"
                and record.get("frames_per_clip") == clips and bool(record.get("samples_sha256"))
                and all(prim and set(prim.attributes.keys()) == set(expected[mesh]) for mesh, prim in prims.items()))
        if not ours:
            raise SceneError(f"{path} is not clip layer {index} ({name}) of this bake", key="layers",
                             value=str(path), allowed="the layers bake_clip wrote for this scene, frames and clips")
        records.append({"frames": [part[0], part[-1]], "samples_sha256": record["samples_sha256"],
                        "device": record.get("device")})
        del layer, prims
    devices = sorted({str(r["device"]) for r in records})
    remove_stale_temps(output)
    tmp = temp_path(output)
    clips_tmp = _token_path(tmp, output, "tmp.clips")
    final = clip_folder(output).absolute()
    moved: list[tuple[Path, Path]] = []
    try:
        clips_tmp.mkdir()
        for path in paths:
            target = clips_tmp / path.name
            if path.absolute().parent == final:  # the earlier output's: it keeps them until the rename
                try:
                    os.link(path, target)
                except OSError:
                    shutil.copy2(path, target)
            else:
                try:
                    os.replace(path, target)
                    moved.append((path, target))
                except OSError:  # another file system
                    shutil.copy2(path, target)
        usd = WriterUSD(tmp, scene, frames=frames, provenance=scene.provenance(device=", ".join(devices),
                                                                               precision=scene.settings.precision),
                        rest=rest, normals=normals, displacement=displacement_primvar, volume=volume_primvar,
                        clips=clips, target=output, clips_into=clips_tmp)
        usd.close_from_clips(records, velocities=velocities)
        del usd
        with _signals_held():
            _commit(output, tmp, clips_tmp, None)
            moved = []  # they are in place
            if on_written is not None:
                on_written(output)
    except BaseException as err:
        for back, there in reversed(moved):
            with contextlib.suppress(OSError):
                os.replace(there, back)
        tmp.unlink(missing_ok=True)
        shutil.rmtree(clips_tmp, ignore_errors=True)
        failure = _file_system_error(err, output)
        if failure is not None:
            raise failure from None
        raise
    return {"output": str(output), "scene": scene.name, "scene_hash": scene.hash, "frames": [frames[0], frames[-1]],
            "step": frames.step, "layers": count, "device": ", ".join(devices),
            "seconds": time.perf_counter() - started}


def remove_stale_layer_temps(folder: str | Path) -> list[Path]:
    """Remove the temporary folders ``bake_clip`` left in ``folder`` (``.<layer>.<pid>@<host>.<random>.tmp.clips``)
    whose owner, a process of this host, is gone; a live bake's are kept. Returns the removed paths."""
    name = re.compile(r"\..+\.(\d+)@([A-Za-z0-9-]+)\.[0-9a-f]{12}\.tmp\.clips")
    removed = []
    for path in Path(folder).glob(".*.tmp.clips"):
        match = name.fullmatch(path.name)
        if match and match.group(2) == HOST and not _alive(int(match.group(1))) and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


def probe_spacing(scene: "Scene") -> float:
    """The volume probes' spacing h: 10⁻³ of the rest pose's largest extent."""
    return 1e-3 * max(1e-9, float(np.ptp(scene.rest_points(), axis=0).max()))


def _write_frames(run: Run, frames: range, writer: Writer, *, velocities: bool,
                  progress: Callable[[int, int], object] | None, clock: dict[str, float]) -> None:
    """Simulate up to the last of ``frames`` and hand each of them to ``writer`` (every frame's points
    checked finite first); ``clock`` accumulates seconds in ``kernels`` and ``usd`` (the writer)."""
    scene = run.scene
    velocity = run.simulator.state(np.zeros((run.state.shape[0], 3))) if velocities else None
    frames_iter = run.frames(frames)  # only the frames asked for where nothing is integrated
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
        everything = state.numpy().reshape(-1, 3)
        points = everything[: scene.vertex_count]
        check_finite_frame(scene, frame, points)
        volume = run.volume_ratios(everything) if run.probe_spacing is not None else None
        pose = run.input_pose(frame)
        if velocity is not None:
            run.velocity(t, velocity)
        v = velocity.numpy().reshape(-1, 3)[: scene.vertex_count] if velocity is not None else None
        if v is not None:
            check_finite_frame(scene, frame, v, what="velocities")
        t1 = time.perf_counter()
        clock["kernels"] += t1 - t0
        writer.begin_frame(frame, t)
        for mesh in scene.meshes:
            s = scene.vertex_slices[mesh.name]
            extra: dict[str, np.ndarray] = {}  # only what there is: a writer of the older protocol still works
            if volume is not None:
                extra["volume"] = volume[s]
            if pose is not None:
                extra["reference"] = pose[s]
            writer.log_mesh(mesh, points[s], velocities=None if v is None else v[s], **extra)
        writer.end_frame()
        clock["usd"] += time.perf_counter() - t1
        if progress is not None:
            progress(frames.index(frame) + 1, len(frames))
        if frame == frames[-1]:
            break
