"""Wall-clock time per phase of the step (neighbours, pressure, forces, integrate, output)."""
from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager

import warp as wp


class PhaseTimers:
    """Accumulates seconds per named phase; with `synchronize`, waits for the device at each boundary
    so GPU time lands in the right phase (CPU launches are synchronous anyway)."""

    def __init__(self, device: str, *, synchronize: bool = False):
        self.device = device
        self.synchronize = synchronize
        self.seconds: dict[str, float] = defaultdict(float)
        self._paused = 0

    @contextmanager
    def paused(self):
        """No timing (and no device waits) inside: while a step is being captured into a graph."""
        self._paused += 1
        try:
            yield
        finally:
            self._paused -= 1

    @contextmanager
    def phase(self, name: str):
        if self._paused:
            yield
            return
        if self.synchronize:
            wp.synchronize_device(self.device)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            if self.synchronize:
                wp.synchronize_device(self.device)
            self.seconds[name] += time.perf_counter() - t0

    def reset(self) -> None:
        self.seconds.clear()
