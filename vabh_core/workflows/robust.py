"""``vabh robust``: a fixed VABH over the plant's uncertainty.

N plants are drawn around the params' plant: each mode's natural frequency, damping
ratio and modal constant scaled by ``1 + u``, ``u`` uniform in ``±spread`` (relative,
:class:`Spread`), independently per mode and sample, and the loop delay uniform over
a range of samples. The controller is the params', fixed. For every sample: stable or
not at its delay (eigenvalues of the closed loop), gain / phase / delay margins, and
the attenuation of each of the nominal plant's resonances (below 500 Hz), followed to
where the sample moved it.

The draws are made at once from ``numpy.random.default_rng(seed)`` in the caller, so
the samples, and the results, do not depend on how many workers evaluate them. The
evaluation reuses what does not change: the controller's response on the margin
grid and on the attenuation grid is computed once (:class:`Evaluator`).

Bounds: the spreads are uniform, so a draw is never outside them; a spread that could
make a damping ratio or a modal constant non-positive, or push a frequency past
Nyquist, is refused with its name.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.stats import binomtest

from ..control.controller import DiscreteVabh, synthesize
from ..control.design import bounds_of, check, resonance_bands
from ..control.loop import Bounds, discretize_plant, judge, margin_grid, margins, max_pole_magnitude
from ..errors import ParamsError
from ..model.structures import PlantModal, experimental_plant
from ..params import SHARED, Config, with_modal_plant

Array = np.ndarray
F_ATT_MAX_HZ = 500.0  # the resonances whose attenuation is reported (as vabh design)
N_ATT_GRID = 16000  # attenuation grid, 0.5-600 Hz log-spaced: 0.035 Hz at 79 Hz, a twelfth
#                    of its half-power bandwidth (the peak within 0.03 dB)


@dataclass(frozen=True)
class Spread:
    """Relative half-widths of the uniform perturbations (one for every mode, or one per
    mode: :func:`spread_from_identify`), and the delay range (samples)."""

    frequency: float | tuple[float, ...] = 0.02
    damping: float | tuple[float, ...] = 0.30
    modal_constant: float | tuple[float, ...] = 0.05
    delay_samples: tuple[int, int] = (0, 0)  # (0, 0): the loop's one block ± 25 %
    source: str = "options"

    def check(self, plant: PlantModal, fs: float) -> None:
        """Refuse, naming it, a spread that leaves the physical range."""
        m = len(plant.omega)
        for opt, name, v in (("frequency", "frequency", self.frequency),
                             ("damping", "damping ratio", self.damping),
                             ("constant", "modal constant", self.modal_constant)):
            a = np.broadcast_to(np.asarray(v, float), (m,)) if np.ndim(v) == 0 or \
                len(np.atleast_1d(v)) == m else None
            if a is None:
                raise ParamsError(f"{opt} spread: {len(np.atleast_1d(v))} values for {m} "
                                  "plant modes")
            if not (np.all(np.isfinite(a)) and np.all(a >= 0) and np.all(a < 1)):
                raise ParamsError(f"{opt} spread: {np.max(a)!r} must be in [0, 1): a "
                                  f"spread of 1 or more makes a {name} zero or negative")
        f_hi = plant.frequency_hz * (1 + np.broadcast_to(np.asarray(self.frequency), (m,)))
        cross = (plant.frequency_hz < fs / 2) & (f_hi >= fs / 2)
        if cross.any():
            k = int(np.argmax(cross))
            raise ParamsError(f"frequency spread: moves the mode at "
                              f"{plant.frequency_hz[k]:.6g} Hz to {f_hi[k]:.6g} Hz, past "
                              f"Nyquist ({fs / 2:g} Hz)")
        xi_hi = plant.xi * (1 + np.broadcast_to(np.asarray(self.damping), (m,)))
        if np.any(xi_hi >= 1):
            raise ParamsError("damping spread: makes a damping ratio reach 1 (critical)")
        lo, hi = self.delay_samples
        if lo < 0 or hi < lo:
            raise ParamsError(f"delay samples {lo}:{hi}: need 1 <= LO <= HI")


@dataclass
class Samples:
    """The drawn plants: per sample and mode, the scale of f, xi and A; per sample, the
    delay (samples)."""

    f_scale: Array
    xi_scale: Array
    a_scale: Array
    delay: Array

    def __len__(self) -> int:
        return len(self.delay)

    def plant(self, nominal: PlantModal, i: int) -> PlantModal:
        return PlantModal(nominal.omega * self.f_scale[i], nominal.xi * self.xi_scale[i],
                          nominal.b * np.sqrt(self.a_scale[i]))


#: an identified mode's values are drawn uniform within this many of its standard errors
IDENTIFY_SIGMAS = 3.0
#: ... but never beyond this relative spread: a mode known no better than that (a weak
#: one at the band's edge) is drawn within ±90 % and the report says so
IDENTIFY_CAP = 0.9


def spread_from_identify(path: str | Path, plant: PlantModal, *,
                         delay_samples: tuple[int, int] = (0, 0)) -> Spread:
    """Per-mode spreads from ``vabh identify``'s ``identify.json``: each mode's frequency,
    damping ratio and modal constant within ±3 of their standard errors (the scatter over
    the stable orders, and the fit's for the constant). The params' plant must be the one
    identified there (its ``plant.yaml``), mode for mode."""
    doc = json.loads(Path(path).read_text())
    modes = doc["modes"]
    f_id = np.array([m["frequency_hz"] for m in modes])
    if len(f_id) != len(plant.omega) or not np.allclose(f_id, plant.frequency_hz,
                                                        rtol=1e-9):
        raise ParamsError(f"identified model {path}: its {len(f_id)} modes are not the params' "
                          f"plant ({len(plant.omega)} modes): give its plant.yaml as the params")
    k, cap = IDENTIFY_SIGMAS, IDENTIFY_CAP
    rel = lambda key, val: tuple(min(cap, k * m[key] / m[val]) for m in modes)  # noqa: E731
    sp = (rel("frequency_std_hz", "frequency_hz"), rel("damping_std", "damping_ratio"),
          rel("modal_constant_std", "modal_constant_per_kg"))
    capped = sum(v == cap for t in sp for v in t)
    note = f"; {capped} capped at ±{100 * cap:g} %" if capped else ""
    return Spread(*sp, delay_samples, f"{path} (±{k:g} standard errors{note})")


def delay_range(spread: Spread, block: int) -> tuple[int, int]:
    """The spread's delay range, or the loop's delay ± 25 % (at least one sample)."""
    if spread.delay_samples != (0, 0):
        return spread.delay_samples
    return max(1, int(round(0.75 * block))), max(1, int(round(1.25 * block)))


def draw(nominal: PlantModal, spread: Spread, n: int, *, seed: int, block: int) -> Samples:
    """N seeded samples (the same on any machine, for any number of workers)."""
    rng = np.random.default_rng(seed)
    m = len(nominal.omega)
    u = lambda s: 1 + np.asarray(s, float) * rng.uniform(-1.0, 1.0, (n, m))  # noqa: E731
    f, x, a = u(spread.frequency), u(spread.damping), u(spread.modal_constant)
    lo, hi = delay_range(spread, block)
    return Samples(f, x, a, rng.integers(lo, hi + 1, n))


class Evaluator:
    """One sample's stability, margins and attenuations; the controller's responses on
    the margin and attenuation grids are computed once, here."""

    def __init__(self, ctrl: DiscreteVabh, nominal: PlantModal, fs: float,
                 bounds: Bounds | None = None) -> None:
        self.ctrl, self.nominal, self.fs = ctrl, nominal, fs
        self.bounds = Bounds() if bounds is None else bounds
        self.grid = margin_grid(fs)
        self.Q_grid = ctrl.freqresp(self.grid)
        self.z_grid = np.exp(2j * np.pi * self.grid / fs)[:, None]
        self.att_f = np.geomspace(0.5, 1.2 * F_ATT_MAX_HZ, N_ATT_GRID)
        self.Q_att = ctrl.freqresp(self.att_f)
        self.z_att = np.exp(2j * np.pi * self.att_f / fs)[:, None]
        self.n_res = int(np.sum(nominal.frequency_hz <= F_ATT_MAX_HZ))

    def __call__(self, samples: Samples, i: int) -> dict[str, Any]:
        plant = samples.plant(self.nominal, i)
        pd = discretize_plant(plant, self.fs)
        d = int(samples.delay[i])
        r = max_pole_magnitude(pd, self.ctrl, d)
        P = pole_residue_response(pd, plant, self.z_grid)
        m = margins(pd, self.ctrl, d, P_on_grid=P, Q_on_grid=self.Q_grid)
        v = judge(r, m, self.bounds, d, self.fs)  # the controllers' verdict on this sample
        out: dict[str, Any] = {"sample": i, "delay_samples": d, "max_pole_magnitude": r,
               "stable": r < 1.0,
               "gain_margin_db": m.gain_margin_db, "phase_margin_deg": m.phase_margin_deg,
               "delay_margin_s": m.delay_margin_s, "attenuation_db": None,
               "accepted": v.accepted, "violated": list(v.violated)}
        if r < 1.0:
            out["attenuation_db"] = self._attenuation(pd, plant, d)
        return out

    def _attenuation(self, pd: Any, plant: PlantModal, delay: int) -> list[float]:
        f = self.att_f
        P = pole_residue_response(pd, plant, self.z_att)
        T = P / (1 + np.exp(-2j * np.pi * f * delay / self.fs) * P * self.Q_att)
        # the k-th resonance of the sample, in frequency order (a large spread may swap two)
        f_modes = np.sort(plant.frequency_hz)[: self.n_res]
        out = []
        for lo, hi in resonance_bands(f_modes):
            s = (f >= lo) & (f <= hi)
            out.append(float(20 * np.log10(np.abs(P[s]).max() / np.abs(T[s]).max()))
                       if s.any() else float("nan"))
        return out


def pole_residue_response(pd: Any, plant: PlantModal, z: Array) -> Array:
    """``pd.freqresp`` at ``z`` (a column of points on the unit circle), each mode as
    ``n1 (z - r) / ((z - p)(z - conj p))`` with its discrete pole ``p = exp(s dt)``:
    4x faster, and within 3e-10 of it (the subtraction ``z - p`` near ``z = 1`` is what
    bounds both)."""
    a, b = pd.A[:, 0, 0], pd.A[:, 0, 1]
    c, d = pd.A[:, 1, 0], pd.A[:, 1, 1]
    B0, B1, C0, C1 = pd.B[:, 0], pd.B[:, 1], pd.C[:, 0], pd.C[:, 1]
    n1 = C0 * B0 + C1 * B1
    n0 = -d * C0 * B0 + b * C0 * B1 + c * C1 * B0 - a * C1 * B1
    w, xi = plant.omega, plant.xi
    p = np.exp((-xi * w + 1j * w * np.sqrt(1 - xi**2)) / pd.sample_rate_hz)
    return pd.D + np.sum(n1 * (z + n0 / n1) / ((z - p) * (z - p.conj())), axis=1)


def evaluate_chunk(job: tuple[Evaluator, Samples, list[int]]) -> list[dict[str, Any]]:
    """A chunk of samples, one BLAS thread (the same numbers whoever runs it)."""
    from threadpoolctl import threadpool_limits

    ev, samples, idx = job
    with threadpool_limits(1):
        return [ev(samples, i) for i in idx]


@dataclass
class RobustResult:
    n: int
    seed: int
    spread: Spread
    delay_range: tuple[int, int]
    rows: list[dict[str, Any]]
    nominal: dict[str, Any] = field(default_factory=dict)
    bounds: Bounds = field(default_factory=Bounds)

    @property
    def unstable(self) -> int:
        return sum(not r["stable"] for r in self.rows)


def run(cfg: Config, *, n: int = 1000, seed: int = 0, spread: Spread = Spread(),
        executor: Any = None, chunk: int = 25, progress: bool = True,
        bounds: Bounds | None = None) -> RobustResult:
    """Evaluate ``n`` plant samples around ``cfg``'s with its controller (see module doc).

    ``executor``: :mod:`vabh_core.workflows.cluster`'s (default: in-process pool over the cores).
    ``bounds``: each sample's verdict is the controllers' against these margins (default:
    the params', :func:`~vabh_core.control.design.bounds_of`). The result's spread records the
    delay range drawn from, given or the default (the same draws, the same record).
    """
    from .cluster import local

    nominal = experimental_plant(cfg)
    fs = cfg.sample_rate_hz
    spread.check(nominal, fs)
    spread = replace(spread, delay_samples=delay_range(spread, cfg.block_size))
    bounds = bounds_of(cfg) if bounds is None else bounds
    ctrl = synthesize(cfg)
    samples = draw(nominal, spread, n, seed=seed, block=cfg.block_size)
    ev = Evaluator(ctrl, nominal, fs, bounds)
    jobs = [(ev, samples, list(range(i, min(n, i + chunk)))) for i in range(0, n, chunk)]
    ex = executor or local()
    try:
        rows = [r for part in ex.map(evaluate_chunk, jobs, desc="plant samples",
                                     unit_scale=chunk, progress=progress) for r in part]
    finally:
        if executor is None:
            ex.close()
    nom = Samples(np.ones((1, len(nominal.omega))), np.ones((1, len(nominal.omega))),
                  np.ones((1, len(nominal.omega))), np.array([cfg.block_size]))
    nom_row = evaluate_chunk((ev, nom, [0]))[0]
    # the nominal plant's verdict is vabh design's, computed the same way
    nom_row["refused"] = list(check(cfg, discretize_plant(nominal, fs), controller=ctrl,
                                    bounds=bounds)[1].reasons)
    return RobustResult(n, seed, spread, spread.delay_samples, rows, nom_row, bounds)


# ----------------------------------------------------------------------------- report
def _q(values: list[float], qs: tuple[float, ...] = (0.05, 0.5, 0.95)) -> dict[str, float]:
    v = np.array([x for x in values if x is not None], float)
    return {f"q{int(100 * q):02d}": float(np.quantile(v, q)) for q in qs} if len(v) else {}


def to_json(res: RobustResult) -> dict[str, Any]:
    """Probability of instability with its 95 % Clopper-Pearson interval, quantiles of each
    margin (over the stable samples) and of each resonance's attenuation, the worst sample,
    and how many samples the controllers would refuse (unstable or below the bounds): the
    figures of ``robust.json`` and of :func:`summary`."""
    k, n = res.unstable, res.n
    ci = binomtest(k, n).proportion_ci(0.95, method="exact")
    stable = [r for r in res.rows if r["stable"]]
    worst = max(res.rows, key=lambda r: r["max_pole_magnitude"]) if k else \
        min(stable, key=lambda r: math.inf if r["gain_margin_db"] is None else r["gain_margin_db"])
    att = np.array([r["attenuation_db"] for r in stable], float) if stable else np.zeros((0, 0))
    refused = sum(not r.get("accepted", r["stable"]) for r in res.rows)
    return {
        "samples": n, "seed": res.seed, "spread": asdict(res.spread),
        "delay_range_samples": list(res.delay_range), "unstable": k,
        "probability_unstable": k / n,
        "probability_unstable_ci95": [float(ci.low), float(ci.high)],
        "margins": {m: _q([r[m] for r in stable]) for m in ("gain_margin_db",
                                                            "phase_margin_deg",
                                                            "delay_margin_s")},
        "attenuation_db": [{"mode": j + 1, **_q(list(att[:, j]))} for j in range(att.shape[1])]
        if att.size else [],
        "worst": worst, "why_worst": "largest closed-loop pole" if k else
        "smallest gain margin", "nominal": res.nominal,
        "bounds": {**asdict(res.bounds), "text": res.bounds.text()},
        "refused": refused, "probability_refused": refused / n,
    }


def _nominal(v: float | None, unit: str = "") -> str:
    return "-" if v is None else f"{v:.4g}{unit}"


def summary(s: dict[str, Any], *, where: str, out: Path | None = None) -> str:
    """The text report of ``vabh robust``: the draws, the probability of instability, the
    quantiles beside the nominal plant's values, the controllers' verdict and the worst
    sample (its params file in ``out``, when given).

    Parameters
    ----------
    s : dict
        :func:`to_json` of the run.
    where : str
        Where the samples were evaluated (the executor's ``describe()``).
    out : Path, optional
        The folder :func:`write` wrote ``worst.yaml`` into.
    """
    lo, hi = s["probability_unstable_ci95"]
    d_lo, d_hi = s["delay_range_samples"]
    worst = f"  worst sample {s['worst']['sample']} ({s['why_worst']})"
    return "\n".join([
        f"robust: {s['samples']} plant samples (seed {s['seed']}) on {where}; "
        f"delay {d_lo}-{d_hi} samples",
        f"  unstable: {s['unstable']} of {s['samples']}, probability "
        f"{s['probability_unstable']:.3g} (95 % interval {lo:.3g} to {hi:.3g})",
        *text_lines(s),
        worst if out is None else f"{worst}: {out / 'worst.yaml'}"])


def text_lines(s: dict[str, Any]) -> list[str]:
    """The quantiles beside the nominal plant's values, and the controllers' verdict (the
    text summary of ``vabh robust``)."""
    nom = s["nominal"]
    lines = [f"  {m:18s} 5 % {q['q05']:10.4g}  median {q['q50']:10.4g}  95 % "
             f"{q['q95']:10.4g}  nominal {_nominal(nom[m]):>10}"
             for m, q in s["margins"].items() if q]
    nom_att = nom.get("attenuation_db") or []
    for a, n_a in zip(s["attenuation_db"], nom_att + [None] * len(s["attenuation_db"]),
                      strict=False):
        lines.append(f"  resonance {a['mode']}: attenuation 5 % {a['q05']:6.2f}  median "
                     f"{a['q50']:6.2f}  95 % {a['q95']:6.2f}  nominal "
                     f"{'-' if n_a is None else format(n_a, '6.2f')} dB")
    b = s["bounds"]
    lines.append(f"  refused by the controllers' bounds ({b['text']}): {s['refused']} of "
                 f"{s['samples']} samples (unstable or below a bound); the nominal plant: "
                 + ("; ".join(nom.get("refused") or []) or "accepted"))
    return lines


def worst_params(cfg_text: str, res: RobustResult, row: dict[str, Any], cfg: Config) -> str:
    """A params file of the sample ``row``: its plant as a modal model, its delay as one
    block. ``vabh design --params`` on it reproduces that sample's figures."""
    nominal = experimental_plant(cfg)
    samples = draw(nominal, res.spread, res.n, seed=res.seed, block=cfg.block_size)
    p = samples.plant(nominal, row["sample"])
    doc = with_modal_plant(cfg_text, p.frequency_hz, p.xi, p.b**2)
    shared = doc[SHARED]["ros__parameters"]
    loop = shared.setdefault("loop", {}) or {}
    shared["loop"] = loop
    loop["block_size"] = int(row["delay_samples"])
    head = (f"# vabh robust: sample {row['sample']} of {res.n} (seed {res.seed}), the worst: "
            f"its plant as a modal model and its delay ({row['delay_samples']} samples) as one "
            "block.\n")
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def _pct(v: float | tuple[float, ...]) -> str:
    a = 100 * np.atleast_1d(np.asarray(v, float))
    return f"{a[0]:g} %" if len(a) == 1 else f"{a.min():.3g}-{a.max():.3g} % (per mode)"


def write(out: Path, s: dict[str, Any], res: RobustResult, worst_text: str) -> None:
    from .figures import plt

    out.mkdir(parents=True, exist_ok=True)
    (out / "robust.json").write_text(json.dumps({**s, "rows": res.rows}, indent=1))
    (out / "worst.yaml").write_text(worst_text)
    lo, hi = s["probability_unstable_ci95"]
    rows = ["# Robustness over the plant's uncertainty", "",
            f"{s['samples']} plant samples (seed {s['seed']}): frequency ±"
            f"{_pct(res.spread.frequency)}, damping ±{_pct(res.spread.damping)}, modal "
            f"constant ±{_pct(res.spread.modal_constant)} (uniform, per mode; from "
            f"{res.spread.source}), delay {res.delay_range[0]}-{res.delay_range[1]} samples.",
            "",
            f"**Unstable: {s['unstable']} of {s['samples']}**, probability "
            f"{s['probability_unstable']:.3g} (95 % interval {lo:.3g}-{hi:.3g}).", "",
            "| margin (stable samples) | 5 % | median | 95 % | nominal |", "|---|---|---|---|---|"]
    for m, q in s["margins"].items():
        if q:
            rows.append(f"| {m} | {q['q05']:.4g} | {q['q50']:.4g} | {q['q95']:.4g} | "
                        f"{_nominal(s['nominal'][m])} |")
    rows += ["", "| resonance | 5 % (dB) | median | 95 % | nominal |", "|---|---|---|---|---|"]
    nom_att = s["nominal"]["attenuation_db"] or []
    for a, n_a in zip(s["attenuation_db"], nom_att, strict=False):
        rows.append(f"| {a['mode']} | {a['q05']:.2f} | {a['q50']:.2f} | {a['q95']:.2f} | "
                    f"{n_a:.2f} |")
    rows += ["", f"Refused by the controllers' bounds ({s['bounds']['text']}): "
             f"{s['refused']} of {s['samples']} samples; the nominal plant: "
             + ("; ".join(s["nominal"].get("refused") or []) or "accepted") + "."]
    rows += ["", f"Worst sample ({s['why_worst']}): {s['worst']['sample']}, written as "
             "`worst.yaml` (`vabh design --params worst.yaml` shows its figures)."]
    (out / "robust.md").write_text("\n".join(rows) + "\n")
    stable = [r for r in res.rows if r["stable"]]
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.5))
    for ax, (m, unit, scale) in zip(axs, (("gain_margin_db", "dB", 1.0),
                                          ("phase_margin_deg", "deg", 1.0),
                                          ("delay_margin_s", "µs", 1e6)), strict=True):
        v = [r[m] * scale for r in stable if r[m] is not None]
        ax.hist(v, bins=40)
        if s["nominal"][m] is not None:
            ax.axvline(s["nominal"][m] * scale, color="C3", label="nominal")
        ax.set_xlabel(f"{m.rsplit('_', 1)[0].replace('_', ' ')} ({unit})")
        ax.legend(fontsize=8)
    axs[0].set_ylabel("samples")
    fig.suptitle(f"margins of {len(stable)} stable samples ({s['unstable']} unstable)")
    fig.tight_layout()
    fig.savefig(out / "margins.png", dpi=110)
    plt.close(fig)
    if stable:
        att = np.array([r["attenuation_db"] for r in stable])
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ax.boxplot(att, whis=(5, 95), showfliers=False)
        ax.plot(range(1, len(nom_att) + 1), nom_att, "o", color="C3", label="nominal")
        ax.set_xlabel("resonance")
        ax.set_ylabel("attenuation (dB)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "attenuation.png", dpi=110)
        plt.close(fig)
