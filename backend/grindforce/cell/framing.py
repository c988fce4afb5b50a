"""Byte framing shared by the serial protocols (VAL-II ALTER link, Astek FS6): pure, no I/O.

Every serial frame is::

    START | LEN | TYPE | BODY ... | CHECK

* ``START``: one byte that marks a frame (each protocol has its own);
* ``LEN``: one byte, the number of bytes in TYPE + BODY (1 .. ``max_payload``);
* ``TYPE``: one byte naming the message;
* ``BODY``: the message's fields, big-endian, laid out by a :mod:`struct` format;
* ``CHECK``: the protocol's checksum over LEN, TYPE and BODY.

A protocol module (``valii_framer``, ``astek_framer``) holds its constants and
message layouts in one place and builds a :class:`MessageCodec` from them; to
match a controller's manual, change that module only. :class:`StreamDecoder`
turns an arbitrary byte stream back into messages: it resynchronises on the
next start byte after garbage, a bad length or a bad checksum, and never raises.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import astuple, dataclass, fields
from typing import Callable


class FrameError(ValueError):
    """Bytes that are not a valid frame or message; the message says why."""


def serial_distance(newer: int, older: int, bits: int) -> int:
    """``newer - older`` for counters that wrap at 2**bits (serial number arithmetic, RFC 1982)."""
    half = 1 << (bits - 1)
    return (newer - older + half) % (1 << bits) - half


def crc16_ccitt(data: bytes) -> bytes:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection), 2 bytes big-endian."""
    return binascii.crc_hqx(data, 0xFFFF).to_bytes(2, "big")


def sum8_complement(data: bytes) -> bytes:
    """One byte that makes the 8-bit sum of ``data`` plus itself zero (two's complement)."""
    return bytes([(-sum(data)) & 0xFF])


@dataclass(frozen=True)
class FrameFormat:
    """The framing of one serial protocol."""

    start: int
    checksum: Callable[[bytes], bytes]
    check_size: int
    max_payload: int = 64

    def encode(self, payload: bytes) -> bytes:
        """Frame a payload (TYPE + BODY)."""
        if not 1 <= len(payload) <= self.max_payload:
            raise FrameError(f"payload must be 1..{self.max_payload} bytes, got {len(payload)}")
        head = bytes([len(payload)]) + payload
        return bytes([self.start]) + head + self.checksum(head)


class StreamDecoder:
    """Incremental decoder: feed bytes as they arrive, get payloads and errors back.

    ``feed`` returns a list whose items are either a payload (``bytes``: TYPE + BODY)
    or a :class:`FrameError` describing bytes that were skipped. It never raises.
    """

    def __init__(self, fmt: FrameFormat):
        self.fmt = fmt
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes | FrameError]:
        fmt = self.fmt
        buf = self._buf
        buf += data
        out: list[bytes | FrameError] = []
        while buf:
            if buf[0] != fmt.start:
                i = buf.find(bytes([fmt.start]))
                skipped = len(buf) if i < 0 else i
                del buf[:skipped]
                out.append(FrameError(f"skipped {skipped} byte(s) before a start byte"))
                continue
            if len(buf) < 2:
                break
            n = buf[1]
            if not 1 <= n <= fmt.max_payload:
                del buf[:1]
                out.append(FrameError(f"bad length {n} (allowed 1..{fmt.max_payload})"))
                continue
            total = 2 + n + fmt.check_size
            if len(buf) < total:
                break
            head = bytes(buf[1 : 2 + n])
            check = bytes(buf[2 + n : total])
            if fmt.checksum(head) != check:
                del buf[:1]  # the start byte may have been data: rescan from the next byte
                out.append(FrameError("bad checksum"))
                continue
            out.append(head[1:])
            del buf[:total]
        return out

    @property
    def pending(self) -> int:
        """Bytes buffered: the start of a frame still incomplete."""
        return len(self._buf)

    def flush(self) -> list[bytes | FrameError]:
        """Give up on the incomplete frame at the head of the buffer (call after a read timeout).

        A corrupted length byte makes the decoder wait for bytes that belong to the
        next frames; dropping the start byte and rescanning finds those frames.
        """
        if not self._buf:
            return []
        del self._buf[:1]
        return [FrameError("incomplete frame dropped")] + self.feed(b"")

    def reset(self) -> None:
        self._buf.clear()


class MessageCodec:
    """Messages of one protocol: each is a frozen dataclass with a TYPE byte and a struct layout.

    Args:
        fmt: The framing.
        layouts: ``{message class: (type byte, struct format without byte order)}``;
            fields are packed in the dataclass' field order, big-endian.
    """

    def __init__(self, fmt: FrameFormat, layouts: dict[type, tuple[int, str]]):
        self.fmt = fmt
        self._by_class = {cls: (code, struct.Struct(">" + layout)) for cls, (code, layout) in layouts.items()}
        self._by_code = {code: (cls, s) for cls, (code, s) in self._by_class.items()}
        if len(self._by_code) != len(self._by_class):
            raise ValueError("two messages share a type byte")
        for cls, (_, s) in self._by_class.items():
            if len(fields(cls)) != len(s.unpack(bytes(s.size))):
                raise ValueError(f"{cls.__name__}: struct layout does not match its fields")

    def encode(self, msg) -> bytes:
        """The framed bytes of a message; FrameError if a field is out of its range."""
        try:
            code, s = self._by_class[type(msg)]
        except KeyError:
            raise FrameError(f"{type(msg).__name__} is not a message of this protocol") from None
        try:
            body = s.pack(*astuple(msg))
        except struct.error as exc:
            raise FrameError(f"{type(msg).__name__}: {exc}") from None
        return self.fmt.encode(bytes([code]) + body)

    def decode_payload(self, payload: bytes):
        """A message from a payload (TYPE + BODY); FrameError if unknown or the wrong size."""
        if not payload:
            raise FrameError("empty payload")
        entry = self._by_code.get(payload[0])
        if entry is None:
            raise FrameError(f"unknown message type 0x{payload[0]:02x}")
        cls, s = entry
        if len(payload) - 1 != s.size:
            raise FrameError(f"{cls.__name__}: body of {len(payload) - 1} bytes, expected {s.size}")
        return cls(*s.unpack(payload[1:]))

    def decoder(self) -> "MessageDecoder":
        return MessageDecoder(self)


class MessageDecoder:
    """A :class:`StreamDecoder` that returns messages (and FrameErrors); never raises."""

    def __init__(self, codec: MessageCodec):
        self.codec = codec
        self._frames = StreamDecoder(codec.fmt)

    def feed(self, data: bytes) -> list:
        return self._messages(self._frames.feed(data))

    def flush(self) -> list:
        """See :meth:`StreamDecoder.flush`."""
        return self._messages(self._frames.flush())

    @property
    def pending(self) -> int:
        return self._frames.pending

    def _messages(self, items) -> list:
        out = []
        for item in items:
            if isinstance(item, FrameError):
                out.append(item)
                continue
            try:
                out.append(self.codec.decode_payload(item))
            except FrameError as exc:
                out.append(exc)
        return out

    def reset(self) -> None:
        self._frames.reset()
