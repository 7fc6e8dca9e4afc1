"""Shared helpers of the test suite."""

import zlib

import numpy as np


def relative_error(u, ref):
    """max_i ‖u_i − ref_i‖ / max_i ‖ref_i‖ (the accuracy metric the README's tables use)."""
    u = np.asarray(u, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    return np.linalg.norm(u - ref, axis=1).max() / np.linalg.norm(ref, axis=1).max()


def random_points(rng, center, radius, n=200):
    """Points within three radii of the centre, the centre itself included."""
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = 3 * radius * rng.random(n) ** (1 / 3)
    pts = np.asarray(center) + directions * radii[:, None]
    pts[0] = center
    return pts


def seed(*parts):
    """A stable seed from test parameters (hash() is salted per process)."""
    return zlib.crc32(repr(parts).encode())


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float) and v != v:
        return "nan"
    if isinstance(v, float) and v in (float("inf"), float("-inf")):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def to_toml(scene):
    """A scene dict ({scene, mesh: [...], material, brush: [...]}) as TOML text."""
    lines = []
    for section, value in scene.items():
        tables = value if isinstance(value, list) else [value]
        header = f"[[{section}]]" if isinstance(value, list) else f"[{section}]"
        for table in tables:
            lines.append(header)
            lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
            lines.append("")
    return "\n".join(lines)


def write_scene(path, scene):
    path.write_text(to_toml(scene))
    return path


def open_stage(path):
    """Open a USD file freshly (a re-baked file must not come from the layer cache)."""
    from pxr import Sdf, Usd

    layer = Sdf.Layer.Find(str(path))
    if layer:  # an expired handle is falsy
        layer.Reload(force=True)
    return Usd.Stage.Open(str(path))


def stage_points(stage, prim_path, frame):
    from pxr import UsdGeom

    return np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath(prim_path)).GetPointsAttr().Get(frame), dtype=np.float64)
