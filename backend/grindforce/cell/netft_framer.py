"""ATI Net F/T Raw Data Transfer (RDT) over UDP: pure encode/decode, no I/O.

As in ATI's Net F/T manual (RDT interface, UDP port 49152), big-endian:

Request, 8 bytes::

    uint16 header = 0x1234 | uint16 command | uint32 sample_count (0 = endless)

Record, 36 bytes::

    uint32 rdt_sequence | uint32 ft_sequence | uint32 status | int32 Fx Fy Fz Tx Ty Tz (counts)

Counts become N and N m through the sensor's calibration: counts per force and
counts per torque (from the sensor's web page / netftapi2.xml; 1 000 000 on
most calibrations).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from .framing import FrameError

DEFAULT_PORT = 49152
HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_STREAMING = 0x0002
CMD_SET_SOFTWARE_BIAS = 0x0042
COMMANDS = (CMD_STOP, CMD_START_STREAMING, CMD_SET_SOFTWARE_BIAS)
COUNTS_PER_FORCE = 1_000_000.0
COUNTS_PER_TORQUE = 1_000_000.0

_REQUEST = struct.Struct(">HHI")
_RECORD = struct.Struct(">III6i")
REQUEST_SIZE = _REQUEST.size
RECORD_SIZE = _RECORD.size


@dataclass(frozen=True)
class Request:
    command: int
    sample_count: int = 0


@dataclass(frozen=True)
class Record:
    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]
    """Fx, Fy, Fz, Tx, Ty, Tz in counts (sensor frame)."""


def encode_request(req: Request) -> bytes:
    try:
        return _REQUEST.pack(HEADER, req.command, req.sample_count)
    except struct.error as exc:
        raise FrameError(f"request: {exc}") from None


def decode_request(data: bytes) -> Request:
    if len(data) != REQUEST_SIZE:
        raise FrameError(f"request of {len(data)} bytes, expected {REQUEST_SIZE}")
    header, command, count = _REQUEST.unpack(data)
    if header != HEADER:
        raise FrameError(f"request header 0x{header:04x}, expected 0x{HEADER:04x}")
    if command not in COMMANDS:
        raise FrameError(f"unknown command 0x{command:04x}")
    return Request(command, count)


def encode_record(rec: Record) -> bytes:
    try:
        return _RECORD.pack(rec.rdt_sequence, rec.ft_sequence, rec.status, *rec.counts)
    except struct.error as exc:
        raise FrameError(f"record: {exc}") from None


def decode_record(data: bytes) -> Record:
    if len(data) != RECORD_SIZE:
        raise FrameError(f"record of {len(data)} bytes, expected {RECORD_SIZE}")
    v = _RECORD.unpack(data)
    return Record(v[0], v[1], v[2], tuple(v[3:]))

