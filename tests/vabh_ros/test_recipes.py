"""The ROS recipes of docs/ run as written, each ending with attenuation figures
(issue 26, item 6): the four nodes by hand (12 s simulated: one settling second and
one whole 10 s period of params/nominal.yaml), and the hard loop at realtime pace on
the shipped one-segment schedule (11 s). Both run the VABH from the start, so the
analysis compares them with the model's plant, and says so; both bags carry their
run's params (the recorder's --params-file files), so `vabh analyze BAG` takes nothing
else. The recipes with a longer schedule (params/sets_schedule.yaml, 33 s: minutes
over ROS) are held by the recorded equivalence instead: a bench bag equals vabh
simulate's of the same schedule sample for sample (test_loop, test_rt), and the
simulate recipe runs as written in tests/vabh_core/workflows/test_analysis.py."""

import json
import subprocess

import numpy as np

from vabh_core import params
from vabh_core.records import bags
from vabh_core.workflows import analysis

from ..conftest import doc_folder
from .conftest import ROOT, offline, rel_err
from .test_interop import _doc_block


def _rows(stdout: str) -> list[tuple[float, ...]]:
    out = []
    for line in stdout.splitlines():
        p = line.split()
        if len(p) == 4 and p[0].isdigit():
            out.append(tuple(float(x) for x in p[1:]))
    return out


def test_readme_by_hand_recipe_as_written_ends_with_attenuation(tmp_path):
    doc_folder(tmp_path)
    script = _doc_block("docs/ros/nodes-by-hand.md", "# The four nodes by hand")
    r = subprocess.run(["bash", "-c", "set -em\n" + script], cwd=tmp_path, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "-p bag_path:=out/hand1/bag" in script
    assert not (tmp_path / "out" / "by_hand").exists()  # by_hand.yaml's own bag_path lost
    assert "incompatible QoS" not in r.stdout + r.stderr
    run = bags.read_run(tmp_path / "out" / "hand1" / "bag")
    # the recorder's files, nominal + by_hand, are the run's document; -p bag_path its own
    cfg = analysis.config_from_document(run.params)
    assert cfg == params.load(ROOT / "params" / "nominal.yaml")
    assert run.params["bag_recorder"]["ros__parameters"]["bag_path"] == "out/hand1/bag"
    # the four console scripts, started in any order, are vabh_core's discrete loop from
    # the first sample to by_hand.yaml's duration_s (the plant exits by itself)
    acc = run.signals["acceleration"]
    duration_s = run.params["plant_simulator"]["ros__parameters"]["duration_s"]
    assert acc.first_sample == 0 and not acc.gaps
    assert len(acc.data) == round(duration_s * cfg.sample_rate_hz)
    a_ref, f_ref = offline(cfg, run)
    assert rel_err(acc.data, a_ref) < 1e-9 and np.abs(f_ref).max() > 0
    assert rel_err(run.signals["control_force"].data[:len(f_ref)], f_ref) < 1e-9
    assert "params: recorded with the run" in r.stdout
    assert "compared with the model's plant" in r.stdout
    rows = _rows(r.stdout)  # one whole period: each resonance measured beside the model
    assert len(rows) >= 5 and np.isfinite(rows).all()
    assert all(abs(m - p) < 0.5 for _, m, p in rows), rows  # a twin: its own model
    assert (tmp_path / "out" / "hand1" / "analysis" / "report.md").exists()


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
