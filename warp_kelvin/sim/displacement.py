"""``wk.displacement``: the summed field of a list of brushes at given points."""

import numpy as np
import warp as wp

from warp_kelvin.kernels import launch_evaluate, launch_evaluate_grabs

from ..errors import SceneError
from ..material import Material
from .arguments import check_brushes, check_device, check_material, check_points, check_precision, check_time
from .packing import PRECISIONS, compact_grabs, pack, to_device


def _as_points(points: object, precision: str) -> np.ndarray:
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise SceneError("points must have shape (N, 3)", key="points", value=pts.shape, allowed="(N, 3)")
    if not np.all(np.isfinite(pts)):
        raise SceneError("points must be finite", key="points", allowed="finite numbers")
    return np.ascontiguousarray(pts, dtype=PRECISIONS[precision].numpy)


def displacement(brushes: object, points: object, *, material: Material, time: float | None = None,
                 device: "str | wp.Device" = "cpu", precision: str = "float64") -> np.ndarray:
    """The summed displacement of ``brushes`` at ``points``.

    For a static brush this is its generator (velocity × duration) with the centre at
    ``center`` (the first path knot); ``time`` is ignored. For a dynamic brush it is
    u(x, time − start), every load term of its profile included.

    Args:
        brushes: a brush or a sequence of brushes (``wk.brush_from_dict`` or the classes).
        points: (N, 3) array-like, scene units.
        material: ``wk.Material``.
        time: seconds (for dynamic brushes; ignored by static ones).
        device: Warp device, ``"cpu"`` or ``"cuda:N"``.
        precision: ``"float64"`` (default) or ``"float32"``.

    Returns:
        (N, 3) NumPy array of the given precision, scene units.
    """
    brushes = check_brushes(brushes)
    material = check_material(material)
    check_precision(precision)
    time = check_time(time, key="time", optional=True)
    device = check_device(device)
    pts = _as_points(check_points(points), precision)
    types = PRECISIONS[precision]
    vec, dtype, scalar = types.vec3, types.numpy, types.scalar
    if time is None and any(b.dynamic for b in brushes):
        raise SceneError("a dynamic brush needs time= (seconds)", key="time", value=None, allowed="a number ≥ 0")
    for b in brushes:
        if getattr(b, "pins_from", None) is not None or b.anchor is not None:
            raise SceneError("anchor and pins_from refer to a mesh: simulate the brush in a scene",
                             key="anchor" if b.anchor is not None else "pins_from")
    packed = [record for b in brushes for record in pack(b, material, time=b.start, velocity=False)]
    points_d = wp.array(pts, dtype=vec, device=device)
    out = wp.zeros(len(pts), dtype=vec, device=device)
    grabs = compact_grabs(packed, precision=precision, device=device)
    if grabs is not None:  # plain grabs are static: the time does not enter
        launch_evaluate_grabs(grabs, 0.0, points_d, out, device=device)
    else:
        records = to_device(packed, precision=precision, device=device)
        targets = wp.zeros((len(packed), 1), dtype=wp.uint8, device=device)
        mesh_index = wp.zeros(len(pts), dtype=wp.int32, device=device)
        launch_evaluate(records, targets, mesh_index, scalar(0.0 if time is None else time), points_d, out,
                        device=device)
    return out.numpy().astype(dtype, copy=False).reshape(-1, 3)
