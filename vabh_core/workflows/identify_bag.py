"""``vabh identify``: the rig's plant from a recorded run, as a params file.

From the bag: the acceleration over the force on the structure (the ``force``
topic when the plant measures it, else ``excitation`` + ``control_force``), in
the run's first configuration with the VABH off, its settling dropped. A
periodic multisine gives the FRF at its lines, averaged over whole periods
(:func:`~vabh_core.signals.estimation.multisine_frf`; each period with a gap is
skipped), with each line's standard error from the spread of the periods;
other excitation gives H1 with coherence. Then :func:`~vabh_core.signals.identify.identify`
(LSCF on a stabilization diagram, LSFD with residuals) and the outputs:
``plant.yaml`` (the params with ``plant.model: modal``), ``identify.json``,
``identify.md`` and figures.

The residual terms are fitted (so that the modes outside the band do not bias
the modal constants) and reported, but they do not enter the plant model: the
upper one (``R_hi s^2``) grows without bound and is no mode, and the lower one
is a feedthrough the bending modes already carry. What the plant model is for,
the loop's margins and the attenuation of each resonance, is set by the modes
in the band; ``tests/vabh_core/signals/test_identify.py`` checks the margins and
attenuations of the identified plant against the true plant's.

Nothing is written when the data cannot support a model: too few whole
periods, a force that is not the multisine given, too little coherence, no
stable mode, or a fit whose median error per line ``|H_fit - H| / |H|`` is above
:data:`MAX_FIT_ERROR`. The lines' spacing bounds what can be resolved: a mode
whose half-power bandwidth ``2 xi f`` is narrower than the spacing falls between
lines; the output names each identified mode that narrow and each resonance of
the measured FRF that no identified mode accounts for (:func:`resolution`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import IdentificationError
from ..params import Config, defaults, with_modal_plant
from ..records.bags import FORCE_TOPIC, BagError, Run, read_run
from ..signals.estimation import h1_h2
from ..signals.excitation import multisine_lines
from ..signals.identify import PERSIST, STABLE, Identification, identify

Array = np.ndarray
MIN_PERIODS = 2  # the noise estimate needs the spread of two periods at least
MAX_REL_ERR = 0.1  # median standard error of a line, relative to |H| (multisine)
MAX_FIT_ERROR = 0.1  # median fit error per line, |H_fit - H| / |H|, of a plant that is written
PEAK_PROMINENCE_DB = 3.0  # a resonance of the measured FRF (as vabh analyze finds them)
MIN_COHERENCE = 0.5  # median coherence in the band (H1)
MIN_LINE_POWER = 0.5  # share of the force's power at the multisine's lines


@dataclass
class FRF:
    f_hz: Array
    H: Array
    method: str
    std: Array  # standard error of H per line
    coherence: Array | None = None
    periods: int = 0
    notes: list[str] = field(default_factory=list)


def _record(run: Run, *, force_topic: str | None, acc_topic: str, delay: int
            ) -> tuple[Array, Array, float, int, int, list[str]]:
    """(force, acceleration, fs, start, end, notes): the samples of the run's first
    configuration with the VABH off (the whole record when it has no states)."""
    notes: list[str] = []
    if acc_topic not in run.signals:
        raise IdentificationError(f"no {acc_topic} signal in the bag "
                                  f"(has: {', '.join(sorted(run.signals)) or 'none'})")
    acc = run.signals[acc_topic]
    if force_topic is None:
        force_topic = FORCE_TOPIC if FORCE_TOPIC in run.signals else "excitation"
    if force_topic not in run.signals:
        raise IdentificationError(f"no {force_topic} signal in the bag "
                                  f"(has: {', '.join(sorted(run.signals))})")
    fs = acc.sample_rate
    a0 = acc.first_sample
    f_sig = run.signals[force_topic]
    n = len(acc.data)
    force = _aligned(f_sig.data, f_sig.first_sample - a0, n)
    if force_topic == "excitation" and "control_force" in run.signals:
        cf = run.signals["control_force"]
        c = _aligned(cf.data, cf.first_sample - a0, n)
        if np.any(np.nan_to_num(c) != 0):  # the force on the structure is their sum
            force = force + np.concatenate([np.zeros(delay), c])[:n]
            notes.append("force on the structure: excitation + control force")
    notes.append(f"force: {force_topic}, acceleration: {acc_topic}")
    start, end = 0, n
    if run.states:
        off = [s for s in run.states if not s.enabled]
        st = off[0] if off else run.states[0]
        if not off:
            notes.append("no configuration with the VABH off: identified in closed loop "
                         "from the total force on the structure")
        later = [s.effective_from_sample for s in run.states
                 if s.effective_from_sample > st.effective_from_sample]
        start = max(0, st.effective_from_sample - a0)
        end = min(n, (min(later) - a0) if later else n)
        notes.append(f"configuration {st.config_id} (VABH {'on' if st.enabled else 'off'}): "
                     f"samples {start + a0} to {end + a0}")
    return force, acc.data, fs, start, end, notes


def _aligned(x: Array, offset: int, n: int) -> Array:
    """``x`` (starting ``offset`` samples after the acceleration) on the acceleration's
    samples, NaN where it has none."""
    out = np.full(n, np.nan)
    lo, hi = max(0, offset), min(n, offset + len(x))
    if hi > lo:
        out[lo:hi] = x[lo - offset: hi - offset]
    return out


def multisine_frf_periods(force: Array, acc: Array, *, n_period: int, lines: Array
                          ) -> FRF:
    """FRF at ``lines`` from whole periods (those with a gap skipped), ratio of the mean
    spectra; standard error from the spread of the periods' ratios."""
    P = len(force) // n_period
    f2 = force[:P * n_period].reshape(P, n_period)
    a2 = acc[:P * n_period].reshape(P, n_period)
    ok = np.isfinite(f2).all(axis=1) & np.isfinite(a2).all(axis=1)
    notes = [f"{int((~ok).sum())} period(s) with a gap skipped"] if (~ok).any() else []
    f2, a2 = f2[ok], a2[ok]
    if len(f2) < MIN_PERIODS:
        raise IdentificationError(
            f"{len(f2)} whole period(s) without a gap after settling ({P} in the record): "
            f"need at least {MIN_PERIODS} (the spread of the periods is the noise estimate)")
    Xall = np.fft.rfft(f2, axis=1)
    X, Y = Xall[:, lines], np.fft.rfft(a2, axis=1)[:, lines]
    share = float(np.sum(np.abs(X) ** 2) / np.sum(np.abs(Xall[:, 1:]) ** 2))
    if share < MIN_LINE_POWER:
        raise IdentificationError(
            f"only {100 * share:.0f} % of the force's power is at the multisine's lines: "
            "the excitation is not the periodic multisine of the params (period_s, f_min_hz, "
            "f_max_hz), or the force is mostly noise; give the run's params, or use method h1")
    spread = float(np.median(np.std(X, axis=0, ddof=1) / np.abs(X.mean(axis=0))))
    if spread > MAX_REL_ERR:
        raise IdentificationError(
            f"the force is not periodic with the multisine's period ({n_period} samples): "
            f"its lines change by {100 * spread:.0f} % from period to period (at most "
            f"{100 * MAX_REL_ERR:g} %); it is not the periodic multisine of the params, or the "
            "force is mostly noise: give the run's params, or use method h1")
    H = Y.mean(axis=0) / X.mean(axis=0)
    Hp = Y / X
    std = np.std(Hp, axis=0, ddof=1) / np.sqrt(len(Hp))
    coh = np.abs(H) ** 2 / (np.abs(H) ** 2 + len(Hp) * std**2)  # per-line analogue
    return FRF(lines.astype(float), H, "multisine", std, coh, len(f2), notes)


def h1_frf(force: Array, acc: Array, *, fs: float, band_hz: tuple[float, float],
           df_hz: float = 0.1) -> FRF:
    """H1 by Welch averaging with lines ``df_hz`` apart or finer (at least 4 averages)."""
    ok = np.isfinite(force) & np.isfinite(acc)
    notes = []
    if not ok.all():  # Welch needs one stretch: the longest without a gap
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
        runs = edges.reshape(-1, 2)
        i = int(np.argmax(runs[:, 1] - runs[:, 0]))
        force, acc = force[runs[i, 0]:runs[i, 1]], acc[runs[i, 0]:runs[i, 1]]
        notes.append(f"gaps: the longest stretch without one is used ({len(force)} samples)")
    nper = 1 << int(np.ceil(np.log2(fs / df_hz)))
    while nper > 256 and len(force) < 2.5 * nper:
        nper //= 2
    if nper > len(force) or len(force) < 2.5 * nper:
        raise IdentificationError(f"{len(force)} samples: too short for an H1 estimate")
    if fs / nper > 2 * df_hz:
        notes.append(f"record too short for {df_hz:g} Hz lines: {fs / nper:.3g} Hz")
    f, H, _H2, coh = h1_h2(force, acc, fs=fs, nperseg=nper)
    n_avg = 2 * len(force) // nper - 1
    sel = (f >= band_hz[0]) & (f <= band_hz[1])
    c = np.clip(coh[sel], 1e-12, 1.0)
    std = np.abs(H[sel]) * np.sqrt((1 - c) / (2 * n_avg * c))
    return FRF(f[sel], H[sel], "h1", std, coh[sel], n_avg, notes)


def estimate_frf(run: Run, cfg: Config, *, method: str = "auto", band_hz: tuple[float, float],
                 force_topic: str | None = None, acc_topic: str = "acceleration",
                 settle_s: float | None = None) -> tuple[FRF, float]:
    """The run's FRF in the band, and its sample rate."""
    # the control force acts one loop delay after it is computed
    delay = run.loop_delay_samples or cfg.block_size
    force, acc, fs, s0, s1, notes = _record(run, force_topic=force_topic, acc_topic=acc_topic,
                                            delay=delay)
    ex = cfg.excitation
    if method == "auto":
        method = "multisine" if ex.kind == "multisine" else "h1"
    if settle_s is None:
        planned = [s for s in (run.schedule or []) if s.get("from_sample") == s0]
        settle_s = float(planned[0]["settle_s"]) if planned else \
            (ex.period_s if method == "multisine" else 0.0)
    start = min(s1, s0 + int(round(settle_s * fs)))
    notes.append(f"settling dropped: {settle_s:g} s")
    if method == "multisine":
        n_period = int(round(ex.period_s * fs))
        lines = multisine_lines(ex)
        lines = lines[(lines / ex.period_s >= band_hz[0]) & (lines / ex.period_s <= band_hz[1])]
        if not len(lines):
            raise IdentificationError(f"no multisine line in {band_hz[0]:g}-{band_hz[1]:g} Hz")
        frf = multisine_frf_periods(force[start:s1], acc[start:s1], n_period=n_period,
                                    lines=lines)
        frf.f_hz = lines / ex.period_s
        rel = float(np.median(frf.std / np.abs(frf.H)))
        if rel > MAX_REL_ERR:
            raise IdentificationError(
                f"too noisy: the median line's standard error is {100 * rel:.0f} % of |H| "
                f"(at most {100 * MAX_REL_ERR:g} %): more periods or more excitation")
    elif method == "h1":
        frf = h1_frf(force[start:s1], acc[start:s1], fs=fs, band_hz=band_hz)
        assert frf.coherence is not None
        coh = float(np.median(frf.coherence))
        if coh < MIN_COHERENCE:
            raise IdentificationError(
                f"too little coherence: median {coh:.2f} in {band_hz[0]:g}-{band_hz[1]:g} Hz "
                f"(at least {MIN_COHERENCE:g}): noise, or a force that does not drive the "
                "acceleration")
    else:
        raise IdentificationError(f"method {method!r}: auto, multisine or h1")
    frf.notes = notes + frf.notes
    return frf, fs


def default_band(cfg: Config, fs: float) -> tuple[float, float]:
    ex = cfg.excitation
    return max(ex.f_min_hz, 1e-9), min(ex.f_max_hz, 0.45 * fs)


def identify_bag(bag: str | Path, cfg: Config | None, *, params_text: str | None = None,
                 out: str | Path | None = None, band_hz: tuple[float, float] | None = None,
                 max_order: int = 60, n_modes: int | None = None, method: str = "auto",
                 hold: str = "auto", force_topic: str | None = None,
                 acc_topic: str = "acceleration", sample_rate_hz: float | None = None,
                 settle_s: float | None = None, run: Run | None = None) -> dict:
    """Identify the plant of a recorded run; write ``out`` (see the module doc).

    ``cfg``, ``params_text``: the params given and their text, which the identified plant
    is written into; None: the run's own, recorded in the bag (a DAQ bag: the defaults).
    A ``cfg`` whose excitation disagrees with the run's is named, and the run's is used
    (:func:`~vabh_core.workflows.analysis.run_config`).
    ``hold``: ``zoh`` (the force is held over each sample: the plant twin, a DAC),
    ``none`` (sampled from a continuous force), ``auto`` (zoh for SignalBlock bags).
    """
    daq = False
    if run is None:
        run, daq = read_any(bag, force_topic=force_topic, acc_topic=acc_topic,
                            sample_rate_hz=sample_rate_hz)
    cfg_notes: list[str] = []
    if daq:  # a DAQ's bag carries no params: without them, its excitation is unknown (h1)
        if cfg is None and method == "auto":
            method = "h1"
            cfg_notes.append("a DAQ bag without params: its excitation unknown, estimated by "
                             "h1 (give the params of the multisine it ran for multisine)")
        cfg = cfg or defaults()
    else:
        from .analysis import run_config

        try:
            cfg, cfg_notes, _ = run_config(run, cfg, method=method, bag=str(bag))
        except BagError as exc:
            raise IdentificationError(str(exc)) from exc
        if params_text is None and run.params is not None:
            params_text = yaml.safe_dump(run.params, sort_keys=False)
    fs = run.signals[acc_topic].sample_rate if acc_topic in run.signals else 0.0
    band = band_hz or default_band(cfg, fs)
    frf, fs = estimate_frf(run, cfg, method=method, band_hz=band, force_topic=force_topic,
                           acc_topic=acc_topic, settle_s=settle_s)
    zoh = {"zoh": True, "none": False, "auto": not daq}[hold]
    ident = identify(frf.f_hz, frf.H, band_hz=band, max_order=max_order, n_modes=n_modes,
                     weight=1.0 / np.maximum(frf.std, 1e-3 * np.abs(frf.H)),
                     zoh_hz=fs if zoh else None)
    result = to_json(ident, frf, bag=str(bag), hold="zoh" if zoh else "none",
                     warnings=run.warnings + cfg_notes)
    result["resolution"] = resolution(frf.f_hz, frf.H, ident)
    check_fit(result)
    if out is not None:
        write(Path(out), result, ident, frf, plant_yaml(ident, params_text, bag=str(bag)))
    return result


def summary(result: dict) -> str:
    """The text report of ``vabh identify``: the FRF it fitted, its notes and bands, each
    mode with its standard errors, the fit error and what the lines cannot resolve.

    Parameters
    ----------
    result : dict
        :func:`identify_bag`'s result.
    """
    r = result
    lines = [f"identify: {r['method']} FRF, {r['lines']} lines in {r['band_hz'][0]:g}-"
             f"{r['band_hz'][1]:g} Hz ({r['periods_or_averages']} periods/averages), hold "
             f"{r['hold']}"]
    lines += [f"  {n}" for n in r["notes"]]
    lines += [f"  band {b['own_hz'][0]:.4g}-{b['own_hz'][1]:.4g} Hz: {b['why']}"
              for b in r["bands"]]
    lines.append("  mode   f (Hz)        xi (%)        A (1/kg)         stable orders")
    lines += [f"  {i + 1:>4}  {m['frequency_hz']:9.3f} ±{m['frequency_std_hz']:<7.2g} "
              f"{100 * m['damping_ratio']:6.3f} ±{100 * m['damping_std']:<6.2g} "
              f"{m['modal_constant_per_kg']:9.5g} ±{m['modal_constant_std']:<7.2g} "
              f"{m['stable_orders']:>4}" for i, m in enumerate(r["modes"])]
    lines.append(f"  fit error per line |H_fit - H| / |H|: median {r['fit_error_median']:.2g} "
                 f"(at most {MAX_FIT_ERROR:g}), max {r['fit_error_max']:.2g}")
    lines += [f"  {n}" for n in r["resolution"]["notes"]]
    return "\n".join(lines)


def check_fit(result: dict) -> None:
    """Refuse a fit whose median error per line exceeds :data:`MAX_FIT_ERROR`."""
    fit = result["fit_error_median"]
    if fit > MAX_FIT_ERROR:
        closed = any("identified in closed loop" in n for n in result["notes"])
        raise IdentificationError(
            f"the fit does not pass: its median error per line |H_fit - H| / |H| is "
            f"{fit:.2g} (at most {MAX_FIT_ERROR:g}) with {len(result['modes'])} mode(s); "
            + ("the run has no configuration with the VABH off: record one; "
               if closed else "")
            + "a narrower band, a higher max_order or no n_modes may fit better; "
            "nothing written")


def resolution(f_hz: Array, H: Array, ident: Identification) -> dict:
    """What the lines' spacing cannot resolve: each identified mode whose half-power
    bandwidth ``2 xi f`` is narrower than the spacing, and each resonance of the measured
    FRF (a peak of :data:`PEAK_PROMINENCE_DB`) that no identified mode accounts for (none
    within two lines or the mode's own bandwidth), with the least damping ratio a mode
    there needs to be resolved, ``df / (2 f)``."""
    import scipy.signal as sig

    df = float(np.median(np.diff(f_hz))) if len(f_hz) > 1 else float("nan")
    narrow = [{"frequency_hz": m.frequency_hz, "bandwidth_hz": 2 * m.damping_ratio
               * m.frequency_hz} for m in ident.modes
              if 2 * m.damping_ratio * m.frequency_hz < df]
    idx, _ = sig.find_peaks(20 * np.log10(np.abs(H)), prominence=PEAK_PROMINENCE_DB)
    f_id = np.array([m.frequency_hz for m in ident.modes])
    reach = np.maximum(2 * df, [2 * m.damping_ratio * m.frequency_hz for m in ident.modes])
    missed = [{"frequency_hz": float(f_hz[i]), "least_damping_ratio": df / (2 * f_hz[i])}
              for i in idx if not np.any(np.abs(f_id - f_hz[i]) <= reach)]
    notes = [f"lines {df:.3g} Hz apart: a mode at f is resolved only when its half-power "
             f"bandwidth 2 xi f is at least {df:.3g} Hz"] if narrow or missed else []
    notes += [f"identified mode at {m['frequency_hz']:.4g} Hz: bandwidth "
              f"{m['bandwidth_hz']:.3g} Hz, narrower than the lines (no line inside its "
              "half-power band): its damping rests on the peak's skirts" for m in narrow]
    notes += [f"resonance near {m['frequency_hz']:.4g} Hz (a peak of the measured FRF) not "
              f"identified: the lines resolve a mode there only with damping >= "
              f"{100 * m['least_damping_ratio']:.2g} %; finer lines (a longer period_s) or a "
              "band around it" for m in missed]
    return {"line_spacing_hz": df, "narrow_modes": narrow, "unidentified_peaks": missed,
            "notes": notes}


def to_json(ident: Identification, frf: FRF, *, bag: str, hold: str, warnings: list[str]
            ) -> dict:
    err = ident.fit_error
    return {
        "bag": bag, "method": frf.method, "hold": hold, "periods_or_averages": frf.periods,
        "band_hz": list(ident.band_hz), "lines": len(frf.f_hz), "notes": frf.notes,
        "warnings": warnings, "order_why": ident.why,
        "bands": [{"fit_hz": list(b.fit_hz), "own_hz": list(b.own_hz), "order": b.order,
                   "why": b.why} for b in ident.bands],
        "criteria": {"stable_relative_change": STABLE, "persist_orders": PERSIST},
        "modes": [asdict(m) for m in ident.modes],
        "residual_lo_per_kg": ident.residual_lo, "residual_hi_per_kg_s2": ident.residual_hi,
        "fit_error_median": float(np.median(err)), "fit_error_max": float(np.max(err)),
        "fit_error_per_line": err.tolist(),
        "f_hz": frf.f_hz.tolist(),
        "stabilization": [{"band_hz": list(b.fit_hz), "order": k,
                           "poles": [asdict(p) for p in d]}
                          for b in ident.bands for k, d in zip(b.orders, b.diagram, strict=True)],
    }


def plant_yaml(ident: Identification, params_text: str | None, *, bag: str) -> str:
    """The params file (``params_text``, or the defaults) with the identified modal plant."""
    doc = with_modal_plant(params_text, [m.frequency_hz for m in ident.modes],
                           [m.damping_ratio for m in ident.modes],
                           [m.modal_constant_per_kg for m in ident.modes])
    orders = ", ".join(f"{b.own_hz[0]:.3g}-{b.own_hz[1]:.3g} Hz: {b.order or '-'}"
                       for b in ident.bands)
    head = (f"# Identified by vabh identify from {bag}: {len(ident.modes)} modes in "
            f"{ident.band_hz[0]:g}-{ident.band_hz[1]:g} Hz, LSCF orders {orders}.\n"
            "# plant.model: modal replaces the FE plant; the beam keys still shape the wedge.\n")
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def write(out: Path, result: dict, ident: Identification, frf: FRF, plant_text: str) -> None:
    from .figures import plt

    out.mkdir(parents=True, exist_ok=True)
    (out / "plant.yaml").write_text(plant_text)
    (out / "identify.json").write_text(json.dumps(result, indent=1))
    rows = ["# Plant identification", "", f"bag: `{result['bag']}`", "",
            f"FRF: {result['method']} ({result['periods_or_averages']} periods/averages), "
            f"{result['lines']} lines in {ident.band_hz[0]:g}-{ident.band_hz[1]:g} Hz, "
            f"hold {result['hold']}", "", f"Model order: {ident.why}.", ""]
    rows += [f"- band {b.own_hz[0]:.4g}-{b.own_hz[1]:.4g} Hz (fitted over "
             f"{b.fit_hz[0]:.4g}-{b.fit_hz[1]:.4g} Hz): {b.why}" for b in ident.bands]
    rows += [""]
    rows += [f"- {n}" for n in result["notes"] + result["warnings"]]
    rows += ["", "| mode | f (Hz) | ± | xi (%) | ± | A (1/kg) | ± | stable orders |",
             "|---|---|---|---|---|---|---|---|"]
    rows += [f"| {i + 1} | {m.frequency_hz:.3f} | {m.frequency_std_hz:.2g} | "
             f"{100 * m.damping_ratio:.3f} | {100 * m.damping_std:.2g} | "
             f"{m.modal_constant_per_kg:.5g} | {m.modal_constant_std:.2g} | {m.stable_orders} |"
             for i, m in enumerate(ident.modes)]
    rows += ["", f"residuals (fitted, not in the plant model): R_lo = {ident.residual_lo:.3g} "
             f"1/kg, R_hi = {ident.residual_hi:.3g} s²/kg", "",
             f"fit error per line |H_fit - H| / |H|: median {result['fit_error_median']:.2g} "
             f"(at most {MAX_FIT_ERROR:g}), max {result['fit_error_max']:.2g}"]
    res = result.get("resolution", {}).get("notes", [])
    rows += (["", "## What the lines cannot resolve", ""] + [f"- {n}" for n in res]) if res \
        else []
    (out / "identify.md").write_text("\n".join(rows) + "\n")

    fig, ax = plt.subplots(figsize=(9, 5))
    pts = np.array([(p.frequency_hz, k, p.stable) for b in ident.bands
                    for k, d in zip(b.orders, b.diagram, strict=True) for p in d
                    if b.own_hz[0] <= p.frequency_hz <= b.own_hz[1]]).reshape(-1, 3)
    st = pts[:, 2] > 0
    ax.plot(pts[~st, 0], pts[~st, 1], "o", ms=3, mfc="none", color="0.6")
    ax.plot(pts[st, 0], pts[st, 1], "+", ms=5, color="C3")
    for b in ident.bands:
        if b.order:
            ax.plot(b.own_hz, [b.order] * 2, color="C2", lw=1.5)
    for m in ident.modes:
        ax.axvline(m.frequency_hz, color="C2", lw=0.4, ls=":")
    ax.plot([], [], color="C2", label="order chosen per band; modes kept (dotted)")
    ax.set_xscale("log")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("model order")
    ax2 = ax.twinx()
    ax2.loglog(frf.f_hz, np.abs(frf.H), lw=0.6, color="C0")
    ax2.set_ylabel("|a / f| (m/s² / N)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("stabilization diagram (+ stable, o not)")
    fig.subplots_adjust(left=0.08, right=0.9, bottom=0.1, top=0.93)  # tight_layout: 2 s here
    fig.savefig(out / "stabilization.png", dpi=120)
    plt.close(fig)

    n_ax = 3 if frf.coherence is not None else 2
    fig, axs = plt.subplots(n_ax, 1, sharex=True, figsize=(8, 7))
    axs[0].semilogy(frf.f_hz, np.abs(frf.H), lw=0.8, label="measured")
    axs[0].semilogy(ident.f_hz, np.abs(ident.H_fit), "--", lw=0.8, label="identified model")
    axs[0].set_ylabel("|a / f| (m/s² / N)")
    axs[0].legend(fontsize=8)
    axs[1].plot(frf.f_hz, np.degrees(np.angle(frf.H)), lw=0.6)
    axs[1].plot(ident.f_hz, np.degrees(np.angle(ident.H_fit)), "--", lw=0.6)
    axs[1].set_ylabel("phase (deg)")
    if frf.coherence is not None:
        axs[2].plot(frf.f_hz, frf.coherence, lw=0.6)
        axs[2].set_ylabel("coherence")
        axs[2].set_ylim(0, 1.05)
    axs[-1].set_xlabel("frequency (Hz)")
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.08, top=0.97, hspace=0.12)
    fig.savefig(out / "frf_fit.png", dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------- reading
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"


def read_any(bag: str | Path, *, force_topic: str | None, acc_topic: str,
             sample_rate_hz: float | None) -> tuple[Run, bool]:
    """A vabh run (SignalBlock topics), or a user's DAQ bag of Float64MultiArray topics
    (``sample_rate_hz`` required); the flag says which."""
    topics = _topics(Path(bag))
    if topics.get(acc_topic) == FLOAT64_MULTI_ARRAY:
        if not force_topic or not sample_rate_hz:
            raise IdentificationError(f"{acc_topic} is a {FLOAT64_MULTI_ARRAY}: give the "
                                      "force topic and the sample rate (it carries neither "
                                      "the sample index nor the rate)")
        return read_daq(Path(bag), (force_topic, acc_topic), sample_rate_hz), True
    req = tuple(t for t in (acc_topic, force_topic) if t)
    only = (*req,) if force_topic else (acc_topic, FORCE_TOPIC, "excitation", "control_force")
    if not force_topic and topics.get(FORCE_TOPIC):
        only = (acc_topic, FORCE_TOPIC)
    try:
        return read_run(bag, require=req, only=only), False
    except BagError as exc:
        raise IdentificationError(str(exc)) from exc


def _topics(path: Path) -> dict[str, str]:
    from rosbags.rosbag2 import Reader

    try:
        with Reader(path) as r:
            return {c.topic: c.msgtype for c in r.connections}
    except Exception:  # noqa: BLE001 - not openable: read_run says why
        return {}


def read_daq(path: Path, topics: tuple[str, str], fs: float) -> Run:
    """Float64MultiArray topics as signals: samples one after the other; a message that
    arrives later than its samples allow (by its log time) marks a gap of the missing
    samples (NaN)."""
    from rosbags.rosbag2 import Reader

    from ..records.bags import Signal, typestore

    ts = typestore()
    parts: dict[str, list[tuple[int, Array]]] = {t: [] for t in topics}
    with Reader(path) as r:
        conns = [c for c in r.connections if c.topic in topics]
        for c, t_ns, raw in r.messages(conns):
            m: Any = ts.deserialize_cdr(raw, c.msgtype)
            parts[c.topic].append((int(t_ns), np.asarray(m.data, float)))
    signals, warnings = {}, []
    for t, msgs in parts.items():
        if not msgs:
            raise IdentificationError(f"{path}: no {t} messages")
        t0 = msgs[0][0]
        out, pos, gaps = [], 0, []
        for t_ns, d in msgs:
            due = int(round((t_ns - t0) * 1e-9 * fs))  # sample index its arrival allows
            if due - pos > 2 * len(d):  # later than two messages' worth: samples missing
                miss = due - pos
                gaps.append((pos, pos + miss))
                out.append(np.full(miss, np.nan))
                pos += miss
            out.append(d)
            pos += len(d)
        signals[t] = Signal(0, np.concatenate(out), fs, len(msgs), gaps)
        if gaps:
            warnings.append(f"{t}: {len(gaps)} gap(s) by the messages' times")
    return Run(signals, [], warnings)
