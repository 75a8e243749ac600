"""Pure per-tick monitors: progress (stuck), geofence, loop timing statistics."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from mapof_service.core.progress import Progress

__all__ = ["LoopStats", "LoopStatsSnapshot", "Progress", "geofence_breach"]


def geofence_breach(
    *, x_m: float, y_m: float, alt_rel_m: float, max_distance_m: float, max_altitude_m: float
) -> str | None:
    """A description of the breach, or ``None`` inside the fence."""
    distance = math.hypot(x_m, y_m)
    if distance > max_distance_m:
        return f"distance {distance:.1f} m from origin > {max_distance_m:g} m"
    if alt_rel_m > max_altitude_m:
        return f"altitude {alt_rel_m:.1f} m > {max_altitude_m:g} m"
    return None


@dataclass(frozen=True, slots=True)
class LoopStatsSnapshot:
    """Loop timing over the recent window."""

    ticks: int
    missed_ticks: int
    tick_rate_hz: float
    period_error_p50_ms: float
    period_error_p99_ms: float
    period_error_max_ms: float
    compute_p50_ms: float
    compute_p99_ms: float
    compute_max_ms: float


def _percentile(sorted_values: list[float], fraction: float) -> float:
    if not sorted_values:
        return 0.0
    index = min(len(sorted_values) - 1, max(0, math.ceil(fraction * len(sorted_values)) - 1))
    return sorted_values[index]


class LoopStats:
    """Rolling window of per-tick period error (|actual − scheduled start|) and compute time."""

    def __init__(self, window: int = 400) -> None:
        self._period_error_s: deque[float] = deque(maxlen=window)
        self._compute_s: deque[float] = deque(maxlen=window)
        self._starts_s: deque[float] = deque(maxlen=window)
        self.ticks = 0
        self.missed_ticks = 0
        self._cached: LoopStatsSnapshot | None = None

    def record(self, *, start_s: float, period_error_s: float, compute_s: float) -> None:
        """Record one tick."""
        self.ticks += 1
        self._starts_s.append(start_s)
        self._period_error_s.append(abs(period_error_s))
        self._compute_s.append(compute_s)
        self._cached = None

    @property
    def last_compute_s(self) -> float:
        """Compute time of the last recorded tick, seconds (0 before the first)."""
        return self._compute_s[-1] if self._compute_s else 0.0

    def record_missed(self, count: int) -> None:
        """Count ticks skipped because the loop fell more than a period behind."""
        self.missed_ticks += count

    def snapshot(self) -> LoopStatsSnapshot:
        """Statistics of the current window (cached until the next tick)."""
        if self._cached is not None:
            return self._cached
        errors = sorted(self._period_error_s)
        computes = sorted(self._compute_s)
        rate = 0.0
        if len(self._starts_s) >= 2:
            span = self._starts_s[-1] - self._starts_s[0]
            rate = (len(self._starts_s) - 1) / span if span > 0 else 0.0
        self._cached = LoopStatsSnapshot(
            ticks=self.ticks,
            missed_ticks=self.missed_ticks,
            tick_rate_hz=rate,
            period_error_p50_ms=1e3 * _percentile(errors, 0.5),
            period_error_p99_ms=1e3 * _percentile(errors, 0.99),
            period_error_max_ms=1e3 * (errors[-1] if errors else 0.0),
            compute_p50_ms=1e3 * _percentile(computes, 0.5),
            compute_p99_ms=1e3 * _percentile(computes, 0.99),
            compute_max_ms=1e3 * (computes[-1] if computes else 0.0),
        )
        return self._cached
