"""Matplotlib figures of a design (Agg backend: files only, no screen needed)."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..control.design import Design  # noqa: E402
from ..control.loop import closed_loop_response, loop_response  # noqa: E402


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def design_figures(d: Design, out: Path, *, delay_sweep: list[dict] | None = None
                   ) -> list[Path]:
    """Controller Bode, plant vs closed-loop FRF, Nyquist of the loop with its margins,
    and (given :func:`~vabh_core.control.design.delay_sweep`) attenuation against loop delay."""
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
    ax.plot(L.real, L.imag, lw=0.8, label="L, 0 to Nyquist")
    ax.plot(L.real, -L.imag, lw=0.5, color="0.6", label="its mirror (negative frequencies)")
    ax.plot([-1], [0], "r+", ms=12, label="critical point -1")
    t = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(t), np.sin(t), ":", lw=0.6, color="0.5", label="|L| = 1")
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
    ax.set_title(rf"Nyquist of $L = z^{{-d}} P Q$, d = {d.delay_samples} samples "
                 f"({d.delay_samples / d.cfg.sample_rate_hz * 1e6:.0f} µs)", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    paths.append(_save(fig, out / "nyquist.png"))
    if delay_sweep:
        paths.append(delay_figure(d, delay_sweep, out / "attenuation_vs_delay.png"))
    return paths


def delay_title(sweep: list[dict]) -> str:
    """What the delay figure shows: shaded unstable delays, or that there are none."""
    if any(not s["stable"] for s in sweep):
        return "unstable delays shaded grey"
    return f"stable at every delay shown (up to {max(s['delay_s'] for s in sweep) * 1e6:.0f} µs)"


def delay_figure(d: Design, sweep: list[dict], path: Path) -> Path:
    """Attenuation of each plant resonance against the loop delay; unstable delays shaded."""
    t_us = np.array([s["delay_s"] for s in sweep]) * 1e6
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, a in enumerate(d.attenuation):
        y = [s["attenuation_db"][k] if s["stable"] else np.nan for s in sweep]
        ax.plot(t_us, y, "o-", ms=2.5, lw=0.9, label=f"mode {a.mode} ({a.frequency_hz:.0f} Hz)")
    unstable = [t for s, t in zip(sweep, t_us, strict=True) if not s["stable"]]
    for t in unstable:
        ax.axvspan(t - 12.5, t + 12.5, color="0.9", lw=0, zorder=0)
    ax.axvline(d.delay_samples / d.cfg.sample_rate_hz * 1e6, ls="--", color="k", lw=0.8,
               label="design delay")
    if d.max_stable_delay_s is not None:
        ax.axvline(d.max_stable_delay_s * 1e6, ls=":", color="C3", lw=1.0,
                   label=f"largest stable {d.max_stable_delay_s * 1e6:.0f} µs")
    ax.set_xlabel("loop delay (µs)")
    ax.set_ylabel("predicted attenuation (dB)")
    ax.set_title(delay_title(sweep), fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)


LIVE_FRF_MIN_S = 2.0  # a live figure is redrawn at most this often (a PNG costs ~0.3 s)
_LIVE_LOCK = threading.Lock()  # matplotlib's text layout is not thread-safe


def live_frf(path: Path, f_hz: Any, magnitude_db: Any, *, baseline_db: Any = None,
             predicted_db: Any = None, title: str = "") -> Path:
    """The live monitor's FRF (current, baseline, prediction) as a PNG, written whole
    (to a temporary file, then renamed: a viewer never reads half a figure). No pyplot:
    it runs in a thread of its own."""
    with _LIVE_LOCK:
        return _live_frf(Path(path), f_hz, magnitude_db, baseline_db, predicted_db, title)


def _live_frf(path: Path, f_hz: Any, magnitude_db: Any, baseline_db: Any, predicted_db: Any,
              title: str) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    if baseline_db is not None and len(baseline_db):
        ax.semilogx(f_hz, baseline_db, color="0.55", lw=0.9, label="baseline")
    ax.semilogx(f_hz, magnitude_db, color="C0", lw=1.0, label="measured")
    if predicted_db is not None and len(predicted_db):
        ax.semilogx(f_hz, predicted_db, "--", color="C3", lw=0.9, label="predicted")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|a / f| (dB re 1 m/s² / N)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=100, format="png")
    tmp.replace(path)
    return path
