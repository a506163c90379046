"""Sequential MCAP reader for bags that were cut short.

A recorder killed mid-run leaves an MCAP file without its summary and footer
and a bag folder without ``metadata.yaml``, which indexed readers (rosbags
included) refuse. This reader walks the records from the start (descending
into chunks, uncompressed or zstd, as rosbags writes them) and yields every message
that is whole, stopping silently at the first truncated record. The MCAP
record layout is the published MCAP specification; no library reads a
truncated file, which is why it is written here.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ..errors import RecordError

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06


class TruncatedError(RecordError):
    """A record runs past the end of its file or chunk (the file was cut short)."""


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return bytes(buf[pos + 4: pos + 4 + n]).decode(), pos + 4 + n


def _records(buf: memoryview) -> Iterator[tuple[int, memoryview]]:
    pos = 0
    while pos < len(buf):
        if pos + 9 > len(buf):
            raise TruncatedError
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + length > len(buf):
            raise TruncatedError
        yield op, buf[pos + 9: pos + 9 + length]
        pos += 9 + length


def _chunk(rec: memoryview, handle: Callable[[int, memoryview], None], path: str) -> bool:
    """Handle the records of a chunk (possibly cut short); False if it was cut."""
    try:
        compression, pos = _string(rec, 8 + 8 + 8 + 4)
        if compression not in ("", "zstd"):
            raise RecordError(f"{path}: compressed chunks ({compression}) are not supported")
        (n,) = struct.unpack_from("<Q", rec, pos)
    except struct.error:
        return False
    whole = pos + 8 + n <= len(rec)
    body = rec[pos + 8: pos + 8 + n]
    if compression:  # a compressed chunk is readable only whole
        if not whole:
            return False
        body = memoryview(_zstd().decompress(bytes(body)))
    try:
        for op, irec in _records(body):
            handle(op, irec)
    except TruncatedError:
        return False
    return whole


def _zstd() -> Any:  # the zstd rosbags writes with (compression.zstd from 3.14 on)
    try:
        from compression import zstd
    except ImportError:
        from backports import zstd
    return zstd


def scan(path: str | Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]],
                                    bool]:
    """Channels {id: (topic, schema name)}, messages [(channel, log_time_ns, data)], truncated.

    Raises :class:`~vabh_core.errors.RecordError` for a file that is not MCAP or whose
    chunks are compressed otherwise than with zstd."""
    data = memoryview(Path(path).read_bytes())
    if bytes(data[:8]) != MAGIC:
        raise RecordError(f"{path}: not an MCAP file")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    messages: list[tuple[int, int, bytes]] = []

    def handle(op: int, rec: memoryview) -> None:
        if op == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", rec, 0)
            schemas[sid], _ = _string(rec, 2)
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", rec, 0)
            topic, _ = _string(rec, 4)
            channels[cid] = (topic, schemas.get(sid, ""))
        elif op == OP_MESSAGE:
            cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", rec, 0)
            messages.append((cid, log_time, bytes(rec[22:])))

    pos, end = 8, len(data)
    while pos < end:
        if bytes(data[pos:]) == MAGIC:  # closing magic of a whole file
            return channels, messages, False
        if pos + 9 > end:
            break
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        rec = data[pos + 9: min(end, pos + 9 + length)]
        whole = pos + 9 + length <= end
        if op == OP_CHUNK:
            if not _chunk(rec, handle, str(path)) or not whole:
                break
        elif not whole:
            break
        elif op == OP_FOOTER:
            return channels, messages, False
        else:
            handle(op, rec)
        pos += 9 + length
    return channels, messages, True  # it ends before its footer: cut short
