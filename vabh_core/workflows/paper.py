"""``vabh paper``: the paper's numerical results of Sections 3-5, recomputed.

Section 3: tip FRF, |R|, modal damping and Γ of no ABH, full ABH and VABH
(paper mesh, Table 1 damping). Section 4: plant, loop with and without the
low-pass, closed-loop FRF. Section 5: the four parametric studies. Writes PNGs,
``report.md`` and ``paper.json`` (the dict it returns).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ..control.controller import continuous_vabh, tustin
from ..control.design import design, to_json
from ..control.loop import loop_response
from ..model import indicators as ind
from ..model import structures as st
from ..model.reduction import craig_bampton
from ..params import Config
from . import study
from .figures import plt


def _systems(cfg: Config) -> dict[str, st.Model]:
    abh = replace(cfg.controller.abh, damping_ratio=cfg.beam.damping_ratio)
    return {"no ABH": st.no_abh(cfg), "full ABH": st.beam_with_abh(cfg, abh),
            "VABH": st.beam_with_abh(cfg, abh, vabh=True)}


def feedback_equivalence_error(cfg: Config) -> float:
    """Literal E/F/G/H feedback vs assembled beam+ABH, coarse mesh (10 + 20 elements)."""
    from ..model.formulation import equivalence_error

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
    from ..control.design import DELAY_SWEEP_S, delay_sweep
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
    (out / "paper.json").write_text(json.dumps(result, indent=1))
    return result


# ----------------------------------------------------------------------------- the paper
#: SI factor and unit of each unit the paper prints
_UNITS: dict[str, tuple[float, str]] = {
    "": (1.0, ""), "m": (1.0, "m"), "mm": (1e-3, "m"), "µm": (1e-6, "m"), "Hz": (1.0, "Hz"),
    "kHz": (1e3, "Hz"), "GPa": (1e9, "Pa"), "kg/m^3": (1.0, "kg/m^3"), "%": (1.0, "%"),
    "dB": (1.0, "dB"), "V": (1.0, "V"), "N/V": (1.0, "N/V"), "g": (1e-3, "kg"),
    "N/m": (1.0, "N/m"), "cm": (1e-2, "m"), "deg": (1.0, "deg")}


@dataclass(frozen=True)
class PaperFigure:
    """A number the paper states, as printed (``"86 kHz"``), where (section or table) and in
    the paper's own words (``quote``); ``key`` names our figure beside it (:func:`ours`)."""

    key: str
    name: str
    printed: str
    where: str
    quote: str

    @property
    def value(self) -> float:
        """The printed number in SI units (``%`` and ``dB`` kept)."""
        number, _, unit = self.printed.partition(" ")
        return float(number) * _UNITS[unit][0]

    @property
    def unit(self) -> str:
        return _UNITS[self.printed.partition(" ")[2]][1]


#: the paper's bending modes (Table 3's columns) are our FE plant's modes 1..7 in order;
#: its modes 3, 6, 8 and 10 are the stinger's and torsional ones, which the FE model has not
TABLE3_MODES = (1, 2, 4, 5, 7, 9, 11)
_T2 = {"f": "f_res (Hz): 16.5 31 42.5 81 161.5 249.5 268 311.5 367 408.5 458",
       "xi": "xi (%): 2.65 1.79 NA 0.28 0.41 2.2 0.41 NA 1.91 NA 7.41"}
_T3 = {"experimental": "Experimental attenuation (modes 1 2 4 5 7 9 11): 3 17.4 23.9 15.9 "
       "10.3 10.3 6.2",
       "numerical": "Numerical attenuation (modes 1 2 4 5 7 9 11): 8 17.1 15.4 11.8 12.1 9.7 5.8"}


def _row(text: str) -> list[str]:
    """A table row's entries as printed (after its label)."""
    return text.split(": ", 1)[1].split()


def _table1() -> list[PaperFigure]:
    """Table 1 (parameters of the coupled system): inputs of ours, stated beside."""
    rows = [("beam.length_m", "beam length L", "1 m", "L = 1 m"),
            ("beam.width_m", "width b", "20 mm", "b = 20 mm"),
            ("beam.thickness_m", "beam thickness h0", "6 mm", "h0 = 6 mm"),
            ("abh.exponent", "wedge exponent m", "2", "m = 2, x0 = 10 mm"),
            ("abh.truncation_m", "wedge truncation x0", "10 mm", "m = 2, x0 = 10 mm"),
            ("abh.length_m", "wedge length L_ABH", "1 m", "L_ABH = 1 m"),
            ("layer.thickness_m", "damping layer thickness h_d", "0.8 mm", "h_d = 0.8 mm"),
            ("beam.youngs_modulus_pa", "beam Young's modulus E_b", "210 GPa", "E_b = 210 GPa"),
            ("abh.youngs_modulus_pa", "wedge Young's modulus E_ABH", "210 GPa",
             "E_ABH = 210 GPa"),
            ("layer.youngs_modulus_pa", "layer Young's modulus E_d", "5 GPa", "E_d = 5 GPa"),
            ("beam.density_kg_m3", "beam density rho_b", "7800 kg/m^3", "rho_b = 7800 kg/m^3"),
            ("abh.density_kg_m3", "wedge density rho_ABH", "7800 kg/m^3",
             "rho_ABH = 7800 kg/m^3"),
            ("layer.density_kg_m3", "layer density rho_d", "920 kg/m^3", "rho_d = 920 kg/m^3"),
            ("beam.damping_ratio", "beam modal damping xi_b", "0.05 %", "xi_b = 0.05 %"),
            ("layer.damping_ratio", "layer modal damping xi_d", "3 %", "xi_d = 3 %")]
    return [PaperFigure(f"input:{k}", f"Table 1: {n} (an input of ours)", p, "Table 1", q)
            for k, n, p, q in rows]


def _tables23() -> list[PaperFigure]:
    """Table 2 (the plant's resonances and damping), Table 3 (attenuation per mode)."""
    out = []
    for i, (f, xi) in enumerate(zip(_row(_T2["f"]), _row(_T2["xi"]), strict=True)):
        out.append(PaperFigure(f"plant_mode_hz:{i + 1}", f"Table 2: plant mode {i + 1}, "
                               "resonance frequency", f"{f} Hz", "Table 2", _T2["f"]))
        if xi != "NA":
            out.append(PaperFigure(f"plant_xi_pct:{i + 1}", f"Table 2: plant mode {i + 1}, "
                                   "damping (an input of ours: plant.identified_damping)",
                                   f"{xi} %", "Table 2", _T2["xi"]))
    for kind, text in _T3.items():
        for k, (m, v) in enumerate(zip(TABLE3_MODES, _row(text), strict=True)):
            out.append(PaperFigure(f"attenuation_db:{k}", f"Table 3: mode {m}, {kind} "
                                   "attenuation (ours: the model, one sample of delay)",
                                   f"{v} dB", "Table 3", text))
    return out


def _section3() -> list[PaperFigure]:
    both = ("full ABH", "VABH")
    return [
        PaperFigure("photo_abh_m", "Introduction: a manufactured ABH (Figure 1's photo), "
                    "length", "35 cm", "Section 1", "Beam with a 35 cm-long ABH. Due to the "
                    "small thickness, the tip was crooked during experimental tests."),
        PaperFigure("tip_thickness_m", "tip thickness h0 (x0 / L_ABH)^m", "0.6 µm",
                    "Section 3.1", "the residual thickness at the tip of the tapered wedge beam "
                    "is very small, i.e., 0.6 µm"),
        PaperFigure("f_cut_hz", "cut-on frequency f_cut of the nominal ABH", "9 Hz",
                    "Section 3.1", "f_cut = h0 / (2 pi L_ABH^2) sqrt(40 E_ABH / (12 rho_ABH)) "
                    "= 9 Hz"),
        PaperFigure("no_abh_xi_mean_pct", "uniform beam + layer: modal damping (ours: mean of "
                    "the modes below 1 kHz)", "0.06 %", "Section 3.3", "For the uniform beam "
                    "upon which a damping layer is attached, the overall damping is around "
                    "0.06 %"),
        *(PaperFigure(f"first_mode_hz:{s}", f"{s}: first mode frequency", "3 Hz",
                      "Section 3.3", "The first mode of both the full ABH and VABH has a "
                      "frequency around 3 Hz") for s in both),
        *(PaperFigure(f"first_mode_xi_pct:{s}", f"{s}: first mode damping", "0.03 %",
                      "Section 3.3", "it exhibits a lower damping ratio around 0.03 %")
          for s in both),
        *(PaperFigure(f"higher_xi_mean_pct:{s}", f"{s}: higher modes' damping (ours: mean "
                      "below 1 kHz)", "0.6 %", "Section 3.3", "the damping ratio increases "
                      "substantially and fluctuates around a value of 0.6 %") for s in both)]


def _section4() -> list[PaperFigure]:
    inputs = [("loop.sample_rate_hz", "sampling frequency", "100 kHz",
               "with a sampling frequency of 100 kHz"),
              ("excitation.f_min_hz", "multisine, lowest frequency", "0.1 Hz",
               "a multi-sine function in the [0.1 Hz, 500 Hz] frequency interval"),
              ("excitation.f_max_hz", "multisine, highest frequency", "500 Hz",
               "a multi-sine function in the [0.1 Hz, 500 Hz] frequency interval"),
              ("excitation.amplitude_v", "multisine amplitude", "0.01 V",
               "with an amplitude of 0.01 V"),
              ("plant.force_gain_n_per_v", "shaker force gain", "160 N/V",
               "The gain between the command in volt and the applied force is 160 N/V"),
              ("plant.head_mass_kg", "impedance head mass", "60 g",
               "A metallic cap with an impedance head of 60 g"),
              ("plant.attach_offset_m", "shaker position from the free tip", "20 mm",
               "at 20 mm of the free tip"),
              ("plant.shaker_mass_kg", "shaker moving mass", "150 g",
               "the effective moving mass (magnetic coil+accelerometer) is equal to 150 g"),
              ("f_lp_hz", "low-pass frequency f_LP", "800 Hz",
               "The low-pass frequency was set to 800 Hz"),
              ("plant.k_ground_n_m", "shaker suspension k_vg", "6.5e3 N/m", "k_vg = 6.5e3 N/m"),
              ("plant.k_stinger_n_m", "stinger stiffness k_vs", "4e5 N/m",
               "The value of the stiffness k_vs, 4e5 N/m"),
              ("n_cb", "Craig-Bampton modes N_CB", "20",
               "N_CB = 20 was the maximum value allowed by the RTC")]
    where = {"plant.k_ground_n_m": "Section 4.2", "plant.k_stinger_n_m": "Section 4.2",
             "n_cb": "Section 4.4"}
    return [*(PaperFigure(f"input:{k}", f"{n} (an input of ours)", p, where.get(k, "Section 4.1"),
                          q) for k, n, p, q in inputs),
            *_tables23(),
            PaperFigure("shaker_hz", "shaker bandwidth", "6 kHz", "Section 4.3",
                        "Beyond the shaker bandwidth around 6 kHz, the modes of the shaker are "
                        "visible"),
            PaperFigure("phase_margin_deg", "acceptable stability margin, a guideline (ours: "
                        "the nominal phase margin, one sample of delay)", "40 deg",
                        "Section 4.3", "In practice, 40-50 deg of stability margins is "
                        "acceptable"),
            PaperFigure("gain_margin_db", "nominal gain margin (ours: one sample of delay)",
                        "7.2 dB", "Section 4.3", "the gain margin of 7.2 dB at 10 Hz"),
            PaperFigure("gain_margin_hz", "frequency of that gain margin (ours: one sample of "
                        "delay)", "10 Hz", "Section 4.3", "the gain margin of 7.2 dB at 10 Hz"),
            *(PaperFigure(f"tip_vabh:{p}", f"VABH at the tip vs at the shaker: {n}", p,
                          "Section 4.4", q) for p, n, q in (
                ("280 Hz", "above it the VABH at the shaker does better",
                 "For frequencies greater than 280 Hz, the VABH placed at the shaker exhibits "
                 "better performance"),
                ("300 Hz", "the tip VABH amplifies from", "the VABH at the tip shows greater "
                 "vibration amplitudes than those of the plant in the range [300 Hz, 370 Hz]"),
                ("370 Hz", "... up to", "the VABH at the tip shows greater vibration amplitudes "
                 "than those of the plant in the range [300 Hz, 370 Hz]")))]


def _section5() -> list[PaperFigure]:
    first = "first-mode attenuation (ours: the model, one sample of delay)"
    return [
        PaperFigure("greatest_attenuation_db", "nominal, greatest attenuation (experimental; "
                    "ours: the model, one sample of delay)", "23.9 dB", "Section 5.1",
                    "the greatest attenuation amounting to 23.9 dB"),
        PaperFigure("study_first_db:abh.damping_ratio=0.5", f"xi_ABH = 50 %: {first}", "10 dB",
                    "Section 5.2", "A 10 dB attenuation is now obtained for the first resonance "
                    "peak of the plant"),
        *(PaperFigure(f"f_cut_hz:{mm}", f"f_cut, L_ABH = {mm} mm", p, "Section 5.2",
                      "It is equal to 86 kHz, 8.6 Hz and 2.15 Hz, respectively")
          for mm, p in ((10, "86 kHz"), (1000, "8.6 Hz"), (2000, "2.15 Hz"))),
        PaperFigure("study_first_db:abh.length_m=2.0", f"L_ABH = 2000 mm: {first}", "9 dB",
                    "Section 5.2", "This is especially true for the first mode whose "
                    "attenuation amounts to 9 dB"),
        PaperFigure("longest_vabh_m", "the longest VABH tested (no better than 2000 mm)",
                    "3000 mm", "Section 5.2", "A 3000 mm-long VABH was also tested "
                    "successfully but did not exhibit better performance than the 2000 mm-long "
                    "ABH"),
        PaperFigure("study_first_db:abh.youngs_modulus_pa=21000000000000.0",
                    f"E_ABH = 21 TPa: {first}", "11 dB", "Section 5.2",
                    "In this case, the first mode is attenuated by 11 dB"),
        PaperFigure("study_min_db:abh.youngs_modulus_pa=21000000000000.0", "E_ABH = 21 TPa: "
                    "least attenuation of any mode (ours: the model, one sample of delay)",
                    "11 dB", "Conclusion", "all the considered resonance peaks of the cantilever "
                    "beam including the one below 20 Hz were attenuated by at least 11 dB")]


#: every number the paper's text and tables state (Sections 3-5 and the conclusion)
PAPER: tuple[PaperFigure, ...] = (*_section3()[:2], *_table1(), *_section3()[2:],
                                  *_section4(), *_section5())


def _damping_stats(m: dict, f_max_hz: float = 1000.0) -> tuple[float, float, float]:
    xi = np.array(m["damping_ratio"])[np.array(m["frequency_hz"]) <= f_max_hz]
    return float(xi.min()), float(xi.max()), float(xi.mean())


def ours(cfg: Config, r: dict) -> dict[str, Any]:
    """Our figure for each :data:`PAPER` key (a number, or the reason there is none)."""
    a = cfg.controller.abh
    o: dict[str, Any] = {"tip_thickness_m": cfg.beam.thickness_m * (a.x0_m / a.length_m)
                         ** a.exponent, "f_cut_hz": r["cut_on_hz"]}
    flat = {**cfg.raw.get("/**", {}), **cfg.raw.get("vabh_controller", {})}
    for name, v in flat.items():
        o[f"input:{name}"] = 100 * float(v) if name.endswith("damping_ratio") else v
    for name, v in cfg.raw.get("excitation_generator", {}).items():
        o[f"input:excitation.{name}"] = v
    o["no_abh_xi_mean_pct"] = 100 * _damping_stats(r["systems"]["no ABH"])[2]
    for s in ("full ABH", "VABH"):
        m = r["systems"][s]
        o[f"first_mode_hz:{s}"] = float(m["frequency_hz"][0])
        o[f"first_mode_xi_pct:{s}"] = 100 * float(m["damping_ratio"][0])
        o[f"higher_xi_mean_pct:{s}"] = 100 * _damping_stats(
            {"frequency_hz": m["frequency_hz"][1:], "damping_ratio": m["damping_ratio"][1:]})[2]
    short = r["design_short_delay"]
    modes = short["plant_damping"]
    for k, mode in enumerate(TABLE3_MODES):
        if k < len(modes):
            o[f"plant_mode_hz:{mode}"] = modes[k]["fe_frequency_hz"]
            o[f"plant_xi_pct:{mode}"] = 100 * modes[k]["damping_ratio"]
    for mode in set(range(1, 12)) - set(TABLE3_MODES):
        o[f"plant_mode_hz:{mode}"] = o[f"plant_xi_pct:{mode}"] = (
            "no mode of ours: the FE model has no stinger or torsional mode (the paper: not "
            "obtained with the FE model)")
    att = short["attenuation"]
    for k, row in enumerate(att):
        o[f"attenuation_db:{k}"] = row["attenuation_db"]
    o["greatest_attenuation_db"] = max(x["attenuation_db"] for x in att)
    o["shaker_hz"] = ("not modelled: the plant's shaker is its moving mass on the stinger "
                      "and suspension (one DOF), without the shaker's own modes")
    c = short["controller"]
    o["gain_margin_db"], o["gain_margin_hz"] = c["gain_margin_db"], c["gain_margin_hz"]
    o["phase_margin_deg"] = c["phase_margin_deg"]
    o["photo_abh_m"] = "not modelled: a manufactured wedge, not the model's"
    for p in ("280 Hz", "300 Hz", "370 Hz"):
        o[f"tip_vabh:{p}"] = ("not computed: our VABH acts at the shaker only (the paper's "
                              "tip placement is not modelled)")
    o["longest_vabh_m"] = ("not computed: the study's lengths are the paper's figures, 10, "
                           "1000 and 2000 mm (vabh study --param abh.length_m --values 3)")
    for e in r["studies"]["bench"]["abh.length_m"]["values"]:
        o[f"f_cut_hz:{e['value'] * 1000:g}"] = float(e["cut_on_hz"])
    for param, s in r["studies"]["short"].items():
        for e in s["values"]:
            key = f"{param}={float(e['value'])!r}"
            if e["stable"]:
                o[f"study_first_db:{key}"] = e["attenuation"][0]["attenuation_db"]
                o[f"study_min_db:{key}"] = min(x["attenuation_db"] for x in e["attenuation"])
            else:
                o[f"study_first_db:{key}"] = o[f"study_min_db:{key}"] = \
                    f"unstable ({e['reason']})"
    return o


def quantities(cfg: Config, r: dict) -> list[dict]:
    """Every figure the paper states (:data:`PAPER`), ours beside it, and the difference.

    Each row: ``name``, ``where`` (section or table), ``paper`` (the printed number, in SI
    units), ``printed`` (as the paper prints it), ``ours`` (a number, or why there is none),
    ``unit``, ``difference`` (ours − paper, where ours is a number).
    """
    mine = ours(cfg, r)
    rows = []
    for p in PAPER:
        v = mine.get(p.key, "not computed")
        num = isinstance(v, int | float) and not isinstance(v, bool)
        rows.append({"name": p.name, "where": p.where, "paper": p.value, "printed": p.printed,
                     "ours": float(v) if num else v, "unit": p.unit,
                     "difference": float(v) - p.value if num else None})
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
              "Every figure the paper's text and tables state (Sections 3-5, the conclusion), "
              "as printed, then in SI units beside ours; the difference is ours − paper. "
              "The paper's figures set none of ours: the model's parameters do (the inputs "
              "are marked), and nothing was tuned to match. Our attenuations are the model's "
              "at one sample of delay (the paper's real-time controller).", "",
              "| quantity | where | paper | paper (SI) | ours | unit | ours − paper |",
              "|---|---|---|---|---|---|---|"]
    lines += [f"| {q['name']} | {q['where']} | {q['printed']} | {_fmt(q['paper'])} | "
              f"{_fmt(q['ours'])} | {q['unit']} | {_fmt(q['difference'])} |"
              for q in r["quantities"]]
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
