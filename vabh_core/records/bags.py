"""rosbag2 bags of a run, written and read with ``rosbags`` (no rclpy needed).

Topics: ``excitation``, ``acceleration``, ``control_force`` (vabh_msgs/SignalBlock),
``force`` when the plant measures it, and ``controller_state``
(vabh_msgs/ControllerState). MCAP storage by default, readable by ``ros2 bag``,
Foxglove and PlotJuggler. The message definitions are embedded here (and checked
against ``msg_defs/`` by the tests) so that the core reads and writes bags on
machines without the built interfaces.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import (
    CompressionFormat,
    CompressionMode,
    Reader,
    ReaderError,
    StoragePlugin,
    Writer,
)
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..errors import RecordError

Array = np.ndarray

SIGNAL_BLOCK = "vabh_msgs/msg/SignalBlock"
CONTROLLER_STATE = "vabh_msgs/msg/ControllerState"
FREQUENCY_RESPONSE = "vabh_msgs/msg/FrequencyResponse"  # vabh_monitor's
ATTENUATION = "vabh_msgs/msg/Attenuation"
MONITOR_FRF, MONITOR_ATTENUATION = "/vabh_monitor/frf", "/vabh_monitor/attenuation"
SIGNAL_TOPICS = ("excitation", "acceleration", "control_force")
STATE_TOPIC = "controller_state"
FORCE_TOPIC = "force"  # the force on the structure as measured (plant measure_force)
SCHEDULE_KEY = "vabh.schedule"  # custom_data of the metadata: the run's planned segments
DELAY_KEY = "vabh.loop_delay_samples"  # ... and its loop delay
PARAMS_KEY = "vabh.params"  # ... and its whole params document (JSON)
CLOCK, CLOCK_TOPIC = "rosgraph_msgs/msg/Clock", "/clock"
DIAGNOSTICS, DIAGNOSTICS_TOPIC = "diagnostic_msgs/msg/DiagnosticArray", "/diagnostics"

SIGNAL_BLOCK_MSG = """\
std_msgs/Header header
uint64 first_sample
float64 sample_rate
float64[] data
"""
CONTROLLER_STATE_MSG = """\
std_msgs/Header header
uint32 config_id
bool enabled
string parameters
uint32 order
float64 gain_margin_db
float64 phase_margin_deg
float64 delay_margin_s
uint64 effective_from_sample
string status
"""
FREQUENCY_RESPONSE_MSG = """\
std_msgs/Header header
uint32 config_id
bool enabled
string method
uint32 periods
uint64 first_sample
uint64 end_sample
float64[] frequency_hz
float64[] magnitude
float64[] magnitude_db
float64[] phase_deg
float64[] coherence
float64[] baseline_magnitude_db
float64[] predicted_magnitude_db
"""
ATTENUATION_MSG = """\
std_msgs/Header header
uint32 config_id
bool enabled
uint32 periods
uint32 baseline_config_id
float64[] frequency_hz
float64[] measured_db
float64[] predicted_db
float64[] std_error_db
float64[] change_db
string parameters
"""


class BagError(RecordError):
    """A bag cannot be read, or lacks what is needed."""


def typestore() -> Typestore:
    """Jazzy's types plus vabh_msgs."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    types.update(get_types_from_msg(SIGNAL_BLOCK_MSG, SIGNAL_BLOCK))
    types.update(get_types_from_msg(CONTROLLER_STATE_MSG, CONTROLLER_STATE))
    types.update(get_types_from_msg(FREQUENCY_RESPONSE_MSG, FREQUENCY_RESPONSE))
    types.update(get_types_from_msg(ATTENUATION_MSG, ATTENUATION))
    ts.register(types)
    return ts


def _stamp(ts: Typestore, t_s: float) -> Any:
    Time = ts.types["builtin_interfaces/msg/Time"]
    sec = math.floor(t_s)
    return Time(sec=int(sec), nanosec=int(round((t_s - sec) * 1e9)) % 1_000_000_000)


def signal_block_cdr(first_sample: int, sample_rate: float, data: Array) -> bytes:
    """A SignalBlock (stamp at ``first_sample / sample_rate``, empty frame_id) as
    little-endian CDR, byte for byte what ``rosbags``' ``serialize_cdr`` gives (tested):
    packed here because a bag of a run holds 15 000 of them a second, 10x faster."""
    t = first_sample / sample_rate
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9)) % 1_000_000_000
    d = np.ascontiguousarray(data, "<f8")
    return b"".join((_CDR_HEAD.pack(b"\0\1\0\0", int(sec), nsec, 1), b"\0\0\0\0",
                     _CDR_BLOCK.pack(int(first_sample), float(sample_rate), len(d)),
                     b"\0\0\0\0" if len(d) else b"", d.tobytes()))


def signal_block_from_cdr(buf: bytes | memoryview) -> tuple[int, float, Array]:
    """(first_sample, sample_rate, data) of a serialized SignalBlock (little-endian CDR,
    any frame_id): what a raw subscription receives, read without building a message.
    ``data`` is a read-only view of ``buf``."""
    b = memoryview(buf)
    if bytes(b[:2]) != b"\0\1":
        raise BagError("SignalBlock: not little-endian CDR")
    # offsets count from the end of the 4-byte encapsulation header
    (n_id,) = struct.unpack_from("<I", b, 4 + 8)
    a = _align8(12 + n_id)  # first_sample (uint64), sample_rate, then len(data)
    first, rate, n = struct.unpack_from("<QdI", b, 4 + a)
    return first, rate, np.frombuffer(b, "<f8", count=n, offset=4 + _align8(a + 20))


def _align8(off: int) -> int:
    return off + (-off % 8)


# encapsulation (CDR_LE), stamp, frame_id's length; then first_sample, sample_rate, len(data)
_CDR_HEAD = struct.Struct("<4siII")
_CDR_BLOCK = struct.Struct("<QdI")
# an MCAP Message record's opcode and length, then channel, sequence, log and publish time
_MCAP_MESSAGE = struct.Struct("<BQHIQQ")
_MCAP_CHUNK_BYTES = 2**20  # where rosbags' MCAP writer closes a chunk


class BagWriter:
    """Write SignalBlock and ControllerState messages (or raw CDR) to a new bag."""

    def __init__(self, path: str | Path, *, storage: str = "mcap",
                 compression: str = "none") -> None:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.ts = typestore()
        self._w = Writer(Path(path), version=9, storage_plugin=plugin)
        if compression == "zstd":  # MCAP: zstd chunks (rosbag2's "storage" compression)
            self._w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        elif compression != "none":
            raise BagError(f"compression {compression!r} is not one of none, zstd")
        self._w.open()
        self._conns: dict[str, Connection] = {}
        st = getattr(self._w, "storage", None)
        # rosbags' MCAP storage while open: write_raw's packed path, flush's chunk
        self._mcap: Any = st if isinstance(st, McapWriter) else None

    def connection(self, topic: str, msgtype: str) -> Connection:
        if topic not in self._conns:
            self._conns[topic] = self._w.add_connection(topic, msgtype, typestore=self.ts)
        return self._conns[topic]

    def write_raw(self, topic: str, msgtype: str, t_ns: int, data: bytes | memoryview) -> None:
        conn = self.connection(topic, msgtype)
        st = self._mcap
        if st is None:
            self._w.write(conn, t_ns, data)
            return
        # rosbags' Writer.write and McapWriter.write (pinned 0.11.9), the record packed at
        # once instead of in six writes to a BytesIO of its own: 11-13 -> 6.5 us a message
        # (a run writes 10 000 a second), byte for byte the same file and metadata.yaml
        # (tests/vabh_core/records/test_bags.py)
        cid = conn.id
        st.message_start_time = min(t_ns, st.message_start_time)
        st.message_end_time = max(t_ns, st.message_end_time)
        st.channel_stats[cid] += 1
        ch = st.chunk
        ch.message_start_time = min(t_ns, ch.message_start_time)
        ch.message_end_time = max(t_ns, ch.message_end_time)
        ch.msgs[cid].append((t_ns, ch.bio.tell()))
        ch.bio.write(_MCAP_MESSAGE.pack(5, 22 + len(data), cid, 0, t_ns, t_ns))
        ch.bio.write(data)
        if ch.bio.tell() > _MCAP_CHUNK_BYTES:
            st.close_chunk()
        w = self._w
        w.counts[cid] += 1
        w.min_timestamp = min(w.min_timestamp, t_ns)
        w.max_timestamp = max(w.max_timestamp, t_ns)

    def write_block(self, topic: str, first_sample: int, sample_rate: float, data: Array) -> None:
        t = first_sample / sample_rate
        self.write_raw(topic, SIGNAL_BLOCK, int(round(t * 1e9)),
                       signal_block_cdr(first_sample, sample_rate, data))

    def write_state(self, state: ControllerState, sample_rate: float) -> None:
        T = self.ts.types
        t = state.effective_from_sample / sample_rate
        nan = float("nan")
        msg = T[CONTROLLER_STATE](
            header=T["std_msgs/msg/Header"](stamp=_stamp(self.ts, t), frame_id=""),
            config_id=state.config_id, enabled=state.enabled,
            parameters=json.dumps(state.parameters), order=state.order,
            gain_margin_db=nan if state.gain_margin_db is None else state.gain_margin_db,
            phase_margin_deg=nan if state.phase_margin_deg is None else state.phase_margin_deg,
            delay_margin_s=nan if state.delay_margin_s is None else state.delay_margin_s,
            effective_from_sample=state.effective_from_sample, status=state.status)
        self.write_raw(STATE_TOPIC, CONTROLLER_STATE, int(round(t * 1e9)),
                       self.ts.serialize_cdr(msg, CONTROLLER_STATE))

    def set_schedule(self, segments: list[dict]) -> None:
        """Record the run's planned segments (``name``, ``from_sample``, ``settle_s``,
        ``periods``) in the bag's metadata (``custom_data["vabh.schedule"]``), so that an
        analysis drops the settling the run planned."""
        self._w.set_custom_data(SCHEDULE_KEY, json.dumps(segments))

    def set_loop_delay(self, samples: int) -> None:
        """Record the run's loop delay (samples) in the metadata, for its predictions."""
        self._w.set_custom_data(DELAY_KEY, str(int(samples)))

    def set_params(self, doc: dict) -> None:
        """Record the run's whole params document (``node: ros__parameters: ...``) in the
        metadata (``custom_data["vabh.params"]``, JSON): its excitation, plant and loop, so
        that analysis, identification and replay need nothing else."""
        self._w.set_custom_data(PARAMS_KEY, json.dumps(doc))

    def flush(self) -> None:
        """Put everything written so far on disk as whole MCAP records.

        rosbags keeps up to 1 MiB of messages in a pending chunk until close; a
        recorder that is killed would lose them. This closes the pending chunk
        and flushes the file (rosbags' MCAP writer internals, pinned 0.11.9).
        """
        st = self._mcap
        if st is None:  # an sqlite3 bag, or closed
            return
        if st.chunk.bio.tell():
            st.close_chunk()
        st.bio.flush()

    def close(self) -> None:
        self._mcap = None  # a write after this goes to rosbags, which refuses it
        self._w.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def params_document(cfg: Any) -> dict:
    """The whole params document of a :class:`~vabh_core.params.Config` (every node's
    section with its defaults filled), nested as a params file is, as a bag records it."""
    doc: dict[str, Any] = {}
    for node, values in cfg.raw.items():
        sec: dict[str, Any] = {}
        for key, v in values.items():
            *groups, name = key.split(".")
            d = sec
            for g in groups:
                d = d.setdefault(g, {})
            d[name] = list(v) if isinstance(v, tuple) else v
        doc[node] = {"ros__parameters": sec}
    return doc


def record_metadata(path: str | Path, values: dict[str, str]) -> None:
    """Add ``custom_data`` entries to a closed bag's ``metadata.yaml`` (a bag written by a
    writer that could not set them, e.g. the hard loop's)."""
    import yaml

    meta = Path(path) / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    info = doc["rosbag2_bagfile_information"]
    info["custom_data"] = {**(info.get("custom_data") or {}), **values}
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))


@dataclass
class ControllerState:
    config_id: int
    enabled: bool
    parameters: dict
    order: int
    effective_from_sample: int
    gain_margin_db: float | None = None
    phase_margin_deg: float | None = None
    delay_margin_s: float | None = None
    status: str = "ok"


@dataclass
class Signal:
    """A signal rebuilt from its blocks, with what was wrong in the stream."""

    first_sample: int
    data: Array
    sample_rate: float
    n_blocks: int
    gaps: list[tuple[int, int]] = field(default_factory=list)
    duplicates: int = 0
    block_starts: Array = field(default_factory=lambda: np.zeros(0, int))


@dataclass
class Run:
    signals: dict[str, Signal]
    states: list[ControllerState]
    warnings: list[str]
    schedule: list[dict] | None = None  # the planned segments, when the bag records them
    loop_delay_samples: int | None = None  # the loop's delay, when the bag records it
    params: dict | None = None  # the run's whole params document, when the bag records it


def _rebuild(blocks: list[tuple[int, Array]], rate: float) -> Signal:
    blocks.sort(key=lambda b: b[0])
    starts = np.array([b[0] for b in blocks], int)
    gaps, dups = [], 0
    out: list[Array] = []
    pos = blocks[0][0] if blocks else 0
    first = pos
    for s, d in blocks:
        if s + len(d) <= pos:
            dups += 1
            continue
        if s > pos:
            gaps.append((pos, s))
            out.append(np.full(s - pos, np.nan))
        out.append(d[pos - s:] if s < pos else d)
        pos = s + len(d)
    data = np.concatenate(out) if out else np.zeros(0)
    return Signal(first, data, rate, len(blocks), gaps, dups, starts)


def _from_blocks(b: Any) -> Signal:
    """A signal from a topic's blocks read at once (:mod:`~vabh_core.records.mcap_fast`): taken as
    it is when the blocks follow each other, else rebuilt block by block."""
    order = np.argsort(b.first, kind="stable")
    first, count = b.first[order], b.count[order]
    if len(first) and np.array_equal(first[1:], first[:-1] + count[:-1]):
        if np.array_equal(order, np.arange(len(order))):
            data = b.data
        else:  # rare: blocks logged out of order
            pieces = np.split(b.data, np.cumsum(b.count)[:-1])
            data = np.concatenate([pieces[i] for i in order])
        return Signal(int(first[0]), data, b.sample_rate, len(first), block_starts=first)
    pieces = np.split(b.data, np.cumsum(b.count)[:-1]) if len(b.count) else []
    return _rebuild([(int(f), d) for f, d in zip(b.first, pieces, strict=True)], b.sample_rate)


def _metadata(path: Path) -> dict:
    """``metadata.yaml``'s bag information ({} when there is none or it does not parse)."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml: 20x faster
    try:
        info = yaml.load((path / "metadata.yaml").read_text(), Loader=loader)
        return dict(info["rosbag2_bagfile_information"])
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return {}


def _mcap_files(path: Path, info: dict) -> list[Path]:
    """The MCAP files of a bag in the order its metadata lists them."""
    if path.is_file():
        return [path]
    try:
        files = [path / f for f in info["relative_file_paths"]]
    except (KeyError, TypeError):
        return []
    if info.get("storage_identifier") == "mcap" and all(f.suffix == ".mcap" for f in files):
        return files
    return []


def _messages_fast(path: Path, topics: tuple[str, ...] | None
                   ) -> tuple[dict[str, str], dict[str, Signal],
                                        list[tuple[str, str, bytes]], dict[str, str]]:
    """A whole MCAP bag's SignalBlock topics at once (raises NotIndexedError otherwise)."""
    from .mcap_fast import NotIndexedError, read

    info = _metadata(path) if path.is_dir() else {}
    files = _mcap_files(path, info)
    if not files:
        raise NotIndexedError(f"{path}: not an MCAP bag")
    if not all(f.is_file() for f in files):
        raise NotIndexedError(f"{path}: a file its metadata lists is not there")
    conns: dict[str, str] = {}
    per_topic: dict[str, list[Any]] = {}
    msgs: list[tuple[str, str, bytes]] = []
    for f in files:
        c, b, m = read(f, block_type=SIGNAL_BLOCK, other_types=(CONTROLLER_STATE,),
                       topics=topics)
        conns.update(c)
        msgs += m
        for t, blk in b.items():
            per_topic.setdefault(t, []).append(blk)
    signals = {}
    for t, bs in per_topic.items():
        if len(bs) > 1:
            from .mcap_fast import Blocks
            bs = [Blocks(np.concatenate([x.first for x in bs]),
                         np.concatenate([x.count for x in bs]), bs[0].sample_rate,
                         np.concatenate([x.data for x in bs]))]
        signals[t] = _from_blocks(bs[0])
    return conns, signals, msgs, dict(info.get("custom_data") or {})


def _messages_rosbags(path: Path) -> tuple[dict[str, str], list[tuple[str, str, bytes]],
                                           dict[str, str]]:
    reader = Reader(path)
    reader.open()
    try:
        conns = {c.topic: c.msgtype for c in reader.connections}
        wanted = [c for c in reader.connections if c.msgtype in (SIGNAL_BLOCK, CONTROLLER_STATE)]
        msgs = [(c.topic, c.msgtype, bytes(raw)) for c, _, raw in reader.messages(wanted)]
    finally:
        reader.close()
    return conns, msgs, _custom_data(path)


def _custom_data(path: Path) -> dict[str, str]:
    """``metadata.yaml``'s custom_data (vabh records its schedule and loop delay there)."""
    return dict(_metadata(path).get("custom_data") or {})


def _messages_scan(path: Path) -> tuple[dict[str, str], list[tuple[str, str, bytes]], bool]:
    from .mcap_scan import scan

    files = [path] if path.is_file() else sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"{path}: no bag here (no metadata.yaml nor .mcap file)")
    conns: dict[str, str] = {}
    msgs: list[tuple[str, str, bytes]] = []
    cut = False
    for f in files:
        try:
            channels, raw, truncated = scan(f)
        except RecordError as exc:
            raise BagError(str(exc)) from exc
        conns.update(dict(channels.values()))
        msgs += [(channels[c][0], channels[c][1], d) for c, _, d in raw if c in channels]
        cut = cut or truncated
    return conns, msgs, cut


def read_run(path: str | Path, *, require: tuple[str, ...] = SIGNAL_TOPICS,
             only: tuple[str, ...] | None = None) -> Run:
    """Read a run's bag: signals rebuilt from ``first_sample``, controller states.

    ``only``: read just these signal topics (default: every SignalBlock topic).

    Gaps are filled with NaN and reported; duplicated blocks are dropped and
    counted. A bag that rosbags cannot open or read to its end (a recorder
    killed, a file cut short) is read record by record up to its last whole
    message, with a warning. Raises :class:`BagError` naming missing topics or types.
    """
    path = Path(path)
    ts = typestore()
    warnings: list[str] = []
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    custom: dict[str, str] = {}
    signals: dict[str, Signal] = {}
    from .mcap_fast import NotIndexedError

    try:  # whole MCAP files by their indexes; else rosbags; else record by record
        conns, signals, msgs, custom = _messages_fast(path, only)
    except NotIndexedError:
        try:
            conns, msgs, custom = _messages_rosbags(path)
        except (ReaderError, FileNotFoundError):  # rosbags' "cannot open or read this bag"
            conns, msgs, cut = _scan_or_fail(path, require)
            warnings.append(f"bag cut short or not closed: read {len(msgs)} whole messages "
                            + ("up to the cut" if cut else "(no index or metadata)"))
    _check_topics(path, conns, require)
    blocks: dict[str, list[tuple[int, Array]]] = {}
    rates: dict[str, float] = {}
    states: list[ControllerState] = []
    for topic, msgtype, raw in msgs:
        if msgtype == SIGNAL_BLOCK and (only is None or topic in only):
            msg: Any = ts.deserialize_cdr(raw, msgtype)
            blocks.setdefault(topic, []).append((int(msg.first_sample), np.asarray(msg.data)))
            rates[topic] = float(msg.sample_rate)
        elif msgtype == CONTROLLER_STATE:
            states.append(_state(ts.deserialize_cdr(raw, msgtype)))
    signals.update({t: _rebuild(b, rates[t]) for t, b in blocks.items()})
    return _finish_run(signals, states, warnings, custom)


def _scan_or_fail(path: Path, require: tuple[str, ...]
                  ) -> tuple[dict[str, str], list[tuple[str, str, bytes]], bool]:
    """The sequential reader's messages; refuses a bag with no whole message."""
    conns, msgs, cut = _messages_scan(path)
    if not msgs and require:
        raise BagError(f"{path}: cut short before its first whole message "
                       f"({'cut' if cut else 'no index or metadata'}): nothing to read")
    return conns, msgs, cut


def _check_topics(path: Path, conns: dict[str, str], require: tuple[str, ...]) -> None:
    missing = [t for t in require if t not in conns]
    if missing:
        raise BagError(f"{path}: missing topic(s) {', '.join(missing)} "
                       f"(has: {', '.join(sorted(conns)) or 'none'})")
    for t in require:
        if conns[t] != SIGNAL_BLOCK:
            raise BagError(f"{path}: topic {t} has type {conns[t]}, expected {SIGNAL_BLOCK}")


def _finish_run(signals: dict[str, Signal], states: list[ControllerState], warnings: list[str],
                custom: dict[str, str]) -> Run:
    states.sort(key=lambda s: s.effective_from_sample)
    for t, sgl in signals.items():
        if sgl.gaps or sgl.duplicates:
            warnings.append(f"{t}: {len(sgl.gaps)} gap(s), {sgl.duplicates} duplicate block(s)")
    try:
        schedule = json.loads(custom[SCHEDULE_KEY]) if SCHEDULE_KEY in custom else None
    except ValueError:
        schedule = None
    delay = int(custom[DELAY_KEY]) if custom.get(DELAY_KEY, "").isdigit() else None
    try:
        doc = json.loads(custom[PARAMS_KEY]) if PARAMS_KEY in custom else None
    except ValueError:
        doc = None
        warnings.append(f"the bag's {PARAMS_KEY} metadata is not JSON: ignored")
    return Run(signals, states, warnings, schedule, delay, doc if isinstance(doc, dict) else None)


def _state(msg: Any) -> ControllerState:
    fin = lambda v: None if not math.isfinite(v) else float(v)  # noqa: E731
    return ControllerState(int(msg.config_id), bool(msg.enabled), json.loads(msg.parameters),
                           int(msg.order), int(msg.effective_from_sample),
                           fin(msg.gain_margin_db), fin(msg.phase_margin_deg),
                           fin(msg.delay_margin_s), str(msg.status))
