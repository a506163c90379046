"""Small bags written with :class:`~vabh_core.records.bags.BagWriter`, and what was written
into them, message by message in the order written."""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from vabh_core.records.bags import (
    CONTROLLER_STATE,
    SIGNAL_BLOCK,
    SIGNAL_TOPICS,
    STATE_TOPIC,
    BagWriter,
    signal_block_cdr,
)

BLOCK, RATE_HZ = 20, 1000.0
FRAMED = "framed"  # a SignalBlock topic with a frame_id and blocks of every length, 0 too


@dataclass
class Written:
    """A bag and what went into it: (topic, type, log time ns, CDR) in the order written,
    and how many of them each flush had written (the ends of the chunks)."""

    path: Path
    compression: str
    messages: list[tuple[str, str, int, bytes]]
    flushed: list[int]

    @property
    def mcap(self) -> Path:
        return next(self.path.glob("*.mcap"))

    def whole_before(self, cut: int) -> int:
        """How many messages (the first ones written) lie whole in the first ``cut`` bytes
        of the file: for uncompressed chunks each message whose bytes end there (found in
        the file), for zstd ones those of each chunk whose record ends there (the official
        ``mcap`` reader's chunk index)."""
        data = self.mcap.read_bytes()
        if self.compression == "none":
            starts = [data.find(m[3]) for m in self.messages]
            assert min(starts) >= 0 and starts == sorted(starts)  # in the file as written
            return sum(s + len(m[3]) <= cut for s, m in zip(starts, self.messages, strict=True))
        with self.mcap.open("rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None
        ends = [c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes]
        assert len(ends) == len(self.flushed)
        return max([n for e, n in zip(ends, self.flushed, strict=True) if e <= cut], default=0)


def _state_cdr(w: BagWriter, k: int) -> bytes:
    T = w.ts.types
    stamp = T["builtin_interfaces/msg/Time"](sec=k, nanosec=0)
    msg = T[CONTROLLER_STATE](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""), config_id=k,
        enabled=bool(k % 2), parameters=json.dumps({"gain": 0.5 * k}), order=4,
        gain_margin_db=6.0, phase_margin_deg=45.0, delay_margin_s=1e-4,
        effective_from_sample=BLOCK * k, status="ok")
    return bytes(w.ts.serialize_cdr(msg, CONTROLLER_STATE))


def _framed_cdr(w: BagWriter, first: int, data: np.ndarray) -> bytes:
    T = w.ts.types
    stamp = T["builtin_interfaces/msg/Time"](sec=first // 1000, nanosec=0)
    msg = T[SIGNAL_BLOCK](header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="imu_link"),
                          first_sample=first, sample_rate=RATE_HZ, data=data)
    return bytes(w.ts.serialize_cdr(msg, SIGNAL_BLOCK))


def write_bag(path: Path, *, compression: str = "none", n_blocks: int = 60,
              flush_every: int = 20, framed: bool = False, seed: int = 0) -> Written:
    """A bag of ``n_blocks`` blocks on each signal topic (random samples), a controller
    state every 10 blocks, and with ``framed`` a topic of blocks 0..7 samples long with a
    frame_id; flushed (a chunk closed) every ``flush_every`` blocks."""
    rng = np.random.default_rng(seed)
    out = Written(path, compression, [], [])
    with BagWriter(path, compression=compression) as w:
        for k in range(n_blocks):
            t_ns = int(round(BLOCK * k / RATE_HZ * 1e9))
            msgs = [(t, SIGNAL_BLOCK, signal_block_cdr(BLOCK * k, RATE_HZ,
                                                        rng.standard_normal(BLOCK)))
                    for t in SIGNAL_TOPICS]
            if framed:
                msgs.append((FRAMED, SIGNAL_BLOCK,
                             _framed_cdr(w, 4 * k, rng.standard_normal(k % 8))))
            if k % 10 == 0:
                msgs.append((STATE_TOPIC, CONTROLLER_STATE, _state_cdr(w, k)))
            for topic, kind, cdr in msgs:
                w.write_raw(topic, kind, t_ns, cdr)
                out.messages.append((topic, kind, t_ns, cdr))
            if (k + 1) % flush_every == 0:
                w.flush()
                out.flushed.append(len(out.messages))
    return out


@pytest.fixture(params=["none", "zstd"])
def written(request, tmp_path) -> Written:
    """A small bag, uncompressed and zstd chunks."""
    return write_bag(tmp_path / f"bag_{request.param}", compression=request.param,
                     framed=True)
