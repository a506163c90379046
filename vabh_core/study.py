"""Parametric studies of Section 5.2: sweep one controller parameter, predict the
closed-loop FRF and the attenuation of each plant resonance for every value."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from .design import design
from .errors import VabhError
from .loop import closed_loop_response, discretize_plant
from .params import Config
from .structures import experimental_plant

PAPER_VALUES: dict[str, list[float]] = {
    "n_cb": [5, 10, 20],
    "abh.damping_ratio": [0.005, 0.05, 0.5],
    "abh.length_m": [0.01, 1.0, 2.0],
    "abh.youngs_modulus_pa": [2.1e9, 210e9, 21e12],
}


def run(cfg: Config, param: str, values: list[float] | None, out: Path | None, *,
        progress: bool = True) -> dict:
    """Sweep ``param`` over ``values`` (default: the paper's three); figure in ``out``."""
    values = PAPER_VALUES.get(param) if values is None else values
    if values is None:
        raise VabhError(f"no default values for {param!r}; pass --values")
    plant = experimental_plant(cfg)
    plant_d = discretize_plant(plant, cfg.sample_rate_hz)
    f = np.linspace(1.0, 500.0, 4000)
    rows, curves = [], []
    for v in tqdm(values, desc=f"study {param}", disable=not progress, leave=False):
        v = int(v) if param == "n_cb" else v
        entry: dict = {"value": v}
        try:
            d = design(cfg.with_controller(**{param: v}), plant=plant, plant_d=plant_d)
            entry.update(stable=True, attenuation=[a.__dict__ for a in d.attenuation],
                         delay_margin_s=d.margins.delay_margin_s, cut_on_hz=d.cut_on_hz)
            curves.append((v, np.abs(closed_loop_response(plant_d, d.controller,
                                                          d.delay_samples, f))))
        except VabhError as exc:  # unstable or impossible: reported, not fatal
            entry.update(stable=False, reason=str(exc))
        rows.append(entry)
    result = {"param": param, "values": rows}
    if out is not None:
        _figure(out, param, f, np.abs(plant_d.freqresp(f)), curves)
        result["figure"] = str(Path(out) / f"study_{param}.png")
    return result


def _figure(out: Path, param: str, f: np.ndarray, P: np.ndarray, curves: list) -> None:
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
    fig.savefig(Path(out) / f"study_{param}.png", dpi=120)
    plt.close(fig)


def summary(result: dict) -> str:
    lines = [f"study of {result['param']}"]
    for e in result["values"]:
        if not e["stable"]:
            lines.append(f"  {e['value']:>10g}: refused: {e['reason']}")
            continue
        att = ", ".join(f"{a['attenuation_db']:.1f}" for a in e["attenuation"])
        lines.append(f"  {e['value']:>10g}: attenuation per mode (dB) {att}")
    return "\n".join(lines)
