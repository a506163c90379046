"""vabh identify against the truth: the plant a run was simulated with.

A noisy identification run (``params/identify.yaml``: a 0.1 Hz multisine, five
periods, noise on both sensors) is recorded to a bag by ``vabh simulate``'s
core, identified, and the identified plant is held to the true one mode by
mode, then through what it is for: the margins and attenuations of the same
VABH designed on it. The bags here use 100-sample blocks: with the VABH off the
block size changes nothing in the plant's response, and it keeps the bags small.
"""

from __future__ import annotations

import copy
import json
import shlex
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core import params
from vabh_core.control.design import design
from vabh_core.control.loop import check_stable, discretize_plant
from vabh_core.errors import IdentificationError, ParamsError
from vabh_core.model.structures import PlantModal, experimental_plant
from vabh_core.records.bags import FORCE_TOPIC, BagWriter, read_run
from vabh_core.signals.identify import identify, lscf, sub_bands
from vabh_core.workflows import simulate
from vabh_core.workflows.identify_bag import identify_bag
from vabh_core.workflows.schedule import Segment

from ...conftest import doc_line, run_doc_line

ROOT = Path(__file__).resolve().parents[3]
IDENTIFY = ROOT / "params" / "identify.yaml"
F_CHECK_HZ = 500.0  # every bending mode below this must be found (the list)
TOL_F, TOL_XI, TOL_A = 1e-3, 0.10, 0.05  # relative: frequency, damping ratio, modal constant
TOL_GM_DB, TOL_REL, TOL_ATT_DB = 1.0, 0.10, 1.0  # design on identified vs true plant


def _doc(**shared) -> dict:
    """params/identify.yaml as a document, with ``shared`` ('beam.length_m': ...) set."""
    doc = yaml.safe_load(IDENTIFY.read_text())
    sp = doc["/**"]["ros__parameters"]
    for key, value in shared.items():
        group, name = key.split(".")
        sp[group][name] = value
    return doc


def _run(tmp_path: Path, doc: dict, *, periods: int = 5, name: str = "run") -> tuple[Path, str]:
    """Simulate ``doc``'s identification run (VABH off) into a bag; (bag, params text)."""
    doc = copy.deepcopy(doc)
    doc["/**"]["ros__parameters"]["loop"]["block_size"] = 100
    text = yaml.safe_dump(doc, sort_keys=False)
    cfg = params.parse(text)
    period = cfg.excitation.period_s
    bag = tmp_path / name
    # gain 0: the VABH off and stable at any delay (a configuration is checked even off)
    simulate.run(cfg, [Segment("open_loop", {"enabled": False, "gain": 0.0}, period,
                               periods)], bag, progress=False)
    return bag, text


def _check_modes(ident: dict, truth) -> list[str]:
    """Every true mode below F_CHECK_HZ matched within the tolerances; the misses."""
    f_id = np.array([m["frequency_hz"] for m in ident["modes"]])
    bad = []
    for f, xi, b in zip(truth.frequency_hz, truth.xi, truth.b, strict=True):
        if f >= F_CHECK_HZ:
            continue
        k = int(np.argmin(np.abs(f_id - f)))
        m = ident["modes"][k]
        errs = (m["frequency_hz"] / f - 1, m["damping_ratio"] / xi - 1,
                m["modal_constant_per_kg"] / b**2 - 1)
        if abs(errs[0]) > TOL_F or abs(errs[1]) > TOL_XI or abs(errs[2]) > TOL_A:
            bad.append(f"{f:.2f} Hz: df {errs[0]:+.2e}, dxi {errs[1]:+.3f}, dA {errs[2]:+.3f}")
    return bad


def _check_design(cfg_true: params.Config, plant_yaml: Path) -> list[str]:
    """The nominal VABH designed on the identified plant against the same on the truth."""
    ident_plant = experimental_plant(params.load(plant_yaml))
    d_id = design(cfg_true, plant=ident_plant)
    d_true = design(cfg_true)
    true_d = discretize_plant(experimental_plant(cfg_true), cfg_true.sample_rate_hz)
    check_stable(true_d, d_id.controller, d_id.delay_samples)  # raises if unstable
    m, t = d_id.margins, d_true.margins
    bad = []
    if abs(m.gain_margin_db - t.gain_margin_db) > TOL_GM_DB:
        bad.append(f"gain margin {m.gain_margin_db:.2f} vs {t.gain_margin_db:.2f} dB")
    for name in ("phase_margin_deg", "delay_margin_s"):
        a, b = getattr(m, name), getattr(t, name)
        if abs(a / b - 1) > TOL_REL:
            bad.append(f"{name} {a:.4g} vs {b:.4g}")
    for x in d_true.attenuation:
        y = min(d_id.attenuation, key=lambda r: abs(r.frequency_hz - x.frequency_hz))
        if abs(y.attenuation_db - x.attenuation_db) > TOL_ATT_DB:
            bad.append(f"{x.frequency_hz:.1f} Hz: {y.attenuation_db:.2f} vs "
                       f"{x.attenuation_db:.2f} dB")
    return bad


def _nominal_with_block(doc: dict) -> params.Config:
    """The setup the identification ran on, with the nominal loop (one 20-sample block)."""
    d = copy.deepcopy(doc)
    d["/**"]["ros__parameters"]["loop"]["block_size"] = 20
    return params.parse(yaml.safe_dump(d))


# ----------------------------------------------------------------------------- algorithms
def test_lscf_and_lsfd_are_exact_on_a_model_of_their_class():
    """LSCF's model is rational in exp(-j w dt): the FRF of a two-mode plant held and
    sampled at 1 / dt (ZOH) is in that class, so its poles come out to the round-off of
    the normal equations (their condition is about 1e6: 1e-9 relative), and LSFD with
    the ZOH columns gives the modal constants to round-off as well."""
    modes = [(37.0, 0.004, 0.8), (121.0, 0.02, 0.3)]
    plant = PlantModal(2 * np.pi * np.array([m[0] for m in modes]),
                       np.array([m[1] for m in modes]), np.sqrt([m[2] for m in modes]))
    f = np.arange(1, 2001) * 0.1
    H = discretize_plant(plant, 400.0).freqresp(f)
    p = lscf(f, H, max_order=4, f_ref_hz=200.0)[4]
    p = p[p.imag > 0][np.argsort(np.abs(p[p.imag > 0]))]
    for (fn, z, _), q in zip(modes, p, strict=True):
        assert abs(abs(q) / (2 * np.pi) / fn - 1) < 1e-9
        assert abs(-q.real / abs(q) / z - 1) < 1e-7
    r = identify(f, H, max_order=12, zoh_hz=400.0)
    assert len(r.modes) == 2
    for m, (fn, z, A) in zip(r.modes, modes, strict=True):
        assert abs(m.frequency_hz / fn - 1) < 1e-9 and abs(m.damping_ratio / z - 1) < 1e-7
        assert abs(m.modal_constant_per_kg / A - 1) < 1e-7
    # continuous data is outside the class: approximated, to the accuracy the order allows
    rc = identify(f, plant.freqresp(f), max_order=24)
    assert [round(m.frequency_hz, 1) for m in rc.modes] == [37.0, 121.0]


def test_sub_bands_cover_the_band_and_overlap():
    bands = sub_bands(1.0, 1500.0)
    own = sorted(b[1] for b in bands)
    assert own[0][0] == 1.0 and own[-1][1] == 1500.0
    assert all(a[1] == b[0] for a, b in zip(own, own[1:], strict=False))
    assert all(f[0] <= o[0] and f[1] >= o[1] for f, o in bands)


# ----------------------------------------------------------------------------- the chain
@pytest.mark.guides
def test_the_guides_recipe_as_written_identifies_and_designs_like_the_truth(tmp_path):
    """docs/guides/identify.md's lines as written: the noisy one-minute run simulated into a
    bag, identified from the bag alone (it carries its params), designed on; then
    docs/guides/robust-and-optimize.md's robust run over the identification's own
    uncertainty. Each against the plant the run was simulated with."""
    page = "docs/guides/identify.md"
    assert shlex.split(doc_line("README.md", "identify out/id/bag"), comments=True) == \
        shlex.split(doc_line(page, "identify out/id/bag"), comments=True)  # the README's too
    for words in (("simulate", "--out out/id"), ("identify out/id/bag",),
                  ("design --params out/id/identify/plant.yaml",)):
        r = run_doc_line(page, *words, cwd=tmp_path, timeout=600)
        assert r.returncode == 0, (words, r.stdout[-2000:], r.stderr[-2000:])
    assert "margins      gain" in r.stdout  # design's report of the identified plant
    out = tmp_path / "out" / "id" / "identify"
    r = json.loads((out / "identify.json").read_text())
    truth = experimental_plant(params.load(IDENTIFY))
    assert not _check_modes(r, truth), _check_modes(r, truth)
    assert not _check_design(params.load(IDENTIFY), out / "plant.yaml")
    # what the tool reports is the file it wrote
    cfg_id = params.load(out / "plant.yaml")
    assert cfg_id.plant.model == "modal"
    assert list(cfg_id.plant.modal_frequencies_hz) == [m["frequency_hz"] for m in r["modes"]]
    for name in ("stabilization.png", "frf_fit.png", "identify.md"):
        assert (out / name).stat().st_size > 0
    # vabh robust over the identification's own uncertainty: the nominal VABH on the
    # identified plant, each mode within 3 of its standard errors
    from vabh_core.workflows import robust

    plant_id = experimental_plant(cfg_id)
    sp = robust.spread_from_identify(out / "identify.json", plant_id)
    below = [i for i, m in enumerate(r["modes"]) if m["frequency_hz"] < F_CHECK_HZ]
    assert all(0 < sp.frequency[i] < 0.01 for i in below)  # the well-identified modes
    assert len(sp.damping) == len(r["modes"]) and max(sp.modal_constant) <= 0.9
    guide = "docs/guides/robust-and-optimize.md"
    rr = run_doc_line(guide, "--identified", cwd=tmp_path, timeout=600)
    assert rr.returncode == 0, rr.stderr[-2000:]
    rj = json.loads((tmp_path / "out" / "robust_id" / "robust.json").read_text())
    assert rj["samples"] == 1000 and rj["unstable"] == 0
    assert (tmp_path / "out" / "robust_id" / "worst.yaml").exists()


def test_a_plant_it_was_not_tuned_for(tmp_path):
    """A shorter, stiffer-damped beam (0.8 m, every mode 1 %), 3x the noise, another seed."""
    doc = _doc(**{"beam.length_m": 0.8, "plant.identified_frequencies_hz": [],
                  "plant.identified_damping": [], "plant.modal_damping_rest": 0.01})
    ps = doc["plant_simulator"]["ros__parameters"]
    ps.update(sensor_noise_m_s2=3 * ps["sensor_noise_m_s2"],
              force_noise_n=3 * ps["force_noise_n"], noise_seed=7)
    bag, text = _run(tmp_path, doc)
    out = tmp_path / "identify"
    r = identify_bag(bag, params.parse(text), params_text=text, out=out)
    truth = experimental_plant(params.parse(text))
    assert not _check_modes(r, truth), _check_modes(r, truth)
    assert not _check_design(_nominal_with_block(doc), out / "plant.yaml")


def _write(tmp_path: Path, text: str) -> str:
    p = tmp_path / "run_params.yaml"
    p.write_text(text)
    return str(p)


# ----------------------------------------------------------------------------- bad input
SMALL = {"loop.sample_rate_hz": 5000.0, "plant.f_max_hz": 2000.0}


def _small_doc(**exc) -> dict:
    doc = _doc(**SMALL)
    doc["excitation_generator"]["ros__parameters"].update(
        {"f_min_hz": 5.0, "f_max_hz": 400.0, "period_s": 4.0, **exc})
    return doc


def _refused(tmp_path: Path, bag: Path, text: str, match: str, **kw) -> None:
    out = tmp_path / "out"
    with pytest.raises(IdentificationError, match=match):
        identify_bag(bag, params.parse(text), params_text=text, out=out, **kw)
    assert not (out / "plant.yaml").exists()


def test_too_few_periods_is_refused(tmp_path):
    bag, text = _run(tmp_path, _small_doc(), periods=1)
    _refused(tmp_path, bag, text, "need at least 2")


def test_a_bag_without_the_topics_is_refused(tmp_path):
    bag = tmp_path / "empty"
    with BagWriter(bag) as w:
        w.write_block("other", 0, 5000.0, np.zeros(10))
    _refused(tmp_path, bag, yaml.safe_dump(_small_doc()), "missing topic")


def test_a_gap_skips_its_period_and_too_many_gaps_are_refused(tmp_path):
    bag, text = _run(tmp_path, _small_doc(), periods=3)
    run = read_run(bag, require=("acceleration",))
    n_per = 20000  # 4 s at 5 kHz; the first period is the settling
    one = copy.deepcopy(run)
    one.signals["acceleration"].data[50:60] = np.nan  # in the settling: nothing lost
    one.signals["acceleration"].data[2 * n_per + 100: 2 * n_per + 200] = np.nan
    r = identify_bag(bag, params.parse(text), params_text=text, run=one)
    assert any("1 period(s) with a gap skipped" in n for n in r["notes"])
    assert r["periods_or_averages"] == 2
    two = copy.deepcopy(one)
    two.signals["acceleration"].data[3 * n_per + 5] = np.nan
    with pytest.raises(IdentificationError, match="1 whole period"):
        identify_bag(bag, params.parse(text), params_text=text, run=two, out=tmp_path / "o2")
    assert not (tmp_path / "o2").exists()


def test_too_much_noise_is_refused(tmp_path):
    doc = _small_doc()
    doc["plant_simulator"]["ros__parameters"]["sensor_noise_m_s2"] = 200.0
    bag, text = _run(tmp_path, doc, periods=2)
    _refused(tmp_path, bag, text, "too noisy")


def test_an_excitation_that_is_not_the_multisine_given_is_refused(tmp_path):
    bag, text = _run(tmp_path, _small_doc(period_s=2.0), periods=4)
    wrong = yaml.safe_dump(_small_doc(period_s=2.5))  # the lines are elsewhere
    # a bag that records its params: the run's multisine is used, the other one named
    r = identify_bag(bag, params.parse(wrong), params_text=wrong)
    assert any("excitation_generator.period_s: 2.5 here, 2.0 in the run" in w
               for w in r["warnings"])
    # one that does not (a DAQ's, or recorded before bags carried them): refused
    run = read_run(bag, require=("acceleration",))
    run.params = None
    out = tmp_path / "out"
    with pytest.raises(IdentificationError, match="not the periodic multisine"):
        identify_bag(bag, params.parse(wrong), params_text=wrong, out=out, run=run)
    assert not out.exists()


def test_h1_with_low_coherence_is_refused_and_noise_excitation_identifies(tmp_path):
    doc = _small_doc(kind="noise", amplitude_v=0.05)
    bag, text = _run(tmp_path, doc, periods=15)
    r = identify_bag(bag, params.parse(text), params_text=text, band_hz=(10.0, 400.0))
    assert r["method"] == "h1"
    truth = experimental_plant(params.parse(text))
    f_id = np.array([m["frequency_hz"] for m in r["modes"]])
    for f in truth.frequency_hz[(truth.frequency_hz > 20) & (truth.frequency_hz < 350)]:
        assert np.min(np.abs(f_id / f - 1)) < 5e-3  # H1's lines are 0.3 Hz apart here
    doc["plant_simulator"]["ros__parameters"]["sensor_noise_m_s2"] = 500.0
    bag2, text2 = _run(tmp_path, doc, periods=15, name="noisy")
    _refused(tmp_path, bag2, text2, "too little coherence", band_hz=(10.0, 400.0))


def test_a_daq_bag_of_float64_multi_arrays(tmp_path):
    """A user's DAQ: two Float64MultiArray topics, no sample index, the rate given."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    bag, text = _run(tmp_path, _small_doc(), periods=3)
    run = read_run(bag, require=("acceleration", FORCE_TOPIC))
    ts = get_typestore(Stores.ROS2_JAZZY)
    M = ts.types["std_msgs/msg/Float64MultiArray"]
    L = ts.types["std_msgs/msg/MultiArrayLayout"]
    daq = tmp_path / "daq"
    fs, per_msg = 5000.0, 500
    with Writer(daq, version=9) as w:
        conns = {t: w.add_connection(t, "std_msgs/msg/Float64MultiArray", typestore=ts)
                 for t in ("/daq/force", "/daq/accel")}
        for i in range(0, len(run.signals["acceleration"].data), per_msg):
            t_ns = int((i + per_msg) / fs * 1e9)
            for topic, sig in (("/daq/force", FORCE_TOPIC), ("/daq/accel", "acceleration")):
                d = run.signals[sig].data[i:i + per_msg]
                w.write(conns[topic], t_ns, ts.serialize_cdr(M(layout=L(dim=[], data_offset=0),
                                                               data=d), M.__msgtype__))
    with pytest.raises(IdentificationError, match="the force topic and the sample rate"):
        identify_bag(daq, params.parse(text), acc_topic="/daq/accel", force_topic="/daq/force")
    r_daq = identify_bag(daq, params.parse(text), acc_topic="/daq/accel",
                         force_topic="/daq/force", sample_rate_hz=fs, hold="zoh")
    r_vabh = identify_bag(bag, params.parse(text))
    assert [round(m["frequency_hz"], 6) for m in r_daq["modes"]] == \
        [round(m["frequency_hz"], 6) for m in r_vabh["modes"]]


# H1 through a Hann window spreads a peak over about two lines either side: the 79 Hz
# mode's half-power bandwidth (0.44 Hz) is four of the 0.1 Hz lines, and its damping ratio
# comes out 8 % low; mode 1 (17 Hz, at the foot of its sub-band) 0.11 % high in frequency.
TOL_F_H1, TOL_XI_H1, TOL_A_H1 = 2e-3, 0.15, 0.01


def _daq_bag(path: Path, truth: PlantModal, *, fs: float, seconds: float) -> None:
    """A DAQ's recording of the true plant: a periodic random force of flat spectrum in
    2-2000 Hz and the acceleration to it, exact at the samples (computed at its lines),
    as std_msgs/Float64MultiArray messages of 0.1 s on /daq/force and /daq/accel."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    n = int(seconds * fs)
    f = np.fft.rfftfreq(n, 1 / fs)
    band = (f >= 2.0) & (f <= 2000.0)
    spectrum = np.zeros(len(f), complex)
    spectrum[band] = np.exp(2j * np.pi * np.random.default_rng(1).random(band.sum()))
    force = np.fft.irfft(spectrum, n)
    acc = np.fft.irfft(np.where(band, spectrum * truth.freqresp(np.where(band, f, 1.0)), 0), n)
    ts = get_typestore(Stores.ROS2_JAZZY)
    M = ts.types["std_msgs/msg/Float64MultiArray"]
    L = ts.types["std_msgs/msg/MultiArrayLayout"]
    per_msg = int(0.1 * fs)
    with Writer(path, version=9) as w:
        conns = {t: w.add_connection(t, "std_msgs/msg/Float64MultiArray", typestore=ts)
                 for t in ("/daq/force", "/daq/accel")}
        for i in range(0, n, per_msg):
            for topic, x in (("/daq/force", force), ("/daq/accel", acc)):
                w.write(conns[topic], int((i + per_msg) / fs * 1e9), ts.serialize_cdr(
                    M(layout=L(dim=[], data_offset=0), data=x[i:i + per_msg]), M.__msgtype__))


def test_the_guides_daq_line_as_written_identifies_the_plant_it_recorded(tmp_path):
    """docs/guides/identify.md's DAQ line as written, on a DAQ bag of the nominal plant
    (51.2 kHz, one minute): without params the excitation is unknown, so H1, and every
    mode of the band is the true one."""
    page = "docs/guides/identify.md"
    truth = experimental_plant(params.defaults())
    _daq_bag(tmp_path / "daq_bag", truth, fs=51200.0, seconds=60.0)
    r = run_doc_line(page, "identify daq_bag", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "h1 FRF" in r.stdout and "its excitation unknown" in r.stderr, (r.stdout, r.stderr)
    res = json.loads((tmp_path / "out" / "daq" / "identify.json").read_text())
    assert yaml.safe_load((tmp_path / "out" / "daq" / "plant.yaml").read_text())
    f_id = np.array([m["frequency_hz"] for m in res["modes"]])
    for f, xi, b in zip(truth.frequency_hz, truth.xi, truth.b, strict=True):
        if not 5.0 < f < 0.85 * 1000.0:  # --band 5:1000; a mode at its edge is half in it
            continue
        m = res["modes"][int(np.argmin(np.abs(f_id - f)))]
        assert abs(m["frequency_hz"] / f - 1) < TOL_F_H1, (f, m)
        assert abs(m["damping_ratio"] / xi - 1) < TOL_XI_H1, (f, m)
        assert abs(m["modal_constant_per_kg"] / b**2 - 1) < TOL_A_H1, (f, m)


# ----------------------------------------------------------------------------- params
@pytest.mark.parametrize(("plant", "match"), [
    ({"model": "modal"}, "plant.modal_frequencies_hz: plant.model is modal"),
    ({"model": "modal", "modal_frequencies_hz": [10.0, 20.0], "modal_damping_ratios": [0.01],
      "modal_constants_per_kg": [1.0, 1.0]}, "plant.modal_damping_ratios: 1 values for 2"),
    ({"model": "modal", "modal_frequencies_hz": [20.0, 10.0], "modal_damping_ratios": [0.01,
      0.01], "modal_constants_per_kg": [1.0, 1.0]}, "not above mode 1"),
    ({"model": "modal", "modal_frequencies_hz": [10.0, 60000.0], "modal_damping_ratios": [0.01,
      0.01], "modal_constants_per_kg": [1.0, 1.0]}, "Nyquist 50000"),
    ({"model": "modal", "modal_frequencies_hz": [10.0], "modal_damping_ratios": [0.0],
      "modal_constants_per_kg": [1.0]}, "plant.modal_damping_ratios: mode 1"),
    ({"model": "modal", "modal_frequencies_hz": [10.0], "modal_damping_ratios": [0.01],
      "modal_constants_per_kg": [0.0]}, "plant.modal_constants_per_kg: mode 1"),
    ({"model": "beam"}, "plant.model: 'beam'"),
])
def test_a_modal_plant_is_validated_with_the_keys_name(plant, match):
    doc = {"/**": {"ros__parameters": {"plant": plant}}}
    with pytest.raises(ParamsError, match=match):
        params.parse(yaml.safe_dump(doc))


def test_a_modal_plant_is_the_plant_it_says():
    f, xi, A = [12.0, 50.0], [0.01, 0.02], [0.5, 0.25]
    doc = {"/**": {"ros__parameters": {"plant": {
        "model": "modal", "modal_frequencies_hz": f, "modal_damping_ratios": xi,
        "modal_constants_per_kg": A}}}}
    p = experimental_plant(params.parse(yaml.safe_dump(doc)))
    assert np.allclose(p.frequency_hz, f, rtol=1e-15) and np.allclose(p.xi, xi)
    assert np.allclose(p.b**2, A, rtol=1e-15)


# ----------------------------------------------------------------------------- independent
def test_sdypy_ema_lscf_agrees_with_our_poles():
    """sdypy-ema (an independent LSCF, its own pole picking) on the same noisy FRF: the
    nominal plant's, with complex noise of the identification run's standard error
    (1e-3 m/s²/N a line). sdypy fits one band at a time: 1-150 Hz and 100-600 Hz.
    Agreement for the modes below 500 Hz: frequency 0.1 %, damping ratio 10 % (the
    identification's own tolerances; measured 0.03 % and 2 % with the default BLAS
    kernel, 0.08 % at the broad 439 Hz mode under OPENBLAS_CORETYPE=Prescott)."""
    import warnings

    from sdypy import EMA

    cfg = params.load(ROOT / "params" / "nominal.yaml")
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    f = np.arange(10, 15001) * 0.1
    rng = np.random.default_rng(3)
    H = plant_d.freqresp(f) + 1e-3 * (rng.standard_normal(len(f))
                                       + 1j * rng.standard_normal(len(f)))
    ours = identify(f, H, band_hz=(1.0, 1500.0), zoh_hz=cfg.sample_rate_hz)
    mine = [m for m in ours.modes if m.frequency_hz < F_CHECK_HZ]
    theirs_f, theirs_xi = [], []
    for lo, hi, order in ((1.0, 150.0, 30), (100.0, 600.0, 40)):
        approx = [m.frequency_hz for m in mine if lo < m.frequency_hz <= min(hi, 140.0)
                  or (lo >= 100 and lo < m.frequency_hz)]
        sel = f <= hi
        model = EMA.Model(frf=H[sel][None, :], freq=f[sel], lower=lo, upper=hi,
                          pol_order_high=order, frf_form="accelerance")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.get_poles(show_progress=False)
            model.select_closest_poles(approx, f_window=3)
        theirs_f += list(model.nat_freq)
        theirs_xi += list(model.nat_xi)
    assert len(theirs_f) == len(mine)
    for m, ft, xt in zip(mine, theirs_f, theirs_xi, strict=True):
        assert abs(ft / m.frequency_hz - 1) < TOL_F, (m.frequency_hz, ft)
        assert abs(xt / m.damping_ratio - 1) < TOL_XI, (m.damping_ratio, xt)
