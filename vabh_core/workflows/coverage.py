"""Which of the plant's modes a run's analysis measured, and why the others were not.

The analysis finds the resonances as peaks of the baseline's FRF at the excitation's
lines; a mode without its own peak has no attenuation to measure. Each measured
resonance is the nearest plant mode's; a plant mode in the excited band that no
resonance is nearest to was not measured, for one of two reasons: its half-power
band is narrower than two lines (the lines step over its peak), or it is damped so
much that its response shows no peak of its own at the lines (the nominal plant's
mode 7: 439 Hz, 7.41 % damping, a half-power band of 65 Hz).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..params import Config

__all__ = ["unmeasured_modes"]


def unmeasured_modes(cfg: Config, resonances: Sequence[dict], *,
                     f_max_hz: float | None = None) -> list[dict]:
    """The plant's modes in the excited band that no measured resonance belongs to.

    Parameters
    ----------
    cfg : Config
        The run's setup: its plant (frequencies and damping ratios of
        :func:`vabh_core.model.structures.experimental_plant`) and multisine (band, lines).
    resonances : sequence of dict
        The analysis' baseline resonances (``frequency_hz`` each).
    f_max_hz : float, optional
        The highest frequency the resonances were looked for up to (default: the
        excitation's ``f_max_hz``).

    Returns
    -------
    list of dict
        ``mode`` (1-based, as ``vabh design`` numbers them), ``frequency_hz``,
        ``damping_ratio``, ``half_power_band_hz`` and ``why`` (words).
    """
    from ..model.structures import experimental_plant

    plant = experimental_plant(cfg)
    f, xi = np.asarray(plant.frequency_hz), np.asarray(plant.xi)
    ex = cfg.excitation
    hi = min(ex.f_max_hz, f_max_hz if f_max_hz is not None else ex.f_max_hz)
    line_hz = 1.0 / ex.period_s
    owners = {int(np.argmin(np.abs(f - r["frequency_hz"]))) for r in resonances}
    out = []
    for k in np.flatnonzero((f >= ex.f_min_hz) & (f <= hi)):
        if int(k) in owners:
            continue
        band = 2.0 * float(xi[k]) * float(f[k])
        why = (f"its half-power band ({band:.3g} Hz) is narrower than two lines "
               f"({line_hz:g} Hz apart): no line on its peak" if band < 2 * line_hz else
               f"{100 * xi[k]:.2f} % damping: no peak of its own at the lines "
               f"(half-power band {band:.3g} Hz)")
        out.append({"mode": int(k) + 1, "frequency_hz": float(f[k]),
                    "damping_ratio": float(xi[k]), "half_power_band_hz": band, "why": why})
    return out
