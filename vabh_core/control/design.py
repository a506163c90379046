"""One VABH design: plant, controller, discrete loop, margins, predicted attenuation.

This is what ``vabh design`` prints and what the controller nodes synthesize
on a parameter change. :func:`check` is the one judgement of a configuration
(synthesis, stability, margins against their bounds, verdict): both controllers and
``vabh simulate`` take it through :func:`vabh_core.control.configuration.configure`,
which raises a refused set's reason; :func:`design` reports a refused set instead, adds the
attenuation and the largest stable delay to the same verdict, and raises
:class:`~vabh_core.errors.UnstableLoopError` (with the design it could make
as ``.design``: its margins and largest stable delay) when the loop with its
delay is unstable.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import asdict, dataclass

import numpy as np

from .. import __version__
from ..errors import ParamsError, UnstableLoopError
from ..model.indicators import f_cut
from ..model.structures import PlantModal, experimental_plant
from ..params import Config
from ..text import duration, samples
from .controller import DiscreteVabh, synthesize
from .loop import (
    GM_NEAR_DB,
    PM_NEAR_DEG,
    Bounds,
    DiscretePlant,
    Margins,
    Verdict,
    discretize_plant,
    max_pole_magnitude,
    max_stable_delay,
    verdict,
)

Array = np.ndarray
DELAY_SWEEP_S = np.linspace(0.0, 1e-3, 41)  # the delay figure: 0 (one sample) to 1 ms
DELAY_LIMIT = 1000  # samples: the largest-stable-delay search stops here (10 ms at 100 kHz)


@dataclass(frozen=True)
class ModeAttenuation:
    mode: int
    frequency_hz: float
    attenuation_db: float


@dataclass(frozen=True)
class Design:
    cfg: Config
    plant: PlantModal
    plant_d: DiscretePlant
    controller: DiscreteVabh
    delay_samples: int
    max_pole_magnitude: float
    margins: Margins
    attenuation: list[ModeAttenuation]
    max_stable_delay_samples: int | None = None  # None: not searched
    delay_limit_samples: int = DELAY_LIMIT
    verdict: Verdict | None = None  # None only for a Design made by hand

    @property
    def max_stable_delay_s(self) -> float | None:
        """Largest loop delay at which this VABH keeps the loop stable (bisection)."""
        k = self.max_stable_delay_samples
        return None if k is None else k / self.cfg.sample_rate_hz

    @property
    def cut_on_hz(self) -> float:
        a = self.cfg.controller.abh
        return f_cut(self.cfg.beam.thickness_m, a.length_m, a.youngs_modulus_pa, a.density_kg_m3)


def resonance_bands(f_modes: Array) -> list[tuple[float, float]]:
    """Band around each resonance: geometric midpoints to its neighbours."""
    edges = np.sqrt(f_modes[1:] * f_modes[:-1])
    lo = np.concatenate([[f_modes[0] / 1.5], edges])
    hi = np.concatenate([edges, [f_modes[-1] * 1.1]])
    return list(zip(lo, hi, strict=True))


def attenuation(plant_d: DiscretePlant, plant: PlantModal, ctrl: DiscreteVabh, delay: int, *,
                f_max_hz: float = 500.0, n_grid: int = 4000) -> list[ModeAttenuation]:
    """Peak reduction ``20 log10(max|P| / max|T|)`` in a band around each plant resonance.

    Peaks are the plant's natural frequencies up to ``f_max_hz``; a band runs
    between the geometric midpoints to the neighbouring resonances, so a peak
    that the controller shifts is still compared with its own.
    """
    bands = _Bands(plant_d, plant, ctrl, f_max_hz=f_max_hz, n_grid=n_grid)
    return [ModeAttenuation(k + 1, float(f), a)
            for k, (f, a) in enumerate(zip(bands.f_modes, bands.reductions(delay), strict=True))]


class _Bands:
    """``P`` and ``Q`` on the band around each resonance, once: they do not depend on
    the loop delay, so :func:`attenuation` at many delays costs one product each."""

    def __init__(self, plant_d: DiscretePlant, plant: PlantModal, ctrl: DiscreteVabh, *,
                 f_max_hz: float, n_grid: int) -> None:
        self.fs = plant_d.sample_rate_hz
        self.f_modes = plant.frequency_hz[plant.frequency_hz <= f_max_hz]
        self.grids = [np.geomspace(lo, hi, n_grid) for lo, hi in resonance_bands(self.f_modes)]
        self.PQ = [(plant_d.freqresp(f), ctrl.freqresp(f)) for f in self.grids]

    def reductions(self, delay: int) -> list[float]:
        """``20 log10(max|P| / max|T|)`` per band, ``T = P / (1 + z^-d P Q)``."""
        out = []
        for f, (P, Q) in zip(self.grids, self.PQ, strict=True):
            T = P / (1 + np.exp(-2j * np.pi * f * delay / self.fs) * P * Q)
            out.append(float(20 * np.log10(np.abs(P).max() / np.abs(T).max())))
        return out


def delay_samples_of(cfg: Config, delay_s: float | None) -> int:
    """The loop delay in samples: ``delay_s`` rounded (at least one), else one block."""
    if delay_s is None:
        return cfg.block_size
    if not math.isfinite(delay_s) or delay_s < 0:
        raise ParamsError(f"delay_s: {delay_s!r} must be a finite delay >= 0",
                          about="delay_s")
    k = max(1, int(round(delay_s * cfg.sample_rate_hz)))
    if k > DELAY_LIMIT:
        raise ParamsError(f"delay_s: {delay_s!r} is beyond the {DELAY_LIMIT} samples "
                          f"({DELAY_LIMIT / cfg.sample_rate_hz:g} s) vabh evaluates",
                          about="delay_s")
    return k


def bounds_of(cfg: Config) -> Bounds:
    """The margin bounds of ``cfg``'s ``vabh_controller`` section (``min_gain_margin_db``,
    ``min_delay_margin_s``), which both controllers take."""
    return Bounds.of(cfg.raw.get("vabh_controller", {}))


def check(cfg: Config, plant_d: DiscretePlant, *, delay_samples: int | None = None,
          bounds: Bounds | None = None, controller: DiscreteVabh | None = None
          ) -> tuple[DiscreteVabh, Verdict]:
    """Synthesis, stability, margins against their bounds: the VABH of ``cfg`` and its
    verdict at ``delay_samples`` (default one block) against ``bounds`` (default
    :func:`bounds_of`). Raises only what cannot be synthesized (ParamsError, DesignError);
    a refusal is the verdict's (``verdict.raise_if_refused()``).

    Examples
    --------
    >>> from vabh_core import params
    >>> from vabh_core.control.loop import discretize_plant
    >>> from vabh_core.model.structures import experimental_plant
    >>> cfg = params.defaults().with_controller(**{"abh.length_m": 2.0})
    >>> pd = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    >>> check(cfg, pd)[1].violated
    ('gain_margin', 'delay_margin')
    """
    q = synthesize(cfg) if controller is None else controller
    delay = cfg.block_size if delay_samples is None else delay_samples
    return q, verdict(plant_d, q, delay, bounds_of(cfg) if bounds is None else bounds)


def design(cfg: Config, *, plant: PlantModal | None = None,
           plant_d: DiscretePlant | None = None, delay_samples: int | None = None,
           delay_search: bool = True, controller: DiscreteVabh | None = None,
           bounds: Bounds | None = None) -> Design:
    """Synthesize and check the VABH of ``cfg`` (plant models may be passed in to reuse).

    ``delay_samples``: the loop delay (default: one block, as the bench runs it).
    ``delay_search``: also find the largest stable delay (:func:`max_stable_delay`).
    ``controller``: the already synthesized VABH of ``cfg``, to reuse.
    ``bounds``: the margins the verdict holds it to (default :func:`bounds_of`); a stable
    design below them is returned with its refusal in ``verdict``, an unstable one raised.

    Examples
    --------
    >>> from vabh_core import params
    >>> d = design(params.defaults())
    >>> d.controller.order, d.delay_samples
    (42, 20)
    """
    plant = experimental_plant(cfg) if plant is None else plant
    plant_d = discretize_plant(plant, cfg.sample_rate_hz) if plant_d is None else plant_d
    ctrl, v = check(cfg, plant_d, delay_samples=delay_samples, bounds=bounds,
                    controller=controller)
    delay = v.delay_samples
    att = attenuation(plant_d, plant, ctrl, delay) if v.stable else []
    k_max = max_stable_delay(plant_d, ctrl, start=delay, limit=DELAY_LIMIT) \
        if delay_search or not v.stable else None  # unstable: always said
    d = Design(cfg, plant, plant_d, ctrl, delay, v.max_pole_magnitude, v.margins, att, k_max,
               verdict=v)
    if not v.stable:
        exc = v.error()
        assert isinstance(exc, UnstableLoopError)
        exc.design = d  # what a report can still show: its margins, largest stable delay
        raise exc
    return d


def delay_sweep(d: Design, delays_s: Array, *, f_max_hz: float = 500.0,
                n_grid: int = 4000) -> list[dict]:
    """Attenuation per plant resonance of ``d``'s VABH at each loop delay (None: unstable),
    on the bands and grids of :func:`attenuation`."""
    fs = d.cfg.sample_rate_hz
    bands = _Bands(d.plant_d, d.plant, d.controller, f_max_hz=f_max_hz, n_grid=n_grid)
    out = []
    for t in delays_s:
        k = max(1, int(round(t * fs)))
        stable = max_pole_magnitude(d.plant_d, d.controller, k) < 1.0
        out.append({"delay_s": k / fs, "stable": stable,
                    "attenuation_db": bands.reductions(k) if stable else None})
    return out


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def to_json(d: Design) -> dict:
    """The ``vabh design --json`` object."""
    c = d.cfg
    return {
        "cut_on_hz": d.cut_on_hz,
        "plant": {"modes": [{"frequency_hz": float(f), "damping_ratio": float(z)}
                            for f, z in zip(d.plant.frequency_hz, d.plant.xi, strict=True)
                            if f <= 2000.0]},
        "controller": {
            "order": d.controller.order,
            "stable": d.verdict.stable if d.verdict else True,
            "sample_rate_hz": c.sample_rate_hz,
            "loop_delay_s": d.delay_samples / c.sample_rate_hz,
            "max_stable_delay_s": d.max_stable_delay_s,
            "max_stable_delay_capped": d.max_stable_delay_samples == d.delay_limit_samples,
            "max_pole_magnitude": d.max_pole_magnitude,
            "gain_margin_db": _num(d.margins.gain_margin_db),
            "phase_margin_deg": _num(d.margins.phase_margin_deg),
            "delay_margin_s": _num(d.margins.delay_margin_s),
            "gain_margin_hz": _num(d.margins.gain_margin_hz),
            "phase_margin_hz": _num(d.margins.phase_margin_hz),
            "delay_margin_hz": _num(d.margins.delay_margin_hz),
            "gain_crossings": [{"margin_db": g, "frequency_hz": f}
                               for g, f in d.margins.gain_crossings],
            "phase_crossings": [{"margin_deg": p, "frequency_hz": f}
                                for p, f in d.margins.phase_crossings],
            "wedge_mass_kg": _wedge_mass_kg(d),
        },
        "verdict": d.verdict.to_json() if d.verdict else None,
        "attenuation": [asdict(a) for a in d.attenuation],
        "plant_damping": d.plant.damping.rows(f_max_hz=500.0) if d.plant.damping else [],
    }


def controller_doc(q: DiscreteVabh, parameters: dict) -> dict:
    """Sample rate, sections, direct term and parameters of a discrete VABH (JSON-ready)."""
    return {
        "format": "vabh-controller/1",
        "generator": f"vabh {__version__}",
        "generated": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "sample_rate_hz": q.sample_rate_hz,
        "input": "acceleration (m/s^2)", "output": "control force on the structure -y (N)",
        "structure": "y = d x + sum_k (b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) x",
        "direct": q.d,
        "sections": [{"b1": float(b1), "b2": float(b2), "a1": float(a1), "a2": float(a2)}
                     for b1, b2, a1, a2 in zip(q.b1, q.b2, q.a1, q.a2, strict=True)],
        "parameters": parameters,
    }


def controller_parameters(cfg: Config) -> dict:
    """The controller's parameters with the loop's sample rate and block size."""
    return {**cfg.raw["vabh_controller"], "loop.sample_rate_hz": cfg.sample_rate_hz,
            "loop.block_size": cfg.block_size}


def controller_file(d: Design) -> dict:
    """The ``controller.json`` written by ``vabh design --out``."""
    return controller_doc(d.controller, controller_parameters(d.cfg))


def summary(d: Design) -> str:
    """Human-readable design report."""
    c, m = d.cfg, d.margins
    a = c.controller.abh
    lines = [
        "VABH design",
        f"  wedge        L_ABH = {a.length_m:g} m, m = {a.exponent:g}, x0 = {a.x0_m:g} m, "
        f"E = {a.youngs_modulus_pa:.3g} Pa, rho = {a.density_kg_m3:g} kg/m^3, "
        f"xi = {a.damping_ratio:g}",
        f"  cut-on       f_cut = {d.cut_on_hz:.2f} Hz",
        f"  controller   N_CB = {c.controller.n_cb}, order {d.controller.order} "
        f"({d.controller.n_sections} sections), f_LP = {c.controller.f_lp_hz:g} Hz, "
        f"static gain {d.controller.dc_gain():.6g} kg (wedge mass "
        f"{_wedge_mass_kg(d):.6g} kg)",
        f"  loop         fs = {c.sample_rate_hz:g} Hz, delay "
        f"{samples(d.delay_samples, c.sample_rate_hz)}, {_stability_text(d)}",
        *margin_lines(m),
        *verdict_lines(d.verdict),
    ]
    if not d.attenuation:
        lines.append("  predicted attenuation: none (the closed loop is unstable)")
    else:
        lines += ["  predicted attenuation of the plant resonances at a loop delay of "
                  f"{samples(d.delay_samples, c.sample_rate_hz)}:",
                  "    mode  f (Hz)   attenuation (dB)"]
    lines += [f"    {x.mode:>4}  {x.frequency_hz:7.2f}  {x.attenuation_db:8.2f}"
              for x in d.attenuation]
    if d.plant.damping is not None:
        lines += ["  plant damping (identified, matched by frequency):",
                  "    mode  FE f (Hz)  identified f (Hz)  xi (%)  source"]
        for r in d.plant.damping.rows(f_max_hz=500.0):
            f_id = r["identified_frequency_hz"]
            lines.append(f"    {r['mode']:>4}  {r['fe_frequency_hz']:9.2f}  "
                         f"{'-' if f_id is None else format(f_id, '.1f'):>17}  "
                         f"{100 * r['damping_ratio']:6.2f}  {r['source']}")
        lines.append(f"    modes above 500 Hz: xi = {100 * c.plant.modal_damping_rest:g} % "
                     "unless identified")
    return "\n".join(lines)


def _stability_text(d: Design) -> str:
    stable = d.verdict is None or d.verdict.stable
    head = f"{'stable' if stable else 'UNSTABLE'} (max |z| = {d.max_pole_magnitude:.8f})"
    if not stable and d.max_stable_delay_samples is None:
        return f"{head}; unstable at any delay, even one sample"
    return head + _max_delay_text(d)


def verdict_lines(v: Verdict | None) -> list[str]:
    """The verdict the controllers would give, against their bounds."""
    if v is None:
        return []
    head = f"  verdict      {'accepted' if v.accepted else 'refused'} by the controllers' " \
        f"bounds ({v.bounds.text()})"
    return [head] + [f"    refused: {r}" for r in v.reasons]


def _max_delay_text(d: Design) -> str:
    k = d.max_stable_delay_samples
    if k is None:
        return ""
    more = " or more" if k == d.delay_limit_samples else ""
    return f"; stable up to {samples(k, d.cfg.sample_rate_hz)}{more}"


def margin_lines(m: Margins) -> list[str]:
    """The margins with the frequency of their crossing, and every near-critical crossing."""
    at = lambda hz: "" if hz is None else f" at {hz:.4g} Hz"  # noqa: E731
    gm = "inf (no crossing of the negative real axis inside the unit circle)" \
        if m.gain_margin_db is None else f"{m.gain_margin_db:.3g} dB{at(m.gain_margin_hz)}"
    pm = "inf (|L| never 1)" if m.phase_margin_deg is None \
        else f"{m.phase_margin_deg:.3g} deg{at(m.phase_margin_hz)}"
    dm = "inf" if m.delay_margin_s is None \
        else f"{duration(m.delay_margin_s)}{at(m.delay_margin_hz)}"
    lines = [f"  margins      gain {gm}, phase {pm}, delay {dm}"]
    if len(m.gain_crossings) > 1:
        lines.append(f"    gain crossings within {GM_NEAR_DB:g} dB: " + ", ".join(
            f"{g:.3g} dB at {f:.4g} Hz" for g, f in m.gain_crossings))
    if len(m.phase_crossings) > 1:
        lines.append(f"    phase crossings within {PM_NEAR_DEG:g} deg: " + ", ".join(
            f"{p:.3g} deg at {f:.4g} Hz" for p, f in m.phase_crossings))
    return lines


def _wedge_mass_kg(d: Design) -> float:
    c = d.controller.continuous
    assert c is not None  # a synthesized controller keeps its continuous model
    return float(c.cb.mass)
