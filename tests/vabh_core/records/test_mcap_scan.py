"""The sequential reader of a file cut short: every whole message, in order, and no more."""

import pytest

from vabh_core.errors import RecordError
from vabh_core.records import mcap_scan

CUT_STEP = 300  # bytes between two cuts


def _scanned(path):
    channels, messages, truncated = mcap_scan.scan(path)
    return [(*channels[c], t, d) for c, t, d in messages], truncated


def test_a_whole_file_is_every_message_written(written):
    got, truncated = _scanned(written.mcap)
    assert not truncated
    assert got == [(t, k, ns, d) for t, k, ns, d in written.messages]


def test_a_file_cut_anywhere_reads_up_to_its_last_whole_message(written, tmp_path):
    """Cut at every ``CUT_STEP`` bytes: exactly the messages that lie whole before the cut
    (for zstd chunks: those of the whole chunks), the first of those written, no more."""
    data = written.mcap.read_bytes()
    cut_file = tmp_path / "cut.mcap"
    seen = set()
    for n in range(len(b"\x89MCAP0\r\n"), len(data), CUT_STEP):
        cut_file.write_bytes(data[:n])
        got, truncated = _scanned(cut_file)
        k = written.whole_before(n)
        assert truncated, n
        assert got == [(t, kd, ns, d) for t, kd, ns, d in written.messages[:k]], n
        seen.add(k)
    assert len(seen) > len(written.flushed)  # the cuts fell between several chunks


@pytest.mark.parametrize("head", [b"", b"\x89MCAP", b"#SQLite format 3\x00" + bytes(100)])
def test_not_mcap_is_refused(tmp_path, head):
    f = tmp_path / "x.mcap"
    f.write_bytes(head)
    with pytest.raises(RecordError, match="not an MCAP file"):
        mcap_scan.scan(f)
