"""Baking many shots on Dask distributed: ``warp-kelvin farm`` and ``wk.bake_many``.

One task per shot (a scene file, optionally with swept overrides), each an idempotent bake into
``OUT_DIR/<shot>.usdc``: a shot whose output is up to date (it opens, records the same scene hash
and frame range, and holds every frame of every mesh) is skipped. A failing shot (an unreadable
scene included) is reported with its message and does not stop the others.

With ``clips=N`` each shot is baked as value clips of N frames. A shot whose brushes are all closed
form (any frame evaluates on its own) is split into chunk tasks, one per clip layer, that bake
their layers in parallel into ``OUT_DIR/.<shot>.farm.clips`` (each under a temporary name, renamed
when complete; a layer already up to date there or in ``<shot>.clips`` is skipped), and one last
task that writes the manifest and renames the clip folder and the manifest into place
(``io.bake.write_clip_manifest``). Any other shot is one task with clips.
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


def up_to_date(path: str | Path, scene: "Scene", *, clips: int | None = None) -> bool:
    """True if ``path`` holds a complete bake of ``scene`` (with ``clips``, a complete clips bake of
    that many frames per layer: see ``clips_up_to_date``); anything else is rebaked.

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

    if clips is not None:
        return clips_up_to_date(path, scene, clips)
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
            names = ("points", "extent", "normals", "velocities", "primvars:displacement", "primvars:volumeRatio")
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


# -- clips: one chunk task per clip layer, then the manifest ---------------------------------------------


def staging_folder(output: str | Path) -> Path:
    """``.<stem>.farm.clips`` beside ``output``: where the farm's chunk tasks put the clip layers they
    bake until the manifest task moves them into ``<stem>.clips``; it outlives a killed run, so a
    rerun reuses the layers that were finished."""
    output = Path(output)
    return output.with_name(f".{output.stem}.farm.clips")


def clip_layer_up_to_date(path: str | Path, scene: "Scene", index: int, clips: int,
                          whole: Any = None) -> str | None:
    """The ``samples_sha256`` of ``path`` if it is a complete, intact clip layer ``index`` of the
    farm's ``clips``-frame clips bake of ``scene`` (every frame of the scene), else None.

    Complete: it opens, its own provenance (``customLayerData["warp_kelvin"]``) records the scene's
    hash, the layer's frames, the bake's frames and ``frames_per_clip``; every mesh's prim holds
    exactly the attributes the farm samples (points, extent, normals where the source had them), each
    sampled at every frame of the layer; and those samples hash to the layer's recorded
    ``samples_sha256``. ``whole`` (a hashlib object) is fed the samples as they are read. Never
    raises for a broken file.
    """
    import hashlib

    import numpy as np
    from pxr import Sdf

    from ..io.bake import clip_frames
    from ..io.writers import sampled_attributes

    frames = scene.frames
    part = clip_frames(frames, clips, index)
    if not Path(path).is_file() or len(part) == 0:
        return None
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
        if not layer:
            return None
        record = dict(layer.customLayerData).get("warp_kelvin") or {}
        if (record.get("scene_hash") != scene.hash or record.get("frames") != f"{part[0]}:{part[-1]}"
                or record.get("bake_frames") != f"{frames[0]}:{frames[-1]}:{frames.step}"
                or record.get("frames_per_clip") != clips or not record.get("samples_sha256")):
            return None
        times = [float(f) for f in part]
        sampled = {}
        for mesh in scene.meshes:
            prim = layer.GetPrimAtPath(f"/World/{mesh.name}")
            names = sampled_attributes(mesh)
            if not prim or set(prim.attributes.keys()) != set(names):
                return None
            sampled[mesh.name] = [Sdf.Path(f"/World/{mesh.name}.{name}") for name in names]
            if any(list(layer.ListTimeSamplesForPath(p)) != times for p in sampled[mesh.name]):
                return None
        digest = hashlib.sha256()
        for frame in part:  # the writer's order: frame by frame, mesh by mesh
            for mesh in scene.meshes:
                for attr in sampled[mesh.name]:
                    data = np.asarray(layer.QueryTimeSample(attr, frame), dtype=np.float32).tobytes()
                    digest.update(data)
                    if whole is not None:
                        whole.update(data)
        return digest.hexdigest() if digest.hexdigest() == record["samples_sha256"] else None
    except Exception:  # pxr raises Tf.ErrorException (a RuntimeError) for a corrupt file, and others
        return None


def _clips_manifest(path: str | Path, scene: "Scene", clips: int) -> tuple[dict[str, Any], Any] | None:
    """(the provenance record, a hashlib object fed the rest points) if ``path`` is a manifest of the
    farm's ``clips``-frame bake of ``scene`` — its hash, time range and ``frames_per_clip``, every
    mesh's topology and rest points, normals where the source had them, value-clip metadata naming
    exactly the bake's layers in ``<stem>.clips`` (relative paths), and a clip manifest there
    declaring exactly the sampled attributes — else None. Says nothing about the layers' samples."""
    import hashlib

    import numpy as np
    from pxr import Sdf

    from ..io.writers import clip_file_name, clip_folder, sampled_attributes

    path = Path(path)
    if not path.is_file():
        return None
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
        if not layer:
            return None
        record = dict(layer.customLayerData).get("warp_kelvin") or {}
        frames = scene.frames
        if (record.get("scene_hash") != scene.hash or layer.startTimeCode != frames[0]
                or layer.endTimeCode != frames[-1] or record.get("frames_per_clip") != clips
                or not record.get("samples_sha256")):
            return None
        folder = f"./{clip_folder(path).name}"
        firsts = list(frames[::clips])
        active = [(float(f), float(k)) for k, f in enumerate(firsts)]
        assets = [f"{folder}/{clip_file_name(path.stem, f, frames, path.suffix)}" for f in firsts]
        manifest_name = f"{path.stem}.manifest{path.suffix}"
        manifest = Sdf.Layer.OpenAsAnonymous(str(clip_folder(path) / manifest_name))
        if not manifest:
            return None
        digest = hashlib.sha256()
        for mesh in scene.meshes:
            prim = f"/World/{mesh.name}"
            for name, expected in (("faceVertexCounts", mesh.face_vertex_counts),
                                   ("faceVertexIndices", mesh.face_vertex_indices)):
                attr = layer.GetAttributeAtPath(f"{prim}.{name}")
                if not attr or not np.array_equal(np.asarray(attr.default), expected):
                    return None
            rest = layer.GetAttributeAtPath(f"{prim}.primvars:rest")
            if not rest or bool(layer.GetAttributeAtPath(f"{prim}.normals")) != mesh.has_normals:
                return None
            digest.update(np.asarray(rest.default, dtype=np.float32).tobytes())  # the writer's first
            info = dict(layer.GetPrimAtPath(prim).GetInfo("clips") or {}).get("default") or {}
            if ([a.path for a in info.get("assetPaths", [])] != assets
                    or [tuple(v) for v in info.get("active", [])] != active
                    or info.get("primPath") != prim
                    or getattr(info.get("manifestAssetPath"), "path", None) != f"{folder}/{manifest_name}"):
                return None
            declared = manifest.GetPrimAtPath(prim)
            if not declared or set(declared.attributes.keys()) != set(sampled_attributes(mesh)):
                return None
        return record, digest
    except Exception:  # a corrupt file, as in up_to_date
        return None


def clips_up_to_date(path: str | Path, scene: "Scene", clips: int, digests: Sequence[str] | None = None) -> bool:
    """True if ``path`` is a complete clips bake of ``scene`` in layers of ``clips`` frames, as the
    farm writes it; anything else is rebaked. Never raises for a broken file.

    The manifest must describe the bake (``_clips_manifest``) and every layer in ``<stem>.clips`` be
    complete and intact (``clip_layer_up_to_date``); then its ``samples_sha256`` must match: for a
    chunked bake (``samples_sha256_of = "clip layers"``) the SHA-256 of the rest points and the
    layers' own digests, for a one-process bake the digest of every sample (the one-file bake's).
    ``digests``: the layers' digests, already checked (the farm's chunk tasks check their own
    layers); a one-process bake's manifest is then not up to date (its digest would need every
    sample read again: the farm writes its own manifest over the same layers instead).
    """
    from ..io.bake import clip_count, clip_frames
    from ..io.writers import clip_file_name, clip_folder

    checked = _clips_manifest(path, scene, clips)
    if checked is None:
        return False
    record, digest = checked
    chained = record.get("samples_sha256_of") == "clip layers"
    frames = scene.frames
    if digests is None:
        whole = None if chained else digest.copy()
        found = []
        for index in range(clip_count(frames, clips)):
            name = clip_file_name(Path(path).stem, clip_frames(frames, clips, index)[0], frames, Path(path).suffix)
            layer_digest = clip_layer_up_to_date(clip_folder(path) / name, scene, index, clips, whole)
            if layer_digest is None:
                return False
            found.append(layer_digest)
        if whole is not None:
            return bool(whole.hexdigest() == record["samples_sha256"])
        digests = found
    elif not chained:
        return False
    for layer_digest in digests:
        digest.update(layer_digest.encode("ascii"))
    return bool(digest.hexdigest() == record["samples_sha256"])


def _shot_scene(shot: Shot) -> "Scene":
    """The shot's scene: its file with the shot's overrides, named after the shot."""
    from ..scene.scene import Scene

    data = read_toml(shot.scene)
    for key, value in shot.overrides:
        apply_override(data, key, value)
    data.setdefault("scene", {})["name"] = shot.name
    return Scene.from_dict(data, file=Path(shot.scene))


def _error(err: Exception) -> str:
    return f"{type(err).__name__}: {err}" if not isinstance(err, SceneError) else str(err)


def frame_independent(scene: "Scene") -> bool:
    """Every brush is a closed-form dynamic brush (``Run(scene).closed_form``, without making a Run):
    any frame evaluates on its own, so clip layers can be baked apart."""
    from ..sim.closed_form import closed_form_brushes

    return len(closed_form_brushes(scene.brushes)) == len(scene.brushes)


def bake_shot(shot: Shot, out_dir: str | Path, *, force: bool, clips: int | None = None) -> Row:
    """Bake one shot; never raises: returns its summary row. With ``clips``, a frame-independent
    shot is not baked here: its row has status ``chunked`` and ``chunks``, the frames of each
    clip layer, for ``bake_chunk`` and ``finish_chunks``."""
    from ..io.bake import bake, clip_count, clip_frames

    started = time.perf_counter()
    out = Path(out_dir) / f"{shot.name}.usdc"
    row: Row = {"shot": shot.name, "status": "failed", "vertices": None, "frames": None, "seconds": 0.0,
                "output": str(out), "error": None, "chunks": None}
    try:
        scene = _shot_scene(shot)
        row["vertices"], row["frames"] = scene.vertex_count, len(scene.frames)
        if clips is not None and frame_independent(scene):
            parts = [clip_frames(scene.frames, clips, k) for k in range(clip_count(scene.frames, clips))]
            row["status"], row["chunks"] = "chunked", [[part[0], part[-1]] for part in parts]
        elif not force and up_to_date(out, scene, clips=clips):
            row["status"] = "skipped"
        else:
            bake(scene, out, device=_worker_device(scene.settings.device), clips=clips)
            row["status"] = "baked"
    except Exception as err:  # a failing shot is reported, not raised: the others go on
        row["error"] = _error(err)
    row["seconds"] = time.perf_counter() - started
    return row


def bake_chunk(shot: Shot, out_dir: str | Path, index: int, *, clips: int, force: bool) -> Row:
    """Bake clip layer ``index`` of a chunked shot into its staging folder, unless a complete,
    up-to-date copy of it is in ``<shot>.clips`` or the staging folder already (and not ``force``).
    Never raises: returns the chunk's row (index, frames, status, layer, samples_sha256, seconds, error)."""
    from ..io.bake import bake_clip, clip_frames
    from ..io.writers import clip_file_name, clip_folder

    started = time.perf_counter()
    out = Path(out_dir) / f"{shot.name}.usdc"
    chunk: Row = {"index": index, "frames": None, "status": "failed", "layer": None, "samples_sha256": None,
                  "seconds": 0.0, "error": None}
    try:
        scene = _shot_scene(shot)
        part = clip_frames(scene.frames, clips, index)
        chunk["frames"] = [part[0], part[-1]]
        name = clip_file_name(out.stem, part[0], scene.frames, out.suffix)
        found = None
        for folder in (() if force else (clip_folder(out), staging_folder(out))):
            digest = clip_layer_up_to_date(folder / name, scene, index, clips)
            if digest is not None:
                found = {"status": "skipped", "layer": str(folder / name), "samples_sha256": digest}
                break
        if found is None:
            result = bake_clip(scene, out, index, clips=clips, into=staging_folder(out),
                               device=_worker_device(scene.settings.device))
            found = {"status": "baked", "layer": result["layer"], "samples_sha256": result["samples_sha256"]}
        chunk.update(found)
    except Exception as err:
        chunk["error"] = _error(err)
    chunk["seconds"] = time.perf_counter() - started
    return chunk


def finish_chunks(shot: Shot, out_dir: str | Path, chunks: Sequence[Row], *, clips: int, force: bool,
                  planned: float = 0.0) -> Row:
    """The last task of a chunked shot: unless every layer is in ``<shot>.clips`` and the manifest there
    is up to date (and not ``force``), write the manifest over the chunks' layers and put them in
    place (``write_clip_manifest``); then empty the staging folder. Never raises: returns the shot's
    row, with ``chunks`` and ``seconds`` summed over its tasks (``planned``: the planning task's)."""
    from ..io.bake import write_clip_manifest
    from ..io.writers import clip_folder

    started = time.perf_counter()
    out = Path(out_dir) / f"{shot.name}.usdc"
    row: Row = {"shot": shot.name, "status": "failed", "vertices": None, "frames": None, "seconds": 0.0,
                "output": str(out), "error": None, "chunks": list(chunks)}
    failed = [c for c in chunks if c["status"] == "failed"]
    if failed:  # no manifest: the finished layers stay staged for the next run
        first = failed[0]
        more = f" (and {len(failed) - 1} more chunks)" if len(failed) > 1 else ""
        frames = f"frames {first['frames'][0]}–{first['frames'][1]}" if first["frames"] else "its frames unknown"
        row["error"] = f"chunk {first['index']} ({frames}) failed{more}: {first['error']}"
        row["seconds"] = planned + sum(c["seconds"] for c in chunks)
        return row
    try:
        scene = _shot_scene(shot)
        row["vertices"], row["frames"] = scene.vertex_count, len(scene.frames)
        in_place = all(Path(c["layer"]).parent == clip_folder(out) for c in chunks)
        if (not force and in_place and all(c["status"] == "skipped" for c in chunks)
                and clips_up_to_date(out, scene, clips, [c["samples_sha256"] for c in chunks])):
            row["status"] = "skipped"
        else:
            write_clip_manifest(scene, out, [c["layer"] for c in chunks], clips=clips)
            row["status"] = "baked"
        _empty_staging(out)
    except Exception as err:
        row["error"] = _error(err)
    row["seconds"] = planned + sum(c["seconds"] for c in chunks) + time.perf_counter() - started
    return row


def _empty_staging(output: Path) -> None:
    """Remove the staging folder's leftover clip layers (all moved or stale once a manifest is in
    place) and dead chunks' temporary folders; the folder goes when nothing else is in it."""
    import contextlib

    from ..io.bake import remove_stale_layer_temps

    folder = staging_folder(output)
    if not folder.is_dir() or folder.is_symlink():
        return
    layers = re.compile(rf"{re.escape(output.stem)}\.-?\d+{re.escape(output.suffix)}")
    for path in folder.iterdir():
        if layers.fullmatch(path.name) and path.is_file() and not path.is_symlink():
            path.unlink()
    remove_stale_layer_temps(folder)
    with contextlib.suppress(OSError):
        folder.rmdir()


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

    from warp_kelvin.kernels.modules import device_modules  # (importing the package defines the modules)

    wp.config.log_level = wp.LOG_WARNING
    cpu = wp.get_device("cpu")
    for module in device_modules(cpu):  # the CPU's block shapes only
        wp.load_module(module, device=cpu)


# -- the driver ----------------------------------------------------------------------------------------


def bake_many(scenes: Iterable[str | Path], *, out_dir: str | Path, client: "Client | None" = None, force: bool = False,
              workers: int | None = None, sweeps: Sequence[Sweep] = (),
              progress: Callable[[Row], object] | None = None, clips: int | None = None) -> list[Row]:
    """Bake every shot of ``scenes`` (paths) × ``sweeps`` on a Dask cluster.

    Args:
        scenes: scene file paths.
        out_dir: where ``<shot>.usdc`` files go (created).
        client: a ``distributed.Client`` to submit to; default: a LocalCluster of ``workers``
            processes (one per core), shut down afterwards.
        force: rebake shots whose output is up to date (see ``up_to_date``).
        sweeps: ``[(dotted key, [values])]``: each scene becomes the cartesian product of variants.
        progress: optional ``callable(row)`` called as each shot finishes.
        clips: bake every shot as value clips of this many frames (``bake(..., clips=N)``): a shot
            whose brushes are all closed form as one chunk task per clip layer, in parallel, and a
            last task that writes the manifest; any other shot as one task.

    Returns:
        list of summary rows (shot, status, vertices, frames, seconds, output, error, chunks), in
        shot order. ``chunks`` is None for a shot baked in one task, else one row per clip layer
        (index, frames, status, layer, samples_sha256, seconds, error); a chunked shot's
        ``seconds`` is the sum over its tasks.

    Raises:
        SceneError: ``workers`` below 1, ``out_dir`` a file, ``clips`` below 1, a sweep path a scene lacks.
        Interrupted: (a KeyboardInterrupt) Ctrl-C; its ``written`` names the shots written so far.
            With a ``client`` of your own, a task already running on a worker is not stopped by the
            cancel: its shot may be written (whole, by a rename) after this is raised.
    """
    from ..io.writers import check_clips

    distributed = _distributed()
    check_options(out_dir, workers)
    check_clips(clips)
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
        futures = [client.submit(bake_shot, shot, str(out_dir), force=force, clips=clips,
                                 key=f"shot-{i}-{shot.name}", pure=False) for i, shot in enumerate(shots)]
        index = {shot.name: i for i, shot in enumerate(shots)}
        done = distributed.as_completed(futures)
        for future in done:
            row = future.result()
            if row["status"] == "chunked":  # its chunks now, in parallel, and the manifest after them
                i = index[row["shot"]]
                chunks = [client.submit(bake_chunk, shots[i], str(out_dir), k, clips=clips, force=force,
                                        key=f"chunk-{i}-{k}-{shots[i].name}", pure=False)
                          for k in range(len(row["chunks"]))]
                last = client.submit(finish_chunks, shots[i], str(out_dir), chunks, clips=clips, force=force,
                                     planned=row["seconds"], key=f"clips-{i}-{shots[i].name}", pure=False)
                futures += [*chunks, last]
                done.add(last)
                continue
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
    from ..io.bake import remove_stale_layer_temps, remove_stale_temps

    for shot in shots:
        if is_plain_name(shot.name):
            remove_stale_temps(Path(out_dir) / f"{shot.name}.usdc")
            staging = staging_folder(Path(out_dir) / f"{shot.name}.usdc")
            if staging.is_dir() and not staging.is_symlink():
                remove_stale_layer_temps(staging)
