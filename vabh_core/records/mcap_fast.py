"""Vectorized reader of a whole MCAP file's SignalBlock topics, by its indexes.

A run's bag holds 5 000 SignalBlock messages a second a topic (20-sample blocks
at 100 kHz). Deserializing each one (rosbags' ``deserialize_cdr``, or any reader
that yields message by message) costs about 15 µs in Python, ten times the time
to read the bytes. This reader never loops over messages in Python: it reads
the summary (schemas, channels, chunk indexes), then per chunk the message
indexes (``(log_time, offset)`` arrays, one per channel), decompresses the chunk
once, and gathers every message's ``first_sample``, ``sample_rate`` and samples
with numpy fancy indexing at offsets computed from the CDR layout of
``vabh_msgs/SignalBlock`` (``std_msgs/Header``, then ``uint64``, ``float64``,
``float64[]``, little-endian CDR, 8-byte alignment from the payload start).

The record layouts are the MCAP specification's (mcap.dev/spec); the official
``mcap`` reader also yields message by message, which is why this is written
here. Only whole, indexed files are read: :class:`NotIndexedError` sends the caller
to a sequential reader (a bag cut short, a file without summary). It is raised for
exactly that, a file its indexes do not describe: not MCAP, no footer or summary, no
chunk or message index, an offset or length outside its file, chunk or record, a
message of another channel where an index points, fewer indexed messages than the
statistics count, a compression or CDR encoding this reader does not read. Any other
exception is a bug, and propagates.
"""

from __future__ import annotations

import contextlib
import mmap
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordError
from .mcap_scan import MAGIC, OP_CHANNEL, OP_CHUNK, OP_FOOTER, OP_MESSAGE, OP_SCHEMA, _zstd

Array = np.ndarray
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS = 0x07, 0x08, 0x0B
_MSG_HEADER = 9 + 2 + 4 + 8 + 8  # record op + length, channel, sequence, log and publish time
_CDR_LE = b"\x00\x01"


class NotIndexedError(RecordError):
    """The file has no summary or chunk indexes (or is not whole): read it sequentially."""


def _need(ok: bool | np.bool_, what: str) -> None:
    """Raise :class:`NotIndexedError` (``what``) unless ``ok``."""
    if not ok:
        raise NotIndexedError(what)


@dataclass
class Blocks:
    """One SignalBlock topic's messages, in log order: first samples, sample counts, rate,
    and every message's samples one after the other."""

    first: Array
    count: Array
    sample_rate: float
    data: Array


def _string(buf: Any, pos: int, end: int) -> tuple[str, int]:
    """The string at ``pos`` of a record ending at ``end``, and the position after it."""
    _need(pos + 4 <= end, "a string runs past its record")
    (n,) = struct.unpack_from("<I", buf, pos)
    _need(pos + 4 + n <= end, "a string runs past its record")
    try:
        return bytes(buf[pos + 4: pos + 4 + n]).decode(), pos + 4 + n
    except UnicodeDecodeError:
        raise NotIndexedError("a string that is not UTF-8") from None


def _map(buf: Any, pos: int, end: int) -> dict[int, int]:
    """The ``map<uint16, uint64>`` at ``pos`` of a record ending at ``end``."""
    _need(pos + 4 <= end, "a map runs past its record")
    (n,) = struct.unpack_from("<I", buf, pos)
    _need(n % 10 == 0 and pos + 4 + n <= end, "a map runs past its record")
    entries = np.frombuffer(buf, dtype=[("c", "<u2"), ("o", "<u8")], count=n // 10,
                            offset=pos + 4)
    return {int(c): int(o) for c, o in entries}


@dataclass
class _Summary:
    """What the summary section says: channels {id: (topic, schema name)}, chunks
    [(file offset, {channel: message index offset})], messages a channel (statistics,
    when it counts them), and where the data section ends."""

    channels: dict[int, tuple[str, str]]
    chunks: list[tuple[int, dict[int, int]]]
    counts: dict[int, int]
    data_end: int


def _footer(buf: Any, path: Path) -> tuple[int, int]:
    """The summary's start and the footer's offset."""
    end = len(buf)
    _need(end >= 2 * len(MAGIC) + 29 and bytes(buf[end - 8:]) == MAGIC,
          f"{path}: no closing magic")
    f = end - 8 - 29
    _need(buf[f] == OP_FOOTER, f"{path}: no footer")
    (summary_start,) = struct.unpack_from("<Q", buf, f + 9)
    _need(summary_start != 0, f"{path}: no summary")
    _need(len(MAGIC) <= summary_start <= f, f"{path}: the summary starts outside the file")
    return summary_start, f


def _summary(buf: Any, path: Path) -> _Summary:
    """The summary section of a whole file (:class:`NotIndexedError` if there is none)."""
    pos, f = _footer(buf, path)
    schemas: dict[int, str] = {}
    out = _Summary({}, [], {}, pos)
    while pos < f:
        _need(pos + 9 <= f, f"{path}: a summary record runs past the footer")
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        r, end = pos + 9, pos + 9 + length
        _need(end <= f, f"{path}: a summary record runs past the footer")
        if op == OP_SCHEMA:
            _need(r + 2 <= end, f"{path}: a schema record too short")
            (sid,) = struct.unpack_from("<H", buf, r)
            schemas[sid], _ = _string(buf, r + 2, end)
        elif op == OP_CHANNEL:
            _need(r + 4 <= end, f"{path}: a channel record too short")
            cid, sid = struct.unpack_from("<HH", buf, r)
            topic, _ = _string(buf, r + 4, end)
            out.channels[cid] = (topic, schemas.get(sid, ""))
        elif op == OP_CHUNK_INDEX:
            _need(r + 32 <= end, f"{path}: a chunk index too short")
            (start,) = struct.unpack_from("<Q", buf, r + 16)
            _need(len(MAGIC) <= start < out.data_end,
                  f"{path}: a chunk index points outside the data")
            out.chunks.append((start, _map(buf, r + 32, end)))
        elif op == OP_STATISTICS:
            out.counts = _map(buf, r + 42, end)
        pos = end
    _need(bool(out.chunks) or not out.channels, f"{path}: no chunk index")
    return out


def _chunk_records(buf: Any, start: int, end: int) -> memoryview:
    """The uncompressed records of the chunk record at ``start`` (the file's records end
    at ``end``)."""
    _need(start + 9 + 28 <= end and buf[start] == OP_CHUNK,
          "a chunk index points elsewhere than a chunk")
    (length,) = struct.unpack_from("<Q", buf, start + 1)
    r, rec_end = start + 9, start + 9 + length
    _need(rec_end <= end, "a chunk runs past the file")
    (size,) = struct.unpack_from("<Q", buf, r + 16)
    compression, pos = _string(buf, r + 28, rec_end)
    _need(pos + 8 <= rec_end, "a chunk too short")
    (n,) = struct.unpack_from("<Q", buf, pos)
    _need(pos + 8 + n <= rec_end, "a chunk's records run past the chunk")
    body = memoryview(buf)[pos + 8: pos + 8 + n]
    if compression == "zstd":
        body = memoryview(_zstd().decompress(bytes(body)))
    else:
        _need(compression == "", f"chunks compressed with {compression}")
    _need(len(body) == size, "a chunk's records are not its stated size")
    return body


def _index(buf: Any, offset: int, end: int) -> Array:
    """The message offsets of a message index record, in log-time order."""
    _need(len(MAGIC) <= offset and offset + 9 + 6 <= end and buf[offset] == OP_MESSAGE_INDEX,
          "a chunk index points elsewhere than a message index")
    (length,) = struct.unpack_from("<Q", buf, offset + 1)
    (n,) = struct.unpack_from("<I", buf, offset + 9 + 2)
    _need(n % 16 == 0 and 6 + n <= length and offset + 9 + length <= end,
          "a message index runs past its record")
    e = np.frombuffer(buf, dtype=[("t", "<u8"), ("o", "<u8")], count=n // 16,
                      offset=offset + 9 + 6)
    order = np.argsort(e["t"], kind="stable")
    return e["o"][order].astype(np.int64)


def _messages(b: Array, offs: Array, cid: int) -> Array:
    """The end of each message record at ``offs`` of the chunk records ``b`` (checked: each
    is a whole message of channel ``cid``)."""
    _need(np.all((offs >= 0) & (offs + _MSG_HEADER <= len(b))),
          "a message index points outside its chunk")
    _need(np.all(b[offs] == OP_MESSAGE), "a message index points elsewhere than a message")
    rec_end = offs + 9 + _gather(b, offs + 1, "<u8").astype(np.int64)
    _need(np.all((rec_end >= offs + _MSG_HEADER) & (rec_end <= len(b))),
          "a message runs past its chunk")
    _need(np.all(_gather(b, offs + 9, "<u2") == cid),
          "a message index points to another channel's message")
    return rec_end


def _gather(b: Array, offs: Array, dtype: str) -> Array:
    """One little-endian value of ``dtype`` at each byte offset of ``b``."""
    size = np.dtype(dtype).itemsize
    return _windows(b, size)[offs].view(dtype).ravel()


def _windows(a: Array, n: int) -> Array:
    """Every run of ``n`` elements of ``a`` as a row (a view): rows gathered by a 1-D index
    are copied whole, much faster than an element-wise 2-D index."""
    return np.lib.stride_tricks.sliding_window_view(a, n)


def _floats(b: Array, starts: Array, counts: Array) -> Array:
    """The float64 runs at byte offsets ``starts``, ``counts`` of them each, concatenated:
    each run's bytes gathered as one row (whatever its alignment), then read as floats."""
    if not len(counts):
        return np.zeros(0)
    if np.all(counts == counts[0]):
        c = int(counts[0])
        return _windows(b, 8 * c)[starts].view("<f8").ravel() if c else np.zeros(0)
    out = np.empty(int(counts.sum()))
    pos = np.concatenate([[0], np.cumsum(counts)])
    for c in np.unique(counts):
        sel = np.flatnonzero(counts == c)
        if c:
            vals = _windows(b, 8 * int(c))[starts[sel]].view("<f8")
            out[(pos[sel][:, None] + np.arange(c)).ravel()] = vals.ravel()
    return out


def _signal_blocks(b: Array, offs: Array, rec_end: Array) -> tuple[Array, Array, Array, Array]:
    """first_sample, sample_rate, count and samples of the SignalBlock messages at ``offs``
    (records ending at ``rec_end``)."""
    cdr = offs + _MSG_HEADER
    p = cdr + 4  # CDR alignment counts from here
    _need(np.all(p + 12 <= rec_end), "a SignalBlock shorter than its header")
    _need(np.all((b[cdr] == 0) & (b[cdr + 1] == 1)), "a SignalBlock that is not little-endian CDR")
    flen = _gather(b, p + 8, "<u4").astype(np.int64)  # header.frame_id's length
    q = p + ((12 + flen + 7) & ~7)
    _need(np.all(q + 20 <= rec_end), "a SignalBlock shorter than its fields")
    first = _gather(b, q, "<u8").astype(np.int64)
    rate = _gather(b, q + 8, "<f8")
    count = _gather(b, q + 16, "<u4").astype(np.int64)
    # the samples start 8-aligned, at q + 24; an empty block ends at its length, q + 20
    _need(np.all((count == 0) | (q + 24 + 8 * count <= rec_end)),
          "a SignalBlock longer than its record")
    return first, rate, count, _floats(b, q + 24, count)


def _close(mm: mmap.mmap) -> None:
    """Unmap ``mm`` now, or, while an exception's frames still hold views of it, once they
    are freed (closing would raise BufferError over the exception)."""
    with contextlib.suppress(BufferError):
        mm.close()


def read(path: str | Path, *, block_type: str, other_types: tuple[str, ...],
         topics: tuple[str, ...] | None = None
         ) -> tuple[dict[str, str], dict[str, Blocks], list[tuple[str, str, bytes]]]:
    """Topics {topic: type}, ``block_type`` topics as :class:`Blocks`, and the raw CDR of
    every message of ``other_types`` topics as ``(topic, type, bytes)`` in log order;
    ``topics``: only these ``block_type`` topics (default: all)."""
    path = Path(path)
    with path.open("rb") as fh:
        try:
            mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError as exc:  # an empty file
            raise NotIndexedError(f"{path}: {exc}") from None
    try:
        _need(bytes(mm[:8]) == MAGIC, f"{path}: not an MCAP file")
        summary = _summary(mm, path)
        channels = summary.channels
        wanted = {c for c, (t, k) in channels.items() if k in other_types
                  or k == block_type and (topics is None or t in topics)}
        parts, others = _read_chunks(mm, summary, wanted, block_type)
    finally:
        _close(mm)
    blocks = {}
    for cid, ps in parts.items():
        rates = np.concatenate([p[1] for p in ps])
        blocks[channels[cid][0]] = Blocks(
            np.concatenate([p[0] for p in ps]), np.concatenate([p[2] for p in ps]),
            float(rates[0]) if len(rates) else 0.0, np.concatenate([p[3] for p in ps]))
        ps.clear()
    others.sort()
    types = {t: k for t, k in channels.values()}
    return types, blocks, [(t, k, d) for _, _, t, k, d in others]


def _read_chunks(mm: Any, summary: _Summary, wanted: set[int], block_type: str
                 ) -> tuple[dict[int, list[tuple[Array, Array, Array, Array]]],
                            list[tuple[int, int, str, str, bytes]]]:
    """The ``wanted`` channels' messages, chunk by chunk: ``block_type`` ones as arrays
    per channel, the others as (log time, order, topic, type, CDR); checked against the
    statistics' message counts."""
    parts: dict[int, list[tuple[Array, Array, Array, Array]]] = {}
    others: list[tuple[int, int, str, str, bytes]] = []
    counted = dict.fromkeys(wanted, 0)
    for start, idx in summary.chunks:
        mine = {c: o for c, o in idx.items() if c in wanted}
        if not mine:
            continue
        b = np.frombuffer(_chunk_records(mm, start, summary.data_end), np.uint8)
        for cid, ioff in mine.items():
            offs = _index(mm, ioff, summary.data_end)
            rec_end = _messages(b, offs, cid)
            counted[cid] += len(offs)
            topic, kind = summary.channels[cid]
            if kind == block_type:
                parts.setdefault(cid, []).append(_signal_blocks(b, offs, rec_end))
                continue
            t = _gather(b, offs + 9 + 6, "<u8")
            for o, e, tt in zip(offs, rec_end, t, strict=True):
                others.append((int(tt), len(others), topic, kind,
                               b[o + _MSG_HEADER: e].tobytes()))
        del b
    for cid, n in counted.items():
        _need(not summary.counts or n == summary.counts.get(cid, 0),
              f"{summary.channels[cid][0]}: {n} messages indexed, "
              f"{summary.counts.get(cid, 0)} counted")
    return parts, others
