"""``vabh paper``: the paper's numerical results of Sections 3-5, recomputed.

Section 3: tip FRF, |R|, modal damping and Γ of no ABH, full ABH and VABH
(paper mesh, Table 1 damping). Section 4: plant, loop with and without the
low-pass, closed-loop FRF. Section 5: the four parametric studies. Writes PNGs
and ``report.md``; returns a JSON-ready dict.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from . import indicators as ind
from . import structures as st
from . import study
from .controller import continuous_vabh, tustin
from .design import design, to_json
from .figures import plt
from .loop import loop_response
from .params import Config
from .reduction import craig_bampton


def _systems(cfg: Config) -> dict[str, st.Model]:
    abh = replace(cfg.controller.abh, damping_ratio=cfg.beam.damping_ratio)
    return {"no ABH": st.no_abh(cfg), "full ABH": st.beam_with_abh(cfg, abh),
            "VABH": st.beam_with_abh(cfg, abh, vabh=True)}


def feedback_equivalence_error(cfg: Config) -> float:
    """Literal E/F/G/H feedback vs assembled beam+ABH, coarse mesh (10 + 20 elements)."""
    from .formulation import equivalence_error

    c = replace(cfg, beam=replace(cfg.beam, n_elements=10))
    abh = replace(cfg.controller.abh, n_elements=20, damping_ratio=cfg.beam.damping_ratio)
    return equivalence_error(c, abh, f_hz=np.geomspace(1.0, 1000.0, 60))


def run(cfg: Config, out: Path, *, progress: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    steps = tqdm(total=8, desc="vabh paper", disable=not progress, leave=False)
    f = np.geomspace(1.0, 1000.0, 1500)
    a = cfg.controller.abh
    fcut = ind.f_cut(cfg.beam.thickness_m, a.length_m, a.youngs_modulus_pa, a.density_kg_m3)
    systems, sols, frf, modes = _systems(cfg), {}, {}, {}
    for name, m in systems.items():
        sols[name] = ind.modal_solution(m, f_basis_hz=10000.0)
        frf[name] = np.abs(sols[name].response(m.dofs["tip"], np.array([m.dofs["tip"]]), f)[:, 0])
        fr, xi = sols[name].damped(1000.0)
        modes[name] = {"frequency_hz": fr[:12].tolist(), "damping_ratio": xi[:12].tolist()}
    steps.update()
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for ax, other in zip(axes, ("full ABH", "VABH"), strict=True):
        for name in ("no ABH", other):
            ax.loglog(f, frf[name], label=name)
        ax.axvline(fcut, ls="--", color="k", lw=0.8)
        ax.set_ylabel("|x_tip / f| (m/N)")
        ax.legend()
    axes[1].set_xlabel("frequency (Hz)")
    _save(fig, out / "fig7_frf.png")
    # |R| (Denis et al.): excite at 0.1 L, fit waves on [0.3 L, 0.8 L] of the host beam
    b, ly = cfg.beam, cfg.layer
    EI = b.youngs_modulus_pa * b.width_m * b.thickness_m**3 / 12
    rA = b.density_kg_m3 * b.width_m * b.thickness_m
    EI_l = EI + 2 * ly.youngs_modulus_pa * b.width_m * (
        ly.thickness_m**3 / 12 + ly.thickness_m * (b.thickness_m / 2 + ly.thickness_m / 2) ** 2)
    rA_l = rA + 2 * ly.density_kg_m3 * b.width_m * ly.thickness_m
    fR = np.geomspace(5.0, 1000.0, 300)
    L = b.length_m
    fig, ax = plt.subplots(figsize=(7, 4))
    R = {}
    for name, m in systems.items():
        ei, ra = (EI_l, rA_l) if name == "no ABH" else (EI, rA)
        R[name] = ind.reflection_coefficient(m, sols[name], fR, EI=ei, rhoA=ra, x_exc=0.1 * L,
                                             x_meas=(0.3 * L, 0.8 * L))
        ax.semilogx(fR, R[name], label=name)
    ax.axvline(fcut, ls="--", color="k", lw=0.8)
    ax.set_ylabel("|R|")
    ax.set_xlabel("frequency (Hz)")
    ax.legend()
    _save(fig, out / "fig8_reflection.png")
    steps.update()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in systems:
        ax.semilogx(modes[name]["frequency_hz"], np.array(modes[name]["damping_ratio"]) * 100,
                    "o-", label=name)
    ax.axvline(fcut, ls="--", color="k", lw=0.8)
    ax.set_ylabel("modal damping ratio (%)")
    ax.set_xlabel("frequency (Hz)")
    ax.legend()
    _save(fig, out / "fig9_damping.png")
    # Γ: the no-ABH reference is a uniform beam of length L + L_ABH
    long = st.no_abh(cfg, length_m=L + a.length_m)
    sol_long = ind.modal_solution(long, f_basis_hz=10000.0)
    fG = np.geomspace(5.0, 1000.0, 300)
    gam = {"no ABH": ind.energy_ratio(long, sol_long, long.dofs["tip"], fG, x_split=L)}
    for name in ("full ABH", "VABH"):
        gam[name] = ind.energy_ratio(systems[name], sols[name], systems[name].dofs["tip"], fG)
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, g in gam.items():
        ax.semilogx(fG, g, label=name)
    ax.axvline(fcut, ls="--", color="k", lw=0.8)
    ax.set_ylabel("Γ (dB)")
    ax.set_xlabel("frequency (Hz)")
    ax.legend()
    _save(fig, out / "fig10_energy_ratio.png")
    steps.update()
    # Section 4: loop with and without the low-pass, closed loop
    d = design(cfg)
    cb = craig_bampton(st.wedge_frame(cfg.beam, a, None), n_cb=cfg.controller.n_cb,
                       xi=a.damping_ratio)
    no_lp = tustin(continuous_vabh(cb, f_lp_hz=np.inf), sample_rate_hz=cfg.sample_rate_hz)
    fl = np.geomspace(1.0, cfg.sample_rate_hz / 2 * 0.999, 4000)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.loglog(fl, np.abs(loop_response(d.plant_d, no_lp, d.delay_samples, fl)), label="no low-pass")
    ax.loglog(fl, np.abs(loop_response(d.plant_d, d.controller, d.delay_samples, fl)),
              label=f"low-pass {cfg.controller.f_lp_hz:g} Hz")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_ylabel("|z^-d P Q|")
    ax.set_xlabel("frequency (Hz)")
    ax.legend()
    _save(fig, out / "fig14_open_loop.png")
    from .design import DELAY_SWEEP_S, delay_sweep
    from .figures import design_figures

    design_figures(d, out / "design", delay_sweep=delay_sweep(d, DELAY_SWEEP_S))
    # the largest stable delay is the controller's, whatever the design delay
    d_short = replace(design(cfg, plant=d.plant, plant_d=d.plant_d, delay_samples=1,
                             delay_search=False, controller=d.controller),
                      max_stable_delay_samples=d.max_stable_delay_samples)
    steps.update()
    # the paper's cases at its real-time controller's short delay and at the bench's
    studies: dict[str, dict] = {"short": {}, "bench": {}}
    for param in study.PAPER_VALUES:
        studies["short"][param] = study.run(cfg, param, None, out, progress=False,
                                            delay_s=1 / cfg.sample_rate_hz)
        studies["bench"][param] = study.run(cfg, param, None, out, progress=False)
        steps.update()
    err = feedback_equivalence_error(cfg)
    result = {"cut_on_hz": fcut, "systems": modes, "feedback_equivalence_error": err,
              "feedback_equivalence_mesh": "beam 10 + wedge 20 elements (literal dense E, F, G, H)",
              "design": to_json(d), "design_short_delay": to_json(d_short),
              "studies": studies, "out": str(out)}
    result["quantities"] = quantities(cfg, result)
    steps.close()
    (out / "report.md").write_text(report(result))
    return result


# What the paper prints in its text (Sections 3-5) where it is not withheld.
PAPER_PRINTED: dict[str, float] = {"tip_thickness_m": 0.6e-6}
WITHHELD = "[withheld]"


def _damping_stats(m: dict, f_max_hz: float = 1000.0) -> tuple[float, float, float]:
    xi = np.array(m["damping_ratio"])[np.array(m["frequency_hz"]) <= f_max_hz]
    return float(xi.min()), float(xi.max()), float(xi.mean())


def quantities(cfg: Config, r: dict) -> list[dict]:
    """Every quantity the paper's text states, ours beside the paper's (or [withheld]).

    Each row: ``name``, ``ours`` (number or text), ``unit``, ``paper`` (the printed
    value, or ``[withheld]``), ``difference`` (ours − paper where both are numbers).
    """
    rows: list[dict] = []

    def add(name: str, ours: Any, unit: str = "", key: str | None = None) -> None:
        paper: Any = PAPER_PRINTED.get(key, WITHHELD) if key else WITHHELD
        diff = ours - paper if isinstance(paper, float) and isinstance(ours, float) else None
        rows.append({"name": name, "ours": ours, "unit": unit, "paper": paper,
                     "difference": diff})

    a = cfg.controller.abh
    add("tip thickness h0 (x0 / L_ABH)^m", cfg.beam.thickness_m * (a.x0_m / a.length_m)
        ** a.exponent, "m", "tip_thickness_m")
    lo, hi, mean = _damping_stats(r["systems"]["no ABH"])
    add("uniform beam + layer: modal damping, modes below 1 kHz (min / max / mean)",
        f"{100 * lo:.3f} / {100 * hi:.3f} / {100 * mean:.3f} %")
    for name in ("full ABH", "VABH"):
        m = r["systems"][name]
        add(f"{name}: first mode frequency (f_cut = {r['cut_on_hz']:.2f} Hz)",
            float(m["frequency_hz"][0]), "Hz")
        add(f"{name}: first mode damping", float(100 * m["damping_ratio"][0]), "%")
        rest = {"frequency_hz": m["frequency_hz"][1:], "damping_ratio": m["damping_ratio"][1:]}
        lo, hi, mean = _damping_stats(rest)
        add(f"{name}: higher modes below 1 kHz, damping (min / max / mean)",
            f"{100 * lo:.2f} / {100 * hi:.2f} / {100 * mean:.2f} %")
    for e in r["studies"]["bench"]["abh.length_m"]["values"]:
        add(f"f_cut, L_ABH = {e['value'] * 1000:g} mm", float(e["cut_on_hz"]), "Hz")
    for label, key in (("one sample", "design_short_delay"), ("the bench's one block",
                                                              "design")):
        c = r[key]["controller"]
        add(f"nominal gain margin, loop delay {label}", c["gain_margin_db"], "dB")
        add(f"nominal gain margin frequency, loop delay {label}", c["gain_margin_hz"], "Hz")
        att = r[key]["attenuation"]
        add(f"nominal attenuation per plant mode, delay {label}",
            ", ".join(f"{x['frequency_hz']:.0f} Hz: {x['attenuation_db']:.1f}" for x in att),
            "dB")
        add(f"nominal greatest attenuation, delay {label}",
            max(x["attenuation_db"] for x in att), "dB")
    for delay in ("short", "bench"):
        s = r["studies"][delay]
        xi50 = next(e for e in s["abh.damping_ratio"]["values"] if e["value"] == 0.5)
        l2 = next(e for e in s["abh.length_m"]["values"] if e["value"] == 2.0)
        for label, e in (("xi_ABH = 50 %", xi50), ("L_ABH = 2000 mm", l2)):
            add(f"{label}: first-mode attenuation, {delay} delay",
                e["attenuation"][0]["attenuation_db"] if e["stable"]
                else f"unstable ({e['reason']})", "dB")
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "—" if v is None else str(v)


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(r: dict) -> str:
    lines = ["# vabh paper — recomputed results", "",
             f"f_cut = {r['cut_on_hz']:.2f} Hz; feedback formulation vs assembled structure: "
             f"{r['feedback_equivalence_error']:.1e} ({r['feedback_equivalence_mesh']}).", "",
             "## Natural frequencies (Hz) and modal damping (%) — Section 3", ""]
    for name, m in r["systems"].items():
        pairs = ", ".join(f"{f:.1f} ({100 * z:.2f})" for f, z in
                          zip(m["frequency_hz"][:8], m["damping_ratio"][:8], strict=True))
        lines.append(f"- **{name}**: {pairs}")
    lines += ["", "## What the paper states, ours beside it", "",
              "Where the paper prints a number, the difference is ours − paper; "
              "`[withheld]` marks numbers the paper's text leaves for the reader to compute. "
              "Nothing was tuned to match.", "",
              "| quantity | ours | unit | paper | difference |", "|---|---|---|---|---|"]
    lines += [f"| {q['name']} | {_fmt(q['ours'])} | {q['unit']} | {_fmt(q['paper'])} | "
              f"{_fmt(q['difference'])} |" for q in r["quantities"]]
    lines += ["", "## Nominal VABH — Sections 4-5", ""]
    for label, key in (("one sample of delay", "design_short_delay"),
                       ("one block of delay (the bench)", "design")):
        c = r[key]["controller"]
        lines.append(f"- {label}: order {c['order']}, gain margin {_fmt(c['gain_margin_db'])} dB "
                     f"at {_fmt(c['gain_margin_hz'])} Hz, phase margin "
                     f"{_fmt(c['phase_margin_deg'])} deg at {_fmt(c['phase_margin_hz'])} Hz, "
                     f"delay margin {_fmt(c['delay_margin_s'])} s, largest stable delay "
                     f"{_fmt(c['max_stable_delay_s'])} s")
    lines += ["", "| mode | f (Hz) | attenuation, one sample (dB) | attenuation, one block (dB) |",
              "|---|---|---|---|"]
    lines += [f"| {a['mode']} | {a['frequency_hz']:.2f} | {b['attenuation_db']:.2f} | "
              f"{a['attenuation_db']:.2f} |" for a, b in
              zip(r["design"]["attenuation"], r["design_short_delay"]["attenuation"],
                  strict=True)]
    lines += ["", "## Parametric studies", ""]
    for delay, studies in r["studies"].items():
        lines += [f"### {'one sample' if delay == 'short' else 'one block'} of loop delay", ""]
        lines += [study.summary(s) for s in studies.values()]
        lines.append("")
    lines += ["", "Figures: fig7_frf.png, fig8_reflection.png, fig9_damping.png, "
              "fig10_energy_ratio.png, fig14_open_loop.png, design/ (with "
              "attenuation_vs_delay.png), study_*_10us.png and study_*_200us.png"]
    return "\n".join(lines) + "\n"


def summary(r: dict) -> str:
    return report(r)
