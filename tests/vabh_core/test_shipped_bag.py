"""The bag shipped in bags/: old bags keep reading, and they are what the model says."""

from pathlib import Path

import numpy as np
import yaml
from mcap_ros2.reader import read_ros2_messages

from vabh_core import bags, params
from vabh_core.analysis import analyze_bag
from vabh_core.controller import synthesize
from vabh_core.loop import discretize_plant, simulate
from vabh_core.structures import experimental_plant

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / "bags" / "nominal_off_on"
PARAMS = ROOT / "bags" / "short_multisine.yaml"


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


def test_shipped_bag_is_the_discrete_loop_and_analyzes():
    cfg = params.load(PARAMS)
    run = bags.read_run(BAG)
    acc = run.signals["acceleration"].data
    exc = run.signals["excitation"].data[:len(acc)]
    sched = [(s.effective_from_sample,
              synthesize(cfg.with_controller(**s.parameters)) if s.enabled else None)
             for s in run.states]
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    a_ref, f_ref = simulate(plant_d, sched, exc, block_size=cfg.block_size)
    scale = np.sqrt(np.mean(a_ref**2))
    assert np.max(np.abs(acc - a_ref)) < 1e-9 * scale
    r = analyze_bag(BAG, cfg=cfg, settle_s=0.8)
    assert len(r["resonances"]) >= 6
    att = r["segments"][1]["attenuation"]
    assert len(att) >= 6
    for a in att:
        assert abs(a["attenuation_db"] - a["predicted_db"]) < 0.5, a
