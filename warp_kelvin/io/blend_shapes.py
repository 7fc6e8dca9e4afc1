"""Blend shapes (``UsdSkelBlendShape``) as fitting targets: the bound mesh's points plus the offsets."""

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import SceneError
from ..scene.meshes import MeshData, load_mesh

if TYPE_CHECKING:
    from pxr import Usd

USD_SUFFIXES = (".usd", ".usda", ".usdc")


def _open(path: str | Path, key: str) -> "Usd.Stage":
    from pxr import Usd

    try:
        stage = Usd.Stage.Open(str(path))
    except Exception:  # pxr.Tf.ErrorException: a corrupt or foreign file
        stage = None
    if stage is None:
        raise SceneError("cannot open USD file", key=key, value=str(path))
    return stage


def blend_shapes(path: str | Path, *, key: str = "target") -> dict[str, str | None]:
    """{blend shape prim path: the UsdGeomMesh path it is bound to (or None)} of a USD file ({} if none)."""
    from pxr import UsdGeom, UsdSkel

    path = Path(path)
    if path.suffix.lower() not in USD_SUFFIXES or not path.is_file():
        return {}
    stage = _open(path, key)
    shapes: dict[str, str | None] = {str(p.GetPath()): None for p in stage.Traverse() if p.IsA(UsdSkel.BlendShape)}
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh) and prim.HasAPI(UsdSkel.BindingAPI):
            for target in UsdSkel.BindingAPI(prim).GetBlendShapeTargetsRel().GetTargets():
                if str(target) in shapes:
                    shapes[str(target)] = str(prim.GetPath())
    for shape, mesh in shapes.items():  # unbound shapes: the mesh they sit under
        parent = stage.GetPrimAtPath(shape).GetParent()
        if mesh is None and parent.IsA(UsdGeom.Mesh):
            shapes[shape] = str(parent.GetPath())
    return shapes


def _pick(shapes: dict[str, str | None], name: str | None, path: Path, key: str) -> str:
    if not shapes and path.suffix.lower() not in USD_SUFFIXES:
        raise SceneError(f"not a USD file, so it holds no blend shape to fit: with no TARGET, {key} must be a USD "
                         "file holding a UsdSkelBlendShape", key=key, value=str(path),
                         allowed="a TARGET mesh, --markers FILE, or a USD file with a blend shape")
    if not shapes:
        raise SceneError("the USD file holds no UsdSkelBlendShape", key=key, value=str(path))
    if name is None:
        if len(shapes) > 1:
            raise SceneError("the USD file holds several blend shapes: choose one", key="--blend-shape",
                             allowed=", ".join(sorted(shapes)))
        return next(iter(shapes))
    match = [s for s in shapes if s == name or s.rsplit("/", 1)[-1] == name]
    if len(match) != 1:
        raise SceneError("no such blend shape", key="--blend-shape", value=name, allowed=", ".join(sorted(shapes)))
    return match[0]


def blend_shape_offsets(path: str | Path, shape: str, vertex_count: int, *, key: str = "target") -> np.ndarray:
    """(vertex_count, 3) float64 offsets of one blend shape in its mesh's local space (sparse ones expanded)."""
    from pxr import UsdSkel

    stage = _open(path, key)  # held: a prim is invalid once its stage is released
    blend = UsdSkel.BlendShape(stage.GetPrimAtPath(shape))
    offsets = np.asarray(blend.GetOffsetsAttr().Get() or [], dtype=np.float64).reshape(-1, 3)
    indices = blend.GetPointIndicesAttr().Get()
    out = np.zeros((vertex_count, 3))
    if indices:
        indices = np.asarray(indices, dtype=np.int64)
        if len(indices) != len(offsets) or indices.min() < 0 or indices.max() >= vertex_count:
            raise SceneError("the blend shape's pointIndices do not match its offsets and the mesh", key=key,
                             value=f"{path}:{shape}", allowed=f"{len(offsets)} indices in 0 … {vertex_count - 1}")
        out[indices] = offsets
    elif len(offsets) != vertex_count:
        raise SceneError("the blend shape's offset count differs from the mesh's vertex count", key=key,
                         value=f"{path}:{shape} ({len(offsets)} offsets)", allowed=f"{vertex_count}")
    else:
        out[:] = offsets
    if not np.all(np.isfinite(out)):
        raise SceneError("the blend shape has NaN or infinite offsets", key=key, value=f"{path}:{shape}")
    return out


def read_blend_shape(path: str | Path, *, shape: str | None = None, rest: MeshData | None = None,
                     key: str = "target") -> tuple[MeshData, np.ndarray, str]:
    """Rest and target positions from a blend shape.

    Args:
        path: a USD file holding a ``UsdSkelBlendShape``.
        shape: its prim path or name (needed when the file holds several).
        rest: a ``MeshData`` the offsets apply to (same vertex order); default: the mesh the shape is bound to.

    Returns:
        (rest MeshData, target (N, 3) float64 in the rest's world space, the shape's prim path).
    """
    path = Path(path)
    shapes = blend_shapes(path, key=key)
    shape = _pick(shapes, shape, path, key)
    if rest is None:
        if shapes[shape] is None:
            raise SceneError("the blend shape is bound to no mesh", key=key, value=f"{path}:{shape}")
        rest = load_mesh({"name": path.stem, "path": str(path.resolve()), "prim": shapes[shape]},
                         base_dir=path.parent, key=key)
    offsets = blend_shape_offsets(path, shape, rest.vertex_count, key=key)
    # Offsets are vectors of the mesh's local space: only the linear part of its transform applies.
    return rest, rest.rest_points + offsets @ rest.to_world[:3, :3], shape
