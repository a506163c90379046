"""Words and numbers as a report prints them: counts with their noun, durations in the unit
a reader expects."""

from __future__ import annotations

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
    """A duration in s, ms or µs with ``digits`` significant figures and no exponent:
    ``908 µs``, ``1.1 ms``, ``10 µs``, ``2.5 s``."""
    a = abs(t_s)
    if a == 0:
        return "0 s"
    for scale, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "µs"), (1e-9, "ns")):
        if a >= scale or unit == "ns":
            v = t_s / scale
            break
    if v == int(v) or abs(v) >= 10 ** digits:
        return f"{v:.0f} {unit}"
    return f"{float(f'{v:.{digits}g}'):g} {unit}"


def samples(k: int, sample_rate_hz: float) -> str:
    """A delay in samples and in time: ``1 sample (10 µs)``, ``20 samples (200 µs)``."""
    return f"{plural(k, 'sample')} ({duration(k / sample_rate_hz)})"
