"""The one interface every cell backend implements (simulated, VAL-II + Astek, KUKA RSI + ATI Net F/T).

The worker drives a cell like this (section 6.1's VAL-II program)::

    cell.connect()
    cell.tare()                      # sensor bias: zero force and moments, gravity removed
    cell.approach()                  # APPROS/MOVES PSTART: from a gap to the start of the path
    clock = cell.clock() or DeadlineClock(T)
    for k in range(N):
        late = clock.wait()          # the next 28 ms tick (the robot's interrupt on hardware)
        s = cell.read_force()        # the force measured at it
        ... law ... safety ...
        cell.send(u)                 # tool-z correction, mm, absolute w.r.t. the nominal path
    cell.depart()                    # DEPARTS 50: retract along -tool z
    cell.close()

Units: force N (+ = pushing), correction mm (+ = into the work), time ns (monotonic).
A backend raises :class:`CellError` (or a subclass) for link failures; the worker
turns those into a safety trip, never an exception out of the loop.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field


class CellError(RuntimeError):
    """The cell cannot do what was asked (link down, timeout, refused command)."""


@dataclass
class ForceSample:
    """One force reading.

    Attributes:
        force: Normal force along tool z, N (after tare). NaN if the sensor sent garbage.
        timestamp_ns: When it was measured, monotonic ns (time.monotonic_ns on this host).
        sequence: The sensor's own sample counter; the same value twice means a stale sample.
        fresh: False if no new sample arrived for this tick (the previous one is repeated).
        extra: Backend-specific readings (full wrench, simulated truth such as d and position).
    """

    force: float
    timestamp_ns: int
    sequence: int
    fresh: bool = True
    extra: dict = field(default_factory=dict)


@dataclass
class LinkHealth:
    """What the console shows about a cell's links."""

    connected: bool = False
    cycle_rate_hz: float | None = None
    late_replies: int = 0
    dropped_samples: int = 0
    last_sample_age_s: float | None = None
    detail: dict = field(default_factory=dict)


class TickClock(abc.ABC):
    """Something that paces the loop: the worker's deadline clock, or the robot's interrupts."""

    period_ns: int

    @abc.abstractmethod
    def wait(self) -> int:
        """Block until the next tick; return its lateness in ns (>= 0)."""


class Cell(abc.ABC):
    """A robot with a force sensor, seen from the loop."""

    name: str = "cell"

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def tare(self) -> None:
        """Bias the force sensor so that the current reading is zero (no contact)."""

    @abc.abstractmethod
    def approach(self) -> None:
        """Move to the start of the path (PSTART), out of contact or just touching."""

    def clock(self) -> TickClock | None:
        """The cell's own clock when the robot paces the loop (hardware); None for the worker's."""
        return None

    @abc.abstractmethod
    def read_force(self) -> ForceSample:
        """The force measured at this tick (call right after the clock's ``wait``)."""

    @abc.abstractmethod
    def send(self, correction_mm: float) -> None:
        """Send the tool-z correction for this tick, mm, absolute with respect to the nominal path."""

    @abc.abstractmethod
    def depart(self) -> None:
        """Retract along -tool z (DEPARTS); after it the tool is out of contact."""

    @abc.abstractmethod
    def close(self) -> None: ...

    def health(self) -> LinkHealth:
        return LinkHealth(connected=True)
