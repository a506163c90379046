"""A bag carries its run's params (issue 26, item 6): what vabh simulate writes is read
back by analyze and identify with nothing else; a --params that disagrees is named; a
bag recorded before bags carried them says what is missing. The recipes of docs/
that need no ROS run here as written (in a folder of their own, the repository's
params, bags and .venv linked in)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core import params
from vabh_core.records import bags
from vabh_core.workflows import analysis

from ...conftest import doc_command, doc_folder

ROOT = Path(__file__).resolve().parents[3]


def run_as_written(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=doc_folder(cwd), capture_output=True, text=True, timeout=600)


def attenuation_rows(stdout: str) -> list[tuple[float, float, float]]:
    """(f, measured, predicted) of every attenuation row of vabh analyze's table."""
    rows = []
    for line in stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[0].isdigit():
            rows.append(tuple(float(p) for p in parts[1:]))
    return rows


def test_shipped_bag_recipe_ends_with_attenuation_and_without_params_says_what_is_missing(
        tmp_path):
    argv = doc_command("docs/guides/bench-and-simulate.md",
                       ".venv/bin/vabh analyze bags/nominal_off_on")
    assert argv == doc_command("README.md", ".venv/bin/vabh analyze bags/nominal_off_on")
    r = run_as_written(argv, tmp_path)
    assert r.returncode == 0, r.stderr
    rows = attenuation_rows(r.stdout)
    # its six resolved resonances, each measured beside the prediction (their agreement is
    # test_shipped_bag's)
    assert len(rows) == 6 and np.isfinite(rows).all()
    assert "records no params document" in r.stderr  # said, not silent
    # without --params: no excitation to take, and it says so, instead of 10 s periods
    bare = run_as_written(argv[:3], tmp_path)
    assert bare.returncode == 2 and "0 whole periods" not in bare.stdout + bare.stderr
    assert "records no params document" in bare.stderr and "--params" in bare.stderr
    assert "excitation (multisine period and lines)" in bare.stderr


def test_simulate_rt_recipe_as_written_carries_its_params_and_analyzes_alone(tmp_path):
    """`vabh simulate --loop rt --schedule params/sets_schedule.yaml`: each configuration
    on ends with its attenuation table (the model's prediction within 0.1 dB: a twin);
    the bag's own params let `vabh analyze BAG` and `vabh identify BAG` take nothing else,
    and a --params that disagrees is named and not used."""
    argv = doc_command("docs/guides/hard-loop-and-daq-backend.md",
                       ".venv/bin/vabh simulate --loop rt --schedule")
    assert "params/sets_schedule.yaml" in argv
    r = run_as_written(argv, tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = attenuation_rows(r.stdout)
    assert len(rows) >= 10 and all(abs(m - p) < 0.1 for _, m, p in rows)
    bag = tmp_path / argv[argv.index("--out") + 1] / "bag"
    run = bags.read_run(bag)
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    assert analysis.config_from_document(run.params) == cfg  # the whole document, exact
    assert run.loop_delay_samples == 1 and len(run.schedule) == 3
    alone = run_as_written([".venv/bin/vabh", "analyze", str(bag), "--json"], tmp_path)
    assert alone.returncode == 0, alone.stderr
    j = json.loads(alone.stdout)
    assert j["params_from"] == "recorded with the run" and j["baseline"] == "run"
    assert [a["attenuation_db"] for s in j["segments"] for a in s["attenuation"]] == \
        pytest.approx([m for _, m, _ in rows], abs=0.006)  # the table's 2 decimals
    # another run's params: named, and the run's excitation used all the same
    other = run_as_written([".venv/bin/vabh", "analyze", str(bag), "--params",
                            "bags/short_multisine.yaml", "--json"], tmp_path)
    assert other.returncode == 0, other.stderr
    assert "excitation_generator.period_s: 0.5 here, 10.0 in the run" in other.stderr
    assert json.loads(other.stdout)["segments"][1]["attenuation"] == \
        j["segments"][1]["attenuation"]


def test_simulate_block_loop_recipe_as_written_is_the_rt_loop_at_one_block(tmp_path):
    """The README's (and the bench guide's) `vabh simulate --schedule
    params/sets_schedule.yaml --out out/sim1`, as written: each configuration on ends with
    its attenuation table, the model's prediction at one block within 0.1 dB (a twin), and
    the bag carries the run's whole params document."""
    argv = doc_command("README.md", ".venv/bin/vabh simulate --schedule")
    assert argv == doc_command("docs/guides/bench-and-simulate.md",
                               ".venv/bin/vabh simulate --schedule")
    r = run_as_written(argv, tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = attenuation_rows(r.stdout)
    assert len(rows) >= 10 and all(abs(m - p) < 0.1 for _, m, p in rows)
    run = bags.read_run(tmp_path / "out" / "sim1" / "bag")
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    assert analysis.config_from_document(run.params) == cfg
    assert run.loop_delay_samples == cfg.block_size and len(run.schedule) == 3


def test_a_run_with_the_vabh_on_throughout_is_compared_with_the_model(tmp_path):
    """No configuration off (a one-segment realtime schedule, the nodes by hand): the
    baseline is the params' plant on the same lines, said so; for the plant twin that is
    the truth, so measured equals predicted."""
    from vabh_core.workflows import simulate
    from vabh_core.workflows.schedule import load_schedule

    doc = yaml.safe_load((ROOT / "bags" / "short_multisine.yaml").read_text())
    cfg = params.parse(yaml.safe_dump(doc))
    sched = load_schedule(ROOT / "params" / "realtime_schedule.yaml", cfg)
    sched[0].settle_s = 3.0  # mode 1's transient (2.65 %: 0.35 s time constant) gone
    simulate.run(cfg, sched, tmp_path / "bag", progress=False, loop="rt")
    r = analysis.analyze_bag(tmp_path / "bag")
    assert r["baseline"] == "model" and "model's plant" in r["baseline_note"]
    att = r["segments"][0]["attenuation"]
    assert len(att) >= 5 and "compared with the model's plant" in r["segments"][0]["note"]
    meas, pred = (np.array([a[k] for a in att]) for k in ("attenuation_db", "predicted_db"))
    assert np.abs(meas - pred).max() < 0.01
    with pytest.raises(bags.BagError, match="auto, run or model"):
        analysis.analyze_bag(tmp_path / "bag", baseline="none")
    assert "no baseline segment" in " ".join(
        analysis.analyze_bag(tmp_path / "bag", baseline="run")["warnings"])
