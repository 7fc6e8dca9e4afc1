"""The device clock: the step times the step kernels read, so a frame's launches can be replayed.

Every step kernel reads (τ_a, τ_b, τ_c, h) from clock[slot : slot + 4] instead of taking them as
launch arguments: with the times in device memory, a frame's launches can be captured once as a
CUDA graph and replayed with new times.
"""

from collections.abc import Sequence

import numpy as np
import warp as wp

from warp_kelvin.kernels.integrators import CLOCK_STRIDE


class DeviceClock:
    """clock[4 s : 4 s + 4] = (tau_a, tau_b, tau_c, h) of step s of a launch sequence.

    Args:
        scalar: the Warp scalar type of the simulation's precision.
        device: the Warp device.
    """

    stride = CLOCK_STRIDE

    def __init__(self, scalar: type, device: wp.Device) -> None:
        self.scalar = scalar
        self.device = device
        self.array: wp.array | None = None
        self._host: wp.array | None = None
        self._view: np.ndarray | None = None
        self._uploaded: wp.Event | None = None

    def write(self, entries: Sequence[Sequence[float]]) -> bool:
        """Write one entry per step; returns True when the array had to grow (a new allocation:
        graphs captured with the old one must be dropped).

        On CUDA the values go through a pinned host buffer with an asynchronous upload; before the
        buffer is rewritten, the previous upload is waited for (it has long finished in practice).
        """
        values = np.asarray(entries, dtype=np.float64).reshape(-1)
        grown = self.array is None or self.array.shape[0] < len(values)
        if grown:
            size = max(len(values), 4 * CLOCK_STRIDE)
            self.array = wp.zeros(size, dtype=self.scalar, device=self.device)
            self._host = wp.zeros(size, dtype=self.scalar, device="cpu", pinned=self.device.is_cuda)
            self._view = self.array.numpy() if not self.device.is_cuda else self._host.numpy()
            self._uploaded = None
        view = self._view
        assert view is not None  # allocated with the array
        if not self.device.is_cuda:
            view[: len(values)] = values
            return grown
        if self._uploaded is not None:
            wp.synchronize_event(self._uploaded)
        view[: len(values)] = values
        wp.copy(self.array, self._host, count=len(values))
        self._uploaded = self.device.stream.record_event()
        return grown
