"""The plant's random streams: unit-normal draws of the hub disturbance (per integrated period) and of the
measurement noise (per sample), indexed by the sample k, for the plant node (flexlink_sim)."""

from __future__ import annotations

import numpy as np


class UnitNormals:
    """Unit-normal draws of the disturbance (per integrated period) and the noise (per sample), by k.

    With a known number of periods (duration > 0) they are the sequences of flexlink.sim.simulate: all
    disturbance draws, then all noise draws, from ``default_rng(seed)``, so a node run reproduces the batch
    run. Without one (duration = 0) they come in blocks of BLOCK from two streams spawned from ``seed``,
    and only the block of the latest k is kept (k only grows): a run without end must not grow with it.
    """

    BLOCK = 4096

    def __init__(self, seed: int, steps: int | None) -> None:
        if steps is not None:
            rng = np.random.default_rng(seed)
            self._values = [rng.standard_normal(steps), rng.standard_normal(steps)]
            self._streams = None
        else:
            seeds = np.random.SeedSequence(seed).spawn(2)
            self._streams = [np.random.default_rng(s) for s in seeds]
            self._values = [np.empty(0), np.empty(0)]
        self._block = [-1, -1]  # the block each stream holds (streams only)

    def disturbance(self, k: int) -> float:
        return self._draw(0, k)

    def noise(self, k: int) -> float:
        return self._draw(1, k)

    def _draw(self, stream: int, k: int) -> float:
        if self._streams is None:
            if k >= len(self._values[stream]):
                raise IndexError(f"period {k} is beyond the run's duration")
            return float(self._values[stream][k])
        block, i = divmod(k, self.BLOCK)
        if block != self._block[stream]:
            if block < self._block[stream]:
                raise IndexError(f"period {k} is before the kept block {self._block[stream]}")
            gen = self._streams[stream]
            for _ in range(block - self._block[stream] - 1):  # blocks passed over: drawn and dropped
                gen.standard_normal(self.BLOCK)
            self._values[stream], self._block[stream] = gen.standard_normal(self.BLOCK), block
        return float(self._values[stream][i])
