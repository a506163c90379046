"""FRF estimators from sampled signals: multisine line ratios and H1/H2 with coherence."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.signal as sig

Array = np.ndarray


def multisine_frf(exc: Array, acc: Array, *, n_period: int, lines: Array,
                  with_error: bool = False) -> tuple[Any, ...]:
    """Per-line ratio of the DFTs averaged over the whole periods of the record.

    Exact for a linear system in periodic steady state (no window, no leakage).
    Returns (H at ``lines``, number of periods used), and with ``with_error``
    the relative standard error of each line, ``std_k(Y) / (sqrt(P) |mean Y|)``
    from the spread of the P periods: what noise leaves in the estimate.
    """
    n_per = len(exc) // n_period
    if n_per < 1:
        nan = np.full(len(lines), np.nan + 0j)
        return (nan, 0, nan.real) if with_error else (nan, 0)
    use = n_per * n_period
    X = np.fft.rfft(exc[:use].reshape(n_per, n_period), axis=1)[:, lines]
    Yp = np.fft.rfft(acc[:use].reshape(n_per, n_period), axis=1)[:, lines]
    Y = Yp.mean(axis=0)
    H = Y / X.mean(axis=0)
    if not with_error:
        return H, n_per
    if n_per < 2:
        return H, n_per, np.full(len(lines), np.nan)
    rel = np.std(Yp, axis=0, ddof=1) / np.sqrt(n_per) / np.abs(Y)
    return H, n_per, rel


def cross_spectra(x: Array, y: Array, *, fs: float, nperseg: int = 2**14, window: str = "hann",
                  noverlap: int | None = None) -> tuple[Array, Array, Array, Array]:
    """Welch's (f, S_xx, S_yy, S_xy): sums of these over records give their H1."""
    kw = {"fs": fs, "nperseg": min(nperseg, len(x)), "window": window, "noverlap": noverlap}
    f, Sxx = sig.welch(x, **kw)
    _, Syy = sig.welch(y, **kw)
    _, Sxy = sig.csd(x, y, **kw)
    return f, Sxx, Syy, Sxy


def h1_h2(x: Array, y: Array, *, fs: float, nperseg: int = 2**14, window: str = "hann",
          noverlap: int | None = None) -> tuple[Array, Array, Array, Array]:
    """H1 = S_xy / S_xx, H2 = S_yy / S_yx and the coherence, by Welch averaging.

    Returns (f, H1, H2, coherence). H1 is unbiased by output noise, H2 by
    input noise; their ratio is the coherence.
    """
    f, Sxx, Syy, Sxy = cross_spectra(x, y, fs=fs, nperseg=nperseg, window=window,
                                     noverlap=noverlap)
    with np.errstate(divide="ignore", invalid="ignore"):
        H1 = Sxy / Sxx
        H2 = Syy / np.conj(Sxy)
        coh = np.abs(Sxy) ** 2 / (Sxx * Syy)
    return f, H1, H2, coh
