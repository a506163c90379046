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
to a sequential reader (a bag cut short, a file without summary).
"""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordError
from .mcap_scan import MAGIC, OP_CHANNEL, OP_FOOTER, OP_SCHEMA, _zstd

Array = np.ndarray
OP_CHUNK_INDEX = 0x08
_MSG_HEADER = 9 + 2 + 4 + 8 + 8  # record op + length, channel, sequence, log and publish time
_CDR_LE = b"\x00\x01"


class NotIndexedError(RecordError):
    """The file has no summary or chunk indexes (or is not whole): read it sequentially."""


@dataclass
class Blocks:
    """One SignalBlock topic's messages, in log order: first samples, sample counts, rate,
    and every message's samples one after the other."""

    first: Array
    count: Array
    sample_rate: float
    data: Array


def _string(buf: Any, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return bytes(buf[pos + 4: pos + 4 + n]).decode(), pos + 4 + n


def _summary(buf: Any, path: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, dict]]]:
    """Channels {id: (topic, schema name)} and chunks [(file offset, {channel: index offset})]."""
    end = len(buf)
    if end < 2 * len(MAGIC) + 29 or bytes(buf[end - 8:]) != MAGIC:
        raise NotIndexedError(f"{path}: no closing magic")
    f = end - 8 - 29
    if buf[f] != OP_FOOTER:
        raise NotIndexedError(f"{path}: no footer")
    (summary_start,) = struct.unpack_from("<Q", buf, f + 9)
    if summary_start == 0:
        raise NotIndexedError(f"{path}: no summary")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    chunks: list[tuple[int, dict]] = []
    pos = summary_start
    while pos < f:
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        r = pos + 9
        if op == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", buf, r)
            schemas[sid], _ = _string(buf, r + 2)
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", buf, r)
            topic, _ = _string(buf, r + 4)
            channels[cid] = (topic, schemas.get(sid, ""))
        elif op == OP_CHUNK_INDEX:
            (start,) = struct.unpack_from("<Q", buf, r + 16)
            (n_map,) = struct.unpack_from("<I", buf, r + 32)
            entries = np.frombuffer(buf, dtype=[("c", "<u2"), ("o", "<u8")],
                                    count=n_map // 10, offset=r + 36)
            chunks.append((start, {int(c): int(o) for c, o in entries}))
        pos += 9 + length
    if not chunks and channels:
        raise NotIndexedError(f"{path}: no chunk index")
    return channels, chunks


def _chunk_records(buf: Any, start: int) -> memoryview:
    """The uncompressed records of the chunk record at ``start``."""
    if buf[start] != 0x06:
        raise NotIndexedError("a chunk index points elsewhere than a chunk")
    r = start + 9
    compression, pos = _string(buf, r + 28)
    (n,) = struct.unpack_from("<Q", buf, pos)
    body = memoryview(buf)[pos + 8: pos + 8 + n]
    if compression == "":
        return body
    if compression == "zstd":
        return memoryview(_zstd().decompress(bytes(body)))
    raise NotIndexedError(f"chunks compressed with {compression}")


def _index(buf: Any, offset: int) -> Array:
    """The message offsets of a message index record, in log-time order."""
    (n,) = struct.unpack_from("<I", buf, offset + 9 + 2)
    e = np.frombuffer(buf, dtype=[("t", "<u8"), ("o", "<u8")], count=n // 16,
                      offset=offset + 9 + 6)
    order = np.argsort(e["t"], kind="stable")
    return e["o"][order].astype(np.int64)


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


def _signal_blocks(b: Array, offs: Array) -> tuple[Array, Array, Array, Array]:
    """first_sample, sample_rate, count and samples of the SignalBlock messages at ``offs``."""
    cdr = offs + _MSG_HEADER
    if len(offs) and not np.all((b[cdr] == 0) & (b[cdr + 1] == 1)):
        raise NotIndexedError("a SignalBlock that is not little-endian CDR")
    p = cdr + 4  # CDR alignment counts from here
    flen = _gather(b, p + 8, "<u4").astype(np.int64)  # header.frame_id's length
    q = p + ((12 + flen + 7) & ~7)
    first = _gather(b, q, "<u8").astype(np.int64)
    rate = _gather(b, q + 8, "<f8")
    count = _gather(b, q + 16, "<u4").astype(np.int64)
    rec_end = offs + 9 + _gather(b, offs + 1, "<u8").astype(np.int64)
    if np.any(q + 24 + 8 * count > rec_end):
        raise NotIndexedError("a SignalBlock longer than its record")
    return first, rate, count, _floats(b, q + 24, count)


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
        if bytes(mm[:8]) != MAGIC:
            raise NotIndexedError(f"{path}: not an MCAP file")
        channels, chunks = _summary(mm, path)
        parts: dict[int, list[tuple[Array, Array, Array, Array]]] = {}
        others: list[tuple[int, int, str, str, bytes]] = []
        for start, idx in chunks:
            wanted = {c: o for c, o in idx.items() if c in channels
                      and (channels[c][1] in other_types or channels[c][1] == block_type
                           and (topics is None or channels[c][0] in topics))}
            if not wanted:
                continue
            b = np.frombuffer(_chunk_records(mm, start), np.uint8)
            for cid, ioff in wanted.items():
                offs = _index(mm, ioff)
                topic, kind = channels[cid]
                if kind == block_type:
                    parts.setdefault(cid, []).append(_signal_blocks(b, offs))
                    continue
                ln = _gather(b, offs + 1, "<u8").astype(np.int64)
                t = _gather(b, offs + 9 + 6, "<u8")
                for o, n, tt in zip(offs, ln, t, strict=True):
                    others.append((int(tt), len(others), topic, kind,
                                   b[o + _MSG_HEADER: o + 9 + n].tobytes()))
            del b
    finally:
        mm.close()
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
