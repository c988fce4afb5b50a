"""Clocks that pace the loop: a deadline clock on absolute monotonic time, and a free-running one.

The deadline clock keeps tick k on the grid ``t0 + (k + 1) T`` of
:func:`time.perf_counter_ns` (monotonic, the finest clock on Linux), so errors do
not accumulate: it sleeps until ``spin_ns`` short of the deadline (the scheduler
may wake a sleeper late by a fraction of a millisecond), then spins on the clock
to finish precisely. Each :meth:`DeadlineClock.wait` returns that tick's lateness
(ns after its deadline). If a tick comes later than a whole period, the missed
grid points are skipped, not caught up in a burst: a robot's interrupts do not
queue either; :attr:`DeadlineClock.missed` counts them.

On hardware the robot paces the loop and the cell provides the clock
(:meth:`grindforce.cell.base.Cell.clock`); both implement
:class:`~grindforce.cell.base.TickClock`.
"""

from __future__ import annotations

import time

import numpy as np

from ..cell.base import TickClock
from ..control import units

PERIOD_NS = int(round(units.SAMPLE_PERIOD * 1e9))
"""28 ms, the VAL-II ALTER cycle."""
DEFAULT_SPIN_NS = 1_500_000
"""Sleep until 1.5 ms before the deadline, then spin."""
ATTRIBUTE_NS = 500_000
"""A tick more than 0.5 ms late is attributed to a cause (:attr:`DeadlineClock.late_causes`)."""
LATE_CAUSES = ("entered_late", "overslept", "stalled_spinning")
"""Why a tick was late: the wait began after the deadline (the previous tick's work, or the thread lost the CPU
before it), the sleep returned after the deadline (the OS or the hypervisor woke the thread late), or the thread
lost the CPU while it spun (it was running: an interrupt, another thread of higher priority, or the host
preempting the virtual CPU)."""


class DeadlineClock(TickClock):
    """Ticks on absolute deadlines: sleep short of each, then spin to it.

    Args:
        period_ns: Tick period, ns (28 ms).
        spin_ns: How long before a deadline to stop sleeping and start spinning, ns.
    """

    def __init__(self, period_ns: int = PERIOD_NS, spin_ns: int = DEFAULT_SPIN_NS):
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        if not 0 <= spin_ns < period_ns:
            raise ValueError(f"spin_ns must be in [0, period_ns), got {spin_ns}")
        self.period_ns = int(period_ns)
        self.spin_ns = int(spin_ns)
        self.missed = 0
        """Grid points skipped because a tick came more than a period late."""
        self.late_causes = dict.fromkeys(LATE_CAUSES, 0)
        """Ticks more than ATTRIBUTE_NS late, by cause (:data:`LATE_CAUSES`)."""
        self.max_oversleep_ns = 0
        """The latest a sleep returned after the time it was asked to end, ns (the OS's wake-up latency)."""
        self.max_spin_gap_ns = 0
        """The longest gap between two clock reads of a spin, ns (the CPU taken from a running thread)."""
        self._deadline: int | None = None

    def start(self) -> None:
        """Anchor the grid: the first tick is one period from now."""
        self._deadline = time.perf_counter_ns() + self.period_ns
        self.missed = 0
        self.late_causes = dict.fromkeys(LATE_CAUSES, 0)
        self.max_oversleep_ns = self.max_spin_gap_ns = 0

    @property
    def deadline_ns(self) -> int | None:
        """perf_counter_ns of the next tick."""
        return self._deadline

    def wait(self) -> int:
        if self._deadline is None:
            self.start()
        now_ns = time.perf_counter_ns
        deadline: int = self._deadline  # type: ignore[assignment]  # set by start()
        entered = now_ns()
        woke = entered
        remaining = deadline - entered
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) * 1e-9)
            woke = now_ns()
            over = woke - (deadline - self.spin_ns)
            if over > self.max_oversleep_ns:
                self.max_oversleep_ns = over
        prev = woke
        gap = 0
        while True:
            now = now_ns()
            if now - prev > gap:
                gap = now - prev
            prev = now
            if now >= deadline:
                break
        if gap > self.max_spin_gap_ns:
            self.max_spin_gap_ns = gap
        late = now - deadline
        if late > ATTRIBUTE_NS:
            cause = "entered_late" if entered >= deadline else "overslept" if woke >= deadline else "stalled_spinning"
            self.late_causes[cause] += 1
        nxt = deadline + self.period_ns
        if now >= nxt:  # more than a period late: skip the grid points already gone
            skipped = (now - deadline) // self.period_ns
            self.missed += skipped
            nxt = deadline + (skipped + 1) * self.period_ns
        self._deadline = nxt
        return late


class FreeRunningClock(TickClock):
    """No waiting: ticks back to back (tests, batch studies). Lateness is always 0."""

    def __init__(self, period_ns: int = PERIOD_NS):
        self.period_ns = int(period_ns)
        self.missed = 0

    def wait(self) -> int:
        return 0


class LatenessHistogram:
    """Tick lateness in fixed bins, O(1) per tick, for live percentiles without sorting.

    Args:
        bin_ns: Bin width, ns (10 us).
        bins: Number of bins; later ticks land in the last one (their maximum is kept exactly).
    """

    def __init__(self, bin_ns: int = 10_000, bins: int = 5_000):
        self.bin_ns = int(bin_ns)
        self.counts = [0] * int(bins)
        self.n = 0
        self.max_ns = 0
        self.total_ns = 0
        self._last = len(self.counts) - 1

    def add(self, late_ns: int) -> None:
        i = late_ns // self.bin_ns
        self.counts[i if i < self._last else self._last] += 1
        self.n += 1
        self.total_ns += late_ns
        if late_ns > self.max_ns:
            self.max_ns = late_ns

    def percentile_ns(self, q: float) -> float:
        """Upper edge of the bin holding the q-th percentile (q in 0..100), ns; NaN if empty."""
        if not self.n:
            return float("nan")
        c = np.cumsum(self.counts)
        i = int(np.searchsorted(c, q / 100.0 * self.n, side="left"))
        return float(min((i + 1) * self.bin_ns, self.max_ns))

    def summary(self) -> dict:
        """p50, p99, max and mean lateness, ms."""
        ms = 1e-6
        return {
            "ticks": self.n,
            "p50_ms": self.percentile_ns(50) * ms,
            "p99_ms": self.percentile_ns(99) * ms,
            "max_ms": self.max_ns * ms if self.n else float("nan"),
            "mean_ms": self.total_ns / self.n * ms if self.n else float("nan"),
        }


def lateness_summary(lateness_ms, overrun_ms: float) -> dict:
    """Exact p50, p99, max and mean of per-tick lateness (ms), and the ticks later than ``overrun_ms``."""
    a = np.asarray(lateness_ms, dtype=float)
    a = a[np.isfinite(a)]
    if not a.size:
        return {"ticks": 0, "p50_ms": None, "p99_ms": None, "max_ms": None, "mean_ms": None, "overruns": 0}
    p50, p99 = np.percentile(a, [50, 99])
    return {"ticks": int(a.size), "p50_ms": float(p50), "p99_ms": float(p99), "max_ms": float(a.max()),
            "mean_ms": float(a.mean()), "overruns": int(np.count_nonzero(a > overrun_ms))}


__all__ = ["DeadlineClock", "FreeRunningClock", "LatenessHistogram", "lateness_summary", "PERIOD_NS", "LATE_CAUSES",
           "ATTRIBUTE_NS"]
