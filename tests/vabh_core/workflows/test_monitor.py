"""The online estimator against the offline analysis of the same run, and against
the truth: a gap, an excitation that is not periodic, a configuration change
announced late, a sample that is not finite, H1 on noise."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core import params
from vabh_core.control.controller import synthesize
from vabh_core.control.loop import check_stable, closed_loop_response, discretize_plant, simulate
from vabh_core.model.structures import experimental_plant
from vabh_core.params import CONTROLLER_SPECS
from vabh_core.records.bags import ControllerState, Run, Signal
from vabh_core.signals.excitation import excitation_force
from vabh_core.workflows.analysis import analyze_bag
from vabh_core.workflows.monitor import OnlineFRF, State, compare_with_analysis

ROOT = Path(__file__).resolve().parents[3]
SETTLE_S = 0.4
# configurations: off (the baseline), on, a lower gain, a shorter wedge
SETS = [{"enabled": False}, {"enabled": True}, {"gain": 0.5}, {"abh.length_m": 0.8}]
PERIODS = 3


@pytest.fixture(scope="module")
def cfg(tmp_path_factory):
    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    sp = doc["/**"]["ros__parameters"]
    sp["loop"].update(sample_rate_hz=5000.0, block_size=2)  # 400 µs of delay
    sp["plant"]["f_max_hz"] = 2000.0
    # the nominal VABH keeps 3.7 dB of gain margin at 400 µs: below the controllers' bound,
    # which a monitor's test loop need not hold (vabh simulate does)
    doc["vabh_controller"]["ros__parameters"]["min_gain_margin_db"] = 0.0
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=2.5, f_max_hz=500.0,
                                                          period_s=0.4)
    p = tmp_path_factory.mktemp("monitor") / "p.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return params.load(p)


def _run(cfg, sets=SETS, periods=PERIODS, kind_noise=False, settle_s=SETTLE_S):
    """The loop offline: each configuration for settling + ``periods`` periods, its
    first sample on a block boundary; the run as the bag reader would give it."""
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    fs, n_per = cfg.sample_rate_hz, int(round(cfg.excitation.period_s * cfg.sample_rate_hz))
    flat = {k: v for k, v in cfg.raw["vabh_controller"].items() if k in CONTROLLER_SPECS}
    seg = int(round(settle_s * fs)) + periods * n_per + 30 * cfg.block_size  # + a partial
    states, sched = [], []
    for i, s in enumerate(sets):
        flat = {**flat, **s}
        q = synthesize(cfg.with_controller(**flat))
        check_stable(plant_d, q, cfg.block_size)
        states.append(ControllerState(i, flat["enabled"], dict(flat), q.order, i * seg))
        sched.append((i * seg, q if flat["enabled"] else None))
    n = seg * len(sets)
    if kind_noise:
        exc = np.random.default_rng(3).standard_normal(n)
    else:
        exc = excitation_force(cfg.excitation, fs, n, cfg.plant.force_gain_n_per_v)
    acc, force = simulate(plant_d, sched, exc, block_size=cfg.block_size)
    sig = {k: Signal(0, v, fs, n // cfg.block_size) for k, v in
           (("excitation", exc), ("acceleration", acc), ("control_force", force))}
    return Run(sig, states, []), plant_d


def _feed(mon: OnlineFRF, run: Run, *, block: int = 20, skip_blocks=(), states_late=False,
          ) -> list:
    """Blocks in order (of ``block`` samples, some left out), the states as they apply
    (or all at the end); every event."""
    exc, acc = run.signals["excitation"].data, run.signals["acceleration"].data
    states = [State(s.config_id, s.enabled, s.parameters, s.effective_from_sample)
              for s in run.states]
    events = []
    pending = list(states)
    for k, lo in enumerate(range(0, len(acc), block)):
        while pending and not states_late and pending[0].effective_from_sample <= lo:
            events += mon.add_state(pending.pop(0))
        if k not in skip_blocks:
            mon.add_block("excitation", lo, exc[lo:lo + block])
            mon.add_block("acceleration", lo, acc[lo:lo + block])
        events += mon.step()
    for s in pending:
        events += mon.add_state(s)
    return events + mon.step(flush=True)


def _monitor(cfg, settle_s=SETTLE_S, **kw) -> OnlineFRF:
    return OnlineFRF(sample_rate_hz=cfg.sample_rate_hz, excitation=cfg.excitation,
                     settle_s=settle_s, **kw)


def test_every_configuration_equals_the_analysis_of_the_run(cfg):
    run, _ = _run(cfg)
    mon = _monitor(cfg)
    events = _feed(mon, run, block=37)  # blocks not on the loop's boundaries
    assert not [e for e in events if e.kind in ("skip", "retract")]
    ref = analyze_bag("offline", run=run, cfg=cfg, settle_s=SETTLE_S)
    got = mon.summary()
    assert got["baseline"] == "config 0"
    assert np.allclose(got["resonances_hz"], [r["frequency_hz"] for r in ref["resonances"]])
    for seg, c in zip(ref["segments"], got["configs"], strict=True):
        assert c["periods"] == seg["periods"] == PERIODS
        assert c["first_sample"] == seg["start_sample"]
        if seg["config"] == 0:
            continue
        for a, b in zip(seg["attenuation"], c["attenuation"], strict=True):
            assert abs(a["attenuation_db"] - b["attenuation_db"]) < 1e-9, (a, b)
            assert abs(a["std_error_db"] - b["std_error_db"]) < 1e-9
    # the change since the last set, from each configuration's last estimate
    a1, a2 = got["configs"][1]["attenuation"], got["configs"][2]["attenuation"]
    for r1, r2 in zip(a1, a2, strict=True):
        assert math.isclose(r2["change_db"], r2["attenuation_db"] - r1["attenuation_db"])
        assert math.isclose(r1["change_db"], r1["attenuation_db"])  # from the baseline: 0 dB
    # one estimate a period, as the periods come
    est = [e for e in events if e.kind == "estimate" and e.config_id == 1]
    assert [e.estimate.periods for e in est] == list(range(1, PERIODS + 1))


def test_the_measured_attenuation_is_the_models_with_the_models_prediction(cfg):
    """The truth: the exact discrete loop's peaks (the run is noise-free and settled
    enough that the periods above 100 Hz are the steady state to 0.05 dB)."""
    run, plant_d = _run(cfg, periods=2, settle_s=1.5)
    mon = _monitor(cfg, settle_s=1.5)
    P = plant_d.freqresp(mon.f_hz)
    mon.open_loop = P
    for s in run.states:
        if s.enabled:
            q = synthesize(cfg.with_controller(**s.parameters))
            mon.predictions[s.config_id] = closed_loop_response(plant_d, q, cfg.block_size,
                                                                mon.f_hz)
    _feed(mon, run)
    checked = 0
    for c in mon.summary()["configs"][1:]:
        for r in c["attenuation"]:
            if r["frequency_hz"] < 100:  # the lowest modes settle slowest
                continue
            checked += 1
            assert abs(r["attenuation_db"] - r["predicted_db"]) < 0.05, r
    assert checked >= 9


def test_a_gap_skips_its_period_and_only_it(cfg):
    run, _ = _run(cfg)
    mon = _monitor(cfg)
    n_per = mon.n_period
    lost = (run.states[1].effective_from_sample + int(SETTLE_S * cfg.sample_rate_hz)
            + n_per + 400) // 20  # (20-sample blocks fed) inside config 1's second period
    events = _feed(mon, run, skip_blocks={lost})
    skips = [e for e in events if e.kind == "skip"]
    assert len(skips) == 1 and skips[0].config_id == 1 and "gap: excitation samples" in \
        skips[0].text, [e.text for e in skips]
    assert mon.summary()["configs"][1]["periods"] == PERIODS - 1
    assert mon.summary()["gaps"] == {"excitation": 20, "acceleration": 20}
    # the estimate is the other periods' alone
    c1 = mon.estimate(1)
    lo = run.states[1].effective_from_sample + int(SETTLE_S * cfg.sample_rate_hz)
    keep = [lo, lo + 2 * n_per]
    exc, acc = run.signals["excitation"].data, run.signals["acceleration"].data
    X = sum(np.fft.rfft(exc[k:k + n_per])[mon.lines] for k in keep)
    Y = sum(np.fft.rfft(acc[k:k + n_per])[mon.lines] for k in keep)
    assert np.allclose(c1.H, Y / X, rtol=1e-12)


def test_the_comparison_with_the_analysis_holds_only_what_used_the_same_periods(cfg):
    """All blocks in: the monitor is the analysis. A baseline period lost: every
    configuration's attenuation is against another baseline, so nothing is compared
    and each is said why (the old comparison took config 1's equal period count
    for equal figures: 1.6 dB apart on a bench under load)."""
    run, _ = _run(cfg)
    ref = analyze_bag("offline", run=run, cfg=cfg, settle_s=SETTLE_S)
    whole = _monitor(cfg)
    _feed(whole, run)
    same = compare_with_analysis(whole.summary(), ref)
    assert same["max_difference_from_analysis_db"] < 1e-9 and not same["not_compared"]
    assert same["compared_values"] == sum(len(s["attenuation"]) for s in ref["segments"]) > 0
    # an analysis against the model's plant is not one against the run's baseline
    model = analyze_bag("offline", run=run, cfg=cfg, settle_s=SETTLE_S, baseline="model")
    other = compare_with_analysis(whole.summary(), model)
    assert other["compared_values"] == 0 and other["not_compared"]
    assert all(w == "the analysis's baseline is model, the monitor's config 0"
               for w in other["not_compared"].values()), other
    lost = (int(SETTLE_S * cfg.sample_rate_hz) + 100) // 20  # in the baseline's 1st period
    cut = _monitor(cfg)
    _feed(cut, run, skip_blocks={lost})
    got = cut.summary()
    assert got["configs"][0]["periods"] == PERIODS - 1
    assert got["configs"][1]["periods"] == PERIODS  # its own periods are all there
    diff = compare_with_analysis(got, ref)
    assert diff["max_difference_from_analysis_db"] is None and diff["compared_values"] == 0
    assert set(diff["not_compared"]) == {s["config"] for s in ref["segments"]
                                         if s["attenuation"]}
    assert all(w.startswith("baseline (config 0): the monitor used 2 period(s)")
               for w in diff["not_compared"].values()), diff["not_compared"]
    # and the figures do differ: comparing them would have been wrong, not strict
    a = ref["segments"][1]["attenuation"]
    b = got["configs"][1]["attenuation"]
    assert max(abs(x["attenuation_db"] - y["attenuation_db"])
               for x, y in zip(a, b, strict=True)) > 1e-6


def test_an_excitation_that_is_not_periodic_is_said_so(cfg):
    run, _ = _run(cfg, sets=SETS[:2])
    exc = run.signals["excitation"].data
    lo = run.states[1].effective_from_sample + int(SETTLE_S * cfg.sample_rate_hz)
    exc[lo + 10:lo + 30] += 5.0  # a knock in config 1's first period
    mon = _monitor(cfg)
    events = _feed(mon, run)
    skips = [e.text for e in events if e.kind == "skip"]
    # the knocked period, and the one after (compared with the knocked one)
    assert len(skips) == 2 and all("not periodic" in s for s in skips), skips
    assert mon.summary()["configs"][1]["periods"] == PERIODS - 2
    # noise is no multisine: every period is skipped, nothing estimated
    noisy, _ = _run(cfg, sets=SETS[:2], kind_noise=True)
    mon = _monitor(cfg)
    events = _feed(mon, noisy)
    assert all(c["periods"] == 0 for c in mon.summary()["configs"])
    assert any("of the excitation's power at the multisine's lines" in e.text for e in events)


def test_a_change_announced_late_never_mixes_two_configurations(cfg):
    run, _ = _run(cfg)
    on_time = _monitor(cfg)
    _feed(on_time, run)
    # the states of configs 1.. arrive only after every sample: config 0 first
    # estimates periods that belong to the others, then takes them back
    late = _monitor(cfg, capacity_s=100.0)
    first_only = Run(run.signals, run.states[:1], [])
    events = _feed(late, first_only)
    for s in run.states[1:]:
        events += late.add_state(State(s.config_id, s.enabled, s.parameters,
                                       s.effective_from_sample))
    events += late.step(flush=True)
    retracts = [e for e in events if e.kind == "retract"]
    assert retracts and retracts[0].config_id == 0
    a, b = on_time.summary(), late.summary()
    for ca, cb in zip(a["configs"], b["configs"], strict=True):
        assert ca["periods"] == cb["periods"] == PERIODS
        for ra, rb in zip(ca.get("attenuation", []), cb.get("attenuation", []), strict=True):
            assert math.isclose(ra["attenuation_db"], rb["attenuation_db"], abs_tol=1e-9)


def test_a_sample_not_finite_and_a_repeated_block(cfg):
    run, _ = _run(cfg, sets=SETS[:2])
    acc = run.signals["acceleration"].data
    lo = run.states[1].effective_from_sample + int(SETTLE_S * cfg.sample_rate_hz)
    acc[lo + 5] = np.nan
    mon = _monitor(cfg)
    events = _feed(mon, run)
    assert [e.text.split("skipped: ")[1][:10] for e in events if e.kind == "skip"] == \
        ["not finite"]
    note = mon.add_block("acceleration", 0, acc[:20])
    assert note is not None and "dropped" in note.text
    assert mon.rings["acceleration"].duplicates == 1


def test_h1_on_noise_is_the_plant(cfg):
    """Noise excitation, the VABH off: H1 over the windows converges to the plant."""
    run, plant_d = _run(cfg, sets=SETS[:1], periods=12, kind_noise=True)
    mon = _monitor(cfg, method="h1", update_s=0.4, nperseg=1000)
    events = _feed(mon, run)
    est = [e for e in events if e.kind == "estimate"][-1].estimate
    assert est.periods == 10 and est.method == "h1"  # the sliding window: the last 10
    P = plant_d.freqresp(est.f_hz)
    good = est.coherence > 0.99
    assert good.mean() > 0.5
    assert np.median(np.abs(est.H[good] / P[good] - 1)) < 0.05


def test_bad_parameters_are_refused(cfg):
    from vabh_core.errors import ParamsError

    with pytest.raises(ParamsError, match="auto, multisine or h1"):
        _monitor(cfg, method="welch")


def test_a_baseline_from_the_model_or_from_a_bag(cfg, tmp_path):
    """Without any VABH-off configuration in the run: the params' plant as the baseline
    gives the model's attenuation; a recorded run's first VABH-off configuration, read
    from its bag, is the same baseline as estimated live."""
    from vabh_core.workflows import simulate
    from vabh_core.workflows.monitor import baseline_from_bag
    from vabh_core.workflows.schedule import Segment

    run, plant_d = _run(cfg, sets=SETS[1:2], periods=2, settle_s=1.5)
    mon = _monitor(cfg, settle_s=1.5)
    mon.open_loop = P = plant_d.freqresp(mon.f_hz)
    mon.set_baseline(P, "model")
    q = synthesize(cfg.with_controller(**run.states[0].parameters))
    mon.predictions[0] = closed_loop_response(plant_d, q, cfg.block_size, mon.f_hz)
    _feed(mon, run)
    rows = mon.summary()["configs"][0]["attenuation"]
    assert mon.summary()["baseline"] == "model" and len(rows) >= 6
    for r in rows:
        if r["frequency_hz"] > 100:
            assert abs(r["attenuation_db"] - r["predicted_db"]) < 0.05, r

    sched = [Segment("off", {"enabled": False}, settle_s=SETTLE_S, periods=2)]
    simulate.run(cfg, sched, tmp_path / "bag", progress=False)
    live = _monitor(cfg)
    off, _ = _run(cfg, sets=SETS[:1], periods=2)
    _feed(live, off)
    H = baseline_from_bag(str(tmp_path / "bag"), cfg, live)
    assert np.allclose(H, live.estimate(0).H, rtol=1e-9)
    from vabh_core.errors import ParamsError

    with pytest.raises(ParamsError, match="no configuration with the VABH off"):
        simulate.run(cfg, [Segment("on", {"enabled": True}, settle_s=0.1, periods=1)],
                     tmp_path / "on", progress=False)
        baseline_from_bag(str(tmp_path / "on"), cfg, live)
