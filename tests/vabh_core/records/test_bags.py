"""Bags: the one shipped in bags/ keeps reading and is what the model says; read_run reads
a whole bag by its indexes, a bag cut short up to its last whole message, and raises a bug."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages

from vabh_core import params
from vabh_core.control.controller import synthesize
from vabh_core.control.loop import loop_model_from_doc, simulate
from vabh_core.model.structures import experimental_plant
from vabh_core.records import bags, mcap_fast
from vabh_core.workflows.analysis import analyze_bag
from vabh_core.workflows.schedule import load_schedule, segment_samples

from .conftest import BLOCK, RATE_HZ, write_bag

ROOT = Path(__file__).resolve().parents[3]
BAG = ROOT / "bags" / "nominal_off_on"
PARAMS = ROOT / "bags" / "short_multisine.yaml"
SCHEDULE = ROOT / "bags" / "off_on.yaml"


def rel_err(x, ref):
    return float(np.max(np.abs(x - ref)) / np.sqrt(np.mean(ref**2)))


def test_shipped_bag_reads_whole_and_on_simulated_time():
    run = bags.read_run(BAG)
    assert not run.warnings
    cfg = params.load(PARAMS)
    acc = run.signals["acceleration"]
    assert acc.first_sample == 0 and not acc.gaps and acc.duplicates == 0
    assert [s.enabled for s in run.states] == [False, True]
    meta = yaml.safe_load((BAG / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    duration_s = meta["duration"]["nanoseconds"] * 1e-9
    assert abs(duration_s - len(acc.data) / cfg.sample_rate_hz) <= cfg.loop_delay_s
    assert sum(f.stat().st_size for f in BAG.iterdir()) <= 10 * 2**20
    n = sum(1 for f in BAG.glob("*.mcap") for _ in read_ros2_messages(str(f)))
    assert n == meta["message_count"]  # Foxglove's reader decodes every message


def _model():
    return loop_model_from_doc(json.loads((BAG / "loop_model.json").read_text()))


def test_shipped_bag_is_the_loop_it_ships_with():
    """The bag is recomputed from the plant and controllers stored beside it
    (``loop_model.json``), so this holds on any machine whatever its BLAS: the
    recomputation's round-off (block products through BLAS) stays below 1e-12 of
    the RMS under the default, Haswell, Prescott and Sandybridge kernels; 1e-9
    leaves a thousandfold margin and still catches a single wrong sample."""
    cfg = params.load(PARAMS)
    _, plant_d, sched, block = _model()
    run = bags.read_run(BAG)
    planned = np.cumsum([0] + [segment_samples(s, cfg) for s in load_schedule(SCHEDULE, cfg)])
    # every switch landed on its planned sample (the bench holds the loop for it)
    assert [s for s, _ in sched] == [s.effective_from_sample for s in run.states]
    assert [s for s, _ in sched] == list(planned[:-1])
    acc = run.signals["acceleration"].data
    assert len(acc) == planned[-1]
    exc = run.signals["excitation"].data[:len(acc)]
    a_ref, f_ref = simulate(plant_d, sched, exc, block_size=block)
    assert rel_err(acc, a_ref) < 1e-9
    assert rel_err(run.signals["control_force"].data, f_ref) < 1e-9


# Today's model against the stored one. The bounds are the spread measured between
# the default, Haswell, Prescott and Sandybridge OpenBLAS kernels (frequencies 2e-10,
# mode shapes at the shaker 4e-9) times fifty; the controller's response is further
# from the stored one on another CPU than between kernels on one: 1.5e-10 between the
# kernels on the CPU that stored it, 1.14e-8 under every kernel on an AMD EPYC (numpy's
# own SIMD math, not only BLAS, differs by CPU, and the sections' poles within 2e-5 of
# z = 1 amplify it), so its bound is 1e-7, still far below a change of the model (a
# parameter moved by 1e-6 moves the response by more). Beyond these, a change of the
# model fails here on purpose (then regenerate the bag, bags/README.md).
OMEGA_REL, SHAPE_REL, CONTROLLER_REL = 1e-8, 2e-7, 1e-7


def test_shipped_loop_model_is_todays_model():
    cfg = params.load(PARAMS)
    plant, _, sched, block = _model()
    today = experimental_plant(cfg)
    assert block == cfg.block_size and len(today.omega) == len(plant.omega)
    assert np.max(np.abs(today.omega / plant.omega - 1)) < OMEGA_REL
    assert np.array_equal(today.xi, plant.xi)
    # a mode shape's sign is arbitrary; its square (the modal constant) is not
    assert np.max(np.abs(today.b**2 / plant.b**2 - 1)) < SHAPE_REL
    run = bags.read_run(BAG)
    f = np.geomspace(1.0, cfg.sample_rate_hz / 2.1, 500)
    for st, (_, q) in zip(run.states, sched, strict=True):
        assert (q is not None) == st.enabled
        if q is not None:
            q_today = synthesize(cfg.with_controller(**st.parameters))
            H, H0 = q_today.freqresp(f), q.freqresp(f)
            assert np.max(np.abs(H / H0 - 1)) < CONTROLLER_REL


def test_shipped_bag_analyzes_as_predicted():
    cfg = params.load(PARAMS)
    r = analyze_bag(BAG, cfg=cfg, settle_s=0.8)
    assert len(r["resonances"]) >= 6
    att = r["segments"][1]["attenuation"]
    assert len(att) >= 6
    for a in att:
        assert abs(a["attenuation_db"] - a["predicted_db"]) < 0.5, a


def _blocks_of(messages, topic):
    return sum(t == topic for t, *_ in messages)


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_the_writers_packed_records_are_rosbags_own_file_byte_for_byte(compression, tmp_path):
    """BagWriter packs each MCAP message record itself (bags.py: for speed): the file and
    metadata.yaml are the ones rosbags' own ``Writer.write`` gives for the same messages,
    over explicit flushes and over the chunks rosbags closes at 1 MiB on its own."""
    ours = write_bag(tmp_path / "a" / "bag", compression=compression, n_blocks=3000,
                     flush_every=2500, framed=True)
    with ours.mcap.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None  # chunks closed by their size too, not only by the flushes
    assert len(summary.chunk_indexes) > len(ours.flushed) + 1
    theirs = tmp_path / "b" / "bag"
    with bags.BagWriter(theirs, compression=compression) as w:
        assert w._mcap is not None  # write_bag's writer took the packed path
        for i, (topic, kind, t_ns, cdr) in enumerate(ours.messages):
            w._w.write(w.connection(topic, kind), t_ns, cdr)  # rosbags' Writer.write
            if i + 1 in ours.flushed:
                w.flush()
    for name in (ours.mcap.name, "metadata.yaml"):
        assert (theirs / name).read_bytes() == (ours.path / name).read_bytes(), name


def test_a_write_after_close_is_refused_not_lost(tmp_path):
    """The packed path ends with the bag: a block written after close is rosbags' error
    (it once went into the closed writer's pending chunk, never to disk)."""
    from rosbags.rosbag2 import WriterError

    w = bags.BagWriter(tmp_path / "bag")
    w.write_block("acceleration", 0, RATE_HZ, np.zeros(BLOCK))
    w.close()
    w.flush()  # nothing left to flush: no error
    with pytest.raises(WriterError, match="not opened"):
        w.write_block("acceleration", BLOCK, RATE_HZ, np.zeros(BLOCK))


def test_a_bag_cut_short_reads_to_its_last_whole_message(written, tmp_path):
    """A bag cut short, with its metadata.yaml (rosbags refuses it) and without (a recorder
    killed): every signal up to its last whole block, every whole state, a warning; cut
    before its first whole message, a BagError that says so."""
    full = bags.read_run(written.path)
    data = written.mcap.read_bytes()
    cut = tmp_path / "cut"
    for n in range(1000, len(data), 4000):
        for metadata in (True, False):
            shutil.rmtree(cut, ignore_errors=True)
            shutil.copytree(written.path, cut)
            (cut / written.mcap.name).write_bytes(data[:n])
            if not metadata:
                (cut / "metadata.yaml").unlink()
            whole = written.messages[:written.whole_before(n)]
            if not whole:
                with pytest.raises(bags.BagError, match="before its first whole message"):
                    bags.read_run(cut)
                continue
            blocks = {t: _blocks_of(whole, t) for t in bags.SIGNAL_TOPICS}
            # cut before a topic's first block: asking for none, that topic has no signal
            run = bags.read_run(cut, require=bags.SIGNAL_TOPICS if all(blocks.values()) else ())
            assert any("cut short" in w for w in run.warnings), (n, metadata)
            for t, k in blocks.items():
                got = run.signals[t].data if k else np.zeros(0)
                assert t in run.signals or not k
                assert np.array_equal(got, full.signals[t].data[:BLOCK * k])
            assert run.states == full.states[:_blocks_of(whole, bags.STATE_TOPIC)]


def test_a_whole_bag_is_read_by_its_indexes(tmp_path, monkeypatch):
    w = write_bag(tmp_path / "bag")
    ref = bags.read_run(w.path)

    def refused(path):
        raise AssertionError("read by rosbags")

    monkeypatch.setattr(bags, "_messages_rosbags", refused)
    run = bags.read_run(w.path)
    assert not run.warnings and run.states == ref.states
    for t in bags.SIGNAL_TOPICS:
        assert np.array_equal(run.signals[t].data, ref.signals[t].data)


def test_a_bug_in_the_fast_reader_is_raised_not_read_around(tmp_path, monkeypatch):
    """Only NotIndexedError sends read_run to the next reader: an IndexError in the fast
    reader is a bug, and read_run raises it instead of reading the bag another way."""
    w = write_bag(tmp_path / "bag")

    def broken(*args, **kwargs):
        raise IndexError("a bug in the fast reader")

    monkeypatch.setattr(mcap_fast, "read", broken)
    with pytest.raises(IndexError, match="a bug in the fast reader"):
        bags.read_run(w.path)
