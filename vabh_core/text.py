"""Words and numbers as a report prints them: counts with their noun, durations in the unit
a reader expects."""

from __future__ import annotations

import math

__all__ = ["duration", "plural", "samples"]


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """``n`` and its noun: ``1 period``, ``2 periods``, ``0 periods``.

    Parameters
    ----------
    n : int
        The count.
    noun : str
        The singular.
    nouns : str, optional
        The plural where it is not ``noun + "s"``.
    """
    return f"{n} {noun if n == 1 else (nouns or noun + 's')}"


def duration(t_s: float, *, digits: int = 3) -> str:
    """A duration in s, ms, µs or ns, rounded to ``digits`` significant figures, with no
    exponent: ``908 µs``, ``1.1 ms``, ``10 µs``, ``2.5 s`` (999.96 µs is ``1 ms``)."""
    if t_s == 0 or not math.isfinite(t_s):
        return f"{t_s:g} s"
    for scale, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "µs"), (1e-9, "ns")):
        v = float(f"{t_s / scale:.{digits}g}")  # rounded first: 999.96 µs moves up to 1 ms
        if abs(v) >= 1 or unit == "ns":
            break
    return f"{v:.{digits + 3}g} {unit}"


def samples(k: int, sample_rate_hz: float) -> str:
    """A delay in samples and in time: ``1 sample (10 µs)``, ``20 samples (200 µs)``."""
    return f"{plural(k, 'sample')} ({duration(k / sample_rate_hz)})"
