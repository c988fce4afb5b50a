"""Small pieces every hardware cell shares: a rate meter, a stale-sample guard, correction limits."""

from __future__ import annotations

import collections
import math
import time

from typing import Callable

from .base import CellError, ForceSample, TickClock


class RateMeter:
    """Events per second over the last ``window`` events (monotonic ns time stamps)."""

    def __init__(self, window: int = 64):
        self._times: collections.deque[int] = collections.deque(maxlen=window)

    def mark(self, t_ns: int) -> None:
        self._times.append(t_ns)

    def reset(self) -> None:
        self._times.clear()

    @property
    def hz(self) -> float | None:
        if len(self._times) < 2 or self._times[-1] == self._times[0]:
            return None
        return (len(self._times) - 1) * 1e9 / (self._times[-1] - self._times[0])


class StaleGuard:
    """Repeats the last good sample (``fresh=False``) for a few ticks, then raises CellError.

    Args:
        max_stale: Consecutive stale ticks allowed; one more raises.
        what: Names the sensor in the error message.
    """

    def __init__(self, max_stale: int, what: str):
        self.max_stale = max_stale
        self.what = what
        self.last: ForceSample | None = None
        self.consecutive = 0
        self.total = 0

    def good(self, sample: ForceSample) -> ForceSample:
        self.last = sample
        self.consecutive = 0
        return sample

    def stale(self, reason: str) -> ForceSample:
        self.consecutive += 1
        self.total += 1
        if self.last is None or self.consecutive > self.max_stale:
            raise CellError(f"{self.what}: {reason} ({self.consecutive} tick(s) without a new sample)")
        last = self.last
        return ForceSample(force=last.force, timestamp_ns=last.timestamp_ns, sequence=last.sequence,
                           fresh=False, extra={**last.extra, "stale_reason": reason})

    def age_s(self) -> float | None:
        if self.last is None:
            return None
        return (time.monotonic_ns() - self.last.timestamp_ns) / 1e9


def check_total(correction_mm: float, lower_mm: float, upper_mm: float) -> float:
    """The correction if it is finite and inside [lower, upper] mm; CellError (refused) otherwise."""
    u = float(correction_mm)
    if not math.isfinite(u):
        raise CellError(f"correction {u!r} mm is not finite: refused")
    if not lower_mm <= u <= upper_mm:
        raise CellError(f"correction {u:.4f} mm outside the link's limits [{lower_mm}, {upper_mm}] mm: refused")
    return u


class RobotClock(TickClock):
    """Ticks when the robot says so (its interrupt, its cycle counter).

    ``wait`` never raises: when the tick does not come (link silent, robot off the
    path, too many late cycles) it returns the time it waited and keeps the
    CellError, which the cell raises from the next ``read_force`` (see
    :meth:`raise_failure`), the call every worker guards.

    Args:
        next_tick: Blocks until the robot's next tick; returns its lateness, ns.
        period_s: The tick period, s.
    """

    def __init__(self, next_tick: Callable[[], int], period_s: float):
        self._next_tick = next_tick
        self.period_ns = int(round(period_s * 1e9))
        self.failure: CellError | None = None

    def wait(self) -> int:
        started = time.monotonic_ns()
        try:
            lateness = self._next_tick()
        except CellError as exc:
            self.failure = exc
            return time.monotonic_ns() - started
        self.failure = None
        return lateness

    def raise_failure(self) -> None:
        if self.failure is not None:
            raise self.failure
