"""``warp-kelvin bench``: the field, displacement, dynamic, closed-form, bake, family, mixed and
long-shot workloads, every available backend in one run.

Backends: ``numpy`` (float64, vectorized over vertices, a loop over brushes: what a user writes
instead), ``libigl`` (``igl.kelvinlets``: a real peer; its own integrator and calibration, so it is
timed, not compared for values), ``warp-cpu`` (one thread), ``warp-cpu-threads`` (disjoint vertex
slices launched from Python threads) and ``warp-cuda``. Medians of repeated runs after a warm-up,
with the kernel cache warm.
"""

import dataclasses
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import warp as wp

from warp_kelvin.kernels import launch_evaluate, launch_evaluate_dynamic, launch_evaluate_grabs

from ..brushes import DynamicAffine, DynamicGrab, KelvinletGrab
from ..host import proc_kilobytes
from ..material import Material
from ..sim.model import BrushModel
from ..sim.packing import PRECISIONS, grabs_to_device, pack, to_device
from ..sim.simulator import Simulator
from . import bench_families
from .machine import cpu_name

if TYPE_CHECKING:
    from ..scene.scene import Scene

MATERIAL = Material(shear_modulus=1.0, poisson_ratio=0.45)
H = 1.0 / 96.0
RADIUS = 0.1
GRAPH_STEPS = 10  # CUDA timings: per call of this many replayed as one CUDA graph
# CUDA field and dynamic steps: frames launched back to back per timing, up to PIPELINED_FRAMES
# and as many as fill PIPELINED_SECONDS
PIPELINED_FRAMES, PIPELINED_SECONDS = 10, 0.05

BACKENDS = ("numpy", "libigl", "warp-cpu", "warp-cpu-threads", "warp-cuda")
WORKLOADS = ("field", "displacement", "dynamic", "closed-form", "bake", "family", "mixed", "long-shot")
FULL = {
    "field": {"numpy": [(100_000, 16), (1_000_000, 16)], "libigl": [(100, 1), (1000, 1)],
              "warp-cpu": [(100_000, 16), (1_000_000, 16), (1_000_000, 64), (10_000_000, 1)],
              "warp-cpu-threads": [(1_000_000, 16), (1_000_000, 64), (10_000_000, 1)],
              "warp-cuda": [(1_000_000, 16), (16_000_000, 1), (16_000_000, 16), (16_000_000, 256)]},
    "displacement": {"warp-cpu": [(10_000_000, 1)], "warp-cuda": [(16_000_000, 1)]},
    "dynamic": {"warp-cpu": [(100_000, 16), (1_000_000, 16)], "warp-cpu-threads": [(1_000_000, 16)],
                "warp-cuda": [(1_000_000, 16), (16_000_000, 16)]},
    "closed-form": {"warp-cpu": [(100_000, 16), (6_000, 256)], "warp-cuda": [(1_000_000, 16), (1_000_000, 256)]},
}
QUICK = {
    "field": {"numpy": [(20_000, 4)], "libigl": [(100, 1)], "warp-cpu": [(20_000, 4)],
              "warp-cpu-threads": [(20_000, 4)], "warp-cuda": [(20_000, 4)]},
    "displacement": {"warp-cpu": [(20_000, 1)], "warp-cuda": [(20_000, 1)]},
    "dynamic": {"warp-cpu": [(20_000, 4)], "warp-cpu-threads": [(20_000, 4)], "warp-cuda": [(20_000, 4)]},
    "closed-form": {"warp-cpu": [(5_000, 16)], "warp-cuda": [(20_000, 16)]},
}


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up (compiles or loads the kernels)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _graph_median(one: Callable[[], object], device: "str | wp.Device", repeats: int) -> float:
    """Median seconds of ``one()`` (CUDA work, no host syncs) as one of GRAPH_STEPS calls captured
    once and replayed as a CUDA graph."""
    one()  # loads the modules before the capture
    with wp.ScopedCapture(device=device, force_module_load=False) as capture:
        for _ in range(GRAPH_STEPS):
            one()

    def run() -> None:
        wp.capture_launch(capture.graph)
        wp.synchronize_device(device)

    return _median_time(run, repeats) / GRAPH_STEPS


def _problem(n: int, b: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.random((n, 3)), rng.random((b, 3)), rng.normal(size=(b, 3))


# -- the NumPy baseline, written as a user would -------------------------------------------------------


def numpy_field(x: np.ndarray, centers: np.ndarray, forces: np.ndarray, eps: float, a: float, b: float) -> np.ndarray:
    """Σ of regularized grabs at x (N, 3), float64."""
    u = np.zeros_like(x)
    for c, f in zip(centers, forces):
        r = x - c
        re2 = np.einsum("ij,ij->i", r, r) + eps * eps
        re = np.sqrt(re2)
        A = (a - b) / re + 0.5 * a * eps * eps / (re * re2)
        B = b / (re * re2)
        u += A[:, None] * f + (B * (r @ f))[:, None] * r
    return u


def numpy_rk4_step(x: np.ndarray, centers: np.ndarray, forces: np.ndarray, eps: float, a: float, b: float,
                   h: float) -> np.ndarray:
    k1 = numpy_field(x, centers, forces, eps, a, b)
    k2 = numpy_field(x + 0.5 * h * k1, centers, forces, eps, a, b)
    k3 = numpy_field(x + 0.5 * h * k2, centers, forces, eps, a, b)
    k4 = numpy_field(x + h * k3, centers, forces, eps, a, b)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


LIBIGL_TIMEOUT_S = 60


def _igl_median(n: int, b: int, repeats: int, *, timeout: float) -> float | None:
    """Median seconds of igl.kelvinlets over b brushes, in a subprocess (it can stall; see README)."""
    code = f"""
import statistics, time, numpy as np, igl
from warp_kelvin.apps.bench import _problem, RADIUS
x, centers, forces = _problem({n}, {b})
zero = np.zeros((3, 3))
def run():
    v = x
    for c, f in zip(centers, forces):
        v = igl.kelvinlets(v, c, f, zero, RADIUS, 1.0, igl.BrushType.GRAB)
run()
times = []
for _ in range({repeats}):
    t0 = time.perf_counter(); run(); times.append(time.perf_counter() - t0)
print(statistics.median(times))
"""
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, check=True)
    except (subprocess.TimeoutExpired, subprocess.CalledProcessError):
        return None
    return float(out.stdout.strip().splitlines()[-1])


# -- workloads -------------------------------------------------------------------------------------------


def _field_brushes(centers: np.ndarray, forces: np.ndarray) -> list[KelvinletGrab]:
    return [KelvinletGrab(center=tuple(c), radius=RADIUS, force=tuple(f)) for c, f in zip(centers, forces)]


def _dynamic_brushes(centers: np.ndarray, forces: np.ndarray) -> list[DynamicGrab | DynamicAffine]:
    out: list[DynamicGrab | DynamicAffine] = []
    for i, (c, f) in enumerate(zip(centers, forces)):
        if i % 2 == 0:
            out.append(DynamicGrab(center=tuple(c), radius=RADIUS, force=tuple(f)))
        else:
            out.append(DynamicAffine(center=tuple(c), radius=RADIUS, force_matrix=np.outer(f, f).tolist()))
    return out


def _warp_step(brushes: list[Any], x: np.ndarray, *, device: str, precision: str, threads: int,
               t: float) -> tuple[Callable[[], None], Callable[[], np.ndarray]]:
    sim = Simulator(BrushModel(brushes, material=MATERIAL, vertex_count=len(x)), precision=precision, device=device,
                    threads=threads)
    a, b = sim.state(x), sim.state(x)

    def run() -> None:
        sim.step(a, b, t, H)
        wp.synchronize_device(sim.device)

    return run, lambda: b.numpy().reshape(-1, 3)



def _warp_graph_frame(brushes: list[Any], x: np.ndarray, *, precision: str, t: float,
                      graphs: bool = True) -> tuple[Callable[..., None], Callable[[], np.ndarray]]:
    """(run, read): ``run(frames=1)`` advances that many frames of GRAPH_STEPS substeps through
    ``Simulator.advance`` on CUDA, launched back to back, then synchronizes (frames replay as CUDA
    graphs once captured; ``graphs=False`` launches every substep from Python)."""
    sim = Simulator(BrushModel(brushes, material=MATERIAL, vertex_count=len(x)), precision=precision,
                    device="cuda:0", graphs=graphs)
    a, b = sim.state(x), sim.state(x)
    result: dict[str, wp.array] = {}

    def run(frames: int = 1) -> None:
        for _ in range(frames):
            result["state"], _ = sim.advance(a, b, t, t + GRAPH_STEPS * H, steps=GRAPH_STEPS)
        wp.synchronize_device(sim.device)

    return run, lambda: result["state"].numpy().reshape(-1, 3)


def run_displacement(backend: str, n: int, b: int, *, precision: str = "float32", repeats: int = 5) -> dict[str, Any]:
    """One pass of the summed displacement of b plain grabs over n points (the kernel behind
    ``wk.displacement``; one evaluation per vertex and brush), device arrays in and out. On CUDA,
    timed per pass of GRAPH_STEPS passes replayed as a CUDA graph."""
    device = wp.get_device("cuda:0" if backend == "warp-cuda" else "cpu")
    x, centers, forces = _problem(n, b)
    vec, dtype = PRECISIONS[precision].vec3, PRECISIONS[precision].numpy
    packed = [r for brush in _field_brushes(centers, forces) for r in pack(brush, MATERIAL, time=0.0, velocity=False)]
    grabs = grabs_to_device(packed, precision=precision, device=device)
    points = wp.array(x.astype(dtype), dtype=vec, device=device)
    out = wp.zeros_like(points)

    def one() -> None:
        launch_evaluate_grabs(grabs, 0.0, points, out, device=device)

    if device.is_cuda:
        median = _graph_median(one, device, repeats)
    else:
        def run() -> None:
            one()
            wp.synchronize_device(device)

        median = _median_time(run, repeats)
    vec_bytes = 12 if precision == "float32" else 24
    return {"workload": "displacement", "backend": backend, "vertices": n, "brushes": b, "precision": precision,
            "threads": 1, "device": device.name if device.is_cuda else cpu_name(), "median_s": median,
            "evals_per_s": n * b / median, "bytes_per_s": 2 * vec_bytes * n / median}


CLOSED_FORM_TIME = 2.0  # evaluation time of the closed-form workload; onsets are spread over [0, 2)


def _closed_form_records(centers: np.ndarray, forces: np.ndarray, *, seed: int = 0) -> list[Any]:
    """Impulse load terms (pulses: grabs and affines, half each) with onsets spread over
    [0, CLOSED_FORM_TIME): at that time their ages run from 0 to 2 s, so the series (r < 0.15·S) covers
    a small ball around a young impulse and much of the unit cube around an old one, as in a shot of
    many ringing impulses (scenes/bunny_hop.toml)."""
    starts = np.random.default_rng(seed).uniform(0.0, CLOSED_FORM_TIME, len(centers))
    packed: list[Any] = []
    for brush, start in zip(_dynamic_brushes(centers, forces), starts):
        brush = dataclasses.replace(brush, profile="impulse", start=float(start))
        packed += pack(brush, MATERIAL, time=brush.start, velocity=False)
    return packed


def _interleaved_medians(fns: Sequence[Callable[[], object]], repeats: int) -> list[list[float]]:
    """Seconds of each of ``fns`` over ``repeats`` rounds, the functions taking turns in each round
    (after one warm-up call each), so that both see the same load on a shared machine."""
    for fn in fns:
        fn()
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, times):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
    return times


def run_closed_form(backend: str, n: int, b: int, *, precision: str = "float32",
                    repeats: int = 5) -> list[dict[str, Any]]:
    """One evaluation of b dynamic impulse records at n points at CLOSED_FORM_TIME, as the closed-form
    dynamics evaluate a frame: the general kernel (``launch_evaluate``) and the dynamic-records kernel
    (``launch_evaluate_dynamic``) timed in turns in one run; one result each."""
    if backend == "warp-cuda" and not wp.is_cuda_available():
        return []
    device = wp.get_device("cuda:0" if backend == "warp-cuda" else "cpu")
    x, centers, forces = _problem(n, b)
    p_types = PRECISIONS[precision]
    records = to_device(_closed_form_records(centers, forces), precision=precision, device=device)
    targets = wp.ones((records.shape[0], 1), dtype=wp.uint8, device=device)
    mesh_index = wp.zeros(n, dtype=wp.int32, device=device)
    points = wp.array(x.astype(p_types.numpy), dtype=p_types.vec3, device=device)
    outs = [wp.zeros_like(points), wp.zeros_like(points)]
    tau = p_types.scalar(CLOSED_FORM_TIME)
    kernels = (("general", launch_evaluate), ("dynamic-records", launch_evaluate_dynamic))

    def timed(launch: Callable[..., None], out: wp.array) -> Callable[[], None]:
        def one() -> None:
            launch(records, targets, mesh_index, tau, points, out, device=device)
            wp.synchronize_device(device)
        return one

    times = _interleaved_medians([timed(launch, out) for (_, launch), out in zip(kernels, outs)], repeats)
    general, fast = (o.numpy().astype(np.float64) for o in outs)
    difference = float(np.linalg.norm(fast - general, axis=1).max() / np.linalg.norm(general, axis=1).max())
    ratios = [g / f for g, f in zip(*times)]
    results = []
    for (name, _), ts in zip(kernels, times):
        median = statistics.median(ts)
        r: dict[str, Any] = {"workload": "closed-form", "backend": backend, "kernel": name, "vertices": n,
                             "brushes": b, "precision": precision, "threads": 1,
                             "device": device.name if device.is_cuda else cpu_name(),
                             "median_s": median, "min_s": min(ts), "max_s": max(ts), "evals_per_s": n * b / median}
        if name == "dynamic-records":
            r.update(speedup=statistics.median(times[0]) / median, speedup_min=min(ratios),
                     speedup_max=max(ratios), max_relative_difference=difference)
        results.append(r)
    return results


def unavailable(backend: str) -> str | None:
    """Why ``backend`` cannot run here, or None: warp-cuda needs a CUDA device, libigl its package."""
    if backend == "warp-cuda" and not wp.is_cuda_available():
        return "warp-cuda needs a CUDA device (and its driver)"
    if backend == "libigl":
        import importlib.util

        if importlib.util.find_spec("igl") is None:
            return "libigl needs the libigl package (pip install libigl)"
    return None


def run_workload(workload: str, backend: str, n: int, b: int, *, precision: str = "float32",
                 repeats: int = 5) -> dict[str, Any] | None:
    """One (workload, backend, size) measurement -> result dict (None when the backend is absent)."""
    if backend == "warp-cuda" and not wp.is_cuda_available():
        return None
    if workload == "displacement":
        return run_displacement(backend, n, b, precision=precision, repeats=repeats)
    x, centers, forces = _problem(n, b)
    result: dict[str, Any] = {"workload": workload, "backend": backend, "vertices": n, "brushes": b,
                              "precision": precision}
    if backend == "numpy":
        result["precision"] = "float64"
        median = _median_time(lambda: numpy_rk4_step(x, centers, forces, RADIUS, MATERIAL.a, MATERIAL.b, H), repeats)
    elif backend == "libigl":
        try:
            import igl  # noqa: F401
        except ImportError:
            return None
        result["precision"] = "float64"
        result["note"] = "igl.kelvinlets per brush (its own integrator and calibration)"
        igl_median = _igl_median(n, b, repeats, timeout=LIBIGL_TIMEOUT_S)
        if igl_median is None:
            result.update(median_s=None, evals_per_s=None,
                          note=f"igl.kelvinlets did not return within {LIBIGL_TIMEOUT_S} s")
            return result
        median = igl_median
    else:
        device = "cuda:0" if backend == "warp-cuda" else "cpu"
        if backend == "warp-cuda" and not wp.is_cuda_available():
            return None
        threads = (os.cpu_count() or 1) if backend == "warp-cpu-threads" else 1  # cpu_count() may be None
        brushes = (_field_brushes if workload == "field" else _dynamic_brushes)(centers, forces)
        t = 0.0 if workload == "field" else 0.5
        run, read = _warp_step(brushes, x, device=device, precision=precision, threads=threads, t=t)
        median = _median_time(run, repeats)
        if backend == "warp-cuda":
            # The step above is launched from Python (and synchronized) one at a time; a baked
            # frame runs its substeps as a CUDA graph. Report that per-step time as the result.
            frame, _ = _warp_graph_frame(brushes, x, precision=precision, t=t)
            frame()  # the first frame launches eagerly, the second is captured
            result["python_launch_median_s"] = median
            # Frame by frame, each synchronized (the host's Python time per frame adds to the
            # GPU's), and frames launched back to back (the host prepares the next frame while
            # the GPU runs this one: the steady state of a simulation). The result is the latter.
            synced = _median_time(frame, repeats)
            frames = min(PIPELINED_FRAMES, max(2, math.ceil(PIPELINED_SECONDS / synced)))
            result["synced_frame_median_s"] = synced / GRAPH_STEPS
            median = _median_time(lambda: frame(frames), repeats) / (frames * GRAPH_STEPS)
            result["timing"] = (f"per step of {frames} frames launched back to back, each frame "
                                f"{GRAPH_STEPS} steps replayed as a CUDA graph")
            # Bitwise check on fresh states: three frames (eager, captured, replayed) against three
            # frames launched step by step.
            results = []
            for graphs in (True, False):
                check, read_check = _warp_graph_frame(brushes, x, precision=precision, t=t, graphs=graphs)
                for _ in range(3):
                    check()
                results.append(read_check())
            result["graph_bitwise_identical"] = bool(np.array_equal(results[0], results[1]))
        result["threads"] = threads
        result["device"] = str(wp.get_device(device).name) if backend == "warp-cuda" else cpu_name()
        if backend == "warp-cpu-threads":
            single, read_single = _warp_step(brushes, x, device="cpu", precision=precision, threads=1, t=t)
            single()
            run()
            result["bitwise_identical"] = bool(np.array_equal(read(), read_single()))
    result["median_s"] = median
    result["evals_per_s"] = 4.0 * n * b / median  # four field evaluations per RK4 step
    if backend.startswith("warp"):
        # An RK4 step reads and writes the points once (the general kernel of the dynamic
        # workload also reads the mesh index); brush records stay in cache.
        vec_bytes = 12 if precision == "float32" else 24
        result["bytes_per_s"] = n * (2 * vec_bytes + (4 if workload == "dynamic" else 0)) / median
    return result


def copy_bandwidth(n: int = 16_000_000, *, device: str = "cuda:0", repeats: int = 10) -> dict[str, Any]:
    """Device-to-device copy of n vec3f: (read + write) bytes per second, timed like the CUDA
    field steps (GRAPH_STEPS copies replayed as a CUDA graph, per copy)."""
    src = wp.zeros(n, dtype=wp.vec3f, device=device)
    dst = wp.zeros(n, dtype=wp.vec3f, device=device)
    median = _graph_median(lambda: wp.copy(dst, src), device, repeats)
    return {"workload": "copy", "backend": "warp-cuda", "vertices": n, "median_s": median,
            "bytes_per_s": 2 * 12 * n / median, "timing": f"per copy of {GRAPH_STEPS} replayed as a CUDA graph"}


# -- bake ----------------------------------------------------------------------------------------------


def _dense_showcase(vertex_target: int, frames: int, workdir: str) -> "Scene":
    """The showcase scene on the bunny subdivided to about ``vertex_target`` vertices (midpoint
    subdivision keeps the original vertices first, so the showcase's anchors stay valid)."""
    import tomllib

    import trimesh

    from ..scene.meshes import resolve_path
    from ..scene.scene import Scene
    from .cli import showcase_path

    data = tomllib.loads(showcase_path().read_text())
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(resolve_path(data["mesh"][0]["path"], ".")))
    usd_mesh = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
    v = np.asarray(usd_mesh.GetPointsAttr().Get(), np.float64)
    f = np.asarray(usd_mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
    while len(v) < 0.9 * vertex_target:
        v, f = trimesh.remesh.subdivide(v, f)
    path = os.path.join(workdir, f"bunny_{len(v)}.ply")
    trimesh.Trimesh(v, f, process=False).export(path)
    data["mesh"][0] = {"name": "bunny", "path": path}
    data["scene"]["frame_end"] = data["scene"]["frame_start"] + frames - 1
    return Scene.from_dict(data, base_dir=workdir)


def _peak_rss_bytes() -> int:
    """This process's peak resident memory. VmHWM, not getrusage: Linux carries ru_maxrss across
    fork and exec, so a child of a large parent would report the parent's size."""
    import resource

    peak = proc_kilobytes("/proc/self/status", "VmHWM")
    return peak if peak is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def bake_child(vertex_target: int, frames: int) -> None:
    """Run in a fresh process: bake, and print timings and the peak resident memory as JSON."""
    import tempfile

    from ..io.bake import bake

    with tempfile.TemporaryDirectory() as workdir:
        scene = _dense_showcase(vertex_target, frames, workdir)
        timings: dict[str, float] = {}
        summary = bake(scene, os.path.join(workdir, "out.usdc"), timings=timings)
        size = os.path.getsize(os.path.join(workdir, "out.usdc"))
    peak = _peak_rss_bytes()
    total = summary["seconds"]
    print(json.dumps({"workload": "bake", "backend": "warp-cpu", "vertices": scene.vertex_count,
                      "frames": frames, "median_s": total, "kernel_share": timings["kernels"] / total,
                      "usd_share": timings["usd"] / total,
                      "python_share": max(0.0, 1 - (timings["kernels"] + timings["usd"]) / total),
                      "peak_rss_bytes": peak, "output_bytes": size}))


def run_bake(vertex_target: int, frames: int) -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-m", "warp_kelvin", "bench", "--bake-child", str(vertex_target),
                          str(frames)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


# -- driver ----------------------------------------------------------------------------------------------


def machine_info() -> dict[str, Any]:
    info: dict[str, Any] = {"platform": platform.platform(), "processor": cpu_name(),
            "cpu_count": os.cpu_count(), "python": platform.python_version()}
    if wp.is_cuda_available():
        info["gpu"] = wp.get_device("cuda:0").name
    return info


def versions() -> dict[str, str]:
    from ..version import __version__

    out = {"warp-kelvin": __version__, "warp": wp.config.version, "numpy": np.__version__}
    try:
        from importlib.metadata import version

        import igl  # noqa: F401

        out["libigl"] = version("libigl")
    except Exception:  # libigl is optional
        pass
    return out


# Console table: one header with units, then one aligned row per measurement.
COLUMNS = (("workload", 12, "<"), ("backend", 17, "<"), ("precision", 9, "<"), ("threads", 7, ">"),
           ("vertices", 11, ">"), ("brushes", 7, ">"), ("median (ms)", 12, ">"), ("G evals/s", 10, ">"))
LEGEND = ("median (ms): one RK4 step (field, dynamic) or one evaluation pass (displacement, closed-form), "
          "after a warm-up",
          "G evals/s: 10⁹ brush evaluations per second (vertices × brushes, × 4 per RK4 step)",
          "closed-form: dynamic impulse records at one time, general kernel and dynamic-records kernel in turns",
          "family: one RK4 step per family (a bi/tri-scale brush counts one evaluation per scale), families in "
          "turns, × grab: the ratio to the plain grab of the same backend and round",
          "mixed: one RK4 step of the showcase's mix of families; long-shot: the last frame of many impulses "
          "and steps (500 over 2,400 frames; --quick: 16 over 240), every load against those still ringing")


def table_row(*cells: object) -> str:
    """One aligned console row of the COLUMNS (then any note)."""
    text = " ".join(f"{str(c):{align}{width}}" for c, (_, width, align) in zip(cells, COLUMNS))
    return (text + ("  " + " ".join(map(str, cells[len(COLUMNS):])) if len(cells) > len(COLUMNS) else "")).rstrip()


def table_header() -> list[str]:
    return [table_row(*(name for name, _, _ in COLUMNS)), "-" * len(table_row(*(name for name, _, _ in COLUMNS)))]


def _family_rows(*, quick: bool, backends: Sequence[str] | None, repeats: int,
                 out: Callable[[str], object]) -> list[dict[str, Any]]:
    size = "quick" if quick else "full"
    rounds = 2 if quick else 3
    rows: list[dict[str, Any]] = []
    for backend in bench_families.BACKENDS:
        if backends and backend not in backends:
            continue
        n, b = (bench_families.CUDA_FAMILY_SIZE if backend == "warp-cuda" else bench_families.FAMILY_SIZE)[size]
        # NumPy: one step per family and round (seconds each at the full size)
        reps = 1 if backend == "numpy" else repeats
        for r in bench_families.run_family(backend, n, b, rounds=rounds, repeats=reps):
            rows.append(r)
            note = r["family"] + (f": {r['vs_grab']:.3f}× grab ({r['vs_grab_min']:.3f}–{r['vs_grab_max']:.3f}; "
                                  f"CPU time {r['vs_grab_cpu_min']:.3f}–{r['vs_grab_cpu_max']:.3f})"
                                  if "vs_grab" in r else "")
            out(table_row("family", backend, r["precision"], r["threads"], f"{n:,}", b, f"{r['median_s'] * 1e3:.3f}",
                          f"{r['evals_per_s'] / 1e9:.3f}", note))
    return rows


def _mixed_rows(*, quick: bool, backends: Sequence[str] | None, repeats: int,
                out: Callable[[str], object]) -> list[dict[str, Any]]:
    n = bench_families.MIXED_VERTICES["quick" if quick else "full"]
    chosen = [b for b in bench_families.BACKENDS if not backends or b in backends]
    rows = bench_families.run_mixed(chosen, n, repeats=repeats)
    for r in rows:
        note = ", ".join(f"{k} ×{v}" for k, v in r["mix"].items()) if r["backend"] == "numpy" else \
            (f"{r['vs_numpy']:.1f}× NumPy, " if "vs_numpy" in r else "") + \
            (f"max difference {r['max_relative_difference']:.1e}" if "max_relative_difference" in r else "")
        out(table_row("mixed", r["backend"], r["precision"], r["threads"], f"{n:,}", r["brushes"],
                      f"{r['median_s'] * 1e3:.3f}", f"{r['evals_per_s'] / 1e9:.3f}", note.rstrip(", ")))
    return rows


def _long_shot_rows(*, quick: bool, backends: Sequence[str] | None, repeats: int,
                    out: Callable[[str], object]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for backend, (n, impulses, frames) in bench_families.LONG_SHOT["quick" if quick else "full"].items():
        if backends and backend not in backends:
            continue
        for r in bench_families.run_long_shot(backend, n, impulses, frames, repeats=repeats):
            rows.append(r)
            what = "a closed-form frame" if r["evaluation"] == "closed-form" else "an advected RK4 step"
            note = (f"{r['evaluation']}, {r['variant']}: {what} at t = {r['time_s']:.1f} s, {r['brushes']} of "
                    f"{impulses} impulses and steps ({r['ringing']} ringing"
                    + (f", {r['summed_terms']} summed" if "summed_terms" in r else "")
                    + (f", {r['snapshots']} snapshots held, {r['folded_pushes']} pushes folded"
                       if "snapshots" in r else "") + ")"
                    + (f", {r['vs_ringing']:.2f}× the ringing-only time" if "vs_ringing" in r else "")
                    + f", peak RSS {r['peak_rss_bytes'] / 2**20:.0f} MiB"
                    + (f", device {r['peak_device_bytes'] / 2**20:.0f} MiB" if "peak_device_bytes" in r else ""))
            out(table_row("long-shot", backend, r["precision"], r["threads"], f"{n:,}", r["brushes"],
                          f"{r['median_s'] * 1e3:.3f}", "-", note))
    return rows


FAMILY_WORKLOADS = {"family": _family_rows, "mixed": _mixed_rows, "long-shot": _long_shot_rows}


def run(*, quick: bool = False, workloads: Sequence[str] = WORKLOADS, backends: Sequence[str] | None = None,
        out: Callable[[str], object] = print) -> dict[str, Any]:
    """Run the benchmarks, printing a table; returns the JSON-ready report."""
    plan = QUICK if quick else FULL
    repeats = 3 if quick else 5
    results: list[dict[str, Any]] = []
    r: dict[str, Any] | None
    for line in LEGEND + tuple(table_header()):
        out(line)
    for workload in workloads:
        if workload == "bake":
            sizes = [(20_000, 24)] if quick else [(100_000, 240), (100_000, 960), (1_000_000, 240)]
            run_bake(1_000, 2)  # fills the kernel cache: no child's peak memory includes a compile
            for n, frames in sizes:
                r = run_bake(n, frames)
                results.append(r)
                out(table_row("bake", "warp-cpu", r.get("precision", "float32"), 1, f"{r['vertices']:,}", "-",
                              f"{r['median_s'] * 1e3:,.0f}", "-",
                              f"{frames} frames in {r['median_s']:.2f} s (kernels {r['kernel_share']:.0%}, "
                              f"USD {r['usd_share']:.0%}, Python {r['python_share']:.0%}), "
                              f"peak RSS {r['peak_rss_bytes'] / 2**20:.0f} MiB"))
            continue
        if workload in FAMILY_WORKLOADS:
            for r in FAMILY_WORKLOADS[workload](quick=quick, backends=backends, repeats=repeats, out=out):
                results.append(r)
            continue
        if workload == "closed-form":
            for backend, sizes in plan[workload].items():
                if backends and backend not in backends:
                    continue
                for n, b in sizes:
                    for r in run_closed_form(backend, n, b, repeats=repeats):
                        results.append(r)
                        note = r["kernel"] + (f": {r['speedup']:.2f}× the general kernel "
                                              f"({r['speedup_min']:.2f}–{r['speedup_max']:.2f}), relative "
                                              f"difference {r['max_relative_difference']:.1e}"
                                              if "speedup" in r else "")
                        out(table_row(workload, backend, r["precision"], 1, f"{n:,}", b,
                                      f"{r['median_s'] * 1e3:.3f}", f"{r['evals_per_s'] / 1e9:.3f}", note))
            continue
        if workload == "field" and wp.is_cuda_available() and (not backends or "warp-cuda" in backends):
            r = copy_bandwidth(16_000_000 if not quick else 1_000_000)
            results.append(r)
            out(table_row("copy", "warp-cuda", "float32", "-", f"{r['vertices']:,}", "-", "-", "-",
                          f"{r['bytes_per_s'] / 1e9:.1f} GB/s device-to-device copy"))
        for backend, sizes in plan[workload].items():
            if backends and backend not in backends:
                continue
            for n, b in sizes:
                precisions = ["float32", "float64"] if backend == "warp-cpu" and workload == "field" else ["float32"]
                for precision in precisions:
                    r = run_workload(workload, backend, n, b, precision=precision, repeats=repeats)
                    if r is None:
                        continue
                    results.append(r)
                    cells = (workload, backend, r["precision"], r.get("threads", 1), f"{n:,}", b)
                    if r["median_s"] is None:
                        out(table_row(*cells, "-", "-", r["note"]))
                        continue
                    out(table_row(*cells, f"{r['median_s'] * 1e3:.3f}", f"{r['evals_per_s'] / 1e9:.3f}"))
    return {"machine": machine_info(), "versions": versions(), "results": results}
