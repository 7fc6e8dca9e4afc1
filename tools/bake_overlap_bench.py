"""Does the bake keep up? The same bake with the serial writer and with the writer process, beside
the simulation alone, pxr alone writing the same precomputed points, and the writer alone, in one run.

    python tools/bake_overlap_bench.py [--vertices N] [--frames F] [--device cpu|cuda] [--repeats R]
                                       [--normals] [--velocities] [--json OUT]

The scene is the showcase on the bunny (from the warp-lang wheel) midpoint-subdivided to at least
0.9 N vertices (the original vertices first, so the showcase's anchors hold), written as a .usdc
mesh (``--normals``: with vertex normals, which the bake then recomputes and writes every frame).
Timed, median of R rounds, the variants in turns within a round:

- ``serial``: ``wk.bake(..., writer_process=False)`` to a .usdc;
- ``process``: ``wk.bake(..., writer_process=True)``, the same file;
- ``simulate``: ``wk.bake(..., writer=wk.WriterNull())``: the simulation and its per-frame host work
  (copy to the host, the finiteness checks) without writing;
- ``pxr``: pxr alone writing the precomputed float32 points of every frame (and their extents;
  normals and velocities where asked, also precomputed) into a new .usdc, saved every 32 frames;
- ``writer``: ``WriterUSD`` alone given the precomputed points (the serial writer's own work: the
  extents, normals, hashes and saves);
- ``child_writer``: the same with the child's writer, which hashes on a thread of its own;
- ``process_writer``: a ``WriterProcess`` fed the precomputed points (the process bake without the
  simulation: the child's start, the hand-off through shared memory and the child's writer; on
  the CPU, where the simulation takes the cores, the nearest to what ``process`` is on CUDA).

Also timed: ``startup``, a writer process made and closed with no frames (a Python, NumPy, pxr
and the writer's modules started). The precomputed frames are held in memory (F × N × 12 bytes,
twice with ``--normals``). Needs numpy, warp-lang, pxr (usd-core), pydantic and this package; not
trimesh.
"""

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def subdivide(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint subdivision: one new vertex per edge (after the old ones), four triangles per triangle."""
    n = len(v)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    lo, hi = edges.min(axis=1).astype(np.int64), edges.max(axis=1).astype(np.int64)
    keys, inverse = np.unique(lo * n + hi, return_inverse=True)
    mid = 0.5 * (v[keys // n] + v[keys % n])
    ab, bc, ca = (inverse.reshape(3, -1) + n).astype(f.dtype)
    a, b, c = f.T
    faces = np.concatenate([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return np.concatenate([v, mid]), faces


def dense_scene(vertex_target: int, frames: int, workdir: str, *, normals: bool):
    """The showcase on the bunny subdivided to about ``vertex_target`` vertices, ``frames`` frames."""
    from pxr import Usd, UsdGeom, Vt

    import warp_kelvin as wk
    from warp_kelvin.apps.cli import showcase_path
    from warp_kelvin.scene.meshes import resolve_path, vertex_normals

    data = tomllib.loads(showcase_path().read_text())
    stage = Usd.Stage.Open(str(resolve_path(data["mesh"][0]["path"], ".")))
    mesh = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
    v = np.asarray(mesh.GetPointsAttr().Get(), np.float64)
    f = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), np.int32).reshape(-1, 3)
    while len(v) < 0.9 * vertex_target:
        v, f = subdivide(v, f)
    path = os.path.join(workdir, f"bunny_{len(v)}.usdc")
    out = Usd.Stage.CreateNew(path)
    dense = UsdGeom.Mesh.Define(out, "/bunny")
    out.SetDefaultPrim(dense.GetPrim())
    dense.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
    dense.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)))
    dense.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.ravel()))
    if normals:
        dense.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(vertex_normals(v, f)))
        dense.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    out.Save()
    data["mesh"][0] = {"name": "bunny", "path": path}
    data["scene"]["frame_end"] = data["scene"]["frame_start"] + frames - 1
    return wk.Scene.from_dict(data, base_dir=workdir)


class Recorder:
    """A writer that keeps every frame's float32 points (and velocities) of the one mesh."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, np.ndarray, np.ndarray | None]] = []

    def begin_frame(self, frame: int, time: float) -> None:
        self.frame = frame

    def log_mesh(self, mesh, points, *, velocities=None, volume=None, reference=None) -> None:
        v = None if velocities is None else np.array(velocities, np.float32)
        self.frames.append((self.frame, np.array(points, np.float32), v))

    def end_frame(self) -> None:
        pass

    def close(self) -> None:
        pass


def pxr_alone(path: str, scene, frames, normals) -> None:
    """Write the precomputed frames with pxr: topology once, points and extent (normals, velocities) per frame."""
    from pxr import Usd, UsdGeom, Vt

    (mesh,) = scene.meshes
    stage = Usd.Stage.CreateNew(path)
    usd = UsdGeom.Mesh.Define(stage, "/World/bunny")
    usd.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(mesh.face_vertex_counts.astype(np.int32)))
    usd.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.face_vertex_indices.astype(np.int32)))
    points_attr, extent_attr = usd.CreatePointsAttr(), usd.CreateExtentAttr()
    normals_attr, velocities_attr = usd.CreateNormalsAttr(), usd.CreateVelocitiesAttr()
    for k, (frame, points, velocities) in enumerate(frames):
        value = Vt.Vec3fArray.FromNumpy(points)
        points_attr.Set(value, frame)
        extent_attr.Set(UsdGeom.PointBased.ComputeExtent(value), frame)
        if normals is not None:
            normals_attr.Set(Vt.Vec3fArray.FromNumpy(normals[k]), frame)
        if velocities is not None:
            velocities_attr.Set(Vt.Vec3fArray.FromNumpy(velocities), frame)
        if (k + 1) % 32 == 0:
            stage.Save()
    stage.Save()


def writer_alone(path: str, scene, frames, provenance, *, child: bool = False, process: bool = False) -> None:
    from warp_kelvin.io.writer_process import WriterProcess, _HashingWriter
    from warp_kelvin.io.writers import WriterUSD

    (mesh,) = scene.meshes
    make = WriterProcess if process else _HashingWriter if child else WriterUSD
    writer = make(path, scene, frames=scene.frames, provenance=provenance)
    for frame, points, velocities in frames:
        writer.begin_frame(frame, 0.0)
        writer.log_mesh(mesh, points, velocities=velocities)
        writer.end_frame()
    writer.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vertices", type=int, default=100_000)
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--normals", action="store_true", help="the mesh has normals: the bake writes them")
    parser.add_argument("--velocities", action="store_true")
    parser.add_argument("--json")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    import warp as wp

    wp.config.quiet = True
    import warp_kelvin as wk
    from warp_kelvin.io.writer_process import WriterProcess
    from warp_kelvin.scene.meshes import vertex_normals

    workdir = tempfile.mkdtemp(prefix="bake_overlap_")
    scene = dense_scene(args.vertices, args.frames, workdir, normals=args.normals)
    device = args.device
    wk.bake(scene, writer=wk.WriterNull(), device=device, frames=range(1, 3), limits=False)  # kernels loaded
    recorder = Recorder()
    wk.bake(scene, writer=recorder, device=device, velocities=args.velocities, limits=False)
    normals = [vertex_normals(p.astype(np.float64), scene.meshes[0].triangles) for _, p, _ in recorder.frames] \
        if scene.meshes[0].has_normals else None
    provenance = scene.provenance(device=device, precision=scene.settings.precision)
    out = os.path.join(workdir, "out.usdc")

    def remove() -> None:
        if os.path.exists(out):
            os.remove(out)

    variants = {
        "serial": lambda: wk.bake(scene, out, device=device, velocities=args.velocities, writer_process=False,
                                  limits=False),
        "process": lambda: wk.bake(scene, out, device=device, velocities=args.velocities, writer_process=True,
                                   limits=False),
        "simulate": lambda: wk.bake(scene, writer=wk.WriterNull(), device=device, velocities=args.velocities,
                                    limits=False),
        "pxr": lambda: pxr_alone(out, scene, recorder.frames, normals),
        "writer": lambda: writer_alone(out, scene, recorder.frames, provenance),
        "child_writer": lambda: writer_alone(out, scene, recorder.frames, provenance, child=True),
        "process_writer": lambda: writer_alone(out, scene, recorder.frames, provenance, process=True),
    }

    def startup() -> None:
        writer = WriterProcess(out, scene, frames=scene.frames, provenance=provenance)
        writer.close()

    variants["startup"] = startup
    times: dict[str, list[float]] = {name: [] for name in variants}
    sizes = {}
    for round_ in range(args.repeats):
        names = list(variants)
        names = names[round_ % len(names):] + names[:round_ % len(names)]
        for name in names:
            remove()
            t = time.perf_counter()
            variants[name]()
            times[name].append(time.perf_counter() - t)
            if os.path.exists(out):
                sizes[name] = os.path.getsize(out)
            print(f"round {round_ + 1}: {name:8s} {times[name][-1]:.3f} s", file=sys.stderr, flush=True)
    remove()
    medians = {name: statistics.median(t) for name, t in times.items()}
    report = {
        "tool": "tools/bake_overlap_bench.py", "vertices": scene.vertex_count, "frames": args.frames,
        "device": str(wp.get_device(device)), "normals": scene.meshes[0].has_normals, "velocities": args.velocities,
        "repeats": args.repeats, "median_s": medians, "all_s": times, "output_bytes": sizes,
        "serial_over_process": medians["serial"] / medians["process"],
        "serial_over_pxr": medians["serial"] / medians["pxr"],
        "process_over_pxr": medians["process"] / medians["pxr"],
        "child_writer_over_pxr": medians["child_writer"] / medians["pxr"],
        "process_writer_over_pxr": medians["process_writer"] / medians["pxr"],
        "over_pxr_by_round": {name: [a / b for a, b in zip(t, times["pxr"])] for name, t in times.items()
                              if name != "pxr"},
        "ideal_s": max(medians["simulate"], medians["child_writer"]),
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "gpu": wp.get_device("cuda:0").name if wp.is_cuda_available() else None},
        "versions": {"warp": wp.config.version, "numpy": np.__version__, "warp-kelvin": wk.__version__},
    }
    print(json.dumps(report, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
