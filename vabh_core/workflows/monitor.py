"""Online FRF and attenuation of a running loop, one period at a time
(the computation behind ``vabh_monitor`` and ``vabh watch``).

Blocks of excitation and acceleration arrive in order, of any size, possibly
with gaps; configurations arrive as controller states with the first sample
they apply to. Each configuration's settling (``settle_s``) is dropped, then
whole periods from there are estimated one at a time: the windows
:func:`vabh_core.workflows.analysis.analyze_bag` takes, so that a configuration's
estimate after all its periods is the analysis of the recorded bag.

- multisine: each period's DFT of excitation and acceleration at the lines;
  the configuration's FRF is the ratio of the mean spectra over its periods
  (:func:`vabh_core.signals.estimation.multisine_frf`);
- other excitation: each window of ``update_s`` gives Welch's auto and cross
  spectra; the FRF is H1 over the configuration's windows, with coherence.

The baseline is the first configuration with the VABH off that has a whole
period (or a given FRF: a model's, a bag's), and each baseline resonance's
attenuation is computed as the analysis does (:func:`band_attenuation`).

A period is skipped, and said so, when it holds a gap (in either signal),
a sample that is not finite, or an excitation that is not the periodic
multisine (power off its lines, or lines that changed from the previous
period); a period cut by a configuration change is never used, and a state
that arrives after a period it cuts was estimated takes that period back
(``retract``): an estimate never mixes two configurations.

Nothing here speaks ROS: :class:`OnlineFRF` is fed plain arrays and returns
:class:`Event` records, which the node publishes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..control.design import resonance_bands
from ..errors import ParamsError
from ..params import ExcitationParams
from ..signals.estimation import cross_spectra
from ..signals.excitation import multisine_lines
from .analysis import (
    DEFAULT_SETTLE_S,
    aligned_signals,
    band_attenuation,
    find_resonances,
)

Array = np.ndarray
MIN_LINE_POWER = 0.9  # share of the excitation's power at the multisine's lines
MAX_LINE_CHANGE = 0.01  # median relative change of the lines from the previous period
SIGNALS = ("excitation", "acceleration")
H1_WINDOWS = 10  # h1's sliding window by default: the last this many update windows


@dataclass(frozen=True)
class State:
    """What the monitor uses of a controller state (``ControllerState``)."""

    config_id: int
    enabled: bool
    parameters: dict
    effective_from_sample: int

    @classmethod
    def from_msg(cls, m: Any) -> State:
        try:
            params = json.loads(m.parameters) if m.parameters else {}
        except ValueError:
            params = {}
        return cls(int(m.config_id), bool(m.enabled), params, int(m.effective_from_sample))


class Ring:
    """The last ``capacity`` samples of one signal by absolute sample index, with the
    gaps and duplicates of what arrived. One writer (:meth:`add`)."""

    def __init__(self, capacity: int) -> None:
        self.buf = np.zeros(capacity)
        self.cap = capacity
        self.start: int | None = None  # first sample ever received
        self.end: int | None = None    # one past the last
        self.gaps: list[tuple[int, int]] = []  # [lo, hi) never received
        self.duplicates = 0
        self.missing = 0

    def add(self, first: int, data: Array) -> str | None:
        """Append a block; returns a note on a gap or a duplicate, else None."""
        note = None
        if self.end is None:
            self.start = self.end = first
        if first < self.end:  # a repeat (or overlap): keep what is new, if anything
            data = data[self.end - first:]
            if not len(data):
                self.duplicates += 1
                return f"block at sample {first} again: dropped"
            first = self.end
        if first > self.end:
            self.gaps.append((self.end, first))
            self.missing += first - self.end
            note = f"samples {self.end}..{first - 1} missing"
        n = len(data)
        if n > self.cap:
            data, first = data[-self.cap:], first + n - self.cap
            n = self.cap
        i = first % self.cap
        k = min(n, self.cap - i)
        self.buf[i:i + k] = data[:k]
        self.buf[:n - k] = data[k:]
        self.end = first + n
        lo = self.end - self.cap
        self.gaps = [g for g in self.gaps if g[1] > lo]
        return note

    def gap_in(self, lo: int, hi: int) -> tuple[int, int] | None:
        """The first gap overlapping [lo, hi), or the part before the first sample."""
        if self.start is None or lo < self.start:
            return (lo, min(hi, self.start if self.start is not None else hi))
        return next(((max(a, lo), min(b, hi)) for a, b in self.gaps if a < hi and b > lo), None)

    def get(self, lo: int, hi: int) -> Array | None:
        """A copy of samples [lo, hi), or None when they are not all held."""
        if self.end is None or hi > self.end or lo < self.end - self.cap:
            return None
        idx = np.arange(lo, hi) % self.cap
        return self.buf[idx]


@dataclass
class Period:
    lo: int
    hi: int
    a: Array  # multisine: X at the lines; h1: S_xx
    b: Array  # multisine: Y at the lines; h1: S_yy
    c: Array | None = None  # h1: S_xy


@dataclass
class Estimate:
    """One configuration's FRF over its periods so far."""

    state: State
    method: str
    periods: int
    first_sample: int
    end_sample: int
    f_hz: Array
    H: Array
    rel_err: Array       # relative standard error per line (NaN under 2 periods)
    coherence: Array
    baseline_H: Array | None = None
    predicted: Array | None = None


@dataclass
class Event:
    """What happened in one step: ``estimate`` (a period added), ``skip`` (a period not
    used), ``retract`` (periods taken back), ``note`` (a gap or duplicate seen)."""

    kind: str
    config_id: int | None
    text: str
    estimate: Estimate | None = None
    attenuation: list[dict] = field(default_factory=list)


@dataclass
class _Record:
    state: State
    periods: list[Period] = field(default_factory=list)
    last_attenuation: list[dict] | None = None


class OnlineFRF:
    """The monitor's estimator (see the module doc).

    Parameters
    ----------
    sample_rate_hz : float
    excitation : ExcitationParams
        The run's excitation: a multisine gives the period and the lines.
    method : {"auto", "multisine", "h1"}
        ``auto``: multisine when the excitation is one.
    settle_s : float
        Dropped at the start of each configuration.
    update_s : float
        h1: the length of one window (an estimate each window).
    nperseg : int
        h1: Welch's segment.
    average_periods : int
        Average the last this many periods of a configuration (0: all of them for a
        multisine, the last :data:`H1_WINDOWS` windows for h1).
    hold_s : float
        A period is estimated once this much more signal has arrived after it, so
        that a configuration change announced a little later than the samples it
        applies to is known first (a later one still retracts).
    f_max_hz : float
        Resonances are looked for up to here.
    capacity_s : float
        Signal held (0: enough for the settling, two periods and the hold).

    Examples
    --------
    >>> from vabh_core.params import defaults
    >>> cfg = defaults()
    >>> mon = OnlineFRF(sample_rate_hz=cfg.sample_rate_hz, excitation=cfg.excitation)
    >>> mon.n_period == int(cfg.excitation.period_s * cfg.sample_rate_hz)
    True
    """

    def __init__(self, *, sample_rate_hz: float, excitation: ExcitationParams,
                 method: str = "auto", settle_s: float = DEFAULT_SETTLE_S,
                 update_s: float = 1.0, nperseg: int = 4096, average_periods: int = 0,
                 hold_s: float = 0.05, f_max_hz: float = 500.0,
                 capacity_s: float = 0.0) -> None:
        fs = sample_rate_hz
        if method == "auto":
            method = "multisine" if excitation.kind == "multisine" else "h1"
        if method not in ("multisine", "h1"):
            raise ParamsError(f"method {method!r}: auto, multisine or h1")
        if method == "multisine" and excitation.kind != "multisine":
            raise ParamsError("method multisine needs excitation kind multisine "
                              f"(it is {excitation.kind!r}): use h1")
        self.fs, self.method, self.f_max_hz = fs, method, f_max_hz
        self.settle = int(round(settle_s * fs))
        self.hold = int(round(hold_s * fs))
        # h1 slides over its last windows (the record keeps growing); a multisine's
        # periods all estimate the same steady state: all of them by default
        self.average = average_periods or (H1_WINDOWS if method == "h1" else 0)
        if method == "multisine":
            self.n_period = int(round(excitation.period_s * fs))
            self.lines = multisine_lines(excitation)
            self.f_hz: Array = self.lines / excitation.period_s
        else:
            self.n_period = int(round(update_s * fs))
            self.nperseg = min(nperseg, self.n_period)
            f = np.fft.rfftfreq(self.nperseg, 1 / fs)
            self.band = (f > 0) & (f <= 2 * f_max_hz)
            self.f_hz = f[self.band]
        if self.n_period < 2:
            raise ParamsError("a period (or update window) of fewer than 2 samples")
        cap = int(round(capacity_s * fs)) or (self.settle + 2 * self.n_period + self.hold
                                              + int(fs))
        self.rings = {s: Ring(cap) for s in SIGNALS}
        self.states: list[State] = []
        self.records: dict[int, _Record] = {}
        self.cursor: int | None = None
        self.prev_x: Array | None = None  # the previous period's excitation lines
        self.baseline_id: int | None = None
        self.fixed_baseline: Array | None = None  # a given baseline FRF on f_hz
        self.fixed_baseline_name = ""
        self.open_loop: Array | None = None       # the model's plant on f_hz
        self.predictions: dict[int, Array] = {}   # the model's closed loop per config
        self.skipped = 0
        self.skip_reasons: dict[str, int] = {}

    # ------------------------------------------------------------------ input
    def add_block(self, signal: str, first_sample: int, data: Array) -> Event | None:
        note = self.rings[signal].add(int(first_sample), np.asarray(data, dtype=float))
        return None if note is None else Event("note", None, f"{signal}: {note}")

    def add_state(self, st: State) -> list[Event]:
        """A configuration (a repeat of a known one is ignored: a status change)."""
        if any(s.config_id == st.config_id for s in self.states):
            return []
        self.states.append(st)
        self.states.sort(key=lambda s: (s.effective_from_sample, s.config_id))
        self.records.setdefault(st.config_id, _Record(st))
        events = []
        e = st.effective_from_sample
        for rec in self.records.values():
            if rec.state.config_id == st.config_id:
                continue
            cut = [p for p in rec.periods if p.hi > e and rec.state.effective_from_sample < e]
            if cut:
                rec.periods = [p for p in rec.periods if p.hi <= e]
                events.append(Event("retract", rec.state.config_id,
                                    f"config {rec.state.config_id}: {len(cut)} period(s) "
                                    f"taken back: config {st.config_id} applies from sample "
                                    f"{e}, inside them"))
                if self.baseline_id == rec.state.config_id and not rec.periods:
                    self.baseline_id = None
        if self.cursor is not None and self.cursor > e:
            self.cursor = e  # re-estimate from the change (what the ring still holds)
        return events

    def set_baseline(self, H: Array, name: str) -> None:
        """A given baseline FRF on :attr:`f_hz` (a model's, a bag's)."""
        if len(H) != len(self.f_hz):
            raise ParamsError(f"baseline {name}: {len(H)} lines, the run has {len(self.f_hz)}")
        self.fixed_baseline, self.fixed_baseline_name = np.asarray(H), name

    # ------------------------------------------------------------------ estimation
    def step(self, *, flush: bool = False) -> list[Event]:
        """Estimate every whole period now available (``flush``: without the hold)."""
        events: list[Event] = []
        ends = [r.end for r in self.rings.values()]
        if not self.states or any(e is None for e in ends):
            return events
        avail = min(e for e in ends if e is not None)
        hold = 0 if flush else self.hold
        if self.cursor is None:
            self.cursor = self.states[0].effective_from_sample
        while True:
            i = self._config_at(self.cursor)
            if i is None:  # before the first state: jump to it
                self.cursor = self.states[0].effective_from_sample
                continue
            st = self.states[i]
            nxt = self.states[i + 1].effective_from_sample if i + 1 < len(self.states) \
                else math.inf
            lo = max(self.cursor, st.effective_from_sample + self.settle)
            hi = lo + self.n_period
            if hi > nxt:  # cut by the next configuration: never used
                self.cursor = int(nxt)
                continue
            if hi + hold > avail:
                self.cursor = lo
                break
            self.cursor = hi
            events.append(self._period(st, lo, hi))
        return events

    def _config_at(self, sample: int) -> int | None:
        idx = None
        for i, s in enumerate(self.states):
            if s.effective_from_sample <= sample:
                idx = i
        return idx

    def _skip(self, st: State, lo: int, hi: int, reason: str) -> Event:
        self.skipped += 1
        key = reason.split(":")[0]
        self.skip_reasons[key] = self.skip_reasons.get(key, 0) + 1
        return Event("skip", st.config_id, f"config {st.config_id}: period {lo}..{hi - 1} "
                     f"skipped: {reason}")

    def _period(self, st: State, lo: int, hi: int) -> Event:
        for name, ring in self.rings.items():
            g = ring.gap_in(lo, hi)
            if g is not None:
                return self._skip(st, lo, hi, f"gap: {name} samples {g[0]}..{g[1] - 1} "
                                  "not received")
        x, y = self.rings["excitation"].get(lo, hi), self.rings["acceleration"].get(lo, hi)
        if x is None or y is None:
            return self._skip(st, lo, hi, "behind: the samples left the monitor's buffer "
                              "before it got to them")
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            return self._skip(st, lo, hi, "not finite: a sample is NaN or infinite")
        if self.method == "multisine":
            X = np.fft.rfft(x)
            share = float(np.sum(np.abs(X[self.lines]) ** 2) / max(np.sum(np.abs(X[1:]) ** 2),
                                                                    1e-300))
            Xl, prev = X[self.lines], self.prev_x
            # the lines referred to sample 0: equal for any window of a periodic signal
            self.prev_x = Xl * np.exp(-2j * np.pi * self.lines * (lo % self.n_period)
                                      / self.n_period)
            if share < MIN_LINE_POWER:
                return self._skip(st, lo, hi, f"not periodic: {100 * share:.0f} % of the "
                                  "excitation's power at the multisine's lines (the params' "
                                  "period_s, f_min_hz, f_max_hz?)")
            if prev is not None:
                change = float(np.median(np.abs(self.prev_x - prev) / np.abs(prev)))
                if change > MAX_LINE_CHANGE:
                    return self._skip(st, lo, hi, f"not periodic: the excitation's lines "
                                      f"changed by {100 * change:.1f} % from the previous "
                                      "period")
            p = Period(lo, hi, Xl, np.fft.rfft(y)[self.lines])
        else:
            _f, sxx, syy, sxy = cross_spectra(x, y, fs=self.fs, nperseg=self.nperseg)
            p = Period(lo, hi, sxx[self.band], syy[self.band], sxy[self.band])
        rec = self.records[st.config_id]
        rec.periods.append(p)
        if self.baseline_id is None and self.fixed_baseline is None and not st.enabled:
            self.baseline_id = st.config_id
        est = self.estimate(st.config_id)
        assert est is not None
        att = self.attenuation(est)
        if att:
            rec.last_attenuation = att
        return Event("estimate", st.config_id,
                     f"config {st.config_id}: {est.periods} period(s)", est, att)

    def estimate(self, config_id: int) -> Estimate | None:
        """The configuration's FRF over its (last ``average_periods``) periods."""
        rec = self.records.get(config_id)
        if rec is None or not rec.periods:
            return None
        ps = rec.periods[-self.average:] if self.average else rec.periods
        H, rel, coh = self._frf(ps)
        base = self.baseline()
        return Estimate(rec.state, self.method, len(ps), ps[0].lo, ps[-1].hi, self.f_hz, H,
                        rel, coh, base[0] if base else None, self.predictions.get(config_id))

    def _frf(self, ps: list[Period]) -> tuple[Array, Array, Array]:
        """(H, relative standard error, coherence) of periods ``ps``: the ratio of the
        mean spectra and the periods' spread (multisine), or H1 (h1)."""
        n = len(ps)
        A, B = np.array([p.a for p in ps]), np.array([p.b for p in ps])
        nan = np.full(A.shape[1], np.nan)
        if self.method == "h1":
            sxx, syy = A.sum(axis=0), B.sum(axis=0)
            sxy = np.array([p.c for p in ps]).sum(axis=0)
            with np.errstate(divide="ignore", invalid="ignore"):
                return sxy / sxx, nan, np.abs(sxy) ** 2 / (sxx * syy)
        Y = B.mean(axis=0)
        H = Y / A.mean(axis=0)
        if n < 2:
            return H, nan, np.ones(len(H))
        rel = np.std(B, axis=0, ddof=1) / np.sqrt(n) / np.abs(Y)
        std = np.std(B / A, axis=0, ddof=1) / np.sqrt(n)
        return H, rel, np.abs(H) ** 2 / (np.abs(H) ** 2 + n * std**2)

    def baseline(self) -> tuple[Array, Array | None, str] | None:
        """(FRF, relative error or None, what it is) of the baseline, if there is one."""
        if self.fixed_baseline is not None:
            return self.fixed_baseline, None, self.fixed_baseline_name
        rec = self.records.get(self.baseline_id) if self.baseline_id is not None else None
        if rec is None or not rec.periods:
            return None
        ps = rec.periods[-self.average:] if self.average else rec.periods
        H, rel, _ = self._frf(ps)
        return H, rel, f"config {self.baseline_id}"

    def resonances(self) -> Array:
        """The baseline's resonances (Hz), none before there is a baseline."""
        base = self.baseline()
        if base is None:
            return np.zeros(0)
        return find_resonances(self.f_hz, base[0], f_max_hz=self.f_max_hz)

    def attenuation(self, est: Estimate) -> list[dict]:
        """Each baseline resonance's attenuation by ``est``'s configuration, with the
        model's prediction (when given) and the change from the previous configuration."""
        base = self.baseline()
        if base is None:
            return []
        peaks = find_resonances(self.f_hz, base[0], f_max_hz=self.f_max_hz)
        if not len(peaks):
            return []
        if self.baseline_id == est.state.config_id:
            rows = [{"mode": k + 1, "frequency_hz": float(f), "attenuation_db": 0.0,
                     "predicted_db": 0.0} for k, f in enumerate(peaks)]
        else:
            rows = band_attenuation(self.f_hz, resonance_bands(peaks), peaks, base[0], est.H,
                                    P=self.open_loop, T=est.predicted, base_rel=base[1],
                                    rel=est.rel_err if est.periods > 1 else None)
        prev = self._previous(est.state, len(peaks))
        for r in rows:
            r["change_db"] = math.nan
            if prev is not None:
                k = int(r["mode"]) - 1
                if k < len(prev):
                    r["change_db"] = r["attenuation_db"] - prev[k]["attenuation_db"]
        return rows

    def _previous(self, st: State, n_modes: int) -> list[dict] | None:
        """The last attenuation of the configuration before ``st`` that has one; the
        baseline's (``n_modes`` resonances), all zero."""
        i = next(k for k, s in enumerate(self.states) if s.config_id == st.config_id)
        for s in reversed(self.states[:i]):
            rec = self.records[s.config_id]
            if s.config_id == self.baseline_id and rec.periods:
                return [{"attenuation_db": 0.0}] * n_modes
            if rec.periods and rec.last_attenuation:
                return rec.last_attenuation
        return None

    def summary(self) -> dict:
        """Every configuration's last estimate and attenuation, and what was skipped."""
        out: dict[str, Any] = {"method": self.method, "settle_samples": self.settle,
                               "period_samples": self.n_period, "skipped_periods": self.skipped,
                               "skip_reasons": self.skip_reasons,
                               "gaps": {s: r.missing for s, r in self.rings.items()},
                               "duplicates": {s: r.duplicates for s, r in self.rings.items()},
                               "baseline": (self.baseline() or (None, None, None))[2],
                               "resonances_hz": [float(f) for f in self.resonances()],
                               "configs": []}
        for s in self.states:
            est = self.estimate(s.config_id)
            item: dict[str, Any] = {"config": s.config_id, "enabled": s.enabled,
                                    "effective_from_sample": s.effective_from_sample,
                                    "parameters": s.parameters,
                                    "periods": est.periods if est else 0}
            if est is not None:
                item["first_sample"], item["end_sample"] = est.first_sample, est.end_sample
                item["attenuation"] = self.attenuation(est)
            out["configs"].append(item)
        return out


def compare_with_analysis(monitor: dict, analysis: dict) -> dict:
    """The largest difference (dB) of a monitor's attenuations from a bag's analysis,
    over the configurations both estimated from the same periods against the same baseline.

    ``monitor`` is :meth:`OnlineFRF.summary` (or the node's ``monitor.json``),
    ``analysis`` :func:`~vabh_core.workflows.analysis.analyze_bag`'s result. An
    attenuation is relative to the baseline's FRF, so a configuration is compared only
    where its own periods (count and first sample) are the same in both, and the
    baseline is the same: the same configuration over the same periods, or the model in
    both. A monitor that skipped a period (a gap, a sample that came too late) then
    legitimately has other figures; each configuration the analysis has figures for and
    that is not compared is named with the reason (``not_compared``).

    Returns
    -------
    dict
        ``max_difference_from_analysis_db`` (None when nothing compares),
        ``compared_values`` and ``not_compared`` (config id: why).
    """
    by_id = {c["config"]: c for c in monitor.get("configs", [])}

    def differs(seg: dict) -> str | None:
        c = by_id.get(seg["config"])
        if c is None or not c.get("periods"):
            return "the monitor has no whole period of it (skip_reasons say why)"
        if (c["periods"], c.get("first_sample")) != (seg["periods"], seg["start_sample"]):
            return (f"the monitor used {c['periods']} period(s) from sample "
                    f"{c.get('first_sample')}, the analysis {seg['periods']} from "
                    f"{seg['start_sample']}")
        return None

    segs = analysis.get("segments", [])
    theirs = monitor.get("baseline")
    base = next((s for s in segs if not s["enabled"] and s["periods"]), None)
    if analysis.get("baseline") == "run" and base is not None:
        base_why = differs(base) or (None if theirs == f"config {base['config']}" else
                                     f"the monitor's baseline is {theirs}")
        base_why = base_why and f"baseline (config {base['config']}): {base_why}"
    else:
        base_why = None if theirs == analysis.get("baseline") else (
            f"the analysis's baseline is {analysis.get('baseline')}, the monitor's {theirs}")
    diffs: list[float] = []
    why: dict[int, str] = {}
    for seg in segs:
        mine = seg["attenuation"]
        if not mine:
            continue  # nothing to compare with
        rows = by_id.get(seg["config"], {}).get("attenuation") or []
        reason = differs(seg) or base_why
        if reason is None and not (len(rows) == len(mine) and np.allclose(
                [r["frequency_hz"] for r in rows], [r["frequency_hz"] for r in mine],
                rtol=1e-9, atol=0.0)):
            reason = (f"the monitor's {len(rows)} resonance(s) are not the analysis's "
                      f"{len(mine)}")
        if reason:
            why[seg["config"]] = reason
            continue
        diffs += [abs(a["attenuation_db"] - b["attenuation_db"])
                  for a, b in zip(mine, rows, strict=True)]
    return {"max_difference_from_analysis_db": max(diffs) if diffs else None,
            "compared_values": len(diffs), "not_compared": why}


def baseline_from_bag(bag: str, cfg: Any, mon: OnlineFRF) -> Array:
    """The FRF of a recorded run's first configuration with the VABH off, on ``mon``'s
    lines (the same multisine), its settling dropped as ``mon`` drops it."""
    from ..records.bags import read_run
    from ..signals.estimation import multisine_frf
    from .analysis import segments

    if mon.method != "multisine":
        raise ParamsError("a baseline from a bag needs the multisine method")
    run = read_run(bag, only=SIGNALS)
    rate = run.signals["acceleration"].sample_rate
    if abs(rate - mon.fs) > 1e-9 * mon.fs:
        raise ParamsError(f"baseline {bag}: recorded at {rate:g} Hz, the run is at "
                          f"{mon.fs:g} Hz")
    e, a = aligned_signals(run)
    for state, s0, s1 in segments(run, n_total=len(a)):
        if state.enabled:
            continue
        H, periods = multisine_frf(e[s0 + mon.settle:s1], a[s0 + mon.settle:s1],
                                   n_period=mon.n_period, lines=mon.lines)
        if periods and np.isfinite(H).all():
            return H
    raise ParamsError(f"baseline {bag}: no configuration with the VABH off holds a whole "
                      "period without a gap after settling")

