"""The one configuration path of both controllers and vabh simulate (configure): the nominal
set accepted with the controller and margins of its loop, a set beyond the margin bounds or
the loop's stability refused with the verdict's reason (checked against the loop itself),
the configuration frozen.

That both nodes run it shows over their parameter services: their refusals are this path's
wording (tests/vabh_ros/test_vabh_controller.py::test_a_set_is_held_to_the_margin_bounds_and_
0_turns_a_bound_off, tests/vabh_ros/test_vabh_rt.py::test_a_set_on_vabh_rt_is_held_to_the_
margin_bounds_at_one_sample), and vabh simulate's states are its configurations
(test_simulate_states_are_the_configurations below)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from vabh_core import params
from vabh_core.control.configuration import Configuration, configure
from vabh_core.control.controller import synthesize
from vabh_core.control.design import check
from vabh_core.control.loop import (
    Bounds,
    discretize_plant,
    margins,
    max_pole_magnitude,
)
from vabh_core.errors import MarginError, UnstableLoopError
from vabh_core.model.structures import experimental_plant
from vabh_core.workflows import simulate
from vabh_core.workflows.schedule import Segment

ROOT = Path(__file__).resolve().parents[3]
LONG = {"abh.length_m": 2.0}  # stable at one block, below both margin bounds
STIFF = {"abh.youngs_modulus_pa": 2.1e13}  # unstable at one block


@pytest.fixture(scope="module")
def nominal():
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    flat = {k: v for k, v in cfg.raw["vabh_controller"].items()
            if k in params.CONTROLLER_SPECS or k in params.SAFETY_SPECS}
    return cfg, discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz), flat


@pytest.fixture(scope="module")
def accepted(nominal):
    cfg, pd, flat = nominal
    return configure(cfg, pd, flat, config_id=3)


@pytest.fixture(scope="module")
def long_refused(nominal):
    cfg, pd, flat = nominal
    with pytest.raises(MarginError) as e:
        configure(cfg, pd, {**flat, **LONG})
    return e.value


def _same_vabh(a, b) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("b1", "b2", "a1", "a2")) \
        and a.d == b.d and a.sample_rate_hz == b.sample_rate_hz


def test_the_nominal_set_is_accepted_with_its_loops_controller_and_margins(nominal, accepted):
    cfg, pd, flat = nominal
    c = accepted
    assert c.config_id == 3 and c.enabled and c.verdict.accepted
    assert _same_vabh(c.controller, synthesize(cfg))  # the VABH of these values
    delay = cfg.block_size
    assert c.verdict.delay_samples == delay
    assert c.verdict.max_pole_magnitude == max_pole_magnitude(pd, c.controller, delay) < 1.0
    assert c.margins == c.verdict.margins == margins(pd, c.controller, delay)
    b = Bounds.of(cfg.raw["vabh_controller"])  # the params' bounds, as the nodes take them
    assert c.verdict.bounds == b and c.margins.gain_margin_db >= b.min_gain_margin_db
    assert c.margins.delay_margin_s >= b.min_delay_margin_s
    # the values it was given, the controller's apart (vabh_rt's safety limits ride along)
    assert dict(c.values) == flat and list(c.controller_values()) == list(params.CONTROLLER_SPECS)
    assert json.dumps(c.controller_values())  # a ControllerState's parameters


def test_a_set_below_the_margin_bounds_is_refused_with_the_verdicts_reason(nominal,
                                                                          long_refused):
    cfg, pd, flat = nominal
    q, v = check(cfg.with_controller(**LONG), pd)  # design.check's verdict, the nodes' wording
    assert str(long_refused) == v.reason()
    m = margins(pd, q, cfg.block_size)  # the loop itself: stable, both margins short
    assert max_pole_magnitude(pd, q, cfg.block_size) < 1.0
    assert m.gain_margin_db < 6.0 and m.delay_margin_s < 1e-4
    assert long_refused.violated == ("gain_margin", "delay_margin")
    text = str(long_refused)
    assert text.startswith("margins below their bounds at a loop delay of 20 samples")
    assert f"gain margin {m.gain_margin_db:.3g} dB" in text
    # 0 turns the bounds off: the same set is accepted
    assert configure(cfg, pd, {**flat, **LONG}, bounds=Bounds(0.0, 0.0)).verdict.accepted


def test_an_unstable_set_is_refused_naming_its_pole(nominal):
    cfg, pd, flat = nominal
    with pytest.raises(UnstableLoopError) as e:
        configure(cfg, pd, {**flat, **STIFF}, bounds=Bounds(0.0, 0.0))
    q = synthesize(cfg.with_controller(**STIFF))
    r = max_pole_magnitude(pd, q, cfg.block_size)
    assert r >= 1.0 and e.value.max_pole_magnitude == r
    assert str(e.value) == (f"closed loop unstable: a pole has |z| = {r:.6f} >= 1 with a "
                            "loop delay of 20 samples (200 µs)")


def test_the_delay_is_the_callers(nominal, accepted):
    """vabh_rt's loop delay, one sample, against the block loop's: the loop is the same but
    for 19 samples of delay, so at the same crossing the delay margin is 19 samples more."""
    cfg, pd, flat = nominal
    c1 = configure(cfg, pd, flat, delay_samples=1)
    cb = accepted
    assert c1.verdict.delay_samples == 1 and c1.margins == margins(pd, c1.controller, 1)
    assert c1.margins.delay_margin_hz == pytest.approx(cb.margins.delay_margin_hz, rel=1e-12)
    assert c1.margins.delay_margin_s - cb.margins.delay_margin_s == pytest.approx(
        (cfg.block_size - 1) / cfg.sample_rate_hz, rel=1e-9)


def test_the_configuration_is_frozen(nominal, accepted):
    cfg, pd, flat = nominal
    given = dict(flat)
    a = accepted
    c = Configuration(0, given, a.controller, a.margins, a.verdict)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.config_id = 1  # type: ignore[misc]
    with pytest.raises(TypeError):
        c.values["enabled"] = False  # type: ignore[index]
    given["gain"] = 2.0  # the caller's dict is its own
    assert c.values["gain"] == flat["gain"]
    off = c.with_values(c.config_id + 1, enabled=False)  # the divergence guard's disable
    assert (off.config_id, off.enabled, c.enabled) == (c.config_id + 1, False, True)
    assert off.controller is c.controller and off.verdict is c.verdict
    assert c.with_values(force_limit_n=1.0).config_id == c.config_id


def test_simulate_states_are_the_configurations(nominal, accepted, long_refused):
    """vabh simulate's plan: an accepted set is a configuration of this path, a refused one
    is refused with its reason and the settings it was computed with."""
    cfg, pd, _ = nominal
    sched = [Segment("vabh", {}, 0.0, 1), Segment("long", dict(LONG), 0.0, 1)]
    states, ctrls, events = simulate.plan(cfg, sched, pd)
    assert [e["accepted"] for e in events] == [True, False] and len(states) == 1
    assert events[1]["reasons"][0].startswith(str(long_refused) + " (asked: abh.length_m=2;")
    s, c = states[0], accepted
    assert (s.config_id, s.enabled, s.parameters, s.order) == (
        0, True, c.controller_values(), c.controller.order)
    assert (s.gain_margin_db, s.phase_margin_deg, s.delay_margin_s) == c.margin_values()
    assert ctrls[0] is not None and _same_vabh(ctrls[0], c.controller)
