"""``warp-kelvin bench`` workloads over the brush families: ``family`` (every family, one RK4 step,
beside the plain grab), ``mixed`` (the showcase's mix of families at 1M vertices) and
``long-shot`` (500 dynamic impulses over 2,400 frames: the last frame's step with every impulse
against the impulses still ringing then, and peak memory).

Every backend goes through the public ``Simulator``/``BrushModel``/``brush_from_dict`` API; the
``numpy`` backend is ``bench_numpy`` (float64, written from the formulas, no kernels).
"""

import json
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
import warp as wp

from ..brushes import brush_from_dict
from ..material import Material
from ..sim.model import BrushModel
from ..sim.simulator import Simulator
from . import bench_numpy
from .machine import cpu_name

MATERIAL = Material(shear_modulus=1.0, poisson_ratio=0.45)
H = 1.0 / 96.0  # one substep of a 24 fps frame in 4
STEP_TIME = 0.1  # the family and mixed steps run from t = 0.1 (every static brush acts over [0, 1))
BACKENDS = ("numpy", "warp-cpu", "warp-cpu-threads", "warp-cuda")

_GRADIENT = [[0.0, 0.1, 0.05], [-0.1, 0.05, 0.0], [0.02, 0.0, -0.08]]
_DRAG = [0.05, 0.0, 0.0]
# family -> (brush table without its centre, evaluations per vertex, brush and RK4 stage: its scale count)
FAMILIES: dict[str, tuple[dict[str, Any], int]] = {
    "grab": ({"type": "kelvinlet.grab", "displacement": _DRAG, "radius": 0.2}, 1),
    "grab-bi": ({"type": "kelvinlet.grab", "displacement": _DRAG, "radius": 0.2, "scales": 2}, 2),
    "grab-tri": ({"type": "kelvinlet.grab", "displacement": _DRAG, "radius": 0.2, "scales": 3}, 3),
    "twist": ({"type": "kelvinlet.twist", "axis": [0, 1, 0], "angle": 0.5, "radius": 0.2}, 1),
    "twist-tri": ({"type": "kelvinlet.twist", "axis": [0, 1, 0], "angle": 0.5, "radius": 0.2, "scales": 3}, 3),
    "scale": ({"type": "kelvinlet.scale", "factor": 0.2, "radius": 0.2}, 1),
    "pinch": ({"type": "kelvinlet.pinch", "matrix": [[0.1, 0, 0], [0, -0.1, 0], [0, 0, 0]], "radius": 0.2}, 1),
    "affine": ({"type": "kelvinlet.affine", "gradient": _GRADIENT, "radius": 0.2}, 1),
    "sharp-laplacian": ({"type": "kelvinlet.grab", "displacement": _DRAG, "radius": 0.2, "kernel": "laplacian"}, 1),
    "sharp-bilaplacian": ({"type": "kelvinlet.grab", "displacement": _DRAG, "radius": 0.2,
                           "kernel": "bilaplacian"}, 1),
    "sharp-cusp": ({"type": "kelvinlet.grab", "displacement": _DRAG, "radius": 0.2, "kernel": "cusp"}, 1),
    "sharp-cusp-bilaplacian": ({"type": "kelvinlet.grab", "displacement": _DRAG, "radius": 0.2,
                                "kernel": "cusp-bilaplacian"}, 1),
    "classic-grab": ({"type": "classic.grab", "displacement": _DRAG, "radius": 0.4}, 1),
    "classic-twist": ({"type": "classic.twist", "axis": [0, 1, 0], "angle": 0.5, "radius": 0.4}, 1),
    "field-translate": ({"type": "field.translate", "displacement": _DRAG, "inner_radius": 0.1,
                         "outer_radius": 0.4}, 1),
    "field-rotate": ({"type": "field.rotate", "axis": [0, 1, 0], "angle": 0.5, "inner_radius": 0.1,
                      "outer_radius": 0.4}, 1),
    "dynamic-grab": ({"type": "dynamic.grab", "displacement": _DRAG, "radius": 0.2, "profile": "step",
                      "evaluation": "advected"}, 1),
    "dynamic-affine": ({"type": "dynamic.affine", "gradient": _GRADIENT, "radius": 0.2, "profile": "step",
                        "evaluation": "advected"}, 1),
}

FAMILY_SIZE = {"full": (200_000, 16), "quick": (2_000, 2)}
# on CUDA (the GPU size): 1M vertices × 16 brushes, timed over frames as a simulation runs
CUDA_FAMILY_SIZE = {"full": (1_000_000, 16), "quick": (20_000, 4)}
# 10 frames, as the field workload times them: with fewer, the host's preparation of the first frame
# (before the GPU has work) weighs more than it does in a simulation of many frames
CUDA_FRAMES, CUDA_STEPS = 10, 10
CUDA_TIMING = (f"per RK4 step of {CUDA_FRAMES} frames of {CUDA_STEPS} steps launched back to back, each frame one "
               "CUDA graph, synchronized after the last")
MIXED_VERTICES = {"full": 1_000_000, "quick": 20_000}
# long shot: backend -> (vertices, impulses, frames); fewer vertices on the CPU, where an advected
# step over 500 impulses takes tens of seconds
LONG_SHOT = {"full": {"warp-cpu": (10_000, 500, 2_400), "warp-cuda": (1_000_000, 500, 2_400)},
             "quick": {"warp-cpu": (600, 16, 240), "warp-cuda": (20_000, 16, 240)}}
LONG_SHOT_BUDGET_S = 5.0  # timed repeats after the first call: as many as fit (at least one)
FPS = 24.0


def _device_of(backend: str) -> str:
    return "cuda:0" if backend == "warp-cuda" else "cpu"


def _threads(backend: str) -> int:
    return (os.cpu_count() or 1) if backend == "warp-cpu-threads" else 1


def available(backend: str) -> bool:
    return backend != "warp-cuda" or wp.is_cuda_available()


def family_points(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 3)) * 0.5


def family_brushes(name: str, count: int, seed: int = 1) -> list[Any]:
    """``count`` brushes of one family, centres N(0, 0.3²) per axis; static ones act over [0, 1)."""
    table, _ = FAMILIES[name]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        extra: dict[str, Any] = {"center": [float(c) for c in rng.normal(size=3) * 0.3]}
        if not table["type"].startswith("dynamic."):
            extra["duration"] = 1.0
        out.append(brush_from_dict(table | extra))
    return out


class TimedRun(NamedTuple):
    """One backend's timed work (see ``_stepper``)."""

    run: Callable[[], None]
    read: Callable[[], np.ndarray]
    close: Callable[[], None]
    per_run: int  # RK4 steps per run
    reset: Callable[[], None]  # before each timed run, untimed: every frame's state back to x
    states: list[tuple[wp.array, wp.array]]  # each frame's state pair (none for NumPy)
    warmups: int  # runs before the timed ones (CUDA: one eager, one that captures the graphs)

    def warm_up(self) -> None:
        for _ in range(self.warmups):
            self.reset()
            self.run()


def _stepper(backend: str, brushes: list[Any], x: np.ndarray, *, precision: str, t: float = STEP_TIME) -> TimedRun:
    """(run, read one RK4 step from x as (N, 3) float64, close, RK4 steps per run, reset, the
    frames' state pairs, warm-up runs) on one backend.

    ``run`` takes one step from x, except on CUDA: there it advances CUDA_FRAMES frames of
    CUDA_STEPS steps, launched back to back, each frame replayed as one CUDA graph (as a simulation
    runs, so that the host's per-launch work overlaps the GPU's rather than being timed as if it
    were). Each frame advances a state pair of its own, which ``reset`` sets back to x: every run
    starts from the same positions, as a CPU step does, not from where the runs before it (the
    same time span, again and again) had pushed the vertices, which changes what a dynamic brush
    costs (how many blocks have a vertex inside a series radius). ``warm_up()`` before timing: on
    CUDA two runs, one to load and pack, one to capture the graphs."""
    if backend == "numpy":
        result: dict[str, np.ndarray] = {}

        def run_numpy() -> None:
            result["x"] = bench_numpy.rk4_step(brushes, MATERIAL, x, t, H)

        def read_numpy() -> np.ndarray:
            if "x" not in result:
                run_numpy()
            return result["x"]

        return TimedRun(run_numpy, read_numpy, lambda: None, 1, lambda: None, [], 1)
    sim = Simulator(BrushModel(brushes, material=MATERIAL, vertex_count=len(x)), precision=precision,
                    device=_device_of(backend), threads=_threads(backend))
    cuda = backend == "warp-cuda"
    rest = sim.state(x) if cuda else None
    pairs = [(sim.state(x), sim.state(x)) for _ in range(CUDA_FRAMES if cuda else 1)]

    def run() -> None:
        if cuda:
            for a, b in pairs:
                sim.advance(a, b, t, t + CUDA_STEPS * H, steps=CUDA_STEPS)
        else:
            sim.step(*pairs[0], t, H)
        wp.synchronize_device(sim.device)

    def reset() -> None:
        if rest is not None:
            for a, _ in pairs:
                wp.copy(a, rest)
            wp.synchronize_device(sim.device)

    def read() -> np.ndarray:
        fresh, out = sim.state(x), sim.state(x)
        sim.step(fresh, out, t, H)
        return out.numpy().reshape(-1, 3).astype(np.float64)

    return TimedRun(run, read, sim.close, CUDA_FRAMES * CUDA_STEPS if cuda else 1, reset, pairs, 2 if cuda else 1)


def _row_base(workload: str, backend: str, precision: str) -> dict[str, Any]:
    numpy = backend == "numpy"
    timing = "per call from Python" + ("" if numpy else ", synchronized")
    if backend == "warp-cuda" and workload in ("family", "mixed"):  # _stepper's CUDA frames
        timing = CUDA_TIMING
    return {"workload": workload, "backend": backend, "precision": "float64" if numpy else precision,
            "threads": _threads(backend),
            "device": wp.get_device("cuda:0").name if backend == "warp-cuda" else cpu_name(),
            "timing": timing}


# -- family -------------------------------------------------------------------------------------------


def run_family(backend: str, n: int, b: int, *, precision: str = "float32", rounds: int = 3,
               repeats: int = 5, families: Sequence[str] = tuple(FAMILIES)) -> list[dict[str, Any]]:
    """One RK4 step of n vertices × b brushes of each family on one backend: in each of ``rounds``
    rounds (after one warm-up step each), ``repeats`` steps of every family, the families taking
    turns within each repeat so that a change of load on a shared machine falls on all of them
    alike; a row per family with the median over rounds of its evaluations per second and of its
    ratio to the plain grab of the same round, by wall time and by process CPU time (``_cpu``: the
    time the process waits for a core does not count)."""
    if not available(backend):
        return []
    x = family_points(n)
    steps = {name: _stepper(backend, family_brushes(name, b), x, precision=precision) for name in families}
    for stepper in steps.values():
        stepper.warm_up()
    rates: dict[str, list[float]] = {name: [] for name in families}
    cpu_rates: dict[str, list[float]] = {name: [] for name in families}
    medians: dict[str, list[float]] = {name: [] for name in families}
    for _ in range(rounds):
        times: dict[str, list[float]] = {name: [] for name in families}
        cpu: dict[str, list[float]] = {name: [] for name in families}
        for _ in range(repeats):
            for name, stepper in steps.items():
                stepper.reset()
                t0, c0 = time.perf_counter(), time.process_time()
                stepper.run()
                times[name].append(time.perf_counter() - t0)
                cpu[name].append(time.process_time() - c0)
        for name in families:
            per_run = steps[name].per_run
            evaluations = 4.0 * n * b * FAMILIES[name][1]  # per RK4 step
            medians[name].append(statistics.median(times[name]) / per_run)
            rates[name].append(evaluations / medians[name][-1])
            cpu_rates[name].append(evaluations * per_run / statistics.median(cpu[name]))
    for stepper in steps.values():
        stepper.close()
    rows = []
    grab = rates.get("grab")
    for name in families:
        row = _row_base("family", backend, precision)
        row.update(family=name, brush_type=FAMILIES[name][0]["type"], scales=FAMILIES[name][1], vertices=n, brushes=b,
                   rounds=rounds, repeats=repeats, median_s=statistics.median(medians[name]),
                   evals_per_s=statistics.median(rates[name]), evals_per_s_min=min(rates[name]),
                   evals_per_s_max=max(rates[name]))
        if grab:
            ratios = [r / g for r, g in zip(rates[name], grab)]
            row.update(vs_grab=statistics.median(ratios), vs_grab_min=min(ratios), vs_grab_max=max(ratios))
            cpu_ratios = [r / g for r, g in zip(cpu_rates[name], cpu_rates["grab"])]
            row.update(vs_grab_cpu=statistics.median(cpu_ratios), vs_grab_cpu_min=min(cpu_ratios),
                       vs_grab_cpu_max=max(cpu_ratios))
        rows.append(row)
    return rows


# -- mixed ----------------------------------------------------------------------------------------------


def showcase_mix() -> list[dict[str, Any]]:
    """The showcase's brush tables, all acting over [0, 1) (anchors replaced by their vertex's
    position would need the bunny: a centre of the same region instead); names dropped."""
    import tomllib

    from .cli import showcase_path

    tables = []
    rng = np.random.default_rng(2)
    for table in tomllib.loads(showcase_path().read_text())["brush"]:
        table = {k: v for k, v in table.items() if k not in ("name", "anchor", "start")}
        if "path" not in table and "center" not in table:
            table["center"] = [float(c) for c in rng.normal(size=3) * 0.3]
        if "path" in table:  # knot times relative to start, the last one the duration: rescale to 1 s
            last = table["path"][-1][0]
            table["path"] = [[k[0] / last, *k[1:]] for k in table["path"]]
        table["duration"] = 1.0
        tables.append(table)
    return tables


def mix_summary(tables: Sequence[dict[str, Any]]) -> dict[str, int]:
    """'kelvinlet.grab ×2 scales' style family name -> count."""
    out: dict[str, int] = {}
    for t in tables:
        name = t["type"] + (f" ({t['scales']} scales)" if t.get("scales", 1) > 1 else "")
        out[name] = out.get(name, 0) + 1
    return out


def mixed_points(tables: Sequence[dict[str, Any]], n: int, seed: int = 0) -> np.ndarray:
    """n points around the brushes' centres (the box of the centres, grown by 0.3)."""
    centres = np.array([t["center"] if "center" in t else t["path"][0][1:] for t in tables], dtype=np.float64)
    lo, hi = centres.min(axis=0) - 0.3, centres.max(axis=0) + 0.3
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, 3))


def run_mixed(backends: Sequence[str], n: int, *, precision: str = "float32", repeats: int = 5) -> list[dict[str, Any]]:
    """One RK4 step of the showcase's family mix over n vertices on each backend (one after the other,
    median of ``repeats`` after a warm-up); each warp row also gives its largest difference from the
    NumPy float64 step (relative to the largest displacement) when that ran."""
    tables = showcase_mix()
    brushes = [brush_from_dict(t) for t in tables]
    evaluations = sum(t.get("scales", 1) for t in tables)
    x = mixed_points(tables, n)
    rows, reference = [], None
    for backend in backends:
        if not available(backend):
            continue
        stepper = _stepper(backend, brushes, x, precision=precision)
        per_run = stepper.per_run
        stepper.warm_up()
        times = []
        for _ in range(repeats):
            stepper.reset()
            t0 = time.perf_counter()
            stepper.run()
            times.append(time.perf_counter() - t0)
        out = stepper.read()
        stepper.close()
        median = statistics.median(times) / per_run
        row = _row_base("mixed", backend, precision)
        row.update(vertices=n, brushes=len(brushes), mix=mix_summary(tables), evaluations_per_vertex=evaluations,
                   median_s=median, min_s=min(times) / per_run, max_s=max(times) / per_run,
                   evals_per_s=4.0 * n * evaluations / median)
        if backend == "numpy":
            reference = out
        elif reference is not None:
            scale = float(np.abs(reference - x).max())
            row["max_relative_difference"] = float(np.abs(out - reference).max() / scale)
        rows.append(row)
    numpy_time = next((r["median_s"] for r in rows if r["backend"] == "numpy"), None)
    for r in rows:
        if numpy_time is not None and r["backend"] != "numpy":
            r["vs_numpy"] = numpy_time / r["median_s"]
    return rows


# -- long shot ---------------------------------------------------------------------------------------------


def long_shot_brushes(impulses: int, frames: int, *, evaluation: str, seed: int = 3) -> list[Any]:
    """``impulses`` dynamic loads (grabs and affines, half each; impulses and steps, half each;
    radius 0.1) centred in the unit cube, onsets uniform over the first 99.5 % of ``frames`` frames
    at 24 fps."""
    rng = np.random.default_rng(seed)
    end = (frames - 1) / FPS
    starts = np.sort(rng.uniform(0.0, 0.995 * end, impulses))
    out = []
    for i, start in enumerate(starts):
        table: dict[str, Any] = {"center": [float(c) for c in rng.random(3)], "radius": 0.1,
                                 "profile": "impulse" if i % 4 < 2 else "step", "evaluation": evaluation,
                                 "start": float(start)}
        if i % 2 == 0:
            table |= {"type": "dynamic.grab", "displacement": [float(c) for c in rng.normal(size=3) * 0.012]}
        else:
            table |= {"type": "dynamic.affine", "gradient": (rng.normal(size=(3, 3)) * 0.06).tolist()}
        out.append(brush_from_dict(table))
    return out


def ringing(brushes: Sequence[Any], x: np.ndarray, t: float, material: Material = MATERIAL) -> list[Any]:
    """The loads still ringing at time t: started, and their shear front not yet SETTLE_RADII radii
    past the farthest vertex (the regularized pulse is then below 1e-7 of its centre peak), or, for
    a closed-form step, PUSH_SETTLE_RADII radii (the push is then within 8.4e-8 of its static field,
    which replaces it; an advected step's velocity is a pulse)."""
    from ..brushes.follow import SETTLE_RADII
    from ..sim.closed_form import PUSH_SETTLE_RADII

    beta = math.sqrt(material.shear_modulus / material.density)
    out = []
    for b in brushes:
        reach = float(np.linalg.norm(x - np.asarray(b.center), axis=1).max())
        push = b.profile != "impulse" and b.evaluation != "advected"
        margin = PUSH_SETTLE_RADII if push else SETTLE_RADII
        if b.start <= t < b.start + (reach + margin * b.radius) / beta:
            out.append(b)
    return out


def _peak_memory(device: wp.Device) -> dict[str, int]:
    from .bench import _peak_rss_bytes

    out = {"peak_rss_bytes": _peak_rss_bytes()}
    if device.is_cuda and wp.is_mempool_enabled(device):
        out["peak_device_bytes"] = int(wp.get_mempool_used_mem_high(device))
    return out


def long_shot_child(evaluation: str, backend: str, n: int, impulses: int, frames: int, repeats: int) -> None:
    """In a fresh process (its peak memory is its own): the last frame of the long shot with only the
    loads ringing then, and then with every impulse and step; one JSON line each, with the process's
    peak resident memory after that variant (the high-water mark: the ringing-only run comes first).

    ``closed-form`` (onset evaluation): positions snapshotted at every onset up to the last frame, in
    time order, the active terms taken at each (as a closed-form bake reaching that frame does, so the
    snapshots of settled onsets are released and settled pushes folded into the settled array), then
    the frame's Σ u_k timed, with the terms summed, the snapshots held and the pushes folded;
    ``advected``: one RK4 substep from the last frame's time."""
    import gc

    from ..sim.closed_form import ClosedFormDynamics

    x = np.random.default_rng(4).random((n, 3))
    t = (frames - 1) / FPS
    mode = "onset" if evaluation == "closed-form" else "advected"
    brushes = long_shot_brushes(impulses, frames, evaluation=mode)
    still = ringing(brushes, x, t)
    device = wp.get_device(_device_of(backend))

    def measure(variant: str, used: list[Any]) -> dict[str, Any]:
        sim = Simulator(BrushModel(used, material=MATERIAL, vertex_count=n, scene_size=1.0), device=device,
                        threads=_threads(backend))
        state, scratch = sim.state(x), sim.state(x)
        summed = None
        held: dict[str, int] = {}
        if evaluation == "closed-form":
            dynamics = ClosedFormDynamics(sim, sim.state(x))
            for onset in (s for s in dynamics.onsets if s <= t):
                dynamics.snapshot(onset, state)
                dynamics.active(onset)  # as a bake's frames do: releases the snapshots of settled onsets

            def run() -> None:
                dynamics.field(state, t, scratch)
                wp.synchronize_device(device)

            summed = len(dynamics.active(t))
            held = {"snapshots": len(dynamics._snapshots), "folded_pushes": dynamics._folded}
        else:
            def run() -> None:
                sim.step(state, scratch, t, H)
                wp.synchronize_device(device)

        t0 = time.perf_counter()
        run()  # packs the records (and loads the kernels)
        first = time.perf_counter() - t0
        times = []
        for _ in range(max(1, min(repeats, int(LONG_SHOT_BUDGET_S / first)))):
            t0 = time.perf_counter()
            run()
            times.append(time.perf_counter() - t0)
        sim.close()
        result: dict[str, Any] = {"evaluation": evaluation, "variant": variant, "brushes": len(used),
                                  "ringing": len(still), "median_s": statistics.median(times), "min_s": min(times),
                                  "max_s": max(times), "repeats": len(times), "first_call_s": first}
        if summed is not None:
            result["summed_terms"] = summed
        return result | held

    for variant, used in (("ringing", still), ("all", brushes)):
        result = measure(variant, used)
        gc.collect()
        result.update(_peak_memory(device))
        print(json.dumps(result), flush=True)


def run_long_shot(backend: str, n: int, impulses: int, frames: int, *, repeats: int = 5) -> list[dict[str, Any]]:
    """The long shot's last frame on one backend: closed-form and advected evaluation (a fresh process
    each), each with only the ringing loads and with every impulse and step; the ``all`` rows carry the
    ratio ``vs_ringing`` of their time to the ringing-only time."""
    if not available(backend):
        return []
    rows = []
    for evaluation in ("closed-form", "advected"):
        code = (f"from warp_kelvin.apps.bench_families import long_shot_child; "
                f"long_shot_child({evaluation!r}, {backend!r}, {n}, {impulses}, {frames}, {repeats})")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        pair = {}
        for line in out.stdout.strip().splitlines()[-2:]:
            child = json.loads(line)
            row = _row_base("long-shot", backend, "float32")
            row.update(vertices=n, impulses=impulses, frames=frames, time_s=(frames - 1) / FPS, **child)
            pair[child["variant"]] = row
        pair["all"]["vs_ringing"] = pair["all"]["median_s"] / pair["ringing"]["median_s"]
        rows += [pair["all"], pair["ringing"]]
    return rows
