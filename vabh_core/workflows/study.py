"""Parametric studies of Section 5.2: sweep one controller parameter, predict the
closed-loop FRF and the attenuation of each plant resonance for every value, at
a chosen loop delay, with the largest loop delay each case stays stable at.

Length rule. A wedge as short as its truncation has no tip: when the study
sweeps ``abh.length_m`` and the params give the truncation in metres, the
truncation is held as a fraction of the length (``abh.truncation_fraction =
x0 / L_ABH`` of the params), which holds the tip thickness ``h0 (x0 /
L_ABH)^m`` (0.6 µm for the paper's wedge) and the shape of the profile. The
paper's 10 mm case is then a 10 mm wedge truncated at 0.1 mm.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..control.controller import synthesize
from ..control.design import DELAY_LIMIT, bounds_of, delay_samples_of, design
from ..control.loop import Bounds, closed_loop_response, discretize_plant, max_stable_delay
from ..errors import UnstableLoopError, VabhError
from ..model.indicators import f_cut
from ..model.structures import experimental_plant
from ..params import CONTROLLER_SPECS, Config, ParamsError

PAPER_VALUES: dict[str, list[float]] = {
    "n_cb": [5, 10, 20],
    "abh.damping_ratio": [0.005, 0.05, 0.5],
    "abh.length_m": [0.01, 1.0, 2.0],
    "abh.youngs_modulus_pa": [2.1e9, 210e9, 21e12],
}


def length_rule(cfg: Config) -> tuple[Config, str | None]:
    """``cfg`` with the truncation held as a fraction of the length (module doc)."""
    a = cfg.controller.abh
    if a.truncation_fraction > 0:
        return cfg, f"x0 / L_ABH = {a.truncation_fraction:g} (abh.truncation_fraction)"
    frac = a.truncation_m / a.length_m
    h_tip = cfg.beam.thickness_m * frac ** a.exponent
    return (cfg.with_controller(**{"abh.truncation_fraction": frac}),
            f"x0 / L_ABH held at {frac:g} (tip thickness {h_tip * 1e6:.3g} µm)")


def _case(shared: tuple, v: float) -> tuple[dict, Any]:
    """One value of the study: its entry, and its closed-loop FRF (None if refused)."""
    base, param, plant, plant_d, delay, f, bounds = shared
    fs = plant_d.sample_rate_hz
    entry: dict = {"value": v}
    curve = None
    try:
        c = base.with_controller(**{param: v})
        a = c.controller.abh
        entry["cut_on_hz"] = f_cut(c.beam.thickness_m, a.length_m, a.youngs_modulus_pa,
                                   a.density_kg_m3)
        q = synthesize(c)
        k_max = max_stable_delay(plant_d, q, start=delay, limit=DELAY_LIMIT)
        entry["max_stable_delay_s"] = None if k_max is None else k_max / fs
        entry["max_stable_delay_capped"] = k_max == DELAY_LIMIT
        d = design(c, plant=plant, plant_d=plant_d, delay_samples=delay,
                   delay_search=False, controller=q, bounds=bounds)
        assert d.verdict is not None
        entry.update(stable=True, attenuation=[x.__dict__ for x in d.attenuation],
                     delay_margin_s=d.margins.delay_margin_s,
                     gain_margin_db=d.margins.gain_margin_db,
                     accepted=d.verdict.accepted, refused=list(d.verdict.reasons))
        curve = np.abs(closed_loop_response(plant_d, d.controller, d.delay_samples, f))
    except UnstableLoopError as exc:  # unstable at this delay: why, and up to what delay
        entry.update(stable=False, reason=exc.reason, accepted=False, refused=[exc.reason])
    except VabhError as exc:  # an impossible case: reported, not fatal
        entry.update(stable=False, reason=str(exc), accepted=False, refused=[str(exc)])
    return entry, curve


def run(cfg: Config, param: str, values: list[float] | None, out: Path | None, *,
        progress: bool = True, delay_s: float | None = None, executor: Any = None,
        bounds: Bounds | None = None) -> dict:
    """Sweep ``param`` over ``values`` (default: the paper's three); figure in ``out``.

    Each case has the controllers' verdict at the study's delay (``accepted``, and what
    ``refused`` it) against ``bounds`` (default: the params', :func:`bounds_of`).

    ``delay_s``: the loop delay of the study (default: the params' one block).
    Every case reports ``max_stable_delay_s``, also a case refused at ``delay_s``.
    ``executor``: where the cases run (:mod:`vabh_core.workflows.cluster`; default: in-process
    over the cores).
    """
    from .cluster import Local

    spec = CONTROLLER_SPECS.get(param)
    if spec is None or isinstance(spec.default, bool | str):
        known = ", ".join(k for k, v in CONTROLLER_SPECS.items()
                          if not isinstance(v.default, bool | str))
        raise ParamsError(f"param {param!r}: not a numeric controller parameter "
                          f"(one of {known})", about="param")
    values = PAPER_VALUES.get(param) if values is None else values
    if values is None:
        raise VabhError(f"no default values for {param!r}; give the values to study")
    values = [spec.check(param, v) for v in values]  # refused as a params file refuses it
    plant = experimental_plant(cfg)
    plant_d = discretize_plant(plant, cfg.sample_rate_hz)
    fs = cfg.sample_rate_hz
    delay = delay_samples_of(cfg, delay_s)
    base, rule = length_rule(cfg) if param == "abh.length_m" else (cfg, None)
    f = np.linspace(1.0, 500.0, 4000)
    bounds = bounds_of(cfg) if bounds is None else bounds
    ex = executor or Local()
    try:
        cases = ex.map(_case, values, shared=(base, param, plant, plant_d, delay, f, bounds),
                       desc=f"study {param}", progress=progress)
    finally:
        if executor is None:
            ex.close()
    rows = [e for e, _ in cases]
    curves = [(e["value"], c) for e, c in cases if c is not None]
    result = {"param": param, "delay_s": delay / fs, "values": rows,
              "bounds": {"min_gain_margin_db": bounds.min_gain_margin_db,
                         "min_delay_margin_s": bounds.min_delay_margin_s,
                         "text": bounds.text()}}
    if rule:
        result["rule"] = rule
    if out is not None:
        name = f"study_{param}_{round(delay / fs * 1e6)}us"
        _figure(out, name, param, f, np.abs(plant_d.freqresp(f)), curves)
        result["figure"] = str(Path(out) / f"{name}.png")
    return result


def _figure(out: Path, name: str, param: str, f: np.ndarray, P: np.ndarray,
            curves: list) -> None:
    from .figures import plt

    Path(out).mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(f, P, color="k", lw=1, label="plant")
    for v, T in curves:
        ax.semilogy(f, T, lw=0.9, label=f"{param} = {v:g}")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|a / f| (m/s² / N)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(out) / f"{name}.png", dpi=120)
    plt.close(fig)


def _us(t: float | None) -> str:
    return "unstable at any delay" if t is None else f"{t * 1e6:.0f} µs"


def summary(result: dict) -> str:
    lines = [f"study of {result['param']} at a loop delay of {result['delay_s'] * 1e6:.0f} µs"
             + (f"; {result['rule']}" if result.get("rule") else "")]
    if "bounds" in result:
        lines.append(f"  verdict against the controllers' bounds: {result['bounds']['text']}")
    for e in result["values"]:
        head = f"  {e['value']:>10g}:"
        cut = f" f_cut {e['cut_on_hz']:.3g} Hz," if "cut_on_hz" in e else ""
        up_to = (f" stable up to {_us(e['max_stable_delay_s'])}"
                 + (" or more" if e.get("max_stable_delay_capped") else "")
                 if "max_stable_delay_s" in e else "")
        if not e["stable"]:
            lines.append(f"{head}{cut} refused: {e['reason']};{up_to}")
            continue
        verdict = "accepted" if e.get("accepted", True) else \
            "refused: " + "; ".join(e.get("refused", []))
        lines.append(f"{head}{cut}{up_to}; {verdict}")
        lines.append("      attenuation " + ", ".join(
            f"{a['attenuation_db']:.1f} dB at {a['frequency_hz']:.1f} Hz"
            for a in e["attenuation"]))
    return "\n".join(lines)
