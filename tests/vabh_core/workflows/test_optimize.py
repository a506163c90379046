"""vabh optimize: the optimum of a small problem is the one a fine sweep finds, every
returned design meets every constraint when vabh design checks it again."""

import json
import subprocess
import sys

import numpy as np
import pytest

from vabh_core import params
from vabh_core.errors import ParamsError
from vabh_core.records import bags
from vabh_core.workflows import optimize as op

from ...conftest import doc_command, run_doc_line
from ...vabh_ros.conftest import offline, rel_err


def test_one_free_parameter_optimum_matches_a_fine_sweep(cfg):
    """Gain alone: the objective grows with the gain until the 6 dB gain margin stops
    it; differential evolution must find the sweep's best feasible gain."""
    free = [op.parse_free("gain=0.2:1.5")]
    problem = op.Problem(cfg, free)
    # the sweep: 0.05 steps over the box, then 0.01 steps within one coarse step of the
    # coarse best (a peak narrower than 0.05 elsewhere would fail the test, not pass it)
    coarse = [problem.evaluate({"gain": float(g)}) for g in np.linspace(0.2, 1.5, 27)]
    assert any(not e.feasible for e in coarse)  # the constraint cuts the box
    g0 = max((e for e in coarse if e.feasible), key=lambda e: e.objective).values["gain"]
    fine = [problem.evaluate({"gain": float(g)})
            for g in np.linspace(max(0.2, g0 - 0.05), min(1.5, g0 + 0.05), 11)]
    best = max((e for e in coarse + fine if e.feasible), key=lambda e: e.objective)
    r = op.optimize(problem, budget=40, seed=1, workers=2, progress=False)
    assert r.optimum is not None and r.optimum.feasible
    # the sweep steps the gain by 0.01, so its best is within one step of the true one; the
    # optimizer may land anywhere in that step, at most 0.02 dB (the objective's slope) worse
    assert r.optimum.objective >= best.objective - 0.02
    assert abs(r.optimum.values["gain"] - best.values["gain"]) <= 0.02
    assert r.active_constraints() == ["gain_margin"]


def test_constraints_are_never_traded(cfg):
    """A candidate that violates a constraint scores below every feasible one."""
    problem = op.Problem(cfg, [op.parse_free("gain=0.2:3.0")])
    ok, bad = problem.evaluate({"gain": 1.0}), problem.evaluate({"gain": 1.3})
    # 1.3 x the gain: 20 log10(1.3) = 2.3 dB off the 7.4 dB margin, below 6 dB; better objective
    assert ok.feasible and bad.stable and not bad.feasible and bad.objective > ok.objective
    assert "gain_margin" in bad.violations
    assert op.Problem.score(bad) > op.Problem.score(ok)


def test_free_parameter_syntax():
    assert op.parse_free("abh.length_m") == op.Free("abh.length_m", 0.1, 3.0, False)
    assert op.parse_free("n_cb=5:40").hi == 20  # capped by the target's limit
    with pytest.raises(ParamsError, match="not a free controller parameter"):
        op.parse_free("loop.block_size")
    with pytest.raises(ParamsError, match="LO:HI"):
        op.parse_free("gain=1")


@pytest.mark.guides
def test_the_guides_optimize_lines_as_written(tmp_path):
    """docs/guides/robust-and-optimize.md's optimize on the nominal rig and its `vabh
    design` of optimum.yaml, as written: the design shows the optimum's margins, within
    the constraints it was held to, and accepts it. docs/guides/design.md shows the same
    line, so this run is its run too. Then the page's bench of optimum.yaml: the optimum
    over ROS is the discrete loop of the optimum the optimizer returned."""
    page = "docs/guides/robust-and-optimize.md"
    assert doc_command("docs/guides/design.md", "optimize") == \
        doc_command(page, "optimize --params params/nominal.yaml --out out/opt")
    r = run_doc_line(page, "optimize --params params/nominal.yaml --out out/opt", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    j = json.loads((tmp_path / "out" / "opt" / "optimize.json").read_text())
    c, best = j["problem"]["constraints"], j["optimum"]
    assert best["feasible"] and not j["interrupted"] and j["gain_over_nominal_db"] > 0
    assert best["gain_margin_db"] >= c["min_gain_margin_db"]
    assert best["delay_margin_s"] >= c["min_delay_margin_s"]
    assert best["peak_force_n"] <= c["max_force_n"]
    d = run_doc_line(page, "design --params out/opt/optimum.yaml", cwd=tmp_path)
    assert d.returncode == 0, d.stderr[-2000:]
    assert f"gain {best['gain_margin_db']:.3g} dB" in d.stdout, d.stdout
    assert "verdict      accepted by the controllers' bounds" in d.stdout
    # the third line: the optimum over ROS (22 s simulated: the plant, then the optimum)
    b = run_doc_line(page, "bench --params out/opt/optimum.yaml", cwd=tmp_path, timeout=2400)
    assert b.returncode == 0, b.stdout[-3000:] + b.stderr[-3000:]
    s = json.loads((tmp_path / "out" / "opt_bench" / "bench.json").read_text())
    (st,) = s["events"]["sets"]
    assert s["status"] == "completed" and st["accepted"]
    assert s["samples"] == s["planned"]["samples"] == 2_200_000
    assert st["effective_from_sample"] == st["planned_sample"]
    run = bags.read_run(tmp_path / "out" / "opt_bench" / "bag")
    acc = run.signals["acceleration"]
    assert acc.first_sample == 0 and not acc.gaps and len(acc.data) == 2_200_000
    (on,) = {c.config_id: c for c in run.states if c.enabled}.values()  # one, maybe said twice
    for k, v in best["values"].items():
        assert on.parameters[k] == pytest.approx(v, rel=1e-12), k  # YAML/JSON round trip
    a_ref, f_ref = offline(params.load(tmp_path / "out" / "opt" / "optimum.yaml"), run)
    assert rel_err(acc.data, a_ref) < 1e-9  # the discrete loop
    assert rel_err(run.signals["control_force"].data[:len(f_ref)], f_ref) < 1e-9


@pytest.mark.guides
def test_the_guides_robust_optimize_line_as_written_holds_every_constraint_on_50_plants(
        tmp_path):
    """docs/guides/robust-and-optimize.md's `vabh optimize --robust-samples 50` as written
    (the nominal rig): the optimum holds stability, the margins and the peak force at
    every one of the 50 plant samples (the default quantile), the params' VABH is reported
    beside; and `vabh robust` of optimum.yaml over the same draws (the seed and spreads
    it recorded) finds none of them unstable."""
    from vabh_core.workflows import robust

    page = "docs/guides/robust-and-optimize.md"
    r = run_doc_line(page, "optimize --robust-samples 50", cwd=tmp_path, timeout=3600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "held over 50 plant samples" in r.stdout, r.stdout
    out = tmp_path / "out" / "opt_robust"
    j = json.loads((out / "optimize.json").read_text())
    rb, c, best = j["problem"]["robust"], j["problem"]["constraints"], j["optimum"]
    assert rb["samples"] == 50 and rb["quantile"] == 1.0 and not j["interrupted"]
    held = best["robust"]
    assert best["feasible"] and held["unstable"] == 0 and held["allowed_failures"] == 0
    assert held["gain_margin_db"] >= c["min_gain_margin_db"]
    assert held["delay_margin_s"] >= c["min_delay_margin_s"]
    assert held["peak_force_n"] <= c["max_force_n"]
    assert j["nominal"]["robust"]["samples"] == 50  # the params' VABH, beside
    spread = robust.Spread(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in rb["spread"].items()})
    again = robust.run(params.load(out / "optimum.yaml"), n=50, seed=rb["seed"],
                       spread=spread, progress=False)
    assert [row["stable"] for row in again.rows] == [True] * 50


def test_returned_design_meets_every_constraint_in_vabh_design(optimum):
    out, j = optimum
    for f in ("optimum.yaml", "optimize.json", "optimize.md", "frf.png", "tradeoff.png"):
        assert (out / f).stat().st_size > 100, f
    c = j["problem"]["constraints"]
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "design", "--params",
                        str(out / "optimum.yaml"), "--json"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr  # vabh design takes optimum.yaml as is, and it is stable
    d = json.loads(r.stdout)["controller"]
    assert d["gain_margin_db"] >= c["min_gain_margin_db"]
    assert d["delay_margin_s"] >= c["min_delay_margin_s"]
    cfg = params.load(out / "optimum.yaml")
    problem = op.Problem(cfg, [op.parse_free("gain=0.2:1.5")])
    ev = problem.evaluate({"gain": cfg.controller.gain})
    assert ev.feasible and ev.peak_force_n <= c["max_force_n"]
    # optimum.yaml writes the values as YAML floats (repr: exact), so the objective repeats;
    # 1e-9 dB allows another summation order in the re-evaluation
    assert ev.objective == pytest.approx(j["optimum"]["objective_db"], abs=1e-9)
    assert j["gain_over_nominal_db"] > 0
    hist = json.loads((out / "optimize.json").read_text())
    assert len(hist["evaluations"]) == hist["n_evaluations"] and hist["history"]
