"""Size limits: what a bake will cost, estimated before it starts.

Two kinds of limit:

- hard limits, checked when a scene loads: a frame number must be exact as a USD time code
  (|frame| ≤ 2⁵³), a mesh must fit int32 indices, and a primitive must fit in memory to be built;
- work and size limits, checked by ``bake`` before anything is written, and lifted by
  ``wk.bake(..., limits=False)`` / ``warp-kelvin bake --no-limits``: frames, integration steps,
  brush evaluations, the output's size against the free space of its folder, and the memory the
  bake needs against the memory available.

Every refusal is a :class:`SceneError` (exit status 2) that states the estimate. The bake also
checks every frame before writing it (``check_finite_frame``): a NaN or an infinity is a
:class:`NonFiniteError` (exit status 1) and nothing is written.
"""

import math
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import NonFiniteError, SceneError
from ..host import available_memory
from ..sim.closed_form import closed_form_brushes

if TYPE_CHECKING:
    import warp as wp

    from .scene import Scene

MAX_FRAME = 2**53  # |frame|: time codes are doubles, exact up to 2⁵³
MAX_VERTICES = 2**31 - 1  # vertex and face-vertex indices are int32
MAX_FRAMES = 1_000_000  # simulated frames (frame_start … last written frame)
MAX_STEPS = 100_000_000  # substeps in all (about 0.1 ms of host-side scheduling each on a CPU: ~3 h)
MAX_EVALUATIONS = {"cpu": 10**13, "cuda": 10**15}  # vertex × brush × stage (≈ 3 h at 1 G/s; ≈ 1 h at 300 G/s)
STAGES = {"euler": 1, "rk4": 4, "implicit-euler": 4}  # field evaluations per step (implicit: a few iterations)
POINT_BYTES = 12  # float3 per vertex per frame in .usdc
SAMPLE_BYTES = 64  # per time sample and attribute (time-sample table, extent)
CLIP_BYTES = 1536  # per clip layer (header, specs, index, its provenance; 1.4–1.7 kB measured) and the manifest
STATE_BYTES = 200  # host and device bytes per vertex outside the frame buffers (states, rest, copies)
BUILD_BYTES = 100  # bytes per grid point while a primitive is built (float64 grids, index maps)


def _bytes(n: float) -> str:
    """1.2 TB, 340 MB."""
    for prefix in ("", "k", "M", "G", "T"):
        if n < 1000.0:
            return f"{n:.3g} {prefix}B"
        n /= 1000.0
    return f"{n:.3g} PB"


def primitive_size(primitive: str, spec: dict[str, Any]) -> tuple[int, int]:
    """(vertices, grid points built) of a primitive table with normalised size keys."""
    if primitive == "box":
        nx, ny, nz = spec.get("resolution", (8, 8, 8))
        cells = (nx + 1) * (ny + 1) * (nz + 1)
        return cells - max(nx - 1, 0) * max(ny - 1, 0) * max(nz - 1, 0), cells
    if primitive == "plane":
        nx, nz = spec.get("resolution", (16, 16))
        return (nx + 1) * (nz + 1), (nx + 1) * (nz + 1)
    if primitive in ("cylinder", "uv-sphere", "torus"):
        default = {"cylinder": (32, 16), "uv-sphere": (32, 16), "torus": (48, 16)}[primitive]
        a, b = spec.get("resolution", default)
        n = a * (b + 1) if primitive != "torus" else a * b
        return n, n
    subdivisions = spec.get("subdivisions", 3)
    n = 10 * 4**subdivisions + 2
    return n, n


# the fewest cells a closed primitive's resolution needs: below them its faces have fewer than three
# corners (a cylinder's caps), or it has no rings (a uv-sphere's)
MIN_RESOLUTION = {"cylinder": (3, 1), "uv-sphere": (3, 2), "torus": (3, 3)}


def check_primitive(primitive: str, spec: dict[str, Any], *, key: str) -> None:
    """Refuse a primitive that cannot be indexed or built (a hard limit)."""
    size_key = f"{key}.resolution" if "resolution" in spec else key
    value = list(spec["resolution"]) if "resolution" in spec else None
    least = MIN_RESOLUTION.get(primitive)
    if least is not None and value is not None and any(v < m for v, m in zip(value, least)):
        raise SceneError(f"too few cells for a {primitive}", key=size_key, value=value,
                         allowed=f"at least {list(least)}")
    vertices, grid = primitive_size(primitive, spec)
    if vertices > MAX_VERTICES:
        raise SceneError(f"{primitive} of {vertices:.3g} vertices: more than int32 indices hold",
                         key=size_key, value=value, allowed=f"at most {MAX_VERTICES:,} vertices")
    memory = available_memory()
    if memory is not None and grid * BUILD_BYTES > memory:
        raise SceneError(f"{primitive} of {vertices:.3g} vertices needs ~{_bytes(grid * BUILD_BYTES)} "
                         f"of memory to build", key=size_key, value=value,
                         allowed=f"what fits in the {_bytes(memory)} available")


def _terms(brush: Any, scene: "Scene") -> int:
    """Records a brush adds to an evaluation: one per load term of a dynamic brush; a
    ``dynamic.follow`` has one impulse per load-grid step, of which the ringing ones are summed at
    once: those of the last (reach + 24ε)/β seconds, reach bounded by its meshes' bounding box."""
    if not brush.dynamic:
        return 1
    impulses = getattr(brush, "impulses", None)
    if impulses is None:
        return len(brush.breakpoints())
    from ..brushes.dynamic import wave_speeds
    from ..brushes.follow import SETTLE_RADII

    names = brush.targets or tuple(m.name for m in scene.meshes)
    points = np.concatenate([m.rest_points for m in scene.meshes if m.name in names])
    reach = float(np.linalg.norm(np.ptp(points, axis=0)))
    _, beta, _ = wave_speeds(brush.material_of(scene.material))
    window = (reach + SETTLE_RADII * brush.radius) / beta
    steps = scene.settings.fps * scene.settings.substeps
    return min(len(impulses[0]), int(math.ceil(window * steps)) + 1)


def estimate(scene: "Scene", frames: range, *, device: "str | wp.Device" = "cpu", velocities: bool = False,
             normals: bool = True, rest: bool = True, displacement: bool = False,
             clips: int | None = None, volume: bool = False) -> dict[str, Any]:
    """What a bake of ``frames`` (a range, any step: the simulation runs every frame up to the
    last written, the file holds only the written ones) costs, with the bake's output options
    (``clips``: frames per value-clip layer, each layer and the clip manifest adding ``CLIP_BYTES``;
    ``volume``: the volume-ratio primvar, whose six probes per vertex are simulated too).

    Returns:
        dict: ``frames`` simulated, ``steps`` (substeps in all), ``evaluations`` (vertex × brush ×
        stage), ``output_bytes`` (the USD file), ``memory_bytes`` (host memory while baking).
    """
    s = scene.settings
    simulated = (frames[-1] + 1 if len(frames) else frames.start) - s.frame_start  # from frame_start, every frame
    written = len(frames)
    closed = len(closed_form_brushes(scene.brushes)) == len(scene.brushes)
    if closed:  # nothing integrated: only these frames, each evaluated once
        simulated = written
    steps = 0 if closed else max(simulated - 1, 0) * s.substeps
    n = scene.vertex_count
    # Every load term of a dynamic brush is one more record evaluated at every step (advected) or
    # frame (closed form); each onset time of an onset-mode brush keeps a snapshot of the positions.
    terms = sum(_terms(b, scene) for b in scene.brushes)
    snapshots = len({t for b in scene.brushes if b.dynamic and b.evaluation == "onset" for t in b.breakpoints()})
    simulated_points = n * (7 if volume else 1)
    evaluations = simulated_points * max(terms, 1) * (written if closed else steps * STAGES[s.integrator])
    per_vertex = (POINT_BYTES * (1 + bool(velocities)) + 4 * bool(displacement) + 4 * bool(volume)
                  + sum(POINT_BYTES * m.vertex_count for m in scene.meshes if m.has_normals and normals) / max(n, 1))
    attributes = (2 + bool(velocities) + bool(displacement) + bool(volume)
                  + any(m.has_normals and normals for m in scene.meshes))
    topology = sum(4 * (len(m.face_vertex_counts) + len(m.face_vertex_indices))
                   + POINT_BYTES * m.vertex_count * (1 + bool(rest)) for m in scene.meshes)
    output = int(written * (n * per_vertex + attributes * len(scene.meshes) * SAMPLE_BYTES) + topology)
    if clips is not None and clips > 0:
        output += (-(-written // clips) + 1) * CLIP_BYTES
    # the stage holds up to 32 unsaved frames; onset snapshots are float64 positions at most
    memory = int(simulated_points * STATE_BYTES + 32 * n * per_vertex + snapshots * simulated_points * 24)
    return {"frames": simulated, "steps": steps, "evaluations": evaluations, "output_bytes": output,
            "memory_bytes": memory, "device": "cuda" if str(device).startswith("cuda") else "cpu"}


def describe(cost: dict[str, Any]) -> str:
    """One line: frames, steps, evaluations, output size."""
    return (f"{cost['frames']:,} frames, {cost['steps']:,} steps, {cost['evaluations']:.3g} brush evaluations, "
            f"~{_bytes(cost['output_bytes'])} of output")


def check_bake(scene: "Scene", cost: dict[str, Any], output: str | Path | None) -> None:
    """Refuse a bake whose estimate ``cost`` exceeds a work or size limit, or cannot fit its disk or memory."""
    hint = "; pass --no-limits (wk.bake(..., limits=False)) to bake it anyway"
    where = str(scene.file) if scene.file is not None else None
    s = scene.settings
    device = cost["device"]
    checks = [
        (cost["frames"] <= MAX_FRAMES, "scene.frame_end", s.frame_end,
         f"{cost['frames']:,} frames to simulate (limit {MAX_FRAMES:,})"),
        (cost["steps"] <= MAX_STEPS, "scene.substeps", s.substeps,
         f"{cost['steps']:,} integration steps (limit {MAX_STEPS:,})"),
        (cost["evaluations"] <= MAX_EVALUATIONS[device], None, None,
         f"~{cost['evaluations']:.3g} brush evaluations (limit {MAX_EVALUATIONS[device]:.0e} on {device})"),
    ]
    for ok, key, value, amount in checks:
        if not ok:
            extra: dict[str, Any] = {} if key is None else {"value": value}  # no key: no value to name
            raise SceneError(f"too large to bake: {amount}{hint}", file=where, key=key, **extra)
    if output is None:  # frames handed to a writer: no file of ours to fit on a disk
        free = None
    else:
        folder = Path(output).resolve().parent
        free = shutil.disk_usage(folder).free
    if free is not None and cost["output_bytes"] > free:
        raise SceneError(f"the output would need ~{_bytes(cost['output_bytes'])}, {folder} has "
                         f"{_bytes(free)} free{hint}", file=where, key="output", value=str(output))
    memory = available_memory()
    if memory is not None and cost["memory_bytes"] > memory:
        raise SceneError(f"the bake would need ~{_bytes(cost['memory_bytes'])} of memory, "
                         f"{_bytes(memory)} is available{hint}", file=where)


def check_finite_frame(scene: "Scene", frame: int, points: np.ndarray, *, what: str = "points") -> None:

    """Raise NonFiniteError if ``points`` (a frame about to be written) hold a NaN or an infinity.

    The error names the frame and the brushes active since the previous frame (the likely cause:
    a displacement or load too large for the precision, or a radius far below the mesh's spacing).
    """
    finite = np.isfinite(points).all(axis=1)
    if finite.all():
        return
    t = scene.time_of(frame)
    t_prev = scene.time_of(max(frame - 1, scene.settings.frame_start))
    active = [(i, b.name) for i, b in enumerate(scene.brushes)
              if b.start <= t and (b.dynamic or b.end > t_prev)]
    names = ", ".join(f"brush {i}" + (f" ({name!r})" if name else "") for i, name in active) or "no brush"
    where = f"{scene.file}: " if scene.file is not None else ""
    raise NonFiniteError(f"{where}frame {frame}: {int((~finite).sum())} of {len(points)} {what} are not finite "
                         f"(NaN or infinite), from {names}; nothing was written (try precision = \"float64\", "
                         f"more substeps, or a smaller load)", frame=frame, brushes=active)
