"""The hard loop in a microcontroller's arithmetic: float32 and q31 (the coupled form of
vabh_core.control.realization behind the per-sample guard, as `vabh export --target` writes it),
against the host model of the target's C (vabh_core.control.targets.GuardModel), bit for bit."""

from dataclasses import replace

import numpy as np
import pytest

from vabh_core.control import realization as rz
from vabh_core.control import targets as tg
from vabh_core.control.controller import synthesize
from vabh_core.control.design import check
from vabh_core.control.loop import Bounds, discretize_plant
from vabh_core.errors import VabhError
from vabh_core.model.structures import experimental_plant
from vabh_core.rt import hardloop

N = 20000  # samples: 0.2 s, two periods of the 0.1 s multisine


@pytest.fixture(scope="module")
def short(cfg):
    """The nominal setup with a 0.1 s multisine (10 Hz lines, 10-500 Hz)."""
    return replace(cfg, excitation=replace(cfg.excitation, f_min_hz=10.0, period_s=0.1))


@pytest.fixture(scope="module")
def plant(short):
    return experimental_plant(short)


@pytest.fixture(scope="module")
def plant_d(short, plant):
    return discretize_plant(plant, short.sample_rate_hz)


@pytest.fixture(scope="module")
def q(short):
    return synthesize(short)


def _run(cfg, plant_d, q, arithmetic, safety, n=N, noise=0.0):
    first = hardloop.loop_controller(0, q, enabled=True, safety=safety, apply_from=0,
                                   sample_rate_hz=cfg.sample_rate_hz, arithmetic=arithmetic)
    loop = hardloop.HardLoop(cfg, first, plant_d=plant_d, end_sample=n, sensor_noise_m_s2=noise)
    loop.start()
    parts = []
    while not loop.finished:
        parts.append(loop.drain())
    parts.append(loop.drain())
    loop.stop()
    d = hardloop.Drained(*(np.concatenate([getattr(p, f) for p in parts])
                         for f in ("sample", "excitation", "acceleration", "force")))
    assert len(d.sample) == n
    return d, loop.stats()


def _model(q, arithmetic, safety, acceleration):
    """The target's vabh_step_guarded on the host: VABH_FROM_SI, the guard and the
    controller in the target's arithmetic, VABH_TO_SI."""
    r = hardloop.realization_of(q, arithmetic, safety)
    g = tg.GuardModel(r, {**safety, "enabled": True})
    y = [g(u) for u in rz.from_si(r, acceleration)]
    return rz.to_si(r, np.array(y)), g


def _safety(cfg, **kw):
    return {**hardloop.safety_of(cfg.raw["vabh_controller"]), **kw}


@pytest.mark.parametrize("arithmetic", ["float32", "q31"])
def test_the_loops_force_is_the_targets_bit_for_bit(short, plant_d, q, arithmetic):
    """Closed loop on the plant twin with sensor noise: the force the loop computed from
    each acceleration it read is the host model's of the target's C, to the last bit; and
    the loop is the float64 design's within the realization's error: float32 within the
    issue's 1e-4 relative RMS (4e-7 measured), q31 within twice its predicted rounding
    noise (an absolute floor from its full scale of twice the force limit: 1.3x measured
    at this 0.4 N RMS force)."""
    safety = _safety(short)
    d, st = _run(short, plant_d, q, arithmetic, safety, noise=0.05)
    ref, g = _model(q, arithmetic, safety, d.acceleration)
    assert np.array_equal(d.force, ref)
    assert st["input_faults"] == g.input_faults == 0 and st["saturated"] == g.saturated == 0
    assert st["state_saturated"] == 0
    d64, _ = _run(short, plant_d, q, "float64", safety, noise=0.05)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    err = rms(d.force - d64.force)
    if arithmetic == "float32":
        assert err <= rz.BOUND * rms(d64.force)
    else:
        r = hardloop.realization_of(q, arithmetic, safety)
        assert err <= 2 * rz.predict(r, rms(d64.acceleration)).rounding_n


@pytest.mark.parametrize("arithmetic", ["float32", "q31"])
def test_the_guard_in_the_targets_arithmetic(short, plant_d, q, arithmetic):
    """A force limit the loop reaches and a divergence threshold it crosses: clipping, the
    trip sample and the zero force after it are the target's, bit for bit."""
    d0, _ = _run(short, plant_d, q, "float64", _safety(short), n=5000)
    f_rms = float(np.sqrt(np.mean(d0.force**2)))
    a_rms = float(np.sqrt(np.mean(d0.acceleration[2000:] ** 2)))
    safety = _safety(short, force_limit_n=0.5 * f_rms, divergence_rms_m_s2=0.9 * a_rms,
                     divergence_window_s=0.005)
    d, st = _run(short, plant_d, q, arithmetic, safety, n=8000)
    ref, g = _model(q, arithmetic, safety, d.acceleration)
    assert np.array_equal(d.force, ref)
    assert g.saturated > 0 and g.diverged and st["saturated"] == g.saturated
    assert st["diverged"] == 1
    if arithmetic == "q31":  # its full scale, twice the force limit, reached: saturated
        assert g.q31 is not None and st["state_saturated"] == g.q31.saturated > 0
    trip = int(np.flatnonzero(d.force != 0)[-1])
    assert np.all(d.force[trip + 1:] == 0) and trip < 7000


def test_float64_is_todays_direct_form(short, plant_d, q):
    """The default arithmetic is the export's direct form: the same fields as asked for."""
    safety = _safety(short)
    a = hardloop.loop_controller(0, q, enabled=True, safety=safety, sample_rate_hz=1e5)
    b = hardloop.loop_controller(0, q, enabled=True, safety=safety, sample_rate_hz=1e5,
                               arithmetic="float64")
    fa, fb = a.fields(), b.fields()
    assert a.coupled is None and b.coupled is None and list(fa) == list(fb)
    assert all(np.array_equal(fa[k], fb[k]) for k in fa if k != "coupled")


def test_an_unknown_arithmetic_is_refused(short, q):
    with pytest.raises(hardloop.RtLoopError, match="one of float64, float32, q31"):
        hardloop.loop_controller(0, q, enabled=True, safety=_safety(short),
                               sample_rate_hz=1e5, arithmetic="float16")


def test_the_as_built_loop_is_checked(short, plant, plant_d, q):
    """The configuration path checks the loop with the controller as stored: q31 of the
    nominal design keeps its margins and attenuation (the export's check, at one sample);
    bounds the as-built loop misses refuse it with the figures."""
    _, v = check(short, plant_d, delay_samples=1, controller=q)
    lc = hardloop.check_as_built(short, q, v, "q31", safety=_safety(short), plant=plant,
                               plant_d=plant_d, bounds=Bounds.of({}))
    assert lc is not None and not lc.problems and lc.worst_loss_db < rz.ATTENUATION_LOSS_DB
    assert hardloop.check_as_built(short, q, v, "float64", safety=_safety(short), plant=plant,
                                 plant_d=plant_d, bounds=Bounds.of({})) is None
    gm = lc.built_margins.gain_margin_db
    with pytest.raises(VabhError, match="as built, gain margin"):
        hardloop.check_as_built(short, q, v, "float32", safety=_safety(short), plant=plant,
                              plant_d=plant_d, bounds=Bounds(gm + 1.0, 0.0))


def test_the_command_offers_the_loops_arithmetics():
    from vabh import cli

    assert cli.ARITHMETICS == hardloop.ARITHMETICS


def test_simulate_records_the_arithmetic_it_ran(cfg, tmp_path):
    """`vabh simulate --loop rt --arithmetic q31`: the bag's params say q31 (an analysis or
    a replay of it knows what ran); the block loop refuses an arithmetic it does not run."""
    from vabh_core.records import bags
    from vabh_core.workflows import simulate as vs
    from vabh_core.workflows.schedule import Segment

    short = replace(cfg, excitation=replace(cfg.excitation, f_min_hz=100.0, period_s=0.01))
    sched = [Segment("on", {"enabled": True}, 0.0, 2)]
    s = vs.run(short, sched, tmp_path / "bag", progress=False, loop="rt", arithmetic="q31")
    assert s["arithmetic"] == "q31" and s["samples"] == 2000
    doc = bags.read_run(tmp_path / "bag").params
    assert doc is not None and doc["vabh_rt"]["ros__parameters"]["arithmetic"] == "q31"
    with pytest.raises(VabhError, match="the block loop runs float64"):
        vs.run(short, sched, tmp_path / "b2", progress=False, arithmetic="q31")


@pytest.mark.parametrize("arithmetic, swaps", [("float32", [0]), ("q31", [0, 5000])])
def test_new_limits_keep_the_state_unless_the_stored_controller_changes(
        short, plant_d, q, arithmetic, swaps):
    """The same configuration with a new force limit: float32 stores the same controller
    (its scaling is the acceleration limit's), so only the guard's limit changes and the
    filter keeps its state; q31's output full scale is twice the force limit, so its
    stored controller changes and starts from zero state, announced as a swap."""
    fs = short.sample_rate_hz
    tup = lambda **kw: hardloop.loop_controller(  # noqa: E731
        0, q, enabled=True, safety=_safety(short, **kw), sample_rate_hz=fs, apply_from=0,
        arithmetic=arithmetic)
    loop = hardloop.HardLoop(short, tup(), plant_d=plant_d, end_sample=10000)
    loop.hold(5000)
    loop.start()
    while loop.sample < 5000:
        loop.drain()
    loop.publish(tup(force_limit_n=40.0))
    loop.hold(0)
    while not loop.finished:
        loop.drain()
    loop.stop()
    assert [n for k, _, n in loop.events() if k == hardloop.EVENT_SWAP] == swaps
