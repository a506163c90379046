"""The ROS recipes of docs/ run as written, each ending with attenuation figures
(issue 26, item 6): the four nodes by hand (12 s simulated: one settling second and
one whole 10 s period of params/nominal.yaml), the hard loop at realtime pace on the
shipped one-segment schedule (11 s), the bench guide's (and the README's) nominal
bench (22 s: the plant, then the VABH) with the lines that read its bag: both analyze
lines, the composed bench (the same bag), and the replay into a fresh controller; and
the guide's bench of params/sets_schedule.yaml (33 s) beside its `vabh simulate`, the
same samples bit for bit. The by-hand and realtime recipes run the VABH from the start,
so the analysis compares them with the model's plant, and says so; every bag carries its
run's params (the recorder's --params-file files), so `vabh analyze BAG` takes nothing
else. The runs of minutes (the nominal bench and its lines, the sets bench, the four
nodes by hand) are the guides tier (``pytest -m guides``, ``make test-guides``); ``make
test`` runs the by-hand block on a 0.5 s run file, and holds the others by the short
runs of tests/vabh_ros/rig/test_runs.py (a bench bag equals vabh simulate's of the same
schedule, sample for sample)."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core import params
from vabh_core.records import bags
from vabh_core.workflows import analysis

from ..conftest import doc_command, doc_folder, run_doc_line
from .conftest import ROOT, configurations, offline, rel_err
from .test_interop import _doc_block


def _rows(stdout: str) -> list[tuple[float, ...]]:
    out = []
    for line in stdout.splitlines():
        p = line.split()
        if len(p) == 4 and p[0].isdigit():
            out.append(tuple(float(x) for x in p[1:]))
    return out


def _by_hand(script: str, cwd: Path, setup: Path) -> tuple[subprocess.CompletedProcess,
                                                            bags.Run]:
    """The nodes-by-hand block ``script`` run by bash from ``cwd``; its bag, which must be
    vabh_core's discrete loop of ``setup`` from the first sample to the run file's
    duration_s, with the recorder's files as the run's document."""
    r = subprocess.run(["bash", "-c", "set -em\n" + script], cwd=cwd, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert not (cwd / "out" / "by_hand").exists()  # by_hand.yaml's own bag_path lost
    assert "incompatible QoS" not in r.stdout + r.stderr
    run = bags.read_run(cwd / "out" / "hand1" / "bag")
    cfg = analysis.config_from_document(run.params)
    assert cfg == params.load(setup)
    assert run.params["bag_recorder"]["ros__parameters"]["bag_path"] == "out/hand1/bag"
    # the four console scripts, started in any order, are vabh_core's discrete loop from
    # the first sample to the run file's duration_s (the plant exits by itself)
    acc = run.signals["acceleration"]
    duration_s = run.params["plant_simulator"]["ros__parameters"]["duration_s"]
    assert acc.first_sample == 0 and not acc.gaps
    assert len(acc.data) == round(duration_s * cfg.sample_rate_hz)
    a_ref, f_ref = offline(cfg, run)
    assert rel_err(acc.data, a_ref) < 1e-9 and np.abs(f_ref).max() > 0
    assert rel_err(run.signals["control_force"].data[:len(f_ref)], f_ref) < 1e-9
    assert "params: recorded with the run" in r.stdout
    assert (cwd / "out" / "hand1" / "analysis" / "report.md").exists()
    return r, run


BY_HAND = ("docs/ros/nodes-by-hand.md", "# The four nodes by hand")


@pytest.mark.guides
def test_readme_by_hand_recipe_as_written_ends_with_attenuation(tmp_path):
    script = _doc_block(*BY_HAND)
    assert "-p bag_path:=out/hand1/bag" in script
    r, _ = _by_hand(script, doc_folder(tmp_path), ROOT / "params" / "nominal.yaml")
    assert "compared with the model's plant" in r.stdout
    rows = _rows(r.stdout)  # one whole period: each resonance measured beside the model
    assert np.isfinite(rows).all() and _close(rows), rows  # a twin: its own model


def test_the_by_hand_block_on_a_short_run_is_the_discrete_loop(tmp_path, small_params):
    """The guides tier runs the block as written (12 s simulated, minutes over ROS); here
    the same four lines, with the setup of a 0.1 s multisine and a run file of 0.5 s:
    every key the page names but duration_s is by_hand.yaml's."""
    cwd = doc_folder(tmp_path)
    run_keys = yaml.safe_load((ROOT / "params" / "by_hand.yaml").read_text())
    run_keys["plant_simulator"]["ros__parameters"]["duration_s"] = 0.5
    (cwd / "short_run.yaml").write_text(yaml.safe_dump(run_keys))
    script = _doc_block(*BY_HAND)
    assert script.count("params/by_hand.yaml") == script.count("params/nominal.yaml") == 1
    script = script.replace("params/nominal.yaml", str(small_params)).replace(
        "params/by_hand.yaml", "short_run.yaml")
    _, run = _by_hand(script, cwd, small_params)
    assert len(run.signals["acceleration"].data) == 50_000


def test_readme_realtime_recipe_as_written_ends_with_attenuation(tmp_path):
    doc_folder(tmp_path)
    page = ROOT / "docs" / "guides" / "hard-loop-and-daq-backend.md"
    line = next(ln for ln in page.read_text().splitlines()
                if "--pace realtime --schedule" in ln and ln.startswith(".venv/bin/vabh"))
    assert "params/realtime_schedule.yaml" in line
    r = subprocess.run(["bash", "-c", line], cwd=tmp_path, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    out = tmp_path / line.split("--out ")[1].split()[0]
    summary = json.loads((out / "bench.json").read_text())
    seg = summary["analysis"]["segments"][0]
    assert summary["analysis"]["baseline"] == "model" and len(seg["attenuation"]) >= 5
    run = bags.read_run(out / "bag")
    assert analysis.config_from_document(run.params).excitation == \
        params.load(ROOT / "params" / "nominal.yaml").excitation
    alone = analysis.analyze_bag(out / "bag", run=run)  # nothing but the bag
    for key in ("attenuation_db", "predicted_db"):
        assert [a[key] for a in alone["segments"][0]["attenuation"]] == \
            [a[key] for a in seg["attenuation"]]


# ---------------------------------------------------------------- the nominal bench's lines
BENCH_PAGE = "docs/guides/bench-and-simulate.md"
ROWS_DB = 0.5  # measured beside predicted, one whole period after 1 s of settling


@pytest.fixture(scope="session")
def nominal_bench(tmp_path_factory):
    """docs/guides/bench-and-simulate.md's (and the README's) first bench, run as written
    once: 22 s simulated, the plant then the nominal VABH (a few minutes over ROS). The
    lines that read its bag run in the same folder."""
    cwd = doc_folder(tmp_path_factory.mktemp("guide"))
    words = "bench --params params/nominal.yaml --out out/bench1"
    assert doc_command("README.md", words) == doc_command(BENCH_PAGE, words)
    r = run_doc_line(BENCH_PAGE, words, cwd=cwd, timeout=1800)
    return cwd, r


def _close(rows, bound_db: float = ROWS_DB) -> bool:
    return len(rows) >= 5 and all(abs(m - p) < bound_db for _, m, p in rows)


@pytest.mark.guides
def test_the_nominal_bench_as_written_is_the_discrete_loop_and_lands_on_its_plan(nominal_bench):
    cwd, r = nominal_bench
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    out = cwd / "out" / "bench1"
    j = json.loads((out / "bench.json").read_text())
    assert j["status"] == "completed" and j["samples"] == j["planned"]["samples"] == 2_200_000
    (s,) = j["events"]["sets"]
    assert s["accepted"] and s["effective_from_sample"] == s["planned_sample"] == 1_100_000
    run = bags.read_run(out / "bag")
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    a_ref, f_ref = offline(cfg, run)
    assert len(run.signals["acceleration"].data) == 2_200_000
    assert rel_err(run.signals["acceleration"].data, a_ref) < 1e-9
    assert rel_err(run.signals["control_force"].data[:len(f_ref)], f_ref) < 1e-9
    assert _close(_rows(r.stdout)), r.stdout[-3000:]


@pytest.mark.guides
def test_the_analyze_lines_of_its_bag_as_written_give_the_benchs_figures(nominal_bench):
    cwd, bench = nominal_bench
    assert bench.returncode == 0
    a = run_doc_line("README.md", "analyze out/bench1/bag --out out/analysis", cwd=cwd)
    assert a.returncode == 0, a.stderr[-3000:]
    assert "params: recorded with the run" in a.stdout
    assert _rows(a.stdout) == _rows(bench.stdout) and _close(_rows(a.stdout))
    g = run_doc_line(BENCH_PAGE, "analyze out/bench1/bag --params params/nominal.yaml", cwd=cwd)
    assert g.returncode == 0, g.stderr[-3000:]
    assert "disagree" not in g.stdout + g.stderr  # the params are the run's own
    assert _rows(g.stdout) == _rows(bench.stdout)
    assert (cwd / "out" / "analysis" / "report.md").exists()


@pytest.mark.guides
def test_the_composed_line_as_written_records_the_same_bag(nominal_bench):
    """One process or four: the same run, sample for sample (the guide's "Runs repeat")."""
    cwd, bench = nominal_bench
    assert bench.returncode == 0
    r = run_doc_line(BENCH_PAGE, "--out out/bench2 --composed", cwd=cwd, timeout=1800)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert json.loads((cwd / "out" / "bench2" / "bench.json").read_text())["composed"]
    one, four = (bags.read_run(cwd / "out" / b / "bag") for b in ("bench2", "bench1"))
    for t in ("excitation", "acceleration", "control_force"):
        assert np.array_equal(one.signals[t].data, four.signals[t].data), t
    assert [c[:2] for c in configurations(one)] == [c[:2] for c in configurations(four)]
    assert _rows(r.stdout) == _rows(bench.stdout)


@pytest.mark.guides
def test_the_replay_block_as_written_answers_as_recorded(nominal_bench):
    """A fresh controller, fed the recorded acceleration from the sample the VABH came on,
    answers what the recorded one did, to the last bit; the echo analyzes alone."""
    cwd, bench = nominal_bench
    assert bench.returncode == 0
    script = _doc_block(BENCH_PAGE, "## Replay")
    assert "--from-sample 1100000" in script and "kill -INT %1" in script
    r = subprocess.run(["bash", "-c", "set -em\n" + script], cwd=cwd, capture_output=True,
                       text=True, timeout=1800)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "largest difference 0 over 1100000 samples" in r.stdout, r.stdout[-3000:]
    run = bags.read_run(cwd / "out" / "bench1" / "bag")
    echo = bags.read_run(cwd / "out" / "echo", require=("control_force",))
    assert np.array_equal(echo.signals["control_force"].data,
                          run.signals["control_force"].data[1_100_000:])
    assert echo.signals["control_force"].first_sample == 1_100_000
    assert "compared with the model's plant" in r.stdout
    assert _close(_rows(r.stdout)), r.stdout[-3000:]


@pytest.mark.guides
def test_the_sets_schedule_bench_as_written_is_the_simulate_line_s_run(tmp_path):
    """The guide's bench of params/sets_schedule.yaml over ROS (33 s simulated: the plant,
    the nominal VABH, its wedge at 50 % damping) and the next line, its `vabh simulate`,
    "same run, no ROS": every set lands on its planned sample, and the two bags hold the
    same samples, bit for bit."""
    cwd = doc_folder(tmp_path)
    sim = run_doc_line(BENCH_PAGE, "simulate --schedule params/sets_schedule.yaml", cwd=cwd)
    assert sim.returncode == 0, sim.stderr[-2000:]
    r = run_doc_line(BENCH_PAGE, "bench --schedule params/sets_schedule.yaml", cwd=cwd,
                     timeout=2400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    j = json.loads((cwd / "out" / "bench3" / "bench.json").read_text())
    assert j["status"] == "completed" and j["samples"] == j["planned"]["samples"] == 3_300_000
    sets = j["events"]["sets"]
    assert len(sets) == 2 and all(s["accepted"] for s in sets), sets
    assert [s["effective_from_sample"] for s in sets] == [s["planned_sample"] for s in sets] \
        == [1_100_000, 2_200_000]
    bench, simulated = (bags.read_run(cwd / "out" / d / "bag") for d in ("bench3", "sim1"))
    assert [c[1] for c in configurations(bench)] == [c[1] for c in configurations(simulated)] \
        == [0, 1_100_000, 2_200_000]
    for topic in ("acceleration", "control_force"):
        assert np.array_equal(bench.signals[topic].data, simulated.signals[topic].data), topic
    assert np.array_equal(bench.signals["excitation"].data[:3_300_000],
                          simulated.signals["excitation"].data)
