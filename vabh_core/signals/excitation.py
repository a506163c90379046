"""Excitation signals: multisine (Schroeder phases), sine, sweep, band-limited noise, off.

Every generator is a deterministic function of the sample index (noise: of the
seed and of the samples already drawn), so a run is reproducible and the
excitation generator node and ``vabh simulate`` produce the same samples.
Values are command volts times the shaker's force gain: forces in N.

``scipy.signal`` (the noise's band-pass) is imported by the noise alone: it is most of
an excitation generator node's start-up (about 2 s here), and a bench starts one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParamsError
from ..params import ExcitationParams

Array = np.ndarray


def multisine_lines(p: ExcitationParams) -> Array:
    """Line indices k (frequency k / period) inside [f_min, f_max]."""
    k0 = max(1, int(np.ceil(p.f_min_hz * p.period_s - 1e-9)))
    k1 = int(np.floor(p.f_max_hz * p.period_s + 1e-9))
    return np.arange(k0, k1 + 1)


def multisine_period(p: ExcitationParams, sample_rate_hz: float) -> Array:
    """One period of the Schroeder-phase multisine, peak-normalized to ``amplitude_v``.

    Equal line amplitudes, phases ``-pi k (k - 1) / N`` (Schroeder 1970) for a
    low crest factor, synthesized with one inverse FFT of the period.
    """
    n = int(round(p.period_s * sample_rate_hz))
    if abs(n - p.period_s * sample_rate_hz) > 1e-6:
        raise ParamsError("excitation period_s must be a whole number of samples")
    k = multisine_lines(p)
    if len(k) == 0 or k[-1] >= n // 2:
        raise ParamsError("multisine has no line in [f_min_hz, f_max_hz] below Nyquist")
    spec = np.zeros(n // 2 + 1, complex)
    idx = np.arange(len(k))
    spec[k] = np.exp(-1j * np.pi * idx * (idx + 1) / len(k))
    x = np.fft.irfft(spec, n)
    return x * (p.amplitude_v / np.max(np.abs(x)))


@dataclass
class Excitation:
    """Stateful block source: ``next(n)`` returns the next n samples (V)."""

    p: ExcitationParams
    sample_rate_hz: float
    position: int = 0

    def __post_init__(self) -> None:
        p, fs = self.p, self.sample_rate_hz
        self._period = multisine_period(p, fs) if p.kind == "multisine" else None
        if p.kind == "noise":
            hi = min(p.f_max_hz, 0.45 * fs)
            lo = max(p.f_min_hz, 1e-6 * fs)
            import scipy.signal as sig

            self._sosfilt = sig.sosfilt
            self._sos = sig.butter(4, [lo, hi], btype="bandpass", fs=fs, output="sos")
            self._zi = np.zeros((self._sos.shape[0], 2))
            self._rng = np.random.default_rng(p.seed)

    def next(self, n: int) -> Array:
        i = self.position + np.arange(n)
        self.position += n
        p, fs = self.p, self.sample_rate_hz
        if p.kind == "off":
            return np.zeros(n)
        if p.kind == "multisine":
            assert self._period is not None
            return self._period[i % len(self._period)]
        t = i / fs
        if p.kind == "sine":
            return p.amplitude_v * np.sin(2 * np.pi * p.frequency_hz * t)
        if p.kind == "sweep":
            tt = np.mod(t, p.period_s)
            rate = (p.f_max_hz - p.f_min_hz) / p.period_s
            return p.amplitude_v * np.sin(2 * np.pi * (p.f_min_hz * tt + 0.5 * rate * tt**2))
        w = self._rng.standard_normal(n)
        y, self._zi = self._sosfilt(self._sos, w, zi=self._zi)
        return p.amplitude_v * y  # unit-variance white noise, band-passed, scaled


def excitation_force(p: ExcitationParams, sample_rate_hz: float, n: int,
                     force_gain_n_per_v: float) -> Array:
    """The first ``n`` samples of the excitation force (N)."""
    return force_gain_n_per_v * Excitation(p, sample_rate_hz).next(n)
