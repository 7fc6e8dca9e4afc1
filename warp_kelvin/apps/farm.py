"""Baking many shots on Dask distributed: ``warp-kelvin farm`` and ``wk.bake_many``.

One task per shot (a scene file, optionally with swept overrides), each an idempotent bake into
``OUT_DIR/<shot>.usdc``: a shot whose output is up to date (it opens, records the same scene hash
and frame range, and holds every frame of every mesh) is skipped. A failing shot (an unreadable
scene included) is reported with its message and does not stop the others.
"""

import itertools
import os
import re
import time
import tomllib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from ..errors import SceneError
from ..scene.scene import is_plain_name

if TYPE_CHECKING:
    from distributed import Client, Worker

    from ..scene.scene import Scene

Sweep = tuple[str, Sequence[Any]]  # (dotted key, [values])
Row = dict[str, Any]  # a shot's summary: shot, status, vertices, frames, seconds, output, error

INSTALL_HINT = 'the farm needs Dask distributed: pip install "warp-kelvin[farm]"'


def _distributed() -> ModuleType:
    try:
        import distributed
    except ImportError as err:
        raise ImportError(INSTALL_HINT) from err
    return distributed


@dataclass(frozen=True)
class Shot:
    """One bake: a scene file, dotted-key overrides (a sweep's values), and the shot's name."""

    name: str
    scene: str
    overrides: tuple[tuple[str, Any], ...] = field(default_factory=tuple)  # ((dotted key, value), ...)


# -- sweeps --------------------------------------------------------------------------------------------


def parse_sweep(text: str) -> Sweep:
    """``KEY=V1,V2,...`` -> (key, [values]); values are TOML (numbers, strings, arrays)."""
    if "=" not in text:
        raise SceneError("a sweep is KEY=V1,V2,...", key="--sweep", value=text,
                         allowed="e.g. material.poisson_ratio=0.3,0.45")
    key, raw = text.split("=", 1)
    values: list[str] = []
    depth, current = 0, ""
    for ch in raw:  # split on commas outside brackets
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            values.append(current)
            current = ""
        else:
            current += ch
    values.append(current)
    parsed: list[Any] = []
    for v in values:
        try:
            parsed.append(tomllib.loads(f"v = {v.strip()}")["v"])
        except tomllib.TOMLDecodeError:
            parsed.append(v.strip())  # a bare word is a string
    if not key or not all(str(v) != "" for v in parsed):
        raise SceneError("empty sweep key or value", key="--sweep", value=text)
    return key.strip(), parsed


def apply_override(data: dict[str, Any], key: str, value: Any) -> None:
    """Set a dotted key (``material.poisson_ratio``, ``brush.0.radius``) in a scene dict."""
    parts = key.split(".")
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        nxt = node[int(part)] if isinstance(node, list) and part.isdigit() and int(part) < len(node) else (
            node.get(part) if isinstance(node, dict) else None)
        if nxt is None:
            raise SceneError("the scene has nothing at this path", key=key, value=".".join(parts[: i + 1]))
        node = nxt
    last = parts[-1]
    if isinstance(node, list):
        if not (last.isdigit() and int(last) < len(node)):
            raise SceneError("no such index", key=key, value=last)
        node[int(last)] = value
    else:
        node[last] = value


def _slug(value: Any) -> str:
    text = value if isinstance(value, str) else repr(value)
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text).strip("_")


def expand(scene_paths: Iterable[str | Path], sweeps: Sequence[Sweep] = ()) -> list[Shot]:
    """Every scene × the cartesian product of the sweeps -> shots with distinct names.

    A scene that cannot be read is one shot named after its file, which fails when it runs.
    """
    shots: list[Shot] = []
    for path in scene_paths:
        try:
            data = read_toml(path)
        except SceneError:
            shots.append(Shot(Path(path).stem, str(Path(path).resolve())))
            continue
        table = data.get("scene")
        base = table.get("name") if isinstance(table, dict) else None
        base = base if isinstance(base, str) and base else Path(path).stem  # a bad name fails in its shot
        combos = list(itertools.product(*[[(k, v) for v in values] for k, values in sweeps])) if sweeps else [()]
        for combo in combos:
            for k, v in combo:
                apply_override(read_toml(path), k, v)  # fail early on a path the scene lacks
            name = base + "".join(f"__{k.split('.')[-1] if k.count('.') == 1 else k}={_slug(v)}" for k, v in combo)
            shots.append(Shot(name, str(Path(path).resolve()), tuple(combo)))
    names = [s.name for s in shots]
    duplicates = {n for n in names if names.count(n) > 1}
    if duplicates:
        raise SceneError("two shots would write the same output", key="shot", value=sorted(duplicates)[0],
                         allowed="scenes with distinct names")
    return shots


def read_toml(path: str | Path) -> dict[str, Any]:
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SceneError("scene file not found", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(f"cannot read the scene file: {err}", file=str(path)) from None
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"not valid TOML: {err}", file=str(path)) from None


# -- one shot (runs on a worker) -----------------------------------------------------------------------


def _worker_device(requested: str) -> str | None:
    """GPU workers are pinned one per device: worker k of a LocalCluster takes cuda:(k mod count)."""
    import warp as wp

    if requested in ("cuda", "auto") and wp.is_cuda_available() and wp.get_cuda_device_count() > 1:
        try:
            from distributed import get_worker

            index = int(str(get_worker().name).split("-")[-1])
        except (ValueError, ImportError):
            index = 0
        return f"cuda:{index % wp.get_cuda_device_count()}"
    return None


def up_to_date(path: str | Path, scene: "Scene") -> bool:
    """True if ``path`` holds a complete bake of ``scene``; anything else is rebaked.

    Complete: the file opens, records the scene's hash and frame range, every mesh has its topology,
    its rest points and a sample of each animated attribute at every frame (normals wherever the
    source had them), and those hash to the ``samples_sha256`` the writer recorded when it
    finished. A missing, empty, truncated, zeroed or foreign file, or a ``--frames`` bake of the
    same scene (a stepped one too, even when its first and last frames are the scene's), or one
    baked with ``--no-rest`` or ``--no-normals`` (it lacks what the farm writes), is not up to date.
    Never raises for a broken file.
    """
    import hashlib

    import numpy as np
    from pxr import Sdf

    if not Path(path).is_file():
        return False
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path))  # never a cached layer of an older file
        if not layer:
            return False
        record = dict(layer.customLayerData).get("warp_kelvin") or {}
        frames = [float(f) for f in scene.frames]
        if (record.get("scene_hash") != scene.hash or layer.startTimeCode != frames[0]
                or layer.endTimeCode != frames[-1] or not record.get("samples_sha256")):
            return False
        sampled = {}
        digest = hashlib.sha256()
        for mesh in scene.meshes:
            prim = f"/World/{mesh.name}"
            for name, expected in (("faceVertexCounts", mesh.face_vertex_counts),
                                   ("faceVertexIndices", mesh.face_vertex_indices)):
                attr = layer.GetAttributeAtPath(f"{prim}.{name}")
                if not attr or not np.array_equal(np.asarray(attr.default), expected):
                    return False
            rest = layer.GetAttributeAtPath(f"{prim}.primvars:rest")
            if not rest or bool(layer.GetAttributeAtPath(f"{prim}.normals")) != mesh.has_normals:
                return False
            digest.update(np.asarray(rest.default, dtype=np.float32).tobytes())  # the writer's first
            names = ("points", "extent", "normals", "velocities", "primvars:displacement")
            sampled[mesh.name] = [Sdf.Path(f"{prim}.{name}") for name in names
                                  if name in ("points", "extent") or layer.GetAttributeAtPath(f"{prim}.{name}")]
            if any(list(layer.ListTimeSamplesForPath(p)) != frames for p in sampled[mesh.name]):
                return False
        for frame in frames:  # the writer's order: frame by frame, mesh by mesh
            for mesh in scene.meshes:
                for attr in sampled[mesh.name]:
                    digest.update(np.asarray(layer.QueryTimeSample(attr, frame), dtype=np.float32).tobytes())
        return digest.hexdigest() == record["samples_sha256"]
    except Exception:  # pxr raises Tf.ErrorException (a RuntimeError) for a corrupt file, and others
        return False


def bake_shot(shot: Shot, out_dir: str | Path, *, force: bool) -> Row:
    """Bake one shot; never raises: returns its summary row."""
    from ..io.bake import bake
    from ..scene.scene import Scene

    started = time.perf_counter()
    out = Path(out_dir) / f"{shot.name}.usdc"
    row: Row = {"shot": shot.name, "status": "failed", "vertices": None, "frames": None, "seconds": 0.0,
           "output": str(out), "error": None}
    try:
        data = read_toml(shot.scene)
        for key, value in shot.overrides:
            apply_override(data, key, value)
        data.setdefault("scene", {})["name"] = shot.name
        scene = Scene.from_dict(data, file=Path(shot.scene))
        row["vertices"], row["frames"] = scene.vertex_count, len(scene.frames)
        if not force and up_to_date(out, scene):
            row["status"] = "skipped"
        else:
            bake(scene, out, device=_worker_device(scene.settings.device))
            row["status"] = "baked"
    except Exception as err:  # a failing shot is reported, not raised: the others go on
        row["error"] = f"{type(err).__name__}: {err}" if not isinstance(err, SceneError) else str(err)
    row["seconds"] = time.perf_counter() - started
    return row


if TYPE_CHECKING:
    from distributed import WorkerPlugin as _WorkerPlugin
else:
    try:  # the farm extra; the rest of this module works without it
        from distributed import WorkerPlugin as _WorkerPlugin
    except ImportError:
        _WorkerPlugin = object


class WarmWarp(_WorkerPlugin):
    """Worker plugin: load the Warp kernel modules once, before the worker's first shot."""

    name = "warp-kelvin-warm"

    def setup(self, worker: "Worker | None" = None) -> None:
        warm_kernels()


def warm_kernels() -> None:
    import warp as wp

    from warp_kelvin import kernels  # noqa: F401  (defines the modules)

    wp.config.log_level = wp.LOG_WARNING
    wp.load_module("warp_kelvin.kernels", device="cpu", recursive=True)


# -- the driver ----------------------------------------------------------------------------------------


def bake_many(scenes: Iterable[str | Path], *, out_dir: str | Path, client: "Client | None" = None, force: bool = False,
              workers: int | None = None, sweeps: Sequence[Sweep] = (),
              progress: Callable[[Row], object] | None = None) -> list[Row]:
    """Bake every shot of ``scenes`` (paths) × ``sweeps`` on a Dask cluster.

    Args:
        scenes: scene file paths.
        out_dir: where ``<shot>.usdc`` files go (created).
        client: a ``distributed.Client`` to submit to; default: a LocalCluster of ``workers``
            processes (one per core), shut down afterwards.
        force: rebake shots whose output is up to date (see ``up_to_date``).
        sweeps: ``[(dotted key, [values])]``: each scene becomes the cartesian product of variants.
        progress: optional ``callable(row)`` called as each shot finishes.

    Returns:
        list of summary rows (shot, status, vertices, frames, seconds, output, error), in shot order.

    Raises:
        SceneError: ``workers`` below 1, ``out_dir`` a file, a sweep path a scene lacks.
        Interrupted: (a KeyboardInterrupt) Ctrl-C; its ``written`` names the shots written so far.
    """
    distributed = _distributed()
    check_options(out_dir, workers)
    shots = expand(scenes, sweeps)
    try:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SceneError(f"cannot create the output folder: {err.strerror}", key="out_dir",
                         value=str(out_dir)) from None
    before = {shot.name: _stat(Path(out_dir) / f"{shot.name}.usdc") for shot in shots}
    own = client is None
    cluster, futures, rows, failure = None, [], {}, None
    try:
        if client is None:  # own
            cluster = distributed.LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1,
                                               processes=True, dashboard_address=":0")
            client = distributed.Client(cluster)
        client.register_plugin(WarmWarp(), name=WarmWarp.name)
        futures = [client.submit(bake_shot, shot, str(out_dir), force=force, key=f"shot-{i}-{shot.name}",
                                 pure=False) for i, shot in enumerate(shots)]
        for future in distributed.as_completed(futures):
            row = future.result()
            rows[row["shot"]] = row
            if progress is not None:
                progress(row)
    except BaseException as err:  # Ctrl-C or a cluster failure: cancel, shut down and clean up first
        failure = err
        if futures and client is not None:  # futures were submitted: the client exists
            client.cancel(futures)
    if own:
        for part in (client, cluster):
            if part is not None:
                part.close()
    _remove_orphans(out_dir, shots)
    if isinstance(failure, KeyboardInterrupt):
        written = [s.name for s in shots if rows.get(s.name, {}).get("status") == "baked"
                   or _stat(Path(out_dir) / f"{s.name}.usdc") not in (None, before[s.name])]
        raise Interrupted(written) from None
    if failure is not None:
        raise failure
    return [rows[s.name] for s in shots]


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) stopped ``bake_many``; ``written`` names the shots whose output was written."""

    def __init__(self, written: list[str]) -> None:
        super().__init__(f"shots written: {', '.join(written) or 'none'}")
        self.written = written


def check_options(out_dir: str | Path, workers: int | None, *, keys: tuple[str, str] = ("out_dir", "workers")) -> None:
    """Refuse a worker count below 1 and an output folder that is a file (SceneError)."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SceneError("must be a whole number of at least 1", key=keys[1], value=workers,
                         allowed="1, 2, … (default: one per core)")
    if Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise SceneError("is a file, not a folder", key=keys[0], value=str(out_dir),
                         allowed="a folder (created if missing)")


def _stat(path: Path) -> tuple[int, int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def _remove_orphans(out_dir: str | Path, shots: Sequence[Shot]) -> None:
    """A worker killed mid-bake cannot clean up: remove its temporary file once its process is gone.

    Live temporary files (another farm's, or a bake's, into the same folder) are kept.
    """
    from ..io.bake import remove_stale_temps

    for shot in shots:
        if is_plain_name(shot.name):
            remove_stale_temps(Path(out_dir) / f"{shot.name}.usdc")
