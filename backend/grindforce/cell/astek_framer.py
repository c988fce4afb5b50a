"""The Astek FS6 six-axis force/torque sensor's serial protocol: pure encode/decode, no I/O.

The thesis used an Astek FS6-120A-200 (section 4): strain gauges filtered by a
third-order 120 Hz analog low-pass, then a second-order digital filter whose
cutoff is selectable from 240 Hz down to 15 Hz; the computer commanded a bias
("set the measured output of all forces and moments to zero", section 6.1)
before each experiment. The wire format is not in the thesis: this module is
the product's definition of it, in one place so that it can be changed to match
the sensor's manual (docs/hardware.md has the same tables).

Framing (:mod:`grindforce.cell.framing`): ``0x5A | LEN | TYPE | BODY | SUM``,
SUM = the byte that makes the 8-bit sum of LEN, TYPE, BODY and SUM zero.
Default line: 115200 baud 8N1. The console polls: one :class:`Query` per tick,
one :class:`Sample` back.
"""

from __future__ import annotations

from dataclasses import dataclass

from .framing import FrameFormat, MessageCodec, sum8_complement

START = 0x5A
BAUDRATE = 115200
FORMAT = FrameFormat(start=START, checksum=sum8_complement, check_size=1, max_payload=32)

COUNTS_PER_NEWTON = 10.0
"""Default force scale: 1 count = 0.1 N (the thesis' integer dN)."""
COUNTS_PER_NEWTON_METRE = 100.0
"""Default torque scale: 1 count = 0.01 N m."""
FILTER_CUTOFFS_HZ = (15, 30, 60, 120, 240)
"""The digital filter's selectable cutoffs (section 5: 240 Hz down to 15 Hz)."""

# Sample.status bits; any non-zero status means the reading must not be used.
STATUS_OVERLOAD = 0x01
"""A gauge is saturated (force or moment beyond the sensor's range)."""
STATUS_GAUGE_FAULT = 0x02
"""A strain-gauge bridge is open or shorted."""
STATUS_NOT_READY = 0x04
"""Bias or filter change in progress."""
STATUS_NAMES = {STATUS_OVERLOAD: "overload", STATUS_GAUGE_FAULT: "gauge fault", STATUS_NOT_READY: "not ready"}

ACK_OK = 0
ACK_BAD_ARGUMENT = 1

INT16 = (-32768, 32767)


@dataclass(frozen=True)
class Query:
    """Ask for one sample; ``tag`` (0..255) is echoed so a late answer can be told apart."""

    tag: int


@dataclass(frozen=True)
class Bias:
    """Zero all six readings at the current load (tare)."""


@dataclass(frozen=True)
class SetFilter:
    """Set the digital filter's cutoff, Hz (one of FILTER_CUTOFFS_HZ)."""

    cutoff_hz: int


@dataclass(frozen=True)
class Sample:
    """One reading: forces Fx, Fy, Fz and moments Tx, Ty, Tz in counts (sensor frame).

    Attributes:
        tag: The query's tag.
        sequence: The sensor's conversion counter, modulo 2**16.
        status: 0, or STATUS_* bits.
    """

    tag: int
    sequence: int
    status: int
    fx: int
    fy: int
    fz: int
    tx: int
    ty: int
    tz: int

    def counts(self) -> tuple[int, int, int, int, int, int]:
        return (self.fx, self.fy, self.fz, self.tx, self.ty, self.tz)


@dataclass(frozen=True)
class Ack:
    """The answer to Bias or SetFilter: ``command`` = its TYPE byte, ``result`` = ACK_*."""

    command: int
    result: int


TYPE_BIAS = ord("B")
TYPE_FILTER = ord("F")

CODEC = MessageCodec(
    FORMAT,
    {
        Query: (ord("Q"), "B"),
        Bias: (TYPE_BIAS, ""),
        SetFilter: (TYPE_FILTER, "H"),
        Sample: (ord("S"), "BHB6h"),
        Ack: (ord("A"), "BB"),
    },
)
encode = CODEC.encode
decoder = CODEC.decoder


def status_text(status: int) -> str:
    names = [name for bit, name in STATUS_NAMES.items() if status & bit]
    rest = status & ~sum(STATUS_NAMES)
    if rest:
        names.append(f"0x{rest:02x}")
    return ", ".join(names) or "ok"
