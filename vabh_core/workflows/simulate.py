"""``vabh simulate``: the bench's schedule run offline with vabh_core alone.

Same excitation samples, plant discretization, controllers, one-block delay
and configuration rule (a new configuration starts from zero state at its
first sample) as the nodes, so a bench bag and a simulated bag of the same
schedule agree sample for sample where their configurations start at the same
samples. The bag has the recorder's format and is analyzed the same way.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..control.configuration import configure
from ..control.controller import DiscreteVabh
from ..control.design import bounds_of
from ..control.loop import Bounds, DiscretePlant, discretize_plant, loop_model_doc, simulate
from ..errors import MarginError, UnstableLoopError, VabhError
from ..model.structures import PlantModal, experimental_plant
from ..params import CONTROLLER_SPECS, Config, settings_text
from ..records.bags import FORCE_TOPIC, BagWriter, ControllerState
from ..signals.excitation import excitation_force
from ..signals.sensors import acceleration_noise, measured_force
from .schedule import Segment, segment_samples


def plan(cfg: Config, schedule: list[Segment], plant_d: DiscretePlant | None = None, *,
         delay: int | None = None, bounds: Bounds | None = None, arithmetic: str = "float64",
         plant: PlantModal | None = None
         ) -> tuple[list[ControllerState], list[DiscreteVabh | None], list[dict]]:
    """Configurations of the schedule: states, controllers and the result of each set,
    checked as the controllers check them (:func:`vabh_core.control.configuration.configure`)
    at the loop's ``delay`` (samples; default one block) against the margin ``bounds`` (default the
    params' :func:`~vabh_core.control.design.bounds_of`, as the nodes take them); ``arithmetic``
    float32 or q31 (the hard loop's): an enabled one also as stored in it, as vabh_rt
    checks it (:func:`vabh_core.rt.hardloop.check_as_built`; ``plant``: the modal plant, to
    reuse)."""
    delay = cfg.block_size if delay is None else delay
    bounds = bounds_of(cfg) if bounds is None else bounds
    if plant_d is None:
        plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    flat = {k: v for k, v in cfg.raw["vabh_controller"].items() if k in CONTROLLER_SPECS}
    states: list[ControllerState] = []
    ctrls: list[DiscreteVabh | None] = []
    events: list[dict] = []
    start = 0
    for i, seg in enumerate(schedule):
        trial = {**flat, **{k: CONTROLLER_SPECS[k].check(k, v) for k, v in seg.set.items()}}
        try:
            c = configure(cfg, plant_d, trial, config_id=len(states), delay_samples=delay,
                          bounds=bounds)
            if c.enabled and arithmetic != "float64":
                from ..rt.hardloop import check_as_built, safety_of

                plant = experimental_plant(cfg) if plant is None else plant
                check_as_built(cfg.with_controller(**trial), c.controller, c.verdict,
                               arithmetic, safety=safety_of(trial), plant=plant,
                               plant_d=plant_d, bounds=c.verdict.bounds, delay_samples=delay)
            accepted, reason = True, ""
        except (UnstableLoopError, MarginError) as exc:
            if i == 0:
                raise
            accepted, reason = False, f"{exc} {settings_text(trial, seg.set)}"
        except VabhError as exc:
            if i == 0:
                raise
            accepted, reason = False, str(exc)
        events.append({"segment": seg.name, "set": seg.set, "accepted": accepted,
                       "reasons": [reason] if reason else [], "effective_from_sample": start})
        if accepted:
            flat = trial
            states.append(ControllerState(c.config_id, c.enabled, c.controller_values(),
                                          c.controller.order, start, *c.margin_values()))
            ctrls.append(c.controller if c.enabled else None)
        start += segment_samples(seg, cfg)
    return states, ctrls, events


def planned_segments(cfg: Config, schedule: list[Segment]) -> list[dict]:
    """The schedule as a bag records it: each segment with the sample it starts at."""
    out, start = [], 0
    for seg in schedule:
        out.append({"name": seg.name, "from_sample": start, "settle_s": seg.settle_s,
                    "periods": seg.periods})
        start += segment_samples(seg, cfg)
    return out


def run(cfg: Config, schedule: list[Segment], bag: Path, *, progress: bool = True,
        publish_samples: int = 1000, model_file: Path | None = None,
        loop: str = "block", bounds: Bounds | None = None,
        arithmetic: str | None = None) -> dict:
    """Simulate the schedule and write the bag; returns a summary.

    ``bounds``: the margins each set is held to, as the controllers hold it (default: the
    params' ``min_gain_margin_db`` and ``min_delay_margin_s``).

    ``loop``: ``block`` (the lockstep block loop, one block of delay) or ``rt`` (the hard
    loop in C on its plant twin, one sample of delay, free pace). ``model_file``: also
    write the loop it ran (plant, discretization, every configuration) there, as
    :func:`~vabh_core.control.loop.loop_model_doc`. ``arithmetic`` (``--loop rt``): the
    controller's, float64, float32 or q31 (default: the params' ``vabh_rt: arithmetic``).
    """
    if loop not in ("block", "rt"):
        raise VabhError(f"loop {loop!r}: block or rt")
    fs, B = cfg.sample_rate_hz, cfg.block_size
    delay = B if loop == "block" else 1
    n = sum(segment_samples(s, cfg) for s in schedule)
    plant = experimental_plant(cfg)
    plant_d = discretize_plant(plant, fs)
    if loop == "block" and arithmetic not in (None, "float64"):
        raise VabhError(f"arithmetic {arithmetic}: the hard loop's (loop rt); the block "
                        "loop runs float64")
    arith = "float64" if loop == "block" else str(
        arithmetic or cfg.raw.get("vabh_rt", {}).get("arithmetic", "float64"))
    if loop == "rt":
        from ..rt.hardloop import arithmetic_of

        arithmetic_of(arith)
    states, ctrls, events = plan(cfg, schedule, plant_d, delay=delay, bounds=bounds,
                                 arithmetic=arith, plant=plant)
    sched = [(s.effective_from_sample, q) for s, q in zip(states, ctrls, strict=True)]
    if model_file is not None:
        model_file.write_text(json.dumps(loop_model_doc(plant, plant_d, sched,
                                                        block_size=delay)))
    summary = {"bag": str(bag), "samples": n, "simulated_s": n / fs, "loop": loop,
               "arithmetic": arith,
               "loop_delay_samples": delay, "events": {"sets": events[1:]},
               "states": len(states)}
    sensors_p = cfg.raw["plant_simulator"]
    if loop == "rt" and (sensors_p["sensor_noise_m_s2"] > 0 or sensors_p["measure_force"]):
        raise VabhError("the hard loop (loop rt): plant_simulator's sensor_noise_m_s2 and "
                        "measure_force are the block loop's plant; the hard loop's twin takes "
                        "vabh_rt: sensor_noise_m_s2 and noise_seed (it measures no force)")
    if loop == "rt":
        from ..rt.hardloop import run_schedule

        r = run_schedule(cfg, states, ctrls, bag, end_sample=n, plant_d=plant_d,
                         samples_per_message=publish_samples,
                         segments=planned_segments(cfg, schedule), arithmetic=arith)
        from ..records.bags import PARAMS_KEY, params_document, record_metadata

        raw = {**cfg.raw, "vabh_rt": {**cfg.raw.get("vabh_rt", {}), "arithmetic": arith}}
        ran = replace(cfg, raw=raw)  # the arithmetic the loop ran, --arithmetic included
        record_metadata(bag, {PARAMS_KEY: json.dumps(params_document(ran))})  # the whole run
        return {**summary, "loop_stats": r["stats"], "wall_s": r["wall_s"]}
    exc = excitation_force(cfg.excitation, fs, n, cfg.plant.force_gain_n_per_v)
    acc, force = simulate(plant_d, sched, exc, block_size=B,
                          sensor_noise=acceleration_noise(sensors_p, n))
    # the force applied in a block is the excitation plus the previous block's control force
    f_meas = measured_force(sensors_p, exc + np.concatenate([np.zeros(B), force[:-B]])[:n])
    with BagWriter(bag) as w:
        w.set_schedule(planned_segments(cfg, schedule))
        w.set_loop_delay(delay)
        from ..records.bags import params_document

        w.set_params(params_document(cfg))  # the whole run: analysis needs nothing else
        for s in states:
            w.write_state(s, fs)
        for i in range(0, n, publish_samples):
            w.write_block("excitation", i, fs, exc[i:i + publish_samples])
        for i in tqdm(range(0, n, B), desc="writing bag", unit="block", unit_scale=True,
                      disable=not progress, leave=False):
            w.write_block("acceleration", i, fs, acc[i:i + B])
            w.write_block("control_force", i, fs, force[i:i + B])
            if f_meas is not None:
                w.write_block(FORCE_TOPIC, i, fs, f_meas[i:i + B])
    return {**summary, "rms_acceleration": float(np.sqrt(np.mean(acc**2)))}


def summary(result: dict) -> str:
    """The text report of ``vabh simulate``: what was simulated and where its bag is, each
    runtime set's verdict, then the analysis's attenuation table.

    Parameters
    ----------
    result : dict
        :func:`run`'s result with its ``analysis``
        (:func:`~vabh_core.workflows.analysis.analyze_bag` of the bag).
    """
    from .analysis import table
    from .schedule import set_lines

    return "\n".join([f"simulate: {result['simulated_s']:.2f} s simulated; bag {result['bag']}",
                      *set_lines(result["events"]["sets"]), table(result["analysis"])])
