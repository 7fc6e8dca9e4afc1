"""``warp-kelvin fit REST [TARGET]``: Kelvinlet brushes that sculpt REST into TARGET, written as a scene."""

import math
import os
import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import SceneError
from ..material import Material
from ..scene.meshes import PACKAGE_PATH, MeshData, load_mesh
from ..scene.toml_text import to_toml, write_atomic
from ..sim.arguments import MAX_SUBSTEPS
from ..sim.fitting import DEFAULT_TYPES, FitResult, fit
from .progress import Progress

if TYPE_CHECKING:
    import argparse



MAX_COUNT = 64  # brushes placed one by one, each a greedy search over the vertices
MAX_STEPS = MAX_SUBSTEPS  # the fitted scene's substeps
MAX_ITERATIONS = 10_000


def add_parser(sub: "argparse._SubParsersAction[Any]") -> "argparse.ArgumentParser":
    """The ``fit`` subcommand of ``build_parser``."""
    p = sub.add_parser("fit", help="fit Kelvinlet brushes to a target shape and write them as a scene")
    p.add_argument("rest", metavar="REST", help="rest mesh (any supported format; USD: may hold the blend shape)")
    p.add_argument("target", metavar="TARGET", nargs="?",
                   help="target mesh (same vertex count and order) or a USD file with a UsdSkelBlendShape "
                        "(default: the blend shape in REST)")
    p.add_argument("-o", "--output", default="fitted.toml", help="scene TOML to write (default: ./fitted.toml)")
    p.add_argument("--count", type=int, default=4, help="number of brushes (default: 4)")
    p.add_argument("--types", default=",".join(DEFAULT_TYPES),
                   help="comma-separated families to place: grab, twist, scale, pinch, affine "
                        f"(default: {','.join(DEFAULT_TYPES)})")
    p.add_argument("--markers", metavar="FILE",
                   help="fit only some vertices: lines 'index x y z' (target positions; no TARGET) or "
                        "'index' (positions from TARGET)")
    p.add_argument("--blend-shape", metavar="NAME", help="the blend shape to fit when the USD file holds several")
    p.add_argument("--frame", type=float, metavar="T",
                   help="the time code of TARGET's points to fit when they are animated (a mesh cache, a bake)")
    p.add_argument("--steps", type=int, default=4, help="RK4 steps of the fitted bake (default: 4)")
    p.add_argument("--iterations", type=int, default=50, help="Levenberg-Marquardt iterations (default: 50)")
    p.add_argument("--poisson-ratio", type=float, default=Material().poisson_ratio,
                   help=f"the material's ν (default: {Material().poisson_ratio})")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)
    return p


def _mesh(path: str, key: str) -> MeshData:
    return load_mesh({"name": _name(path), "path": path}, base_dir=Path.cwd(), key=key)


def _name(path: str | Path) -> str:
    stem = Path(str(path).split(":")[-1]).stem
    return re.sub(r"[^A-Za-z0-9_]", "_", stem) or "mesh"


def _target_points(path: str, frame: float | None) -> np.ndarray:
    """TARGET's points: its only pose, or, when they are animated (USD time samples), the pose at
    the time code ``frame``, which must then be given and lie within the samples."""
    target = _mesh(path, "TARGET")
    animation = target.animation
    # USD time samples or UsdSkel poses (keys cannot come with a bare mesh file)
    codes = getattr(animation, "codes", None) if getattr(animation, "kind", None) in ("cache", "skel") else None
    if codes is None or len(codes) < 2:
        if frame is not None:
            raise SceneError("TARGET's points are not animated: there is no frame to choose", key="--frame",
                             value=frame, allowed="--frame only with a TARGET whose points have time samples")
        # a single sample is the pose (a mesh cache with no default value has only that one)
        return target.rest_points if codes is None else np.array(animation.pose_at(float(codes[0])), dtype=np.float64)
    span = f"{codes[0]:g}–{codes[-1]:g}"
    if frame is None:
        raise SceneError(f"TARGET's points are animated ({len(codes)} time samples, time codes {span}): "
                         "choose the pose to fit with --frame", key="TARGET", value=path,
                         allowed=f"--frame T with {span}")
    if not (math.isfinite(frame) and codes[0] <= frame <= codes[-1]):
        raise SceneError("outside TARGET's time samples", key="--frame", value=frame, allowed=f"{span}")
    return np.array(animation.pose_at(frame), dtype=np.float64)


def load_inputs(rest_path: str, target_path: str | None, *, markers: str | None = None,
                blend_shape: str | None = None,
                frame: float | None = None) -> tuple[MeshData, np.ndarray, np.ndarray | None]:
    """(rest MeshData, target (M, 3), marker indices or None) from the command line's files (``frame``:
    the time code of an animated TARGET's points)."""
    from ..io.blend_shapes import blend_shapes, read_blend_shape

    target: np.ndarray | None
    if frame is not None and target_path is None:
        raise SceneError("--frame chooses a pose of TARGET, and there is none", key="--frame", value=frame,
                         allowed="--frame with a TARGET whose points have time samples")
    if target_path is None and markers is None:
        rest, target, _ = read_blend_shape(rest_path, shape=blend_shape, key="REST")
        return rest, _moved(target, rest.rest_points, "the blend shape", key="REST"), None
    rest = _mesh(rest_path, "REST")
    target = None
    if target_path is not None:
        shapes = blend_shapes(target_path, key="TARGET")
        if blend_shape is not None and not shapes:
            raise SceneError("TARGET holds no blend shape to choose", key="--blend-shape", value=blend_shape,
                             allowed="--blend-shape with a USD TARGET (or REST) that holds UsdSkelBlendShapes")
        if shapes:
            if frame is not None:
                raise SceneError("TARGET is a blend shape: there is no frame to choose", key="--frame", value=frame)
            target = read_blend_shape(target_path, shape=blend_shape, rest=rest, key="TARGET")[1]
        else:
            target = _target_points(target_path, frame)
        if len(target) != rest.vertex_count:
            raise SceneError("TARGET's vertex count differs from REST's", key="TARGET", value=f"{len(target)} vertices",
                             allowed=f"{rest.vertex_count} (the same vertices, in order)")
    if markers is None:
        assert target is not None  # the blend shape in REST is read above
        return rest, _moved(target, rest.rest_points, "TARGET", key="TARGET"), None
    index, positions = read_markers(markers, has_target=target is not None)
    bad = index[(index < 0) | (index >= rest.vertex_count)]  # TARGET has REST's vertex count
    if len(bad):
        raise SceneError("marker vertex index out of range", key="--markers", value=int(bad[0]),
                         allowed=f"0 … {rest.vertex_count - 1}")
    if target is not None:
        positions = target[index]
    assert positions is not None  # from the marker file when there is no TARGET
    return rest, _moved(positions, rest.rest_points[index], "the markers",
                        key="TARGET" if target is not None else "--markers"), index


def _moved(target: np.ndarray, rest: np.ndarray, what: str, *, key: str) -> np.ndarray:
    """``target``, unless it is the rest shape itself (nothing to fit: every brush would come out
    empty), to float32 rounding: no point moved more than 1e-6 of the rest's bounding-box diagonal."""
    rest = np.asarray(rest, np.float64)
    moved = np.abs(np.asarray(target, np.float64) - rest).max(initial=0.0)
    if len(rest) == 0 or moved <= 1e-6 * np.linalg.norm(np.ptp(rest, axis=0)):
        raise SceneError(f"{what} {'are' if what.endswith('s') else 'is'} the rest shape itself: there is "
                         "nothing to fit", key=key,
                         allowed="positions that differ from REST's" + (" (an animated TARGET: choose a pose with "
                                                                        "--frame)" if key == "TARGET" else ""))
    return target


def read_markers(path: str | Path, *, has_target: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """(indices, positions or None) from a marker file: 'index x y z' or 'index' per line, # comments."""
    try:
        rows = [line.split("#")[0].replace(",", " ").split() for line in Path(path).read_text().splitlines()]
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(f"cannot read the marker file ({err.__class__.__name__})", key="--markers",
                         value=str(path)) from None
    rows = [r for r in rows if r]
    width = 1 if has_target else 4
    for n, r in enumerate(rows, 1):
        if len(r) != width:
            raise SceneError(f"line {n}: {len(r)} numbers", key="--markers", value=str(path),
                             allowed="'index' per line (with TARGET)" if has_target else "'index x y z' per line")
    if not rows:
        raise SceneError("the marker file lists no vertices", key="--markers", value=str(path))
    try:
        index = np.array([int(r[0]) for r in rows], dtype=np.int64)
        positions = np.array([[float(v) for v in r[1:]] for r in rows]) if not has_target else None
    except (ValueError, OverflowError) as err:  # an index beyond int64 overflows
        raise SceneError(f"not a number, or an index out of range ({err})", key="--markers",
                         value=str(path)) from None
    return index, positions


def scene_toml(result: FitResult, rest_spec: dict[str, Any], *, name: str,
               header: Sequence[str] = ()) -> str:
    """The scene file of a FitResult: its brushes on [0, 1), one frame, ``steps`` substeps, float64."""
    m = result.material
    brushes = []
    for b in result.brushes:
        assert b.center is not None  # fitted brushes have fixed centres
        keys = {"type": b.type, "name": b.name, "center": list(b.center), "radius": b.radius, "scales": b.scales,
                "scale_ratio": b.scale_ratio, "start": 0.0, "duration": 1.0}
        for load in ("force", "torque", "strength", "force_matrix"):
            if getattr(b, load, None) is not None:
                keys[load] = getattr(b, load)
        brushes.append(keys)
    scene = {"scene": {"format": 1, "name": name, "fps": 1.0, "frame_start": 0, "frame_end": 1,
                       "substeps": result.steps, "integrator": result.integrator, "precision": "float64"},
             "mesh": [rest_spec],
             "material": {"shear_modulus": m.shear_modulus, "poisson_ratio": m.poisson_ratio, "density": m.density},
             "brush": brushes}
    return to_toml(scene, header=header)


def _rest_spec(rest_path: str, rest: MeshData, output: Path) -> dict[str, Any]:
    path = str(rest_path)
    if not (PACKAGE_PATH.fullmatch(path) and not Path(path).exists()):
        assert rest.file is not None  # REST is read from a file
        path = Path(os.path.relpath(rest.file, output.resolve().parent)).as_posix()
    spec = {"name": rest.name, "path": path}
    if rest.source is not None:
        spec["prim"] = rest.source[1]
    return spec


def run(args: "argparse.Namespace") -> int:
    checks = (("--count", args.count, 1, MAX_COUNT), ("--steps", args.steps, 1, MAX_STEPS),
              ("--iterations", args.iterations, 0, MAX_ITERATIONS))
    for key, value, low, high in checks:
        if not low <= value <= high:
            raise SceneError("out of range", key=key, value=value, allowed=f"an integer {low} … {high:,}")
    if not (0.0 <= args.poisson_ratio < 0.5) or not math.isfinite(args.poisson_ratio):
        raise SceneError("out of range", key="--poisson-ratio", value=args.poisson_ratio, allowed="0 ≤ ν < 0.5")
    output = Path(args.output)
    if output.suffix.lower() != ".toml" or not args.output:
        raise SceneError("the output is a scene file", key="--output", value=args.output, allowed="a .toml path")
    if not output.resolve().parent.is_dir():
        raise SceneError("the output's folder does not exist", key="--output", value=args.output,
                         allowed="a path in an existing folder")
    rest, target, markers = load_inputs(args.rest, args.target, markers=args.markers, blend_shape=args.blend_shape,
                                        frame=args.frame)
    material = Material(poisson_ratio=args.poisson_ratio)
    started = time.perf_counter()
    with Progress(quiet=args.quiet, label="fitting", unit="iteration") as progress:
        result = fit(rest.rest_points, target, markers=markers, types=args.types, count=args.count,
                     steps=args.steps, material=material, max_iterations=args.iterations, progress=progress)
    seconds = time.perf_counter() - started
    summary = (f"residual max {100 * result.max_error:.4g} %, RMS {100 * result.rms_error:.4g} % of the target's "
               f"bounding-box diagonal")
    fitted = f"{len(target)} {'markers' if markers is not None else 'vertices'}"
    header = [f"warp-kelvin fit: {len(result.brushes)} brushes fitted to {fitted} of {args.rest}",
              summary, f"bake it with: warp-kelvin bake {output.name} (frame 1 is the fitted shape)"]
    write_atomic(output, scene_toml(result, _rest_spec(args.rest, rest, output), name=_name(output), header=header))
    if not args.quiet:
        print(f"fitted {len(result.brushes)} brushes to {fitted} in {seconds:.1f} s: {summary}")
        print(f"wrote {output}")
    return 0
