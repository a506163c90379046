"""Analysis of a run's bag: segments by controller configuration, FRF
excitation → acceleration per segment, attenuation of each plant resonance
against the baseline, next to vabh_core's prediction for the same
configuration and loop delay.

For a periodic multisine the FRF is the per-line ratio of the DFTs averaged
over whole periods (settling dropped first): exact for a linear periodic
steady state, no window, no leakage. Other excitations use H1 (and H2,
coherence) by Welch averaging (:mod:`vabh_core.signals.estimation`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.signal as sig

from ..control.controller import synthesize
from ..control.design import resonance_bands
from ..control.loop import closed_loop_response, discretize_plant
from ..model.structures import experimental_plant
from ..params import Config, config_from_nodes, defaults, flatten
from ..records.bags import BagError, ControllerState, Run, read_run
from ..signals.estimation import h1_h2, multisine_frf
from ..signals.excitation import multisine_lines
from ..text import plural

Array = np.ndarray
DEFAULT_SETTLE_S = 1.0  # dropped at the start of each configuration when nothing says more


@dataclass
class SegmentFRF:
    state: ControllerState
    start: int
    stop: int
    periods: int
    f_hz: Array
    H: Array
    rel_err: Array | None = None
    predicted: Array | None = None  # P / (1 + z^-d P Q) of the segment's configuration


def segments(run: Run, *, n_total: int) -> list[tuple[ControllerState, int, int]]:
    """(state, first sample, end sample) of each configuration, in order."""
    st = run.states
    out = []
    for i, s in enumerate(st):
        end = st[i + 1].effective_from_sample if i + 1 < len(st) else n_total
        if end > s.effective_from_sample:
            out.append((s, s.effective_from_sample, end))
    return out


def find_resonances(f: Array, H: Array, *, f_max_hz: float) -> Array:
    """Resonance peaks of the baseline FRF up to ``f_max_hz`` (prominent local maxima)."""
    mag = 20 * np.log10(np.abs(H))
    keep = f <= f_max_hz
    idx, _ = sig.find_peaks(mag[keep], prominence=3.0)
    return f[keep][idx]


def analyze_bag(bag: str | Path, *, out: str | Path | None = None, cfg: Config | None = None,
                run: Run | None = None, settle_s: float | None = None, f_max_hz: float = 500.0,
                method: str = "auto", nperseg: int = 2**15, window: str = "hann",
                baseline: str = "auto", params_source: str = "the params given") -> dict:
    """Segments, FRFs and attenuation per mode of a recorded run (see module doc).

    ``cfg``: the params given (``params_source`` names them in what is said); the run's
    own, recorded in the bag, set its excitation and loop (:func:`run_config`).
    ``method``: ``multisine`` (per-line DFT ratio over whole periods), ``h1``
    (Welch H1 with ``nperseg`` and ``window``; H2 and coherence reported), or
    ``auto``: multisine when the run's excitation is one. ``run``: the bag already
    read (:func:`~vabh_core.records.bags.read_run`), to spare a second read. ``baseline``:
    ``run`` (the first configuration with the VABH off), ``model`` (the params' plant,
    open loop, on the same lines) or ``auto`` (the run's, else the model's, said so).
    """
    if baseline not in ("auto", "run", "model"):
        raise BagError(f"baseline {baseline!r}: auto, run or model")
    run = run or read_run(bag)
    cfg, cfg_notes, cfg_from = run_config(run, cfg, source=params_source, method=method,
                                          bag=str(bag))
    if method == "auto":
        method = "multisine" if cfg.excitation.kind == "multisine" else "h1"
    e, a = aligned_signals(run)
    fs = run.signals["acceleration"].sample_rate
    n = len(a)
    settle, settle_from = _settling(run, settle_s)
    segs = []
    coherence = {}
    if method == "multisine":
        n_period = int(round(cfg.excitation.period_s * fs))
        lines = multisine_lines(cfg.excitation)
        f = lines / cfg.excitation.period_s
    a0 = run.signals["acceleration"].first_sample  # a replay's bag starts where it did
    for state, s0, s1 in segments(run, n_total=a0 + n):
        if s1 <= a0:
            continue
        n_settle = int(round(settle(s0) * fs))
        start = min(max(s0 + n_settle, a0), s1)  # samples of the run; a0 is index 0
        i0, i1 = start - a0, s1 - a0
        rel = None
        if method == "multisine":
            H, per, rel = multisine_frf(e[i0:i1], a[i0:i1], n_period=n_period,
                                        lines=lines, with_error=True)
        else:
            per = int(s1 - start >= 2 * min(nperseg, s1 - start) > 0)
            fw, H, _H2, coh = h1_h2(e[i0:i1], a[i0:i1], fs=fs, nperseg=nperseg,
                                    window=window)
            band = (fw > 0) & (fw <= 2 * f_max_hz)
            f, H = fw[band], H[band]
            coherence[state.config_id] = float(np.median(coh[band]))
        segs.append(SegmentFRF(state, start, s1, per, f, H, rel))
    base = None if baseline == "model" else next(
        (s for s in segs if not s.state.enabled and s.periods), None)
    model_base = base is None and baseline != "run"
    result: dict[str, Any] = {
        "bag": str(bag), "method": method, "warnings": run.warnings + cfg_notes,
        "params_from": cfg_from, "baseline": "model" if model_base else "run",
        "settle_s": settle_s if settle_s is not None else
        sorted({settle(s.state.effective_from_sample) for s in segs}),
        "settle_from": settle_from,
        # the prediction's delay: the run's own (the bag records it), else one block
        "loop_delay_samples": run.loop_delay_samples or cfg.block_size,
        "median_coherence": coherence, "gaps": {t: s.gaps for t, s in run.signals.items()},
        "duplicates": {t: s.duplicates for t, s in run.signals.items()}, "resonances": [],
        "segments": [{"config": s.state.config_id, "enabled": s.state.enabled,
                      "parameters": s.state.parameters, "start_sample": s.start,
                      "periods": s.periods, "attenuation": [],
                      "settle_s": settle(s.state.effective_from_sample),
                      "note": _note(s, base, fs=fs, settle_s=settle(s.state.effective_from_sample),
                                    method=method, period_s=cfg.excitation.period_s,
                                    model_base=model_base)} for s in segs]}
    if model_base:
        result["baseline_note"] = (
            "baseline: the model's plant (the params' plant, open loop, on the same lines): "
            + ("the baseline asked for (model)" if baseline == "model" else
               "the run has no configuration with the VABH off and a whole period"))
    if base is None and (not model_base or not any(s.periods for s in segs)):
        result["warnings"].append("no baseline segment (controller off) with a whole period")
    else:
        _attenuation(result, segs, base, cfg, fs, f_max_hz, result["loop_delay_samples"])
    if out is not None:
        _write(Path(out), result, segs)
    return result


def config_from_document(doc: dict) -> Config:
    """The :class:`Config` of a params document as a bag records it
    (:func:`~vabh_core.records.bags.params_document`)."""
    return config_from_nodes({node: flatten((body or {}).get("ros__parameters") or {})
                              for node, body in doc.items()})


#: what a run did (its excitation and loop): the bag's word, whatever --params says
_RUN_FIELDS = {"excitation": "excitation_generator", "sample_rate_hz": "loop.sample_rate_hz",
               "block_size": "loop.block_size"}
#: what the prediction is made of: --params may give another model on purpose
_MODEL_FIELDS = {"beam": "beam", "layer": "layer", "plant": "plant",
                 "damping_f_max_hz": "damping.f_max_hz"}


def _differences(given: Config, own: Config, fields_: dict[str, str]) -> list[str]:
    """``name: X here, Y in the run`` for each field of ``fields_`` that differs."""
    out = []
    for attr, label in fields_.items():
        a, b = getattr(given, attr), getattr(own, attr)
        if a == b:
            continue
        if hasattr(a, "__dataclass_fields__"):
            out += [f"{label}.{k}: {getattr(a, k)!r} here, {getattr(b, k)!r} in the run"
                    for k in a.__dataclass_fields__ if getattr(a, k) != getattr(b, k)]
        else:
            out.append(f"{label}: {a!r} here, {b!r} in the run")
    return out


def run_config(run: Run, given: Config | None, *, source: str = "the params given",
               method: str = "auto", bag: str = "the bag") -> tuple[Config, list[str], str]:
    """The params an analysis of ``run`` takes, what it says of them, and where they come
    from.

    The bag's own document (recorded by ``vabh bench``, ``vabh simulate`` and the
    recorder) sets the run's excitation, sample rate and block: a ``given`` that disagrees
    is named, and the run's are used. A ``given`` plant (beam, layer) other than the run's
    is used for the prediction, and named. A bag without a document (recorded before bags
    carried it) takes ``given``; without either, a multisine analysis is refused, naming
    what is missing (its period and lines are in no bag).
    """
    if run.params is None:
        if given is not None:
            return given, [f"{bag} records no params document (recorded before bags carried "
                           f"one): {source} taken for its excitation and plant"], source
        if method != "h1":
            raise BagError(
                f"{bag} records no params document (recorded before bags carried one) and no "
                "params file was given: the run's excitation (multisine period and lines) and "
                "its plant are unknown; give the params file the run was made with, or use the "
                "h1 method, whose prediction is on the defaults' plant", about="params")
        return defaults(), [f"{bag} records no params document and no params file was given: "
                            "the prediction uses the defaults' plant"], "defaults"
    own = config_from_document(run.params)
    if given is None:
        return own, [], "recorded with the run"
    notes = []
    run_diff = _differences(given, own, _RUN_FIELDS)
    if run_diff:
        notes.append(f"{source} disagrees with the run recorded in {bag}: "
                     + "; ".join(run_diff) + ": the run's own are used")
    model_diff = _differences(given, own, _MODEL_FIELDS)
    if model_diff:
        notes.append(f"the prediction uses {source}'s plant, not the run's: "
                     + "; ".join(model_diff))
    cfg = replace(given, excitation=own.excitation, sample_rate_hz=own.sample_rate_hz,
                  block_size=own.block_size)
    return cfg, notes, "recorded with the run" + (f"; the plant from {source}" if model_diff
                                                  else "")


def aligned_signals(run: Run) -> tuple[Array, Array]:
    """The run's excitation and acceleration on the same samples (from the
    acceleration's first), as long as both go."""
    exc, acc = run.signals["excitation"], run.signals["acceleration"]
    n = min(len(acc.data), len(exc.data) - (acc.first_sample - exc.first_sample))
    return exc.data[acc.first_sample - exc.first_sample:][:n], acc.data[:n]


def predict_closed_loop(cfg: Config, controller: dict, plant_d: Any, delay: int, f_hz: Array
                        ) -> Array:
    """The model's closed loop ``P / (1 + z^-d P Q)`` on ``f_hz`` for the controller
    parameters ``controller`` of ``cfg`` (synthesized here)."""
    q = synthesize(cfg.with_controller(**controller))
    return closed_loop_response(plant_d, q, delay, f_hz)


def _settling(run: Run, settle_s: float | None) -> tuple[Any, str]:
    """Settling per configuration, by its first sample, and where it comes from: the
    value given, else the segment the run planned to start there (the bag's recorded
    schedule), else :data:`DEFAULT_SETTLE_S`."""
    if settle_s is not None:
        return (lambda _s0: settle_s), "given"
    planned = {int(seg["from_sample"]): float(seg["settle_s"]) for seg in run.schedule or ()}
    if planned:
        return (lambda s0: planned.get(s0, DEFAULT_SETTLE_S)), "recorded with the run"
    return (lambda _s0: DEFAULT_SETTLE_S), "default: the bag records no schedule"


def _note(s: SegmentFRF, base: SegmentFRF | None, *, fs: float, settle_s: float, method: str,
          period_s: float, model_base: bool = False) -> str:
    """What the segment's entry holds, or why it holds no estimate (in words)."""
    label = f"config {s.state.config_id} ({'on' if s.state.enabled else 'off'})"
    if not s.periods:
        have_s = (s.stop - s.start) / fs
        if method == "multisine":
            return (f"{label}: 0 whole periods of {period_s:g} s after {settle_s:g} s "
                    f"settling ({have_s:.3g} s left): nothing to estimate")
        return f"{label}: {have_s:.3g} s after settling, too short for H1: nothing to estimate"
    if s is base:
        return f"{label}: baseline, {plural(s.periods, 'period')} (the resonances are found here)"
    if base is None and model_base:
        return f"{label}: {plural(s.periods, 'period')}, compared with the model's plant"
    if base is None:
        return f"{label}: {plural(s.periods, 'period')}, but no baseline to compare with"
    return f"{label}: {plural(s.periods, 'period')}"


def _attenuation(result: dict[str, Any], segs: list[SegmentFRF], base: SegmentFRF | None,
                 cfg: Config, fs: float, f_max_hz: float, delay: int) -> None:
    """Baseline resonances, then per segment the attenuation of each next to the prediction
    (``base`` None: the model's plant, open loop, is the baseline)."""
    first = base or next(s for s in segs if s.periods)
    f = first.f_hz
    plant_d = discretize_plant(experimental_plant(cfg), fs)
    P_lines = plant_d.freqresp(f)
    base_H = base.H if base is not None else P_lines
    base_rel = base.rel_err if base is not None else (
        np.zeros(len(f)) if first.rel_err is not None else None)
    peaks = find_resonances(f, base_H, f_max_hz=f_max_hz)
    bands = resonance_bands(peaks) if len(peaks) else []
    result["resonances"] = [
        {"mode": k + 1, "frequency_hz": float(fk),
         "magnitude": float(np.abs(base_H[np.argmin(np.abs(f - fk))]))}
        for k, fk in enumerate(peaks)]
    for s, entry in zip(segs, result["segments"], strict=True):
        T = P_lines
        if s.state.enabled:
            T = predict_closed_loop(cfg, s.state.parameters, plant_d, delay, f)
        s.predicted = T
        if not s.periods or s is base:
            continue
        entry["attenuation"] = band_attenuation(
            f, bands, peaks, base_H, s.H, P=P_lines, T=T, base_rel=base_rel,
            rel=s.rel_err if base_rel is not None else None)


def band_attenuation(f: Array, bands: list[tuple[float, float]], peaks: Array, base_H: Array,
                     H: Array, *, P: Array | None = None, T: Array | None = None,
                     base_rel: Array | None = None, rel: Array | None = None) -> list[dict]:
    """Per resonance band: ``20 log10`` of the baseline's peak over this FRF's peak in
    the band (a shifted peak is still compared with its own), the model's (``P`` open,
    ``T`` closed loop) beside it (NaN without), and one standard error of the dB value
    from the relative errors ``base_rel``, ``rel`` (the periods' spread)."""
    rows = []
    for k, (lo, hi) in enumerate(bands):
        ib = np.flatnonzero((f >= lo) & (f < hi))
        if not len(ib):
            continue
        jb, js = ib[np.argmax(np.abs(base_H[ib]))], ib[np.argmax(np.abs(H[ib]))]
        item = {"mode": k + 1, "frequency_hz": float(peaks[k]),
                "attenuation_db": float(20 * np.log10(np.abs(base_H[jb]) / np.abs(H[js]))),
                "predicted_db": float(20 * np.log10(np.abs(P[ib]).max() / np.abs(T[ib]).max()))
                if P is not None and T is not None else math.nan}
        if base_rel is not None and rel is not None:
            item["std_error_db"] = float(20 / np.log(10) * np.hypot(base_rel[jb], rel[js]))
        rows.append(item)
    return rows


def _write(out: Path, result: dict, segs: list[SegmentFRF]) -> None:
    from .figures import plt

    out.mkdir(parents=True, exist_ok=True)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for s in segs:
        if not s.periods:
            continue
        lab = f"config {s.state.config_id} ({'on' if s.state.enabled else 'off'})"
        (line,) = a1.semilogy(s.f_hz, np.abs(s.H), lw=0.8, label=lab)
        a2.plot(s.f_hz, np.degrees(np.angle(s.H)), lw=0.6, color=line.get_color())
        if s.predicted is not None:
            a1.semilogy(s.f_hz, np.abs(s.predicted), "--", lw=0.8, color=line.get_color())
    a1.set_ylabel("|a / f| (m/s² / N)")
    a1.legend(fontsize=8)
    a2.set_ylabel("phase (deg)")
    a2.set_xlabel("frequency (Hz)")
    fig.tight_layout()
    fig.savefig(out / "frf.png", dpi=120)
    plt.close(fig)
    rows = ["# Run analysis", "", f"bag: `{result['bag']}`", "",
            f"params: {result.get('params_from', '')}", ""]
    if result.get("baseline_note"):
        rows += [result["baseline_note"], ""]
    for w in result["warnings"]:
        rows.append(f"- warning: {w}")
    if result["resonances"]:
        rows += ["", "## Baseline resonances", "", "| mode | f (Hz) |", "|---|---|"]
        rows += [f"| {r['mode']} | {r['frequency_hz']:.2f} |" for r in result["resonances"]]
    for seg in result["segments"]:
        rows += ["", f"## config {seg['config']} ({seg['periods']} periods)", "", seg["note"]]
        if not seg["attenuation"]:
            continue
        rows += ["", "| mode | f (Hz) | measured (dB) | predicted (dB) |", "|---|---|---|---|"]
        rows += [f"| {a['mode']} | {a['frequency_hz']:.2f} | {a['attenuation_db']:.2f} | "
                 f"{a['predicted_db']:.2f} |" for a in seg["attenuation"]]
        fig, ax = plt.subplots(figsize=(7, 3.5))
        k = np.arange(len(seg["attenuation"]))
        ax.bar(k - 0.2, [a["attenuation_db"] for a in seg["attenuation"]], 0.4, label="measured")
        ax.bar(k + 0.2, [a["predicted_db"] for a in seg["attenuation"]], 0.4, label="predicted")
        ax.set_xticks(k, [f"{a['frequency_hz']:.0f} Hz" for a in seg["attenuation"]])
        ax.set_ylabel("attenuation (dB)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / f"attenuation_config{seg['config']}.png", dpi=120)
        plt.close(fig)
    (out / "report.md").write_text("\n".join(rows) + "\n")
    (out / "analysis.json").write_text(json.dumps(result, indent=2, default=str))


def table(result: dict) -> str:
    """Every segment: its attenuation table, or why it has none; the baseline's resonances."""
    lines = [result["baseline_note"]] if result.get("baseline_note") else []
    if result["resonances"]:
        lines.append("baseline resonances (Hz): " + ", ".join(
            f"{r['frequency_hz']:.2f}" for r in result["resonances"]))
    for seg in result["segments"]:
        lines.append(seg["note"])
        if not seg["attenuation"]:
            continue
        lines.append("  mode  f (Hz)   measured (dB)  predicted (dB)")
        lines += [f"  {a['mode']:>4}  {a['frequency_hz']:7.2f}  {a['attenuation_db']:13.2f}  "
                  f"{a['predicted_db']:14.2f}" for a in seg["attenuation"]]
    return "\n".join(lines)
