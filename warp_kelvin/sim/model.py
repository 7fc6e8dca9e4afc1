"""The brush model: what a simulation is made of, independent of how it is stepped."""

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SceneError
from ..material import Material
from .arguments import check_brushes, check_count, check_material

MAX_VERTICES = 2**31 - 1  # vertex indices are int32


@dataclass
class BrushModel:
    """Brush events, the material and the vertices they act on.

    Attributes:
        brushes: the brush events (``wk.brush_from_dict`` or the brush classes), in order.
        material: ``wk.Material``.
        vertex_count: N, the number of vertices.
        mesh_index: (N,) int32, the mesh each vertex belongs to (default: all mesh 0).
        mesh_names: names of the meshes, in index order, to resolve brush ``targets``.
        mesh_offsets: mesh name -> index of its first vertex, to resolve ``anchor``s (default: 0).
        pin_regions: brush index -> global vertex indices of its ``pins_from`` region.
        scene_size: largest |coordinate| of the rest pose (≥ 1 is used), for tolerances.
    """

    brushes: list[Any]
    material: Material
    vertex_count: int
    mesh_index: np.ndarray | None = None
    mesh_names: tuple[str, ...] = ("mesh",)
    mesh_offsets: dict[str, int] = field(default_factory=dict)
    pin_regions: dict[int, np.ndarray] = field(default_factory=dict)
    scene_size: float = 1.0

    def __post_init__(self) -> None:
        self.brushes = check_brushes(self.brushes)
        self.material = check_material(self.material)
        self.vertex_count = check_count(self.vertex_count, key="vertex_count", high=MAX_VERTICES)
        self.mesh_names = tuple(self.mesh_names)
        if self.mesh_index is None:
            self.mesh_index = np.zeros(self.vertex_count, dtype=np.int32)
        self.mesh_index = np.asarray(self.mesh_index, dtype=np.int32)
        if self.mesh_index.shape != (self.vertex_count,):
            raise SceneError("one mesh index per vertex is needed", key="mesh_index", value=self.mesh_index.shape,
                             allowed=f"({self.vertex_count},)")
        self.mesh_offsets = dict(self.mesh_offsets) or {name: 0 for name in self.mesh_names}
        self.pin_regions = dict(self.pin_regions)
