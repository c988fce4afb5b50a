"""Deadline clock on absolute monotonic time, free-running clock, lateness statistics."""

import time

import numpy as np
import pytest

from grindforce.loop.clock import PERIOD_NS, DeadlineClock, FreeRunningClock, LatenessHistogram, lateness_summary


def test_period_is_the_28_ms_alter_cycle():
    assert PERIOD_NS == 28_000_000
    assert DeadlineClock().period_ns == PERIOD_NS


def test_ticks_never_come_before_their_deadline_and_stay_on_the_grid():
    period = 2_000_000
    clock = DeadlineClock(period, spin_ns=500_000)
    clock.start()
    first = clock.deadline_ns
    for k in range(15):
        deadline = clock.deadline_ns
        late = clock.wait()
        now = time.perf_counter_ns()
        assert now >= deadline and late >= 0
        assert now - deadline >= late
        if clock.missed == 0:
            assert deadline == first + k * period  # absolute: no drift from the work between ticks
        time.sleep(0.0003)  # some work inside the tick


def test_a_tick_later_than_a_period_skips_the_missed_grid_points():
    period = 2_000_000
    clock = DeadlineClock(period, spin_ns=0)
    clock.start()
    start = clock.deadline_ns
    time.sleep(3.5 * period * 1e-9)
    late = clock.wait()
    assert late >= 2 * period
    assert clock.missed == late // period >= 2
    nxt = clock.deadline_ns
    assert (nxt - start) % period == 0 and nxt > time.perf_counter_ns() - period


def test_free_running_clock_never_waits():
    clock = FreeRunningClock()
    clock.start()
    assert [clock.wait() for _ in range(5)] == [0] * 5


@pytest.mark.parametrize("kw", [{"period_ns": 0}, {"period_ns": 1000, "spin_ns": 1000}, {"spin_ns": -1}])
def test_bad_clock_arguments(kw):
    with pytest.raises(ValueError):
        DeadlineClock(**kw)


def test_histogram_percentiles_agree_with_numpy_to_a_bin():
    rng = np.random.default_rng(0)
    late = (rng.exponential(80_000, 5000)).astype(int)
    late[17] = 90_000_000  # beyond the last bin: the max is kept exactly
    h = LatenessHistogram(bin_ns=10_000, bins=5000)
    for x in late:
        h.add(int(x))
    for q in (50, 99):
        assert abs(h.percentile_ns(q) - np.percentile(late, q)) <= h.bin_ns
    s = h.summary()
    assert s["max_ms"] == late.max() * 1e-6 and s["ticks"] == late.size
    exact = lateness_summary(late * 1e-6, overrun_ms=14.0)
    assert exact["overruns"] == 1 and exact["max_ms"] == pytest.approx(90.0)


def test_empty_statistics():
    assert np.isnan(LatenessHistogram().percentile_ns(50))
    assert lateness_summary([], 14.0)["ticks"] == 0


class FakeTime:
    """perf_counter_ns and sleep on a scripted clock: a sleep ends ``oversleep`` ns after it was asked to, and the
    ``stall``-th clock read of a spin (counting from 1) comes ``stall_ns`` after the one before (the CPU taken)."""

    def __init__(self, now=10**9):
        self.now = now
        self.oversleep = 0
        self.stall_at = None
        self.stall_ns = 0
        self.reads = 0

    def perf_counter_ns(self):
        self.reads += 1
        self.now += 1_000  # 1 us a read
        if self.stall_at is not None and self.reads == self.stall_at:
            self.now += self.stall_ns
        return self.now

    def sleep(self, seconds):
        self.now += int(round(seconds * 1e9)) + self.oversleep


@pytest.fixture
def fake(monkeypatch):
    f = FakeTime()
    monkeypatch.setattr(time, "perf_counter_ns", f.perf_counter_ns)
    monkeypatch.setattr(time, "sleep", f.sleep)
    return f


def test_late_ticks_are_attributed_to_their_cause(fake):
    """A late tick says why: a sleep that ended after the deadline, the CPU lost while spinning, or a wait begun
    after the deadline; an on-time tick counts nothing, and the worst oversleep and spin gap are kept."""
    clock = DeadlineClock(4_000_000, spin_ns=1_500_000)
    clock.start()
    assert clock.wait() < 500_000 and clock.late_causes == {"entered_late": 0, "overslept": 0, "stalled_spinning": 0}
    fake.oversleep = 2_200_000  # the sleep ends 0.7 ms after the deadline
    assert clock.wait() > 500_000
    assert clock.late_causes["overslept"] == 1 and clock.max_oversleep_ns >= 2_200_000
    fake.oversleep = 0
    fake.reads, fake.stall_at, fake.stall_ns = 0, 5, 2_500_000  # lost 2.5 ms inside the spin (1 ms before it ends)
    assert clock.wait() > 500_000
    assert clock.late_causes["stalled_spinning"] == 1 and clock.max_spin_gap_ns >= 2_500_000
    fake.stall_at = None
    fake.now = clock.deadline_ns + 800_000  # the tick's work ran 0.8 ms past the next deadline
    assert clock.wait() > 500_000
    assert clock.late_causes == {"entered_late": 1, "overslept": 1, "stalled_spinning": 1}
    clock.start()
    assert sum(clock.late_causes.values()) == 0 and clock.max_oversleep_ns == clock.max_spin_gap_ns == 0
