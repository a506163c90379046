"""One verdict for every configuration: stability, then each margin against its bound, the
same in both controllers' path (design.check), vabh simulate's schedule checks, vabh design,
study and robust. The margins a refusal names are checked against the loop itself: the gain
that destabilizes it and the delay it stops being stable at."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh.cli import main as vabh_main
from vabh_core import params
from vabh_core.control import design as vd
from vabh_core.control.loop import Bounds, discretize_plant, max_pole_magnitude, max_stable_delay
from vabh_core.errors import MarginError, UnstableLoopError
from vabh_core.model.structures import experimental_plant
from vabh_core.workflows import robust, simulate, study
from vabh_core.workflows.cluster import Local
from vabh_core.workflows.schedule import Segment

ROOT = Path(__file__).resolve().parents[3]
LONG = {"abh.length_m": 2.0}  # the first set of docs/guides/bench-and-simulate.md
STIFF = {"abh.youngs_modulus_pa": 2.1e13}  # its second


@pytest.fixture(scope="module")
def nominal():
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    return cfg, discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)


def _params_file(tmp_path: Path, **controller) -> Path:
    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    sec = doc["vabh_controller"]["ros__parameters"]
    for k, v in controller.items():
        *parents, leaf = k.split(".")
        d = sec
        for p in parents:
            d = d[p]
        d[leaf] = v
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def test_the_nominal_design_is_accepted_at_one_block_and_one_sample(nominal):
    cfg, pd = nominal
    b = vd.bounds_of(cfg)
    assert b == Bounds(6.0, 1e-4) == Bounds()  # the specs' defaults, in every params file
    for delay in (cfg.block_size, 1):
        _, v = vd.check(cfg, pd, delay_samples=delay)
        assert v.accepted and v.stable, v.reasons
        assert v.margins.gain_margin_db > b.min_gain_margin_db
        assert v.margins.delay_margin_s > b.min_delay_margin_s


def _named(reason: str, name: str, unit: str) -> tuple[float, float]:
    """The value and the crossing frequency a refusal names for one margin."""
    m = re.search(rf"{name} margin ([\d.]+) ({unit}) at ([\d.]+) Hz, below the bound", reason)
    assert m, reason
    scale = {"dB": 1.0, "µs": 1e-6, "ms": 1e-3}[m[2]]
    return float(m[1]) * scale, float(m[3])


def test_a_refusal_names_each_margin_its_value_bound_and_frequency_and_they_are_true(nominal):
    """L_ABH = 2 m and E_ABH = 21 TPa together (the issue's 0.84 dB / 33 µs loop): both
    margins named; the gain the loop goes unstable at and the delay it stops being stable
    at are the ones named."""
    cfg, pd = nominal
    c = cfg.with_controller(**LONG, **STIFF)
    q, v = vd.check(c, pd)
    assert v.stable and not v.accepted and v.violated == ("gain_margin", "delay_margin")
    reason = v.reason()
    assert "at a loop delay of 20 samples (200 µs)" in reason
    assert "below the bound 6 dB (min_gain_margin_db)" in reason
    assert "below the bound 100 µs (min_delay_margin_s)" in reason
    gm, f_gm = _named(reason, "gain", "dB")
    dm, _ = _named(reason, "delay", "µs")
    assert abs(f_gm - v.margins.gain_margin_hz) < 0.05 and gm < 6.0 and dm < 1e-4
    # the gain margin is the gain that destabilizes the loop (to the printed 3 digits)
    k = 10 ** (v.margins.gain_margin_db / 20)
    for factor, stable in ((0.995, True), (1.005, False)):
        q2 = vd.check(c.with_controller(gain=k * factor), pd)[0]
        assert (max_pole_magnitude(pd, q2, 20) < 1.0) is stable
    # the delay margin is the extra delay it stays stable for: floor(dm fs) more samples
    extra = math.floor(v.margins.delay_margin_s * cfg.sample_rate_hz)
    assert max_stable_delay(pd, q, start=20) == 20 + extra
    with pytest.raises(MarginError, match="min_gain_margin_db"):
        v.raise_if_refused()


def test_the_documented_sequence_is_refused_in_either_order_and_0_turns_a_bound_off(nominal):
    cfg, pd = nominal
    page = (ROOT / "docs" / "guides" / "bench-and-simulate.md").read_text()
    for first, second in ((LONG, STIFF), (STIFF, LONG)):
        running = {}  # a refused set leaves the nominal configuration running
        for step in (first, second):
            _, v = vd.check(cfg.with_controller(**running, **step), pd)
            assert not v.accepted
            if step is STIFF:
                assert not v.stable and v.violated == ("unstable",)
            else:
                assert v.stable and "gain_margin" in v.violated
                gm, f = _named(v.reason(), "gain", "dB")
                assert f"gain margin\n#   {gm:.3g} dB at {f:.4g} Hz, below the bound 6 dB " \
                    "(min_gain_margin_db)" in page  # the page says what it does
    # without bounds, the page's order is accepted step by step (as it was: 0.84 dB left)
    off = Bounds(0.0, 0.0)
    assert vd.check(cfg.with_controller(**LONG), pd, bounds=off)[1].accepted
    v = vd.check(cfg.with_controller(**LONG, **STIFF), pd, bounds=off)[1]
    assert v.accepted and v.margins.gain_margin_db < 1.0
    assert Bounds(0.0, 1e-4).violations(0.01, 2e-4) == []
    assert [k for k, _ in Bounds(6.0, 0.0).violations(0.01, 1e-9)] == ["gain_margin"]
    assert v.with_bounds(Bounds()).violated == ("gain_margin", "delay_margin")


def test_the_schedule_checks_and_vabh_simulate_give_the_controllers_verdict(nominal):
    cfg, pd = nominal
    sched = [Segment("on", {"enabled": True}, 0.0, 1), Segment("long", dict(LONG), 0.0, 1),
             Segment("stiff", dict(STIFF), 0.0, 1)]
    _, _, events = simulate.plan(cfg, sched, pd)
    assert [e["accepted"] for e in events] == [True, False, False]
    for e, ch in zip(events[1:], (LONG, STIFF), strict=True):
        v = vd.check(cfg.with_controller(**ch), pd)[1]
        assert e["reasons"][0].startswith(v.reason() + " (asked: ")
    states, _, events = simulate.plan(cfg, sched, pd, bounds=Bounds(0.0, 0.0))
    assert [e["accepted"] for e in events] == [True, True, True]  # without bounds, as it was
    assert states[-1].gain_margin_db < 1.0  # the loop: 0.84 dB left
    # at one sample (the hard loop) the nominal and the long wedge are accepted
    _, _, events = simulate.plan(cfg, sched[:2], pd, delay=1)
    assert all(e["accepted"] for e in events)
    with pytest.raises(MarginError):  # a first configuration below the bounds: refused
        simulate.plan(cfg, sched[1:2], pd)


def test_vabh_design_of_an_unstable_file_prints_its_margins_and_largest_stable_delay(
        nominal, tmp_path, capsys):
    cfg, pd = nominal
    pf = _params_file(tmp_path, **STIFF)
    assert vabh_main(["design", "--params", str(pf)]) == 2
    out, err = capsys.readouterr()
    assert "closed loop unstable" in err.splitlines()[-1]
    c = params.load(pf)
    q = vd.check(c, pd)[0]
    k = max_stable_delay(pd, q, start=20)
    assert max_pole_magnitude(pd, q, k) < 1.0 <= max_pole_magnitude(pd, q, k + 1)
    assert f"UNSTABLE (max |z| = {max_pole_magnitude(pd, q, 20):.8f}); stable up to " \
        f"{k} samples" in out
    assert re.search(r"margins +gain [\d.]+ dB at", out) and "delay" in out
    with pytest.raises(UnstableLoopError) as exc:
        vd.design(c, delay_search=False)
    assert exc.value.design.max_stable_delay_samples == k
    # a stable design below the bounds: its figures, the verdict, exit 1; 0 turns them off
    pf = _params_file(tmp_path, **LONG)
    assert vabh_main(["design", "--params", str(pf), "--json"]) == 1
    j = json.loads(capsys.readouterr().out)
    assert j["controller"]["stable"] and not j["verdict"]["accepted"]
    assert j["verdict"]["violated"] == ["gain_margin", "delay_margin"]
    assert vabh_main(["design", "--params", str(pf), "--min-gain-margin-db", "0",
                      "--min-delay-margin-s", "0"]) == 0
    assert "verdict      accepted" in capsys.readouterr().out


def test_study_and_robust_give_design_s_verdict_and_study_names_each_frequency(nominal):
    cfg, pd = nominal
    r = study.run(cfg, "gain", [1.0, 2.0], None, progress=False, executor=Local(1))
    ok, bad = r["values"]
    assert ok["accepted"] and ok["refused"] == []
    assert bad["stable"] and not bad["accepted"]
    assert bad["refused"] == list(vd.check(cfg.with_controller(gain=2.0), pd)[1].reasons)
    text = study.summary(r)
    for a in ok["attenuation"]:
        assert f"{a['attenuation_db']:.1f} dB at {a['frequency_hz']:.1f} Hz" in text
    res = robust.run(cfg.with_controller(gain=2.0), n=2, seed=1, executor=Local(1),
                     progress=False)
    assert res.nominal["refused"] == bad["refused"] and not res.nominal["accepted"]
    s = robust.to_json(res)
    assert s["refused"] == sum(not row["accepted"] for row in res.rows)
    for row in res.rows:  # each sample's verdict: its own margins against the bounds
        vio = Bounds().violations(row["gain_margin_db"], row["delay_margin_s"])
        assert row["accepted"] == (row["stable"] and not vio)


def test_robust_records_its_delays_as_drawn_and_reports_the_nominal_values(nominal, tmp_path,
                                                                            capsys):
    """The default delay range and the same range given explicitly are the same draws and
    the same record; the text summary and robust.md show the nominal plant's values, as
    the quantiles are shown (4 digits)."""
    cfg, _ = nominal
    runs = {}
    for name, extra in (("default", []), ("given", ["--delay-samples", "15:25"])):
        out = tmp_path / name
        assert vabh_main(["robust", "--samples", "3", "--seed", "5", "--workers", "1",
                          "--out", str(out), *extra]) == 0
        runs[name] = (json.loads((out / "robust.json").read_text()), capsys.readouterr().out,
                      (out / "robust.md").read_text())
    (a, text, md), (b, _, _) = runs["default"], runs["given"]
    assert a["spread"]["delay_samples"] == b["spread"]["delay_samples"] == [15, 25]
    assert a["rows"] == b["rows"] and a["delay_range_samples"] == [15, 25]
    nom = a["nominal"]
    assert f"nominal {nom['gain_margin_db']:10.4g}" in text
    assert f"nominal {nom['attenuation_db'][0]:6.2f} dB" in text
    assert "refused by the controllers' bounds (gain margin >= 6 dB, delay margin >= 100 µs)" \
        in text
    assert f"| {nom['gain_margin_db']:.4g} |" in md
    assert not re.search(r"\d\.\d{8,}", md), md  # no value printed to 16 digits
    assert np.isfinite(nom["gain_margin_db"])
