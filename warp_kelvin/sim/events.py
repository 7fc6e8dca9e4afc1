"""Brush events that refer to the mesh, resolved when they start.

An ``anchor`` centre becomes the anchored vertex's simulated position at the event start; a
``pins_from`` region becomes explicit pins at its vertices' positions then, thinned to half the
brush radius apart (the residual of the pinned field over the whole region is kept).
"""

from typing import TYPE_CHECKING

import numpy as np
import warp as wp

from ..brushes.pins import thin
from ..errors import SceneError

if TYPE_CHECKING:
    from .model import BrushModel


class Events:
    """The brush list of a simulation, with anchors and pin regions resolved as their events start.

    Args:
        model: the ``BrushModel`` (its brushes are copied; the model is not changed).
    """

    def __init__(self, model: "BrushModel") -> None:
        self.brushes = list(model.brushes)
        self.material = model.material
        self.mesh_offsets = model.mesh_offsets
        self.pin_regions = model.pin_regions
        self.pin_residuals: dict[str, float] = {}

    def due(self, t: float) -> list[int]:
        """Indices of brushes starting by time t whose anchor or pin region is still unresolved."""
        return [i for i, b in enumerate(self.brushes)
                if b.start <= t and (b.anchor is not None or getattr(b, "pins_from", None) is not None)]

    def resolve(self, state: wp.array, t: float) -> bool:
        """Resolve every due brush from the positions in ``state``; returns True when a brush changed
        (packed records must then be rebuilt)."""
        due = self.due(t)
        if not due:
            return False
        points = state.numpy().reshape(-1, 3).astype(np.float64)
        for i in due:
            brush = self.brushes[i]
            try:
                if brush.anchor is not None:
                    brush = brush.anchored(points[self.mesh_offsets[brush.anchor.mesh] + brush.anchor.vertex])
                if getattr(brush, "pins_from", None) is not None:
                    region = points[self.pin_regions[i]]
                    brush = brush.with_pins(thin(region, 0.5 * brush.radius))
                    self.pin_residuals[brush.name or f"brush {i}"] = brush.pin_residual(self.material, region,
                                                                                        time=brush.start)
            except SceneError as err:  # pins placed where the brush starts (its region, its anchor): say whose
                if getattr(self.brushes[i], "pins_from", None) is not None and (err.key or "").startswith("pins"):
                    # the pins are the region's thinned vertices, not a key of the scene: name the region
                    err = type(err)(f"{err.reason} (among the pins thinned from the region, at t = "
                                    f"{self.brushes[i].start:g} s)", key="pins_from",
                                    allowed=err.allowed or "a region whose thinned vertices make a solvable pin system")
                raise (err if err.brush is not None else err.located(brush=(i, self.brushes[i].name))) from None
            self.brushes[i] = brush
        return True
