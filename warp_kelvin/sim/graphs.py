"""CUDA graphs of a frame's launches: run eagerly the first time, captured the second, replayed after."""

from collections.abc import Callable, Hashable

import warp as wp


class GraphCache:
    """Captured launch sequences keyed by what they depend on (segment, step count, buffers).

    The first time a key comes its launches run eagerly (which loads the modules and packs the
    records); the second time they are captured as a CUDA graph; from then on the graph is
    replayed. Same kernels, same clock values: replay is bitwise the eager result.
    """

    def __init__(self, device: wp.Device) -> None:
        self.device = device
        self._graphs: dict[Hashable, wp.Graph | None] = {}  # key -> wp.Graph, or None once seen

    @property
    def captured(self) -> int:
        """How many launch sequences are held as captured graphs."""
        return sum(g is not None for g in self._graphs.values())

    def clear(self) -> None:
        self._graphs.clear()

    def run(self, key: Hashable, launch_all: Callable[[], None]) -> None:
        """Run ``launch_all()`` for ``key``: eagerly, by capturing it, or by replaying its graph."""
        if key not in self._graphs:
            self._graphs[key] = None
            launch_all()
            return
        graph = self._graphs[key]
        if graph is None:
            with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                launch_all()
            graph = self._graphs[key] = capture.graph
        wp.capture_launch(graph)
