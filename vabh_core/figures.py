"""Matplotlib figures of a design (Agg backend: files only, no screen needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .design import Design  # noqa: E402
from .loop import closed_loop_response, loop_response  # noqa: E402


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def design_figures(d: Design, out: Path) -> list[Path]:
    """Controller Bode, plant vs closed-loop FRF and Nyquist of the loop."""
    out.mkdir(parents=True, exist_ok=True)
    f = np.geomspace(0.5, d.cfg.sample_rate_hz / 2 * 0.999, 4000)
    q, c = d.controller, d.controller.continuous
    assert c is not None  # a design keeps its continuous model
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    a1.loglog(f, np.abs(c.freqresp(f)), label="continuous Q h_LP")
    a1.loglog(f, np.abs(q.freqresp(f)), "--", label=f"discrete, {q.sample_rate_hz:g} Hz")
    a1.set_ylabel("|Q| (kg)")
    a1.legend()
    a2.semilogx(f, np.degrees(np.angle(c.freqresp(f))))
    a2.semilogx(f, np.degrees(np.angle(q.freqresp(f))), "--")
    a2.set_ylabel("phase (deg)")
    a2.set_xlabel("frequency (Hz)")
    paths = [_save(fig, out / "controller_bode.png")]

    fr = np.linspace(1.0, 500.0, 5000)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(fr, np.abs(d.plant_d.freqresp(fr)), label="plant")
    ax.semilogy(fr, np.abs(closed_loop_response(d.plant_d, q, d.delay_samples, fr)),
                label="plant + VABH")
    for a in d.attenuation:
        ax.axvline(a.frequency_hz, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|a / f| (m/s² / N)")
    ax.legend()
    paths.append(_save(fig, out / "frf.png"))

    L = loop_response(d.plant_d, q, d.delay_samples, f)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(L.real, L.imag, lw=0.8)
    ax.plot(L.real, -L.imag, lw=0.5, color="0.6")
    ax.plot([-1], [0], "r+", ms=12)
    t = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(t), np.sin(t), ":", lw=0.6, color="0.5")
    m = d.margins  # every near-critical crossing, labelled with its frequency
    for g, fc in m.gain_crossings:
        Lc = loop_response(d.plant_d, q, d.delay_samples, np.array([fc]))[0]
        ax.plot(Lc.real, Lc.imag, "o", ms=4, color="C3")
        ax.annotate(f"GM {g:.2f} dB\n{fc:.4g} Hz", (Lc.real, Lc.imag), fontsize=7,
                    xytext=(4, -14), textcoords="offset points")
    for i, (p, fc) in enumerate(m.phase_crossings):
        Lc = loop_response(d.plant_d, q, d.delay_samples, np.array([fc]))[0]
        ax.plot(Lc.real, Lc.imag, "s", ms=4, color="C2")
        ax.annotate(f"PM {p:.1f}° at {fc:.4g} Hz", (Lc.real, Lc.imag), fontsize=7,
                    xytext=(-110, 8 + 14 * i), textcoords="offset points",
                    arrowprops={"arrowstyle": "-", "lw": 0.5})
    ax.set_xlim(-3, 3)
    ax.set_ylim(-3, 3)
    ax.set_aspect("equal")
    ax.set_title("Nyquist of z^-d P Q (margins with their crossover frequencies)", fontsize=9)
    paths.append(_save(fig, out / "nyquist.png"))
    return paths
