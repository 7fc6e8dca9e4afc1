"""CPU launches split over Python threads on disjoint vertex slices.

Warp releases the GIL during CPU launches and every vertex is independent, so slices launched
from threads run in parallel and give bitwise the result of one launch. Slice edges fall on
multiples of both CPU lane kernels' blocks (32 vertices for static segments, 16 for dynamic ones):
every vertex keeps its SIMD lane.

One slice a thread. Slices taken in turn (4 a thread, the faster thread taking more) were tried
against fixed halves on this shared 2-core machine, in turns, 30 runs of 1M × 16 grabs: runs
under 1.7× one thread, 8 of 30 against 9 of 30, medians 1.82–1.85× against 1.69–1.93×
(benchmarks/cpu_2core_threads_slices_ab.json): no better, and 3 % slower in the good runs (more
launches), so the halves stayed.
"""

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from warp_kelvin.kernels.dynamic_lanes import CPU_LANES as DYNAMIC_CPU_LANES
from warp_kelvin.kernels.grab import CPU_LANES as STATIC_CPU_LANES
from warp_kelvin.kernels.modules import device_modules

# Fewer vertices than this per thread are not split: at 20k vertices × 4 grabs a step takes about
# 0.3 ms and two threads ran it 0.69–0.97× as fast as one (measured on 2 cores); at 100k, 1.3–1.4×.
MIN_SLICE_VERTICES = 32_768
# slice edges fall on multiples of this: a whole block of the static and of the dynamic lane kernels
CPU_LANES = math.lcm(STATIC_CPU_LANES, DYNAMIC_CPU_LANES)


class SliceRunner:
    """Runs ``launch(slice)`` over the vertex array: whole, or in ``threads`` slices on the CPU.

    Args:
        vertex_count: N.
        threads: the number of threads (1: launch directly).
        device: the Warp device (CUDA launches are never split).
    """

    def __init__(self, vertex_count: int, *, threads: int, device: wp.Device) -> None:
        self.vertex_count = vertex_count
        self.threads = int(threads)
        self.device = device
        self._pool: ThreadPoolExecutor | None = None
        if self.threads > 1 and not device.is_cuda:
            for module in device_modules(device):  # built before any thread launches
                wp.load_module(module, device=device)

    def __call__(self, launch: Callable[[slice], object]) -> None:
        n = self.vertex_count
        threads = min(self.threads, n // MIN_SLICE_VERTICES)  # a thread hand-off costs more than a small slice
        if threads <= 1 or self.device.is_cuda:
            launch(slice(0, n))
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self.threads - 1, thread_name_prefix="warp-kelvin")
        edges = np.linspace(0, n // CPU_LANES, threads + 1).astype(int) * CPU_LANES
        edges[-1] = n
        slices = [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
        futures = [self._pool.submit(launch, sl) for sl in slices[1:]]
        launch(slices[0])  # the calling thread takes the first slice itself: one hand-off fewer
        for f in futures:
            f.result()

    def close(self) -> None:
        """Shut the thread pool down (a later call starts a new one)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
