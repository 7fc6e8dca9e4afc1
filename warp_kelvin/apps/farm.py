"""Baking many shots on Dask distributed: ``warp-kelvin farm`` and ``wk.bake_many``.

One task per shot (a scene file, optionally with swept overrides), each an idempotent bake into
``OUT_DIR/<shot>.usdc``: a shot whose output already records the same scene hash is skipped. A
failing shot is reported with its message and does not stop the others.
"""

import itertools
import os
import re
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SceneError

INSTALL_HINT = 'the farm needs Dask distributed: pip install "warp-kelvin[farm]"'


def _distributed():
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
    overrides: tuple = field(default_factory=tuple)  # ((dotted key, value), ...)


# -- sweeps --------------------------------------------------------------------------------------------


def parse_sweep(text):
    """``KEY=V1,V2,...`` -> (key, [values]); values are TOML (numbers, strings, arrays)."""
    if "=" not in text:
        raise SceneError("a sweep is KEY=V1,V2,...", key="--sweep", value=text,
                         allowed="e.g. material.poisson_ratio=0.3,0.45")
    key, raw = text.split("=", 1)
    values, depth, current = [], 0, ""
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
    parsed = []
    for v in values:
        try:
            parsed.append(tomllib.loads(f"v = {v.strip()}")["v"])
        except tomllib.TOMLDecodeError:
            parsed.append(v.strip())  # a bare word is a string
    if not key or not all(str(v) != "" for v in parsed):
        raise SceneError("empty sweep key or value", key="--sweep", value=text)
    return key.strip(), parsed


def apply_override(data, key, value):
    """Set a dotted key (``material.poisson_ratio``, ``brush.0.radius``) in a scene dict."""
    parts = key.split(".")
    node = data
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


def _slug(value):
    text = value if isinstance(value, str) else repr(value)
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text).strip("_")


def expand(scene_paths, sweeps=()):
    """Every scene × the cartesian product of the sweeps -> shots with distinct names."""
    shots = []
    for path in scene_paths:
        data = read_toml(path)
        base = (data.get("scene") or {}).get("name") or Path(path).stem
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


def read_toml(path):
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SceneError("scene file not found", file=str(path)) from None
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"not valid TOML: {err}", file=str(path)) from None


# -- one shot (runs on a worker) -----------------------------------------------------------------------


def _worker_device(requested):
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


def existing_hash(path):
    from pxr import Sdf

    if not Path(path).is_file():
        return None
    layer = Sdf.Layer.FindOrOpen(str(path))
    if not layer:
        return None
    layer.Reload(force=True)
    record = dict(layer.customLayerData).get("warp_kelvin") or {}
    return record.get("scene_hash")


def bake_shot(shot, out_dir, force):
    """Bake one shot; never raises: returns its summary row."""
    from ..io.bake import bake
    from ..scene.scene import Scene

    started = time.perf_counter()
    out = Path(out_dir) / f"{shot.name}.usdc"
    row = {"shot": shot.name, "status": "failed", "vertices": None, "frames": None, "seconds": 0.0,
           "output": str(out), "error": None}
    try:
        data = read_toml(shot.scene)
        for key, value in shot.overrides:
            apply_override(data, key, value)
        data.setdefault("scene", {})["name"] = shot.name
        scene = Scene.from_dict(data, file=Path(shot.scene))
        row["vertices"], row["frames"] = scene.vertex_count, len(scene.frames)
        if not force and existing_hash(out) == scene.hash:
            row["status"] = "skipped"
        else:
            bake(scene, out, device=_worker_device(scene.settings["device"]))
            row["status"] = "baked"
    except Exception as err:  # a failing shot is reported, not raised: the others go on
        row["error"] = f"{type(err).__name__}: {err}" if not isinstance(err, SceneError) else str(err)
    row["seconds"] = time.perf_counter() - started
    return row


try:  # the farm extra; the rest of this module works without it
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:
    _WorkerPlugin = object


class WarmWarp(_WorkerPlugin):
    """Worker plugin: load the Warp kernel modules once, before the worker's first shot."""

    name = "warp-kelvin-warm"

    def setup(self, worker=None):
        warm_kernels()


def warm_kernels():
    import warp as wp

    from warp_kelvin import kernels  # noqa: F401  (defines the modules)

    wp.config.log_level = wp.LOG_WARNING
    wp.load_module("warp_kelvin.kernels", device="cpu", recursive=True)


# -- the driver ----------------------------------------------------------------------------------------


def bake_many(scenes, *, out_dir, client=None, force=False, workers=None, sweeps=(), progress=None):
    """Bake every shot of ``scenes`` (paths) × ``sweeps`` on a Dask cluster.

    Args:
        scenes: scene file paths.
        out_dir: where ``<shot>.usdc`` files go (created).
        client: a ``distributed.Client`` to submit to; default: a LocalCluster of ``workers``
            processes (one per core), shut down afterwards.
        force: rebake shots whose output already holds the same scene hash.
        sweeps: ``[(dotted key, [values])]``: each scene becomes the cartesian product of variants.
        progress: optional ``callable(row)`` called as each shot finishes.

    Returns:
        list of summary rows (shot, status, vertices, frames, seconds, output, error), in shot order.
    """
    distributed = _distributed()
    shots = expand(scenes, sweeps)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    own = client is None
    cluster = None
    if own:
        cluster = distributed.LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1,
                                           processes=True, dashboard_address=":0")
        client = distributed.Client(cluster)
    futures = []
    try:
        client.register_plugin(WarmWarp(), name=WarmWarp.name)
        futures = [client.submit(bake_shot, shot, str(out_dir), force, key=f"shot-{i}-{shot.name}", pure=False)
                   for i, shot in enumerate(shots)]
        rows = {}
        for future in distributed.as_completed(futures):
            row = future.result()
            rows[row["shot"]] = row
            if progress is not None:
                progress(row)
        return [rows[s.name] for s in shots]
    except BaseException:
        if futures:
            client.cancel(futures)
        raise
    finally:
        if own:
            client.close()
            cluster.close()
        _remove_orphans(out_dir, shots)


def _remove_orphans(out_dir, shots):
    """A worker killed mid-bake cannot clean up: remove its temporary file (never a finished output)."""
    for shot in shots:
        for tmp in Path(out_dir).glob(f".{shot.name}.*.tmp.usdc"):
            tmp.unlink(missing_ok=True)
