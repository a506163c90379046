"""The hard loop from Python: the VABH per sample at one sample of delay, in C.

The loop itself is ``vabh_core/rt/rt_loop.c`` (C11, run in a thread of its own,
never touching Python, a lock or the allocator), computing the force with the
hand-written sections and guard that ``vabh export --format c`` writes too
(``vabh_core/rt/vabh_sections.c``, ``vabh_step_guarded_with``; the coefficients come
through the seam, :class:`LoopController`); ``vabh_core/rt/_rtloop.c`` is the one seam.

**Arithmetic** (``arithmetic``): ``float64``, the default, is that direct form in
double. ``float32`` and ``q31`` run what ``vabh export --target`` puts on a
microcontroller: the coupled form of :mod:`vabh_core.control.realization` behind the
per-sample guard, in that arithmetic (``vabh_core/rt/coupled.c``: the
operations, in the order, of :mod:`vabh_core.control.targets`' C, so
:class:`vabh_core.control.targets.GuardModel` is the loop's force bit for bit); the
acceleration enters as ``VABH_FROM_SI`` makes it a sample and the force leaves
as ``VABH_TO_SI`` makes it newtons. Such a configuration is accepted only once
the loop with the controller as stored (its coefficients quantized) keeps the
margin bounds and loses at most
:data:`~vabh_core.control.realization.ATTENUATION_LOSS_DB` at every resonance
(:func:`check_as_built`, the export's :func:`~vabh_core.control.realization.loop_check`).

This module holds what surrounds it: the controller as the loop takes it, the
excitation period, the plant twin's matrices, draining the ring into arrays, the
lateness figures, and :func:`run_schedule`, a schedule run on the loop without ROS
(``vabh simulate --loop rt``).

Loop rule (the paper's real-time controller, one sample of delay): at sample
``n`` the loop reads ``a_n``, computes ``u_n`` and writes
``f_{n+1} = e_{n+1} + u_n``, which acts from sample ``n + 1``. That is
:func:`vabh_core.control.loop.simulate` with ``block_size=1``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..control import targets as tg
from ..control.controller import DiscreteVabh
from ..control.design import Design, Verdict, attenuation
from ..control.loop import Bounds, DiscretePlant
from ..control.realization import Q31_ONE, LoopCheck, Realization, loop_check, realize
from ..errors import DesignError, VabhError
from ..model.structures import PlantModal
from ..params import SAFETY_SPECS, Config
from ..records.bags import BagWriter
from ..signals.excitation import excitation_force

Array = np.ndarray
PACES = ("free", "realtime")
ARITHMETICS = ("float64", "float32", "q31")  # float64: the direct form; else coupled
# The extension's own constants, read from it (never copied here): the compiled capacities
# (pyproject.toml's VABH_MAX_SECTIONS, VABH_WINDOW_CAPACITY), the event and pace codes, the
# histograms' bins; hardloop.MAX_SECTIONS etc. are its values.
SEAM_CONSTANTS = ("MAX_SECTIONS", "WINDOW_CAPACITY", "EVENT_SWAP", "EVENT_DIVERGED",
                  "EVENT_IO_ERROR", "EVENT_END", "PACE_FREE", "PACE_REALTIME", "LATE_BINS",
                  "COMPUTE_BINS", "ARITH_FLOAT64", "ARITH_FLOAT32", "ARITH_Q31")


class RtLoopError(VabhError):
    """The hard loop cannot be built or run as asked."""


def _ext() -> Any:
    try:
        from . import _rtloop  # type: ignore[attr-defined]
    except ImportError as exc:  # pragma: no cover - the setup builds it
        raise RtLoopError("the hard loop's C extension is not built (make setup builds it; "
                          f"it needs a C compiler): {exc}") from exc
    return _rtloop


def __getattr__(name: str) -> Any:
    """The extension's constants (:data:`SEAM_CONSTANTS`) as this module's attributes."""
    if name in SEAM_CONSTANTS:
        return getattr(_ext(), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class Event(NamedTuple):
    """One of the loop's events: its kind (EVENT_SWAP, _DIVERGED, _IO_ERROR, _END), the
    configuration in force, the sample."""

    kind: int
    config_id: int
    sample: int


@dataclass(frozen=True)
class Coupled:
    """A controller in float32 / q31 as the loop takes it (``coupled.h``): the coupled form's
    8 rows of n coefficients (e11, e12, e21, e22, b1, b2, c1, c2), each section's shift (q31),
    the direct term and output shift, the SI conversions and the guard's limits, every value
    exact in the target's type (float32 values, int32 mantissas; limits in samples)."""

    arithmetic: int
    coefficients: Array
    shifts: Array
    d: float
    out_shift: int
    from_si: float
    to_si: float
    force_limit: float
    acceleration_limit: float
    divergence_rms: float
    square_scale: float

    def fields(self) -> dict:
        """The fields by name, as the extension takes them."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class LoopController:
    """One configuration as the loop takes it: the direct form's sections (b1, b2, a1, a2,
    d: float64), the guard's SI limits and window, and, for float32 / q31, the ``coupled``
    controller the loop runs instead (then the sections are unused)."""

    config_id: int
    enabled: bool
    apply_from: int
    d: float
    b1: Array
    b2: Array
    a1: Array
    a2: Array
    force_limit_n: float
    acceleration_limit_m_s2: float
    divergence_rms_m_s2: float
    window_len: int
    coupled: Coupled | None = None

    def fields(self) -> dict:
        """The fields by name, as the extension takes them (``coupled`` too)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["coupled"] = None if self.coupled is None else self.coupled.fields()
        return out


def excitation_period(cfg: Config) -> Array:
    """One period of the excitation force (N) the loop repeats."""
    ex = cfg.excitation
    if ex.kind not in ("multisine", "off"):
        raise RtLoopError(f"the hard loop repeats one period of its excitation: kind "
                          f"{ex.kind!r} has none (use multisine or off)")
    n = int(round(ex.period_s * cfg.sample_rate_hz))
    return np.ascontiguousarray(excitation_force(ex, cfg.sample_rate_hz, n,
                                                 cfg.plant.force_gain_n_per_v))


def safety_of(flat: dict) -> dict:
    """The guard's values of a flat parameter dict (defaults where absent)."""
    return {k: flat.get(k, s.default) for k, s in SAFETY_SPECS.items()}


def arithmetic_of(name: str) -> str:
    """``name`` if it is one of :data:`ARITHMETICS`; RtLoopError naming them otherwise."""
    if name not in ARITHMETICS:
        raise RtLoopError(f"arithmetic {name!r}: one of {', '.join(ARITHMETICS)}")
    return name


def realization_of(q: DiscreteVabh, arithmetic: str, safety: dict) -> Realization:
    """``q`` stored as a target stores it in ``arithmetic`` (float32 or q31), scaled for the
    guard's acceleration limit (q31: full scales of twice the limits)."""
    return realize(q, arithmetic, acceleration_limit_m_s2=float(safety["acceleration_limit_m_s2"]),
                   force_limit_n=float(safety["force_limit_n"]))


def coupled_of(r: Realization, safety: dict) -> Coupled:
    """The coupled controller ``r`` and its guard's limits as the seam takes them (every
    value exact in the target's type: float32 values, int32 mantissas; limits in samples,
    as :func:`vabh_core.control.targets.c_sources` writes them)."""
    n = r.n_sections
    rows = [r.E[:, 0, 0], r.E[:, 0, 1], r.E[:, 1, 0], r.E[:, 1, 1], r.B[:, 0], r.B[:, 1],
            r.C[:, 0], r.C[:, 1]]
    coefs = np.ascontiguousarray(np.concatenate([np.asarray(x, float) for x in rows]))
    shifts = np.ascontiguousarray(np.zeros(n) if r.shift is None else r.shift, dtype=np.float64)
    fl, al, dr = (float(v.rstrip("f")) for v in tg._guard_limits(r, safety))
    q31 = r.precision == "q31"
    ext = _ext()
    return Coupled(
        arithmetic=ext.ARITH_Q31 if q31 else ext.ARITH_FLOAT32, coefficients=coefs,
        shifts=shifts, d=float(r.d), out_shift=int(r.out_shift) if q31 else 0,
        from_si=Q31_ONE / r.input_scale, to_si=r.output_scale / Q31_ONE, force_limit=fl,
        acceleration_limit=al, divergence_rms=dr,
        square_scale=0.0 if q31 else tg.square_scale(float(safety["acceleration_limit_m_s2"])))


def loop_controller(config_id: int, q: DiscreteVabh | None, *, enabled: bool, safety: dict,
                    sample_rate_hz: float, apply_from: int = -1,
                    arithmetic: str = "float64") -> LoopController:
    """A configuration as the loop takes it (``q`` None or ``enabled`` False: zero force);
    ``arithmetic`` float32 or q31: ``q`` in that arithmetic (:func:`coupled_of`)."""
    ext = _ext()
    window = max(1, int(round(safety["divergence_window_s"] * sample_rate_hz)))
    if window > ext.WINDOW_CAPACITY:
        raise RtLoopError(f"divergence_window_s: {safety['divergence_window_s']:g} s is "
                          f"{window} samples, beyond the loop's {ext.WINDOW_CAPACITY}")
    if q is not None and q.n_sections > ext.MAX_SECTIONS:
        raise RtLoopError(f"{q.n_sections} sections: the loop holds at most "
                          f"{ext.MAX_SECTIONS}")
    z = np.zeros(0)
    b1, b2, a1, a2 = ((q.b1, q.b2, q.a1, q.a2) if q is not None else (z, z, z, z))
    arr = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    coupled = None
    if arithmetic_of(arithmetic) != "float64" and q is not None:
        try:
            coupled = coupled_of(realization_of(q, arithmetic, safety), safety)
        except DesignError as exc:
            raise RtLoopError(f"arithmetic {arithmetic}: {exc}") from exc
    return LoopController(
        config_id=int(config_id), enabled=bool(enabled and q is not None),
        apply_from=int(apply_from), d=float(q.d) if q is not None else 0.0, b1=arr(b1),
        b2=arr(b2), a1=arr(a1), a2=arr(a2), force_limit_n=float(safety["force_limit_n"]),
        acceleration_limit_m_s2=float(safety["acceleration_limit_m_s2"]),
        divergence_rms_m_s2=float(safety["divergence_rms_m_s2"]), window_len=window,
        coupled=coupled)


def check_as_built(cfg: Config, q: DiscreteVabh, v: Verdict, arithmetic: str, *,
                   safety: dict, plant: PlantModal, plant_d: DiscretePlant, bounds: Bounds,
                   delay_samples: int = 1) -> LoopCheck | None:
    """The loop with ``q`` as ``arithmetic`` stores it (scaled for the guard's ``safety``
    limits), beside the design (``v``: its verdict at ``delay_samples``), as ``vabh export
    --target`` checks it (:func:`vabh_core.control.realization.loop_check`), and against the margin
    ``bounds``.

    Returns None for float64 (the design itself runs).

    Raises
    ------
    RtLoopError
        The as-built loop unstable, below a bound, or losing more than
        :data:`~vabh_core.control.realization.ATTENUATION_LOSS_DB` at a resonance: the figures.
    """
    if arithmetic_of(arithmetic) == "float64":
        return None
    try:
        built = realization_of(q, arithmetic, safety).as_built().direct_form()
    except DesignError as exc:
        raise RtLoopError(f"arithmetic {arithmetic}: {exc}") from exc
    ref = Design(cfg, plant, plant_d, q, delay_samples, v.max_pole_magnitude, v.margins,
                 attenuation(plant_d, plant, q, delay_samples), verdict=v)
    lc = loop_check(cfg, q, built, reference=ref)
    problems = list(lc.problems)
    m = lc.built_margins
    if m is not None:
        problems += [f"as built, {w}" for _, w in bounds.violations(
            m.gain_margin_db, m.delay_margin_s, gain_margin_hz=m.gain_margin_hz,
            delay_margin_hz=m.delay_margin_hz)]
    if problems:
        raise RtLoopError(f"arithmetic {arithmetic}: refused, the controller as stored: "
                          + "; ".join(problems))
    return lc


def twin_matrices(plant_d: DiscretePlant) -> dict:
    """The plant twin's A, B, C (row-major doubles) and D by name (the same ZOH as
    vabh_core.control.loop)."""
    c = np.ascontiguousarray
    return {"A": c(plant_d.A, dtype=np.float64), "B": c(plant_d.B, dtype=np.float64),
            "C": c(plant_d.C, dtype=np.float64), "D": float(plant_d.D)}


@dataclass
class Drained:
    """Samples out of the ring: index, excitation, acceleration and control force."""

    sample: Array
    excitation: Array
    acceleration: Array
    force: Array


class HardLoop:
    """The C loop, configured and allocated, not yet started.

    Parameters
    ----------
    cfg : Config
        Sample rate and excitation.
    first : LoopController
        The first configuration (:func:`loop_controller`), in force from sample 0.
    plant_d : DiscretePlant, optional
        The plant twin (the built-in backend); or
    backend : str, optional
        A shared library exporting ``vabh_io_backend`` (a DAQ), with ``backend_args``.
    pace : "free" | "realtime"
    ring_capacity : int
        Samples the ring holds (rounded up to a power of two).
    end_sample : int
        Stop before this sample (0: run until stopped).
    fifo_priority, cpu : int
        SCHED_FIFO priority (0: off) and CPU of the loop thread (-1: any); a failure
        is a warning of :meth:`start`, and the loop runs on.
    sensor_noise_m_s2, noise_seed : float, int
        The plant twin's acceleration sensor: white Gaussian noise of this RMS, from the
        C loop's own seeded generator (xoshiro256**: not numpy's stream), which the
        controller sees as the plant node's does.
    """

    def __init__(self, cfg: Config, first: LoopController, *,
                 plant_d: DiscretePlant | None = None,
                 backend: str | None = None, backend_args: str = "", pace: str = "free",
                 ring_capacity: int = 1 << 20, end_sample: int = 0, fifo_priority: int = 0,
                 cpu: int = -1, sensor_noise_m_s2: float = 0.0, noise_seed: int = 1) -> None:
        if pace not in PACES:
            raise RtLoopError(f"pace {pace!r}: free or realtime")
        if backend is None and plant_d is None:
            raise RtLoopError("a backend, or the plant twin's plant, is needed")
        self.fs = cfg.sample_rate_hz
        self.pace = pace
        ext = _ext()
        try:
            twin = {**twin_matrices(plant_d), "noise_rms_m_s2": float(sensor_noise_m_s2),
                    "seed": int(noise_seed)} if plant_d is not None and backend is None else None
            self._loop = ext.Loop(
                self.fs, excitation_period(cfg), first.fields(), plant=twin, backend=backend,
                backend_args=backend_args, ring_capacity=int(ring_capacity),
                pace=ext.PACE_REALTIME if pace == "realtime" else ext.PACE_FREE,
                end_sample=int(end_sample), fifo_priority=int(fifo_priority), cpu=int(cpu))
        except (OSError, ValueError, TypeError) as exc:
            raise RtLoopError(str(exc)) from exc

    def start(self) -> list[str]:
        """Start the loop thread; the options that could not be had, as warnings."""
        return list(self._loop.start())

    def stop(self) -> None:
        self._loop.stop()

    def pause(self, paused: bool) -> None:
        self._loop.pause(paused)

    def hold(self, sample: int) -> None:
        """Free pace: wait before ``sample`` (0: none); a publish made meanwhile applies there."""
        self._loop.hold(int(sample))

    def end(self, sample: int) -> None:
        """Stop before ``sample`` (0: never)."""
        self._loop.end(int(sample))

    def publish(self, controller: LoopController) -> None:
        try:
            self._loop.publish(**controller.fields())
        except (ValueError, TypeError) as exc:
            raise RtLoopError(str(exc)) from exc

    @property
    def sample(self) -> int:
        return int(self._loop.sample)

    @property
    def finished(self) -> bool:
        return bool(self._loop.finished)

    def drain(self, max_samples: int = 1 << 20) -> Drained:
        s, e, a, f = self._loop.drain(int(max_samples))
        return Drained(np.frombuffer(s, np.int64), np.frombuffer(e), np.frombuffer(a),
                       np.frombuffer(f))

    def events(self) -> list[Event]:
        """The events since the last call, oldest first."""
        return [Event(*e) for e in self._loop.events()]

    def stats(self) -> dict:
        return summarize(self._loop.stats(), self.fs)


def summarize(st: dict, sample_rate_hz: float) -> dict:
    """The loop's figures: samples, real-time factor, lateness as cyclictest reports it
    (min, mean, p99, max, histogram overflow; 1 µs bins), compute time per sample
    (median, max), ring drops and waits, swaps, guard counts."""
    late = np.asarray(st.pop("late_hist"), dtype=np.int64)
    comp = np.asarray(st.pop("compute_hist"), dtype=np.int64)
    n_late = int(late.sum() + st["late_overflow"])
    out = dict(st)
    out["simulated_s"] = st["samples"] / sample_rate_hz
    out["real_time_factor"] = out["simulated_s"] / st["wall_s"] if st["wall_s"] > 0 else 0.0
    if n_late:
        c = np.cumsum(late)
        p99 = int(np.searchsorted(c, 0.99 * n_late))
        out.update(latency_samples=n_late, late_min_us=float(st["late_min_us"]),
                   late_mean_us=float(st["late_sum_us"] / n_late),
                   late_p99_us=float(p99) if p99 < len(late) else None,
                   late_max_us=float(st["late_max_us"]),
                   late_share=st["late"] / max(1, st["samples"]))
    else:
        for k in ("late_min_us", "late_max_us"):
            out[k] = None
    out["late_share"] = st["late"] / max(1, st["samples"])  # more than one period late
    out.pop("late_sum_us", None)
    n_comp = int(comp.sum() + st["compute_overflow"])
    if n_comp:
        med = int(np.searchsorted(np.cumsum(comp), 0.5 * n_comp))
        out["compute_median_ns"] = 10.0 * med + 5.0 if med < len(comp) else None
    out["compute_max_ns"] = float(st["compute_max_ns"])
    return out


# ----------------------------------------------------------------------------- a schedule
def run_schedule(cfg: Config, states: list, controllers: list, bag: Path, *,
                 end_sample: int, samples_per_message: int = 1000,
                 plant_d: DiscretePlant, segments: list[dict] | None = None,
                 arithmetic: str | None = None) -> dict:
    """The planned configurations on the hard loop (plant twin, free pace), into a bag.

    ``states`` and ``controllers`` as :func:`vabh_core.workflows.simulate.plan` gives them; each
    configuration is published while the loop holds at its first sample, so it applies
    there exactly. The bag has the recorder's topics in blocks of ``samples_per_message``.
    ``arithmetic``: the controller's (default: the params' ``vabh_rt: arithmetic``).
    """
    fs = cfg.sample_rate_hz
    rt = cfg.raw.get("vabh_rt", {})
    arith = arithmetic_of(arithmetic or rt.get("arithmetic", "float64"))
    configs = [loop_controller(s.config_id, q, enabled=s.enabled,
                              safety=safety_of(s.parameters), sample_rate_hz=fs,
                              apply_from=s.effective_from_sample, arithmetic=arith)
              for s, q in zip(states, controllers, strict=True)]
    loop = HardLoop(cfg, configs[0], plant_d=plant_d, end_sample=end_sample,
                    sensor_noise_m_s2=rt.get("sensor_noise_m_s2", 0.0),
                    noise_seed=rt.get("noise_seed", 1))
    starts = [s.effective_from_sample for s in states][1:]
    if starts:
        loop.hold(starts[0])
    parts: list[Drained] = []
    t0 = time.monotonic()
    loop.start()
    k = 0
    while True:
        parts.append(loop.drain())
        if k < len(starts) and loop.sample == starts[k]:
            loop.publish(configs[k + 1])
            k += 1
            loop.hold(starts[k] if k < len(starts) else 0)
        if loop.finished:
            parts.append(loop.drain())
            break
        time.sleep(0.002)
    loop.stop()
    wall = time.monotonic() - t0
    d = Drained(*(np.concatenate([getattr(p, f) for p in parts])
                  for f in ("sample", "excitation", "acceleration", "force")))
    write_bag(bag, states, d, fs, samples_per_message, segments)
    return {"samples": int(len(d.sample)), "wall_s": wall, "stats": loop.stats(),
            "events": loop.events()}


def write_bag(bag: Path, states: list, d: Drained, fs: float, per_message: int,
              segments: list[dict] | None = None) -> None:
    """The recorder's topics from drained samples (loop delay: one sample)."""
    with BagWriter(bag) as w:
        w.set_loop_delay(1)
        if segments:
            w.set_schedule(segments)
        for s in states:
            w.write_state(s, fs)
        n = len(d.sample)
        for i in range(0, n, per_message):
            first = int(d.sample[i])
            w.write_block("excitation", first, fs, d.excitation[i:i + per_message])
            w.write_block("acceleration", first, fs, d.acceleration[i:i + per_message])
            w.write_block("control_force", first, fs, d.force[i:i + per_message])
