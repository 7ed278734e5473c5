"""A median (or any quantile) of many latencies in fixed memory, for the summary line of a long run."""

from __future__ import annotations

import math


class LatencyHistogram:
    """Median of many latencies in fixed memory: bins 0.1% wide on a log scale.

    From 10 us to about 3.6 hours in 21,000 bins, so a slow board is not cut off and a
    run of a million frames keeps no list of them.
    """

    SMALLEST_S = 1e-5
    GROWTH = 1.001
    BINS = 21_000

    def __init__(self) -> None:
        self.counts = [0] * self.BINS
        self.total = 0

    def add(self, seconds: float) -> None:
        ratio = max(seconds, self.SMALLEST_S) / self.SMALLEST_S
        self.counts[min(int(math.log(ratio, self.GROWTH)), self.BINS - 1)] += 1
        self.total += 1

    def median(self) -> float:
        """Seconds, within 0.05% (the middle of the middle value's bin); NaN when empty."""
        return self.quantile(0.5)

    def quantile(self, q: float) -> float:
        """Seconds at quantile q in (0, 1] (the nearest rank), within 0.05%; NaN when empty."""
        if not self.total:
            return float("nan")
        rank = max(1, math.ceil(q * self.total))  # q = 0.5: the (n + 1) // 2-th value
        seen = 0
        for index, count in enumerate(self.counts):  # noqa: B007 (index: the bin it stops at, used below)
            seen += count
            if seen >= rank:
                break
        return self.SMALLEST_S * float(self.GROWTH ** (index + 0.5))
