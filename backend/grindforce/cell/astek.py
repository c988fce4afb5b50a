"""The console's end of the Astek FS6 link: filter setting, bias, one polled sample per tick.

Each query carries a tag (0..255) that the sensor echoes, so an answer that
arrives after its query timed out is recognised and dropped instead of being
taken for the next tick's reading.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from . import astek_framer as af
from .base import CellError
from .config import AstekConfig
from .framing import FrameError
from .transport import SerialTransport


@dataclass
class AstekStats:
    queries: int = 0
    timeouts: int = 0
    late_answers: int = 0
    bad_frames: int = 0
    status_faults: int = 0


class AstekSession:
    def __init__(self, transport: SerialTransport, config: AstekConfig):
        self.transport = transport
        self.config = config
        self._decoder = af.decoder()
        self._tag = 0
        self.stats = AstekStats()

    def _read_until(self, match, timeout: float):
        """The first decoded message for which ``match`` is true, or None after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            data = self.transport.read(max(0.0, remaining))
            items = self._decoder.feed(data) if data else (self._decoder.flush() if self._decoder.pending else [])
            found = None
            for item in items:
                if isinstance(item, FrameError):
                    self.stats.bad_frames += 1
                elif found is None and match(item):
                    found = item
                elif isinstance(item, af.Sample):
                    self.stats.late_answers += 1
            if found is not None:
                return found
            if remaining <= 0:
                return None

    def _command(self, msg, type_code: int, what: str) -> None:
        self.transport.write(af.encode(msg))
        ack = self._read_until(lambda m: isinstance(m, af.Ack) and m.command == type_code,
                               self.config.command_timeout_s)
        if ack is None:
            raise CellError(f"Astek: no acknowledgement of {what} within {self.config.command_timeout_s:g} s")
        if ack.result != af.ACK_OK:
            raise CellError(f"Astek refused {what} (result {ack.result})")

    def set_filter(self, cutoff_hz: int) -> None:
        self._command(af.SetFilter(cutoff_hz), af.TYPE_FILTER, f"filter {cutoff_hz} Hz")

    def bias(self) -> None:
        """Zero all six readings at the current load (no contact: removes gravity, section 6.1)."""
        self._command(af.Bias(), af.TYPE_BIAS, "bias")

    def query(self) -> tuple[af.Sample, int] | None:
        """One sample and its arrival time (monotonic ns); None if none came within ``sample_timeout_s``."""
        self._tag = tag = (self._tag + 1) % 256
        self.stats.queries += 1
        self.transport.write(af.encode(af.Query(tag)))
        sample = self._read_until(lambda m: isinstance(m, af.Sample) and m.tag == tag, self.config.sample_timeout_s)
        if sample is None:
            self.stats.timeouts += 1
            return None
        if sample.status:
            self.stats.status_faults += 1
        return sample, time.monotonic_ns()
