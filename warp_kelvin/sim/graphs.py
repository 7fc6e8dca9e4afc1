"""CUDA graphs of a frame's launches: run eagerly the first time, captured the second, replayed after."""

import warp as wp


class GraphCache:
    """Captured launch sequences keyed by what they depend on (segment, step count, buffers).

    The first time a key comes its launches run eagerly (which loads the modules and packs the
    records); the second time they are captured as a CUDA graph; from then on the graph is
    replayed. Same kernels, same clock values: replay is bitwise the eager result.
    """

    def __init__(self, device):
        self.device = device
        self._graphs = {}  # key -> wp.Graph, or None once seen

    @property
    def captured(self) -> int:
        """How many launch sequences are held as captured graphs."""
        return sum(g is not None for g in self._graphs.values())

    def clear(self):
        self._graphs.clear()

    def run(self, key, launch_all):
        """Run ``launch_all()`` for ``key``: eagerly, by capturing it, or by replaying its graph."""
        graph = self._graphs.get(key, False)
        if graph is False:
            self._graphs[key] = None
            launch_all()
            return
        if graph is None:
            with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                launch_all()
            graph = self._graphs[key] = capture.graph
        wp.capture_launch(graph)
