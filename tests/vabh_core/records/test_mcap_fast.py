"""The vectorized reader of a whole MCAP file: rosbags' reading, message for message, and
:class:`~vabh_core.records.mcap_fast.NotIndexedError` for exactly what its indexes do not
describe."""

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from vabh_core.records import mcap_fast
from vabh_core.records.bags import CONTROLLER_STATE, SIGNAL_BLOCK, SIGNAL_TOPICS, typestore

from .conftest import FRAMED, write_bag


def _read(path, **kw):
    return mcap_fast.read(path, block_type=SIGNAL_BLOCK, other_types=(CONTROLLER_STATE,), **kw)


def _rosbags(bag):
    """Every message as rosbags reads it: {topic: [(first_sample, rate, data)]} for the
    SignalBlock topics, [(topic, CDR)] for the others, and {topic: type}."""
    ts = typestore()
    blocks, others = {}, []
    with Reader(bag) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        for c, _, raw in r.messages():
            if c.msgtype == SIGNAL_BLOCK:
                m = ts.deserialize_cdr(raw, SIGNAL_BLOCK)
                blocks.setdefault(c.topic, []).append(
                    (m.first_sample, m.sample_rate, np.asarray(m.data)))
            else:
                others.append((c.topic, bytes(raw)))
    return types, blocks, others


def test_equals_rosbags_message_for_message(written):
    """Each topic's first samples, counts, rate and samples, block by block, and every
    controller state's bytes; over several chunks, with a frame_id and blocks of 0..7
    samples on one topic."""
    types, blocks, others = _read(written.mcap)
    r_types, r_blocks, r_others = _rosbags(written.path)
    assert types == r_types
    assert set(blocks) == set(r_blocks) == {*SIGNAL_TOPICS, FRAMED}
    for topic, ref in r_blocks.items():
        b = blocks[topic]
        assert list(b.first) == [f for f, _, _ in ref]
        assert list(b.count) == [len(d) for _, _, d in ref]
        assert b.sample_rate == ref[0][1]
        pieces = np.split(b.data, np.cumsum(b.count)[:-1])
        assert all(np.array_equal(p, d) for p, (_, _, d) in zip(pieces, ref, strict=True))
    assert [(t, d) for t, _, d in others] == r_others
    assert len(written.flushed) == 3 and len(others) == 6


def test_only_the_topics_asked_for(written):
    _, blocks, others = _read(written.mcap, topics=("acceleration",))
    _, full, _ = _read(written.mcap)
    assert set(blocks) == {"acceleration"} and len(others) == 6
    assert np.array_equal(blocks["acceleration"].data, full["acceleration"].data)


def test_a_file_cut_anywhere_is_not_indexed(written, tmp_path):
    """A file cut short has no footer: NotIndexedError (the caller reads it sequentially),
    never another error, wherever the cut."""
    data = written.mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    for n in [0, 1, 8, 40, *range(100, len(data), 997), len(data) - 1]:
        cut.write_bytes(data[:n])
        with pytest.raises(mcap_fast.NotIndexedError):
            _read(cut)


def _summary_records(data):
    """(op, start, end) of each record of the summary section, and the footer's offset."""
    footer = len(data) - 8 - 29
    pos, out = int(np.frombuffer(data, "<u8", 1, footer + 9)[0]), []
    while pos < footer:
        end = pos + 9 + int(np.frombuffer(data, "<u8", 1, pos + 1)[0])
        out.append((data[pos], pos, end))
        pos = end
    return out, footer


def test_a_spoiled_summary_reads_or_is_not_indexed(tmp_path):
    """One byte of the summary or footer spoiled (each of the chunk indexes', the
    statistics' and the footer's, the first 24 of the other records: their op, length, ids
    and strings' lengths): the file reads (a byte the reader does not use, a name or a time
    changed) or raises NotIndexedError; no other error (an index, length or count that no
    longer fits)."""
    w = write_bag(tmp_path / "bag", n_blocks=4, flush_every=2)
    data = bytearray(w.mcap.read_bytes())
    records, footer = _summary_records(data)
    whole = (mcap_fast.OP_CHUNK_INDEX, mcap_fast.OP_STATISTICS)
    where = [i for op, start, end in records
             for i in range(start, end if op in whole else min(end, start + 24))]
    spoiled, refused = tmp_path / "spoiled.mcap", 0
    for i in [*where, *range(footer, len(data))]:
        b = data.copy()
        b[i] = 0xFF if data[i] != 0xFF else 0x00
        spoiled.write_bytes(b)
        try:
            _read(spoiled)
        except mcap_fast.NotIndexedError:
            refused += 1
    assert refused > len(where) // 10  # the checks do refuse


def test_an_index_pointing_to_another_channel_is_not_indexed(tmp_path):
    """Two channels' message index offsets swapped in a chunk index: each index points to
    the other channel's messages, which the reader would otherwise take as its own."""
    w = write_bag(tmp_path / "bag", n_blocks=4, flush_every=4)
    data = bytearray(w.mcap.read_bytes())
    records, _ = _summary_records(data)
    pos = next(start for op, start, _ in records if op == mcap_fast.OP_CHUNK_INDEX)
    entries = pos + 9 + 32 + 4  # the chunk index's map of (channel, offset)
    a, b = data[entries + 2: entries + 10], data[entries + 12: entries + 20]
    data[entries + 2: entries + 10], data[entries + 12: entries + 20] = b, a
    spoiled = tmp_path / "spoiled.mcap"
    spoiled.write_bytes(data)
    with pytest.raises(mcap_fast.NotIndexedError, match="another channel"):
        _read(spoiled)


def test_not_mcap_is_not_indexed(tmp_path):
    f = tmp_path / "x.mcap"
    f.write_bytes(b"#SQLite format 3\x00" + bytes(100))
    with pytest.raises(mcap_fast.NotIndexedError, match="not an MCAP file"):
        _read(f)
