"""Excitation signals: content, amplitude, reproducibility."""

from dataclasses import replace

import numpy as np
import pytest

from vabh_core.errors import ParamsError
from vabh_core.signals.excitation import Excitation, multisine_lines, multisine_period


def test_multisine_lines_flat_and_low_crest(cfg):
    p = replace(cfg.excitation, period_s=0.1, f_min_hz=10.0, f_max_hz=500.0)
    x = multisine_period(p, cfg.sample_rate_hz)
    X = np.abs(np.fft.rfft(x))
    k = multisine_lines(p)
    # equal line amplitudes: an FFT of one exact period, rounding ~n eps = 1e-11
    assert np.allclose(X[k], X[k][0], rtol=1e-9)
    off = np.setdiff1d(np.arange(len(X)), k)
    assert X[off].max() < 1e-9 * X[k].max()  # nothing between or outside the lines
    assert np.max(np.abs(x)) == pytest.approx(p.amplitude_v)
    crest = np.max(np.abs(x)) / np.sqrt(np.mean(x**2))
    assert crest < 2.0  # Schroeder phases (random phases give ~3-4)


def test_blocks_are_one_stream_whatever_their_size(cfg):
    for kind in ("multisine", "sine", "sweep", "noise", "off"):
        p = replace(cfg.excitation, kind=kind, period_s=0.05, f_min_hz=20.0)
        a = Excitation(p, cfg.sample_rate_hz).next(12000)
        src = Excitation(p, cfg.sample_rate_hz)
        b = np.concatenate([src.next(n) for n in (1, 999, 20, 3000, 7980)])
        assert np.array_equal(a, b), kind
        assert np.array_equal(a, Excitation(p, cfg.sample_rate_hz).next(12000)), kind


def test_sine_and_sweep_content(cfg):
    fs = cfg.sample_rate_hz
    s = Excitation(replace(cfg.excitation, kind="sine", frequency_hz=123.0), fs).next(int(fs))
    X = np.abs(np.fft.rfft(s))
    assert np.argmax(X) == 123 and np.max(np.abs(s)) == pytest.approx(0.01, rel=1e-6)
    p = replace(cfg.excitation, kind="sweep", f_min_hz=50.0, f_max_hz=150.0, period_s=1.0)
    w = Excitation(p, fs).next(int(fs))
    f, X = np.fft.rfftfreq(len(w), 1 / fs), np.abs(np.fft.rfft(w))
    band = (f > 55) & (f < 145)
    assert X[band].min() > 0.2 * X[band].max() and X[f > 300].max() < 0.05 * X.max()


def test_noise_seeded_and_band_limited(cfg):
    fs = cfg.sample_rate_hz
    p = replace(cfg.excitation, kind="noise", f_min_hz=10.0, f_max_hz=500.0, seed=4)
    x = Excitation(p, fs).next(2**18)
    y = Excitation(replace(p, seed=5), fs).next(2**18)
    assert not np.array_equal(x, y)
    f, X = np.fft.rfftfreq(len(x), 1 / fs), np.abs(np.fft.rfft(x)) ** 2
    assert X[(f > 20) & (f < 400)].mean() > 1e3 * X[f > 5000].mean()


def test_multisine_period_must_be_whole_samples(cfg):
    with pytest.raises(ParamsError, match="whole number of samples"):
        multisine_period(replace(cfg.excitation, period_s=1.0000001), cfg.sample_rate_hz)
