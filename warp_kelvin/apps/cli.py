"""The ``warp-kelvin`` command line (exit status 0 success, 2 bad input, 1 internal error)."""

import argparse
import json
import os
import re
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any, NoReturn

from ..errors import ConvergenceError, SceneError, check_file_target, did_you_mean
from .progress import Progress

if TYPE_CHECKING:
    from ..scene.scene import Scene

_received: list[int] = []  # the signals (SIGINT, SIGTERM) received while main() runs


def _on_signal(signum: int, frame: FrameType | None) -> None:
    """SIGINT and SIGTERM: stop with KeyboardInterrupt (clean-up runs); later signals only wait for it."""
    _received.append(signum)
    if len(_received) == 1:
        raise KeyboardInterrupt


def check_interrupted() -> None:
    """Raise KeyboardInterrupt if a signal came and code in between swallowed it (``import pxr`` can)."""
    if _received:
        raise KeyboardInterrupt


def _interruption() -> type[BaseException]:
    """What counts as an interruption: after a signal, any error (code on the way may have wrapped the
    KeyboardInterrupt in its own, as pydantic does in a SchemaError); before one, KeyboardInterrupt."""
    return BaseException if _received else KeyboardInterrupt


def _import_pxr() -> None:
    """Import pxr with its diagnostics held back: a signal during the import makes pxr print the
    KeyboardInterrupt as warnings (and swallow it); those are dropped, any others are passed on."""
    import os
    import tempfile

    with tempfile.TemporaryFile() as held:
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            os.dup2(held.fileno(), 2)
            import pxr.Usd  # noqa: F401  (loads pxr's libraries and their Python modules)
            import pxr.UsdGeom  # noqa: F401
            import pxr.UsdShade  # noqa: F401
        except ImportError:
            pass  # reported where pxr is first used
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
        if not _received:
            held.seek(0)
            sys.stderr.write(held.read().decode(errors="replace"))
    check_interrupted()


def _unraisable(hook: Callable[["sys.UnraisableHookArgs"], object]) -> Callable[["sys.UnraisableHookArgs"], None]:
    """``sys.unraisablehook`` that drops a KeyboardInterrupt raised in a ``__del__`` (it is recorded)."""
    def quiet(unraisable: "sys.UnraisableHookArgs") -> None:
        if not issubclass(unraisable.exc_type, KeyboardInterrupt):
            hook(unraisable)
    return quiet


def showcase_path() -> Traversable:
    """The built-in showcase scene, packaged with the wheel."""
    return resources.files("warp_kelvin") / "scenes" / "showcase.toml"


def _load(path: str | Path | None) -> "Scene":
    from ..scene.scene import load_scene

    if path is None:
        with resources.as_file(showcase_path()) as p:
            return load_scene(p)
    return load_scene(path)


def _bake(args: argparse.Namespace) -> int:
    from ..io.bake import bake, parse_frames

    _import_pxr()
    _check_device_option(args.device)
    scene = _load(args.scene)
    output = Path(args.output) if args.output is not None else Path.cwd() / f"{scene.name}.usdc"
    frames = parse_frames(args.frames, scene) if args.frames else None
    try:
        existed = output.exists()
    except OSError:  # a name too long: bake() refuses it, naming the key
        existed = False
    args.outcome = f"{output} was not written" + (" (the existing file is unchanged)" if existed else "")

    def written(path: Path) -> None:  # runs with the signals held back from the rename
        args.outcome = f"{path} was written"

    with Progress(quiet=args.quiet, label=f"baking {scene.name}", unit="frame") as bar:
        def progress(done: int, total: int) -> None:
            check_interrupted()  # a signal swallowed on the way stops the bake at the next frame
            bar(done, total)

        summary = bake(scene, output, device=args.device, frames=frames, overlay=args.overlay,
                       velocities=args.velocities, progress=progress, limits=not args.no_limits, on_written=written,
                       rest=not args.no_rest, displacement_primvar=args.displacement_primvar,
                       normals=not args.no_normals, clips=args.clips, keep_paths=args.keep_paths,
                       overlay_source=args.overlay_source, volume_primvar=args.volume_primvar,
                       writer_process=args.writer_process)
    if not args.quiet:
        first, last = summary["frames"]
        every = f" every {summary['step']}" if summary["step"] > 1 else ""
        print(f"wrote {summary['output']} ({scene.vertex_count} vertices, frames {first}–{last}{every}, "
              f"{summary['seconds']:.1f} s on {summary['device']})")
        for name, residual in summary["pin_residuals"].items():
            print(f"  {name}: pinned region residual max |u|/|load| = {residual:.3g}")
    return 0


def _check_device_option(device: str | None) -> None:
    """A ``--device`` value, checked before the scene is read (errors name ``--device``)."""
    if device is not None:
        from ..scene.timeline import resolve_device

        resolve_device(device, key="--device")


def _motion(animation: Any) -> str:
    """How a mesh moves, for ``check``: its USD time samples or skinned poses, its keys, or nothing."""
    if animation is None:
        return ""
    parts = []
    if getattr(animation, "kind", None) == "keys":
        parts.append("keyed transform")
        animation = animation.base
    if animation is not None:
        frames = animation.frames
        what = "time samples" if animation.kind == "cache" else "skinned poses (UsdSkel)"
        span = f"scene frame {frames[0]:g}" if len(frames) == 1 else f"scene frames {frames[0]:g}–{frames[-1]:g}"
        parts.append(f"{len(frames)} {what} at {span}")
    return ", animated: " + " over ".join(parts)


def _check(args: argparse.Namespace) -> int:
    from ..scene.limits import check_bake, describe, estimate

    scene = _load(args.scene)
    s = scene.settings
    print(f"scene {scene.name!r}: frames {s.frame_start}–{s.frame_end} at {s.fps:g} fps, "
          f"{s.substeps} substeps, {s.integrator}, {s.precision}, device {s.device}")
    m = scene.material
    print(f"material: shear_modulus {m.shear_modulus:g}, poisson_ratio {m.poisson_ratio:g}, density {m.density:g}")
    for mesh in scene.meshes:
        print(f"mesh {mesh.name!r}: {mesh.vertex_count} vertices, {len(mesh.face_vertex_counts)} faces"
              + _motion(mesh.animation))
    for i, b in enumerate(scene.brushes):
        label = f" ({b.name!r})" if b.name else ""
        impulses = getattr(b, "impulses", None)
        if impulses is not None:  # dynamic.follow: loads from the animation
            times = impulses[0]
            when = (f"{len(times)} impulse{'s' if len(times) != 1 else ''} from the motion of {b.region.mesh!r}"
                    + (f", t = {times[0]:g}–{times[-1]:g} s" if len(times) else " (the region does not accelerate)"))
        elif b.dynamic:
            when = f"{b.profile} from t = {b.start:g} s, {b.evaluation}"
        else:
            when = f"t = {b.start:g}–{b.end:g} s"
        print(f"brush {i}{label}: {b.type}, {when}")
        warning = b.advection_warning(scene.material) if b.dynamic else None
        if warning:
            print(f"warning: brush {i}{label}: {warning}")
    for note in scene.notes or ():
        print(f"note: {note}")
    cost = estimate(scene, scene.frames, device=s.device)
    print(f"estimate: {describe(cost)}")
    try:
        check_bake(scene, cost, Path.cwd() / (scene.name + ".usdc"))
    except SceneError as err:
        print(f"note: bake refuses this scene without --no-limits: {err.reason}")
    print(f"would bake to {Path.cwd() / (scene.name + '.usdc')} (scene hash {scene.hash[:16]})")
    return 0


def _schema(args: argparse.Namespace) -> int:
    from ..scene.schema import json_schema

    print(json.dumps(json_schema(), indent=2))
    return 0


def _check_json(path: str | None) -> None:
    """A --json report's path, checked before the work it reports."""
    if path is not None:
        check_file_target(path, key="--json", what="report")


def _bench(args: argparse.Namespace) -> int:
    from . import bench

    if args.bake_child:
        bench.bake_child(int(args.bake_child[0]), int(args.bake_child[1]))
        return 0
    workloads = tuple(args.workload.split(",")) if args.workload else bench.WORKLOADS
    for w in workloads:
        if w not in bench.WORKLOADS:
            raise SceneError("unknown workload", key="--workload", value=w, allowed=", ".join(bench.WORKLOADS))
    backends = tuple(args.backend.split(",")) if args.backend else None
    for b in backends or ():
        if b not in bench.BACKENDS:
            raise SceneError("unknown backend", key="--backend", value=b, allowed=", ".join(bench.BACKENDS))
        missing = bench.unavailable(b)
        if missing:
            here = [name for name in bench.BACKENDS if not bench.unavailable(name)]
            raise SceneError(f"not available on this machine: {missing}", key="--backend", value=b,
                             allowed=", ".join(here))
    _check_json(args.json)
    report = bench.run(quick=args.quick, workloads=workloads, backends=backends)
    if not report["results"]:
        raise SceneError("no benchmark of these workloads runs on these backends (libigl: the field workload "
                         "only)", key="--backend", value=args.backend)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return 0


def _has_preview_extra() -> bool:
    """True when pyvista is installed; else the install hint is printed (the caller exits 2)."""
    from ..io.preview import require_pyvista

    try:
        require_pyvista()
    except ImportError as err:  # the preview extra is not installed
        print(f"warp-kelvin: error: {err}", file=sys.stderr)
        return False
    return True


PICTURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
MOVIE_SUFFIXES = (".mp4", ".gif")
WINDOW_SIZES = (16, 16384)  # pixels a side


def _check_picture_options(args: argparse.Namespace) -> None:
    """The window size and the picture and movie paths of ``preview``/``sculpt``, before any work."""
    low, high = WINDOW_SIZES
    if not all(low <= v <= high for v in args.window_size):
        raise SceneError("out of range", key="--window-size", value=" ".join(map(str, args.window_size)),
                         allowed=f"W H, each {low} … {high} pixels")
    for key, suffixes in (("--screenshot", PICTURE_SUFFIXES), ("--movie", MOVIE_SUFFIXES)):
        path = getattr(args, key[2:], None)
        if path is None:
            continue
        if Path(path).suffix.lower() not in suffixes:
            raise SceneError("not a file type it can write", key=key, value=path, allowed=" ".join(suffixes))
        try:
            if Path(path).is_dir() or not Path(path).resolve().parent.is_dir():
                raise SceneError("is a folder, or in a folder that does not exist", key=key, value=path,
                                 allowed="a file in an existing folder")
        except (OSError, RuntimeError):  # a name too long, a symlink loop
            raise SceneError("cannot be written", key=key, value=path, allowed="a file in an existing folder") from None


def _preview(args: argparse.Namespace) -> int:
    from ..io.preview import Player, SceneFrames, USDFrames

    _check_picture_options(args)
    if not _has_preview_extra():
        return 2
    target = Path(args.target)
    source: USDFrames | SceneFrames
    if target.suffix.lower() in (".usd", ".usda", ".usdc"):
        if not target.is_file():
            raise SceneError("USD file not found", file=str(target))
        source = USDFrames(target)
        if args.quantity == "volume":
            raise SceneError("the volume map needs the scene (a baked file has no probes)", key="--quantity",
                             value="volume", allowed="displacement for USD input")
    else:
        _check_device_option(args.device)
        source = SceneFrames(_load(args.target), device=args.device, probes=args.quantity == "volume")
    if args.frame is not None and args.frame not in source.frames:
        raise SceneError("no such frame", key="--frame", value=args.frame,
                         allowed=f"{source.frames[0]} … {source.frames[-1]}")
    headless = bool(args.screenshot or args.movie)
    if headless:
        args.outcome = (" and ".join(str(p) for p in (args.screenshot, args.movie) if p)
                        + " may be missing or incomplete")
    player = Player(source, quantity=args.quantity, window_size=tuple(args.window_size), off_screen=headless)
    if args.screenshot:
        frame = args.frame if args.frame is not None else source.frames[-1]
        image = player.screenshot(args.screenshot, frame)
        print(f"wrote {Path(args.screenshot).resolve()} ({image.shape[1]}×{image.shape[0]}, frame {frame})")
    if args.movie:
        player.movie(args.movie)
        print(f"wrote {Path(args.movie).resolve()} ({len(source.frames)} frames at {source.fps:g} fps)")
    if not headless:
        player.bind().show_frame(source.frames[0])
        player.interact()
    return 0


def _figures(args: argparse.Namespace) -> int:
    from .figures import FIGURES, make_all

    only = tuple(args.only.split(",")) if args.only else None
    for name in only or ():
        if name not in FIGURES:
            raise SceneError("unknown figure", key="--only", value=name, allowed=", ".join(FIGURES))
    args.outcome = "the figures listed above were written, the others were not"
    make_all(args.outdir, only=only)
    return 0


def _farm(args: argparse.Namespace) -> int:
    from ..io.writers import check_clips
    from .farm import bake_many, check_options, parse_sweep

    check_options(args.out_dir, args.workers, keys=("--out-dir", "--workers"))
    check_clips(args.clips)
    _check_json(args.json)
    try:
        import distributed
    except ImportError:
        from .farm import INSTALL_HINT

        print(f"warp-kelvin: error: {INSTALL_HINT}", file=sys.stderr)
        return 2
    sweeps = [parse_sweep(text) for text in args.sweep or ()]
    client = distributed.Client(args.scheduler) if args.scheduler else None

    def progress(row: dict[str, Any]) -> None:
        if not args.quiet:
            detail = row["error"] if row["status"] == "failed" else f"{row['seconds']:.1f} s"
            print(f"shot {row['shot']}: {row['status']} ({detail})", file=sys.stderr, flush=True)

    started = time.perf_counter()
    try:
        rows = bake_many(args.scenes, out_dir=args.out_dir, client=client, force=args.force, workers=args.workers,
                         sweeps=sweeps, progress=progress, clips=args.clips)
    except KeyboardInterrupt as err:
        written = getattr(err, "written", ())
        args.outcome = (f"shots written to {args.out_dir}: {', '.join(written)}; the others were not" if written
                        else "no shot was written")
        raise
    finally:
        if client is not None:
            client.close()
    wall = time.perf_counter() - started
    if not args.quiet:
        print(f"{'shot':40s} {'status':8s} {'vertices':>9s} {'frames':>6s} {'seconds':>8s}  output")
        for r in rows:
            print(f"{r['shot']:40s} {r['status']:8s} {r['vertices'] or '-':>9} {r['frames'] or '-':>6} "
                  f"{r['seconds']:8.2f}  {r['output'] if r['status'] != 'failed' else r['error']}")
        print(f"{len(rows)} shots in {wall:.1f} s wall time")
    if args.json:
        Path(args.json).write_text(json.dumps({"wall_s": wall, "shots": rows}, indent=2))
    return 0 if all(r["status"] in ("baked", "skipped") for r in rows) else 1


def _sculpt(args: argparse.Namespace) -> int:
    _check_picture_options(args)
    if not _has_preview_extra():
        return 2
    from ..io.sculpt import Sculptor

    sculptor = Sculptor(args.source, output=args.output, window_size=tuple(args.window_size),
                        off_screen=bool(args.screenshot), stroke_frames=args.stroke_frames)
    if args.screenshot:
        image = sculptor.screenshot(args.screenshot)
        print(f"wrote {Path(args.screenshot).resolve()} ({image.shape[1]}×{image.shape[0]})")
        return 0
    print(f"sculpting {args.source}; s saves to {sculptor.output}")
    sculptor.render()
    sculptor.show()
    return 0


def _demo(args: argparse.Namespace) -> int:
    from .demo import run

    run()
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (and a did-you-mean for an unknown option) instead of usage + error."""

    def error(self, message: str) -> NoReturn:
        unknown = re.fullmatch(r"unrecognized arguments: (\S+).*", message)
        if unknown:
            options = [o for a in self._actions for o in a.option_strings]
            message += did_you_mean(unknown.group(1), sorted(set(options)))
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="warp-kelvin", description="Kelvinlet brushes in Warp, baked to USD.")
    sub = parser.add_subparsers(dest="command", required=True)
    bake = sub.add_parser("bake", help="simulate a scene and write USD time samples")
    bake.add_argument("scene", nargs="?", help="scene file (TOML); default: the built-in showcase")
    bake.add_argument("-o", "--output", help="output .usdc/.usda/.usd (default: ./<scene name>.usdc)")
    bake.add_argument("--device", help="cpu, cuda, cuda:N or auto (overrides the scene)")
    bake.add_argument("--frames", help="A:B or A:B:S, inclusive: write only frames A, A+S, … ≤ B "
                      "(the simulation still runs every frame)")
    bake.add_argument("--overlay", action="store_true", help="write a layer over the USD source")
    bake.add_argument("--overlay-source", choices=["relative", "absolute", "copy"],
                      help="how the overlay sublayers its source (default: relative; copy for a package: path)")
    bake.add_argument("--velocities", action="store_true", help="also write velocities (units/s)")
    bake.add_argument("--no-rest", action="store_true", help="do not write the rest points (primvars:rest)")
    bake.add_argument("--displacement-primvar", action="store_true",
                      help="also write |x − X| per vertex and frame (primvars:displacement; X: the input's pose)")
    bake.add_argument("--volume-primvar", action="store_true",
                      help="also write the local volume ratio det ∂x/∂X per vertex and frame (primvars:volumeRatio)")
    bake.add_argument("--no-normals", action="store_true",
                      help="do not write the recomputed normals, even where the source had normals")
    bake.add_argument("--clips", type=int, metavar="N",
                      help="write a manifest and value-clip layers of N frames each in <stem>.clips/")
    bake.add_argument("--keep-paths", action="store_true",
                      help="write meshes read from USD at their source prim paths instead of /World/<name>")
    bake.add_argument("--writer-process", action=argparse.BooleanOptionalAction, default=None,
                      help="write the USD in a child process while the simulation runs (default: for large bakes)")
    bake.add_argument("--quiet", action="store_true", help="print nothing on success")
    bake.add_argument("--no-limits", action="store_true",
                      help="bake even when the estimated work, output size or memory exceeds the limits")
    bake.set_defaults(run=_bake)
    check = sub.add_parser("check", help="validate a scene and print what would be baked")
    check.add_argument("scene")
    check.set_defaults(run=_check)
    schema = sub.add_parser("schema", help="print the JSON Schema of the scene format")
    schema.set_defaults(run=_schema)
    preview = sub.add_parser("preview", help="play a scene (or a baked USD file) in a pyvista window")
    preview.add_argument("target", metavar="SCENE|OUT.usdc")
    preview.add_argument("--screenshot", metavar="PNG", help="render one frame off-screen to this file")
    preview.add_argument("--movie", metavar="OUT.mp4|OUT.gif", help="render every frame off-screen")
    preview.add_argument("--frame", type=int, help="the frame for --screenshot (default: the last)")
    preview.add_argument("--window-size", nargs=2, type=int, default=[960, 720], metavar=("W", "H"))
    preview.add_argument("--quantity", choices=["displacement", "volume"], default="displacement",
                         help="colour map: |x − X|, or the local volume ratio det ∂x/∂X")
    preview.add_argument("--device", help="cpu, cuda, cuda:N or auto (overrides the scene)")
    preview.set_defaults(run=_preview)
    figures = sub.add_parser("figures", help="render the README's pictures and plots into OUTDIR")
    figures.add_argument("outdir")
    figures.add_argument("--only", help="comma-separated figure names")
    figures.set_defaults(run=_figures)
    farm = sub.add_parser("farm", help="bake many shots on a Dask cluster (one task per shot; with --clips, "
                                       "one per clip layer of a closed-form shot)")
    farm.add_argument("scenes", nargs="+", metavar="SCENE")
    where = farm.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786")
    where.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    farm.add_argument("--out-dir", default=".", help="where <shot>.usdc files go (default: .)")
    farm.add_argument("--force", action="store_true", help="rebake shots whose output is up to date")
    farm.add_argument("--clips", type=int, metavar="N",
                      help="bake each shot as value clips of N frames; a closed-form shot as one task per clip layer")
    farm.add_argument("--sweep", action="append", metavar="KEY=V1,V2,...",
                      help="dotted scene key and values; repeat for a cartesian product")
    farm.add_argument("--json", help="also write the summary as JSON")
    farm.add_argument("--quiet", action="store_true")
    farm.set_defaults(run=_farm)
    bench = sub.add_parser("bench", help="benchmarks: field, displacement, dynamic, closed-form, bake, family, "
                                         "mixed and long-shot workloads on every backend")
    bench.add_argument("--quick", action="store_true", help="CI-sized runs")
    bench.add_argument("--json", help="also write the results as JSON")
    bench.add_argument("--workload", help="comma-separated: field, displacement, dynamic, closed-form, bake, "
                                          "family, mixed, long-shot (default: all)")
    bench.add_argument("--backend", help="comma-separated: numpy, libigl, warp-cpu, warp-cpu-threads, warp-cuda")
    bench.add_argument("--bake-child", nargs=2, metavar=("VERTICES", "FRAMES"), help=argparse.SUPPRESS)
    bench.set_defaults(run=_bench)
    sculpt = sub.add_parser("sculpt", help="sculpt a scene (its last frame) or a mesh in a window; s saves the strokes")
    sculpt.add_argument("source", metavar="SCENE|MESH")
    sculpt.add_argument("-o", "--output", help="the scene TOML that s saves (default: ./<source stem>_sculpted.toml)")
    sculpt.add_argument("--window-size", nargs=2, type=int, default=[800, 600], metavar=("W", "H"))
    sculpt.add_argument("--stroke-frames", type=int, default=6, help="frames each stroke lasts in the saved scene")
    sculpt.add_argument("--screenshot", metavar="PNG", help="render the window off-screen to PNG and exit")
    sculpt.set_defaults(run=_sculpt)
    demo = sub.add_parser("demo", help="twist and drag a bar; print a summary")
    demo.set_defaults(run=_demo)
    from . import fit  # the fit subcommand lives in its own module

    fit.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; exit status 0 on success, 2 on bad input, 1 on an internal error, 130 on Ctrl-C (SIGINT)
    and 143 on SIGTERM (both clean up the same way)."""
    handled = (signal.SIGINT, signal.SIGTERM) if threading.current_thread() is threading.main_thread() else ()
    previous = {s: signal.signal(s, _on_signal) for s in handled}
    _received.clear()
    hook, sys.unraisablehook = sys.unraisablehook, _unraisable(sys.unraisablehook)
    try:
        return _run(argv)
    finally:
        sys.unraisablehook = hook
        for s, handler in previous.items():
            signal.signal(s, handler)


def _stdout_closed() -> bool:
    """Whether stdout's reader has gone (a pipe whose reading end is closed, as `| head` leaves it);
    if so, stdout is pointed at the null device, so that what is still buffered for it is dropped
    at exit instead of raising again."""
    try:
        fd = sys.stdout.fileno()
        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        closed = any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no file descriptor, or no poll (Windows)
        return False
    if closed:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    return closed


def _run(argv: Sequence[str] | None) -> int:
    args = argparse.Namespace(outcome="nothing was written")
    try:
        parser = build_parser()
        args, extra = parser.parse_known_args(argv, namespace=args)
        if extra:  # reported by the subcommand, so a did-you-mean offers only its own options
            (subparsers,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
            subparsers.choices[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
        code = args.run(args)
        check_interrupted()
        return code
    except _interruption():
        signum = _received[0] if _received else signal.SIGINT
        print(f"warp-kelvin: interrupted ({signal.Signals(signum).name}); {args.outcome}", file=sys.stderr)
        return 128 + signum
    except SceneError as err:
        scene = getattr(args, "scene", None)
        if err.file is None and scene and getattr(args, "command", None) in ("bake", "check"):
            err = err.located(file=scene)  # found while baking (a pin region, an anchor): name the scene too
        print(f"warp-kelvin: error: {err}", file=sys.stderr)
        return 2
    except ConvergenceError as err:
        print(f"warp-kelvin: error: {err}", file=sys.stderr)
        return 1
    except BrokenPipeError as err:
        if not _stdout_closed():
            print(f"warp-kelvin: error: {err}; no output was written", file=sys.stderr)
            return 1
        return 128 + signal.SIGPIPE  # the reader of stdout stopped early (`| head`): as SIGPIPE ends a tool
    except OSError as err:
        print(f"warp-kelvin: error: {err}; no output was written", file=sys.stderr)
        return 1
