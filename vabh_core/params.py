"""Load and validate ROS 2 parameter files (``node: ros__parameters: ...``).

One YAML file holds the whole configuration; its ``/**`` section is shared by
every node (beam, damping layer, plant, loop) and each node has its own
section (``vabh_controller``, ``excitation_generator``). Nested keys are
flattened with dots, exactly as ROS 2 names nested parameters
(``abh.length_m``). Every key has a :class:`Spec` (default, range, unit,
description) that is also the ROS parameter descriptor of the nodes, so the
CLI and the nodes validate the same way. Unknown keys and bad values raise
:class:`~vabh_core.errors.ParamsError` naming the key.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from .errors import ParamsError

SHARED = "/**"


@dataclass(frozen=True)
class Spec:
    """Descriptor of one parameter: default, inclusive range, unit and meaning."""

    default: Any
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None

    def check(self, key: str, value: Any) -> Any:
        """Return ``value`` converted to the default's type, or raise ParamsError."""
        kind = type(self.default)
        if kind is bool:
            if not isinstance(value, bool):
                raise ParamsError(f"{key}: expected a boolean, got {value!r}")
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ParamsError(f"{key}: expected a string, got {value!r}")
            return value
        if kind is list:
            if not isinstance(value, list | tuple) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value
            ):
                raise ParamsError(f"{key}: expected a list of numbers, got {value!r}")
            vals = [float(v) for v in value]
            for v in vals:
                self._range(key, v)
            return vals
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamsError(f"{key}: expected a number, got {value!r}{_yaml_hint(value)}")
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ParamsError(f"{key}: expected an integer, got {value!r}")
            value = int(value)
        else:
            value = float(value)
        self._range(key, value)
        return value

    def _range(self, key: str, v: float) -> None:
        if not math.isfinite(v):
            raise ParamsError(f"{key}: must be finite, got {v!r}")
        if self.lo is not None and v < self.lo:
            raise ParamsError(f"{key}: {v!r} is below the minimum {self.lo!r} {self.unit}".rstrip())
        if self.hi is not None and v > self.hi:
            raise ParamsError(f"{key}: {v!r} is above the maximum {self.hi!r} {self.unit}".rstrip())


def settings_text(flat: dict, changed: dict | list) -> str:
    """The configuration a refusal was computed for: what was asked, then the settings it
    was combined with (an unstable loop is the product of all of them)."""
    def kv(k: str, v: Any) -> str:
        return f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
    asked = ", ".join(kv(k, flat[k]) for k in changed if k in flat)
    rest = ", ".join(kv(k, v) for k, v in flat.items() if k not in changed and k != "enabled")
    return f"(asked: {asked}; with {rest})"


def _yaml_hint(value: Any) -> str:
    """How to write a number that YAML 1.1 read as text (``2.1e11``: an exponent needs a sign
    and the mantissa a dot)."""
    if not isinstance(value, str):
        return ""
    try:
        float(value)
    except ValueError:
        return ""
    m = re.fullmatch(r"\s*([+-]?\d+)(\.\d*)?[eE](\d+)\s*", value)
    if m:
        mant = m.group(1) + (m.group(2) or ".0")
        return (f" (YAML 1.1 reads an exponent without a sign as text: write "
                f"{mant}e+{m.group(3)})")
    return " (a number in quotes is text: remove the quotes)"


# ----------------------------------------------------------------------------- schema
SHARED_SPECS: dict[str, Spec] = {
    "beam.length_m": Spec(1.0, "host beam length L", "m", 1e-3, 100.0),
    "beam.width_m": Spec(0.02, "beam and wedge width b", "m", 1e-4, 10.0),
    "beam.thickness_m": Spec(0.006, "host beam thickness h0", "m", 1e-5, 1.0),
    "beam.youngs_modulus_pa": Spec(210e9, "beam Young's modulus E_b", "Pa", 1e6, 1e14),
    "beam.density_kg_m3": Spec(7800.0, "beam density rho_b", "kg/m^3", 1.0, 1e5),
    "beam.damping_ratio": Spec(0.0005, "beam modal damping ratio xi_b", "", 0.0, 1.0),
    "beam.n_elements": Spec(400, "finite elements on the host beam", "", 2, 20000),
    "layer.thickness_m": Spec(0.0008, "damping layer thickness h_d (each face)", "m", 0.0, 0.1),
    "layer.youngs_modulus_pa": Spec(5e9, "damping layer Young's modulus E_d", "Pa", 0.0, 1e14),
    "layer.density_kg_m3": Spec(920.0, "damping layer density rho_d", "kg/m^3", 0.0, 1e5),
    "layer.damping_ratio": Spec(0.03, "damping layer modal damping ratio xi_d", "", 0.0, 1.0),
    "damping.f_max_hz": Spec(5000.0, "highest damped (considered) mode", "Hz", 1.0, 1e6),
    "plant.head_mass_kg": Spec(0.06, "impedance head mass", "kg", 0.0, 100.0),
    "plant.attach_offset_m": Spec(0.02, "shaker/head position from the free tip", "m", 0.0, 100.0),
    "plant.shaker_mass_kg": Spec(0.15, "shaker moving mass (coil + accelerometer)", "kg",
                                 1e-6, 100.0),
    "plant.k_ground_n_m": Spec(6.5e3, "shaker suspension stiffness k_vg", "N/m", 0.0, 1e12),
    "plant.k_stinger_n_m": Spec(4e5, "stinger stiffness k_vs", "N/m", 1e-3, 1e12),
    # Identified bending modes (paper Table 2: experimental modes 1, 2, 4, 5, 7, 9, 11;
    # the paper withholds f_res: see params/nominal.yaml for where these come from).
    "plant.identified_frequencies_hz": Spec(
        [17.0, 30.2, 79.1, 158.9, 265.2, 372.6, 458.0],
        "frequencies of the identified plant modes", "Hz", 0.0, 1e6),
    "plant.identified_damping": Spec(
        [0.0265, 0.0179, 0.0028, 0.0041, 0.0041, 0.0191, 0.0741],
        "identified modal damping ratios, one per identified frequency", "", 0.0, 1.0),
    "plant.damping_match_tolerance": Spec(
        0.1, "an FE mode takes the damping of the identified mode nearest in frequency "
        "within this relative distance", "", 0.0, 1.0),
    "plant.modal_damping_rest": Spec(0.02, "damping ratio of the plant modes no identified "
                                     "mode matches", "", 0.0, 1.0),
    "plant.f_max_hz": Spec(20000.0, "highest plant mode kept in the simulator", "Hz", 10.0, 1e6),
    # The plant as a modal model instead (what `vabh identify` writes): a = sum_k A_k s^2 /
    # (s^2 + 2 xi_k w_k s + w_k^2) f, the accelerance at the shaker.
    "plant.model": Spec("fe", "fe: the FE model of the beam, head and shaker above | modal: "
                        "the modal model of plant.modal_* (an identified rig)"),
    "plant.modal_frequencies_hz": Spec([], "modal plant: natural frequencies, ascending, "
                                       "below Nyquist", "Hz", 0.0, 1e7),
    "plant.modal_damping_ratios": Spec([], "modal plant: damping ratio of each mode (> 0)", "",
                                       0.0, 1.0),
    "plant.modal_constants_per_kg": Spec([], "modal plant: modal constant A_k = phi_k^2 of "
                                         "each mode at the shaker (mass-normalized; > 0)",
                                         "1/kg", 0.0, 1e9),
    "plant.force_gain_n_per_v": Spec(160.0, "shaker force per command volt", "N/V", 0.0, 1e6),
    "loop.sample_rate_hz": Spec(100000.0, "sample rate of plant, controller and bags", "Hz",
                                100.0, 1e7),
    "loop.block_size": Spec(20, "samples per block; the loop delay is one block", "", 1, 100000),
}

CONTROLLER_SPECS: dict[str, Spec] = {
    "abh.length_m": Spec(1.0, "virtual wedge length L_ABH", "m", 1e-3, 100.0),
    "abh.exponent": Spec(2.0, "power-law exponent m of the thickness profile", "", 1.0, 10.0),
    "abh.truncation_m": Spec(0.01, "truncation x0 of the wedge tip", "m", 1e-6, 100.0),
    "abh.truncation_fraction": Spec(0.0, "truncation as a fraction x0 / L_ABH, held when the "
                                    "length changes (0: use abh.truncation_m)", "", 0.0, 0.999),
    "abh.youngs_modulus_pa": Spec(210e9, "wedge Young's modulus E_ABH", "Pa", 1e6, 1e15),
    "abh.density_kg_m3": Spec(7800.0, "wedge density rho_ABH", "kg/m^3", 1.0, 1e6),
    "abh.damping_ratio": Spec(0.05, "modal damping ratio xi_ABH of the virtual wedge", "",
                              0.0, 10.0),
    "abh.n_elements": Spec(800, "finite elements on the wedge", "", 2, 20000),
    "n_cb": Spec(20, "Craig-Bampton fixed-interface modes N_CB", "", 1, 400),
    "f_lp_hz": Spec(800.0, "low-pass corner f_LP", "Hz", 1.0, 1e7),
    "gain": Spec(1.0, "gain applied to the synthesized VABH force", "", 0.0, 1e3),
    "enabled": Spec(True, "VABH force applied (false: zero force)"),
    "prewarp": Spec(False, "prewarp Tustin at f_LP"),
}

EXCITATION_SPECS: dict[str, Spec] = {
    "kind": Spec("multisine", "multisine | sine | sweep | noise | off"),
    "f_min_hz": Spec(0.1, "lowest excited frequency", "Hz", 0.0, 1e7),
    "f_max_hz": Spec(500.0, "highest excited frequency", "Hz", 0.0, 1e7),
    "frequency_hz": Spec(50.0, "sine frequency", "Hz", 0.0, 1e7),
    "amplitude_v": Spec(0.01, "command amplitude (multisine: per-line RMS scale)", "V", 0.0, 1e3),
    "period_s": Spec(10.0, "multisine period / sweep duration", "s", 1e-4, 1e5),
    "seed": Spec(0, "random seed (noise)", "", 0, 2**31 - 1),
}

WAIT_SPEC = Spec(1, "publish only once this many nodes subscribe (the peer, + the recorder)",
                 "", 0, 100)

SAFETY_SPECS: dict[str, Spec] = {
    "force_limit_n": Spec(50.0, "actuator force limit (saturation)", "N", 0.0, 1e6),
    "acceleration_limit_m_s2": Spec(1e4, "acceleration beyond this is a sensor fault", "m/s^2",
                                    0.0, 1e9),
    "divergence_rms_m_s2": Spec(500.0, "acceleration RMS over the window that disables the VABH",
                                "m/s^2", 0.0, 1e9),
    "divergence_window_s": Spec(0.02, "window of the divergence guard", "s", 1e-5, 100.0),
    "watchdog_s": Spec(1.0, "no acceleration for this long is a fault (0: off)", "s", 0.0, 1e4),
}

# The least margins a configuration keeps to be accepted, at the loop's own delay (both
# controllers, vabh simulate and the schedule checks; vabh design, study and robust report
# against them). 6 dB: the loop gain may double; 100 µs: ten samples at 100 kHz, half the
# bench's block, of delay nobody modelled. The nominal VABH keeps 7.41 dB / 908 µs at one
# block and 31.7 dB / 1.1 ms at one sample; L_ABH = 2 m with E_ABH = 21 TPa keeps 0.84 dB.
MARGIN_SPECS: dict[str, Spec] = {
    "min_gain_margin_db": Spec(6.0, "refuse a configuration whose gain margin is below this "
                               "(0: no bound)", "dB", 0.0, 200.0),
    "min_delay_margin_s": Spec(1e-4, "refuse a configuration whose delay margin is below "
                               "this (0: no bound)", "s", 0.0, 10.0),
}

CONTROLLER_NODE_SPECS: dict[str, Spec] = {**CONTROLLER_SPECS, **SAFETY_SPECS, **MARGIN_SPECS,
                                          "wait_for_subscribers": WAIT_SPEC}

EXCITATION_NODE_SPECS: dict[str, Spec] = {
    **EXCITATION_SPECS,
    "wait_for_subscribers": WAIT_SPEC,
    "publish_samples": Spec(1000, "samples per published excitation block", "", 1, 10**7),
    "lead_samples": Spec(4000, "largest lead over the plant's time", "samples", 1, 10**8),
}

PLANT_SPECS: dict[str, Spec] = {
    "real_time_factor": Spec(0.0, "1 paces to the wall clock, 0 as fast as possible", "",
                             0.0, 1000.0),
    "duration_s": Spec(0.0, "stop after this much simulated time (0: never)", "s", 0.0, 1e7),
    "hold_at_sample": Spec(0, "wait before the block that starts at this sample until the value "
                           "changes (0: no hold); the bench holds the loop at each schedule "
                           "boundary so that a set lands there", "samples", 0, 2**62),
    "wait_for_subscribers": Spec(1, "start only when this many nodes subscribe to "
                                 "acceleration (controller, recorder)", "", 0, 100),
    "exit_at_end": Spec(False, "exit once duration_s is reached and every subscriber has the "
                        "last block (nodes started by hand)"),
    "clock_every_blocks": Spec(10, "publish /clock every this many blocks", "", 1, 10**6),
    "sensor_noise_m_s2": Spec(0.0, "RMS of white noise added to the measured acceleration",
                              "m/s^2", 0.0, 1e6),
    "noise_seed": Spec(1, "seed of the sensor noise", "", 0, 2**31 - 1),
    "measure_force": Spec(False, "publish the force on the structure as the impedance head "
                          "measures it (excitation + control force + force_noise_n), on "
                          "topic force"),
    "force_noise_n": Spec(0.0, "RMS of white noise added to the measured force (needs "
                          "measure_force)", "N", 0.0, 1e6),
    "extra_delay_blocks": Spec(0, "extra blocks of delay of the control force inside the plant "
                               "(a plant that differs from the model)", "", 0, 10**4),
}

RECORDER_SPECS: dict[str, Spec] = {
    "bag_path": Spec("bags/run", "folder of the new bag (must not exist)"),
    "storage": Spec("mcap", "mcap | sqlite3"),
    "compression": Spec("none", "none | zstd (MCAP chunks)"),
    "flush_s": Spec(0.5, "write the pending messages to disk this often (a killed recorder "
                    "loses at most this much)", "s", 0.01, 3600.0),
    "record_clock": Spec(False, "record /clock too"),
    "record_diagnostics": Spec(True, "record /diagnostics too"),
    "record_monitor": Spec(False, "record vabh_monitor's /vabh_monitor/frf and "
                           "/vabh_monitor/attenuation too (for Foxglove from the bag)"),
    "loop_delay_samples": Spec(0, "the run's loop delay, for the bag's metadata (0: not "
                               "recorded)", "samples", 0, 10**6),
    "schedule_json": Spec("", "the run's planned segments (JSON, as vabh bench writes it) for "
                          "the bag's metadata: the analysis takes each one's settling"),
}

# The live monitor (vabh_monitor, vabh watch): its own keys; it reads the shared ones and
# the excitation_generator's section too (the run's multisine).
MONITOR_SPECS: dict[str, Spec] = {
    "method": Spec("auto", "auto (multisine when the excitation is one) | multisine | h1"),
    "settle_s": Spec(1.0, "dropped at the start of each configuration (as vabh analyze)", "s",
                     0.0, 1e5),
    "update_s": Spec(1.0, "h1: one estimate per this much signal", "s", 1e-3, 1e5),
    "nperseg": Spec(4096, "h1: Welch segment", "samples", 16, 2**24),
    "average_periods": Spec(0, "average a configuration's last this many periods (0: all for "
                            "a multisine, the last 10 windows for h1)", "", 0, 10**6),
    "hold_s": Spec(0.05, "estimate a period once this much signal has followed it (a "
                   "configuration announced late is known first)", "s", 0.0, 100.0),
    "f_max_hz": Spec(500.0, "resonances of the baseline looked for up to here", "Hz", 0.0,
                     1e7),
    "baseline": Spec("run", "run (the first configuration with the VABH off) | model (the "
                     "params' plant) | the path of a bag (its first VABH-off configuration)"),
    "predict": Spec(True, "the model's prediction beside each measurement (the params' "
                    "plant, each configuration's controller)"),
    "loop_delay_samples": Spec(0, "the loop's delay for the prediction (0: 1 when the "
                               "controller is vabh_rt, else one block)", "samples", 0, 10**6),
    "out_dir": Spec("", "write frf.png each period and monitor.json at the end here "
                    "('': none)"),
    "depth": Spec(10000, "history of the signal subscriptions (best effort)", "", 10, 10**6),
}

# The hard loop's supervisor (vabh_rt): the controller's and the excitation's parameters,
# plus the loop's own.
RT_SPECS: dict[str, Spec] = {
    "pace": Spec("free", "free: as fast as it runs (a simulation twin; waits when the ring "
                 "is full) | realtime: absolute deadlines at the sample period"),
    "samples_per_message": Spec(1000, "samples of each SignalBlock message", "", 1, 10**6),
    "ring_size": Spec(1 << 20, "samples the ring between the loop and the node holds", "",
                      1024, 1 << 26),
    "backend": Spec("twin", "twin (the plant twin), or the path of a shared library exporting "
                    "vabh_io_backend (a DAQ)"),
    "backend_args": Spec("", "text handed to the backend's vabh_io_backend"),
    "lock_memory": Spec(False, "mlockall the process (warns and runs on where not permitted)"),
    "fifo_priority": Spec(0, "SCHED_FIFO priority of the loop thread (0: off; warns where not "
                          "permitted)", "", 0, 99),
    "cpu": Spec(-1, "CPU the loop thread is pinned to (-1: any)", "", -1, 4095),
    "duration_s": Spec(0.0, "stop the loop after this much loop time (0: never)", "s", 0.0, 1e7),
    "hold_at_sample": Spec(0, "free pace: wait before this sample until the value changes "
                           "(0: no hold)", "samples", 0, 2**62),
    "wait_for_subscribers": Spec(1, "start the loop only once this many nodes subscribe to "
                                 "acceleration", "", 0, 100),
    "autostart": Spec(True, "configure and activate at start-up (false: wait for the "
                      "lifecycle transitions)"),
    "sensor_noise_m_s2": Spec(0.0, "plant twin: RMS of white noise added to the measured "
                              "acceleration (the C loop's own generator)", "m/s^2", 0.0, 1e6),
    "noise_seed": Spec(1, "plant twin: seed of its sensor noise", "", 0, 2**63 - 1),
    "arithmetic": Spec("float64", "the controller's arithmetic: float64 (the direct form in "
                       "double) | float32 | q31 (the coupled form as vabh export --target runs "
                       "it on a microcontroller, bit for bit; the loop as stored is checked)"),
}
RT_NODE_SPECS: dict[str, Spec] = {**CONTROLLER_SPECS, **SAFETY_SPECS, **MARGIN_SPECS,
                                  **EXCITATION_SPECS, **RT_SPECS}

# Keys of rclpy itself that a params file may hold for any node; not part of a Config.
USE_SIM_TIME = Spec(False, "follow /clock (simulated time)")
QOS_OVERRIDES = "qos_overrides."

NODE_SPECS: dict[str, dict[str, Spec]] = {
    SHARED: SHARED_SPECS,
    "vabh_controller": CONTROLLER_NODE_SPECS,
    "excitation_generator": EXCITATION_NODE_SPECS,
    "plant_simulator": PLANT_SPECS,
    "bag_recorder": RECORDER_SPECS,
    "vabh_rt": RT_NODE_SPECS,
    "vabh_monitor": {**EXCITATION_SPECS, **MONITOR_SPECS},
}


# ----------------------------------------------------------------------------- typed views
@dataclass(frozen=True)
class BeamParams:
    length_m: float
    width_m: float
    thickness_m: float
    youngs_modulus_pa: float
    density_kg_m3: float
    damping_ratio: float
    n_elements: int


@dataclass(frozen=True)
class LayerParams:
    thickness_m: float
    youngs_modulus_pa: float
    density_kg_m3: float
    damping_ratio: float


@dataclass(frozen=True)
class AbhParams:
    length_m: float
    exponent: float
    truncation_m: float
    youngs_modulus_pa: float
    density_kg_m3: float
    damping_ratio: float
    n_elements: int
    truncation_fraction: float = 0.0

    @property
    def x0_m(self) -> float:
        """The truncation in use: ``truncation_fraction * L_ABH`` if set, else ``truncation_m``."""
        if self.truncation_fraction > 0:
            return self.truncation_fraction * self.length_m
        return self.truncation_m


@dataclass(frozen=True)
class PlantParams:
    head_mass_kg: float
    attach_offset_m: float
    shaker_mass_kg: float
    k_ground_n_m: float
    k_stinger_n_m: float
    identified_frequencies_hz: tuple[float, ...]
    identified_damping: tuple[float, ...]
    damping_match_tolerance: float
    modal_damping_rest: float
    f_max_hz: float
    force_gain_n_per_v: float
    model: str = "fe"
    modal_frequencies_hz: tuple[float, ...] = ()
    modal_damping_ratios: tuple[float, ...] = ()
    modal_constants_per_kg: tuple[float, ...] = ()


@dataclass(frozen=True)
class ControllerParams:
    abh: AbhParams
    n_cb: int
    f_lp_hz: float
    gain: float
    enabled: bool
    prewarp: bool


@dataclass(frozen=True)
class ExcitationParams:
    kind: str
    f_min_hz: float
    f_max_hz: float
    frequency_hz: float
    amplitude_v: float
    period_s: float
    seed: int


@dataclass(frozen=True)
class Config:
    """Everything one params file says, typed and validated."""

    beam: BeamParams
    layer: LayerParams
    damping_f_max_hz: float
    plant: PlantParams
    sample_rate_hz: float
    block_size: int
    controller: ControllerParams
    excitation: ExcitationParams
    raw: dict[str, dict[str, Any]] = field(default_factory=dict, compare=False, repr=False)

    @property
    def loop_delay_s(self) -> float:
        """One block of delay (lockstep loop)."""
        return self.block_size / self.sample_rate_hz

    def with_controller(self, **changes: Any) -> Config:
        """A copy with controller fields (dotted ``abh.*`` keys allowed) changed and validated."""
        flat = {k: v for k, v in controller_values(self.controller).items()}
        for key, value in changes.items():
            key = key.replace("__", ".")
            if key not in CONTROLLER_SPECS:
                raise ParamsError(f"vabh_controller: unknown parameter {key!r}"
                                  f"{did_you_mean(key, CONTROLLER_SPECS)}")
            flat[key] = CONTROLLER_SPECS[key].check(key, value)
        ctrl = _controller_from_flat(flat)
        _check_controller(ctrl)
        return replace(self, controller=ctrl)


def _group(cls: Any, flat: dict[str, Any], prefix: str) -> Any:
    return cls(**{f.name: flat[f"{prefix}.{f.name}"] for f in fields(cls)})


def controller_values(c: ControllerParams) -> dict[str, Any]:
    """The controller's parameters by their dotted ROS names."""
    out = {f"abh.{f.name}": getattr(c.abh, f.name) for f in fields(AbhParams)}
    out.update({k: getattr(c, k) for k in ("n_cb", "f_lp_hz", "gain", "enabled", "prewarp")})
    return out


def _controller_from_flat(flat: dict[str, Any]) -> ControllerParams:
    return ControllerParams(
        abh=_group(AbhParams, flat, "abh"), n_cb=flat["n_cb"], f_lp_hz=flat["f_lp_hz"],
        gain=flat["gain"], enabled=flat["enabled"], prewarp=flat["prewarp"])


def _check_controller(c: ControllerParams) -> None:
    if c.abh.truncation_fraction == 0 and c.abh.truncation_m >= c.abh.length_m:
        raise ParamsError(
            f"abh.truncation_m: {c.abh.truncation_m} must be shorter than abh.length_m "
            f"{c.abh.length_m} (or give abh.truncation_fraction = x0 / L_ABH, which holds "
            "the tip geometry when the length changes)")


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``"; did you mean 'n_cb'?"`` for the known names closest to a mistyped one, else ``""``
    (a dotted name is matched by its last part too: ``n_elments`` finds ``abh.n_elements``)."""
    known = list(known)
    near = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
    if not near:
        tails = {k.rsplit(".", 1)[-1]: k for k in known}
        near = [tails[t] for t in difflib.get_close_matches(name.rsplit(".", 1)[-1], tails,
                                                            n=3, cutoff=0.6)]
    return f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""


def flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested mappings to ROS 2 dotted parameter names."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def validate_node(node: str, values: dict[str, Any]) -> dict[str, Any]:
    """Check a node's flattened parameters against its specs; fill defaults."""
    specs = NODE_SPECS.get(node)
    if specs is None:
        raise ParamsError(f"unknown node section {node!r}{did_you_mean(node, NODE_SPECS)} "
                          f"(known: {', '.join(NODE_SPECS)})")
    out = {k: s.default for k, s in specs.items()}
    for key, value in values.items():
        if key == "use_sim_time":  # ROS's own keys: checked here, used by rclpy only
            USE_SIM_TIME.check(f"{node}: {key}", value)
            continue
        if key.startswith(QOS_OVERRIDES):
            continue
        if key == "plant.modal_damping":
            raise ParamsError(f"{node}: plant.modal_damping (ratios in mode order) was replaced "
                              "by plant.identified_frequencies_hz and plant.identified_damping "
                              "(matched by frequency)")
        if key not in specs:
            raise ParamsError(f"{node}: unknown parameter {key!r}{did_you_mean(key, specs)}")
        out[key] = specs[key].check(key, value)
    return out


def parse(text: str, *, source: str = "<string>") -> Config:
    """Parse a params file's text into a :class:`Config`."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParamsError(f"{source}: not valid YAML: {exc}") from exc
    doc = doc or {}
    if not isinstance(doc, dict):
        raise ParamsError(f"{source}: expected a mapping of node names at the top level")
    sections: dict[str, dict[str, Any]] = {}
    for node, body in doc.items():
        node = str(node).lstrip("/") if node != SHARED else SHARED
        if not isinstance(body, dict) or set(body) != {"ros__parameters"}:
            raise ParamsError(f"{source}: section {node!r} must hold exactly 'ros__parameters'")
        params = body["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise ParamsError(f"{source}: {node}.ros__parameters must be a mapping")
        try:
            sections[node] = validate_node(node, flatten(params))
        except ParamsError as exc:
            raise ParamsError(f"{source}: {exc}") from exc
    for node in NODE_SPECS:
        sections.setdefault(node, validate_node(node, {}))
    return _config(sections)


def _config(sections: dict[str, dict[str, Any]]) -> Config:
    s, e = sections[SHARED], sections["excitation_generator"]
    c = {k: v for k, v in sections["vabh_controller"].items() if k in CONTROLLER_SPECS}
    ident = {k: tuple(s[k]) for k in ("plant.identified_frequencies_hz",
                                      "plant.identified_damping", *MODAL_KEYS)}
    plant = _group(PlantParams, {**s, **ident}, "plant")
    if len(plant.identified_frequencies_hz) != len(plant.identified_damping):
        raise ParamsError(
            f"plant.identified_damping: {len(plant.identified_damping)} ratios for "
            f"{len(plant.identified_frequencies_hz)} plant.identified_frequencies_hz")
    _check_modal(plant, s["loop.sample_rate_hz"])
    ctrl = _controller_from_flat(c)
    _check_controller(ctrl)
    beam = _group(BeamParams, s, "beam")
    if plant.attach_offset_m >= beam.length_m:
        raise ParamsError("plant.attach_offset_m must be shorter than beam.length_m")
    ex = ExcitationParams(**{f.name: e[f.name] for f in fields(ExcitationParams)})
    if ex.kind not in ("multisine", "sine", "sweep", "noise", "off"):
        raise ParamsError(f"excitation_generator: kind {ex.kind!r} is not one of "
                          "multisine, sine, sweep, noise, off")
    return Config(
        beam=beam, layer=_group(LayerParams, s, "layer"), damping_f_max_hz=s["damping.f_max_hz"],
        plant=plant, sample_rate_hz=s["loop.sample_rate_hz"], block_size=s["loop.block_size"],
        controller=ctrl, excitation=ex, raw=sections)


MODAL_KEYS = ("plant.modal_frequencies_hz", "plant.modal_damping_ratios",
              "plant.modal_constants_per_kg")


def _check_modal(p: PlantParams, sample_rate_hz: float) -> None:
    """A modal plant's lists: one entry per mode, ascending below Nyquist, xi and A_k > 0."""
    if p.model not in ("fe", "modal"):
        raise ParamsError(f"plant.model: {p.model!r} is not one of fe, modal")
    f, xi, a = p.modal_frequencies_hz, p.modal_damping_ratios, p.modal_constants_per_kg
    if p.model == "modal" and not f:
        raise ParamsError("plant.modal_frequencies_hz: plant.model is modal but no mode is "
                          "given")
    for key, v in (("plant.modal_damping_ratios", xi), ("plant.modal_constants_per_kg", a)):
        if len(v) != len(f):
            raise ParamsError(f"{key}: {len(v)} values for {len(f)} "
                              "plant.modal_frequencies_hz")
    nyq = sample_rate_hz / 2
    for k in range(len(f)):
        if f[k] <= 0 or f[k] >= nyq:
            raise ParamsError(f"plant.modal_frequencies_hz: mode {k + 1} at {f[k]:g} Hz is not "
                              f"inside (0, Nyquist {nyq:g} Hz)")
        if k and f[k] <= f[k - 1]:
            raise ParamsError(f"plant.modal_frequencies_hz: mode {k + 1} at {f[k]:g} Hz is not "
                              f"above mode {k} at {f[k - 1]:g} Hz (ascending)")
        if not 0 < xi[k] < 1:
            raise ParamsError(f"plant.modal_damping_ratios: mode {k + 1}: {xi[k]:g} is not "
                              "inside (0, 1)")
        if a[k] <= 0:
            raise ParamsError(f"plant.modal_constants_per_kg: mode {k + 1}: {a[k]:g} is not "
                              "> 0 (a driving-point constant is phi_k^2)")


def with_modal_plant(text: str | None, f_hz: Any, xi: Any, a_per_kg: Any) -> dict:
    """The params document ``text`` (or the defaults) with ``plant.model: modal`` and these
    modes (what ``vabh identify`` and ``vabh robust`` write)."""
    doc = yaml.safe_load(text or "") or {}
    shared = doc.setdefault(SHARED, {}).setdefault("ros__parameters", {}) or {}
    doc[SHARED]["ros__parameters"] = shared
    plant = shared.setdefault("plant", {}) or {}
    shared["plant"] = plant
    plant.update(model="modal", modal_frequencies_hz=[float(x) for x in f_hz],
                 modal_damping_ratios=[float(x) for x in xi],
                 modal_constants_per_kg=[float(x) for x in a_per_kg])
    return doc


def load(path: str | Path) -> Config:
    """Load and validate a params file.

    Examples
    --------
    >>> cfg = load("params/nominal.yaml")  # doctest: +SKIP
    >>> cfg.controller.n_cb
    20
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamsError(f"{path}: cannot read: {exc.strerror}") from exc
    return parse(text, source=str(path))


def defaults() -> Config:
    """The embedded defaults (the paper's nominal setup)."""
    return parse("", source="<defaults>")


def config_from_nodes(sections: dict[str, dict[str, Any]]) -> Config:
    """A Config from flattened per-node values (missing nodes and keys take defaults).

    ``sections`` maps ``"/**"``, ``"vabh_controller"`` and ``"excitation_generator"``
    to dotted-name values, as ROS nodes hold them.
    """
    full = {node: validate_node(node, sections.get(node, {})) for node in NODE_SPECS}
    return _config(full)
