"""The microcontroller exports, cross-compiled and run on the Cortex-M each targets under
QEMU: their force equals the host model of the same arithmetic bit for bit, stays within
the predicted error of the float64 design, and their guard acts as the host's."""

import shlex
import subprocess
import sys

import numpy as np
import pytest

from vabh_core.control import controller as ct
from vabh_core.control import export as ex
from vabh_core.control import realization as rz
from vabh_core.control import targets as tg
from vabh_core.control.design import controller_parameters
from vabh_core.errors import DesignError

from ...conftest import run_doc_line

MISSING = tg.toolchain_missing()
needs_arm = pytest.mark.skipif(MISSING is not None, reason=MISSING or "")


@pytest.fixture(scope="module")
def q(cfg):
    return ct.synthesize(cfg)


@pytest.fixture(scope="module")
def par(cfg):
    return controller_parameters(cfg)


def _realize(q, par, precision):
    return rz.realize(q, precision, acceleration_limit_m_s2=par["acceleration_limit_m_s2"],
                      force_limit_n=par["force_limit_n"])


def _guard_input(par):
    """Accelerations that meet every rule: NaN and inf (input faults), a spike beyond the
    limit (refused, not clipped), a short loud burst (forces clipped) and a run-away
    (the divergence rule disables the VABH for good)."""
    x = np.random.default_rng(3).standard_normal(6000)
    x[500], x[900] = np.nan, np.inf
    x[1300] = 2 * par["acceleration_limit_m_s2"]
    x[1700:1800] *= 3000.0
    x[3500:] *= np.linspace(1.0, 2000.0, 2500)
    return x


def _compile(d, t):
    """The controller compiled with exactly the Build line of its header."""
    line = next(ln for ln in (d / "vabh_controller.h").read_text().splitlines()
                if ln.startswith(" * Build: "))[len(" * Build: "):]
    assert line == tg.build_line(t)
    subprocess.run([*shlex.split(line), "-Werror"], cwd=d, check=True)
    subprocess.run([*shlex.split(line.replace("vabh_controller.c", "vabh_example.c")),
                    "-Werror"], cwd=d, check=True)
    return tg.object_symbols(d / "vabh_controller.o")


@needs_arm
@pytest.mark.parametrize("name", ["cortex-m7", "cortex-m4f", "cortex-m3"])
def test_target_under_qemu_is_its_host_model(tmp_path, q, par, name):
    t = tg.target(name)
    r = _realize(q, par, t.precision)
    tg.write(r, t, par, tmp_path)
    undefined = _compile(tmp_path, t)
    # no software double (nor, in q31, float) routine: the FPU or integers do it all
    assert not [s for s in undefined if s.startswith("__aeabi_d")], undefined
    if t.precision == "q31":
        assert not [s for s in undefined if s.startswith("__aeabi_f")], undefined
    assert not [s for s in undefined if s in ("sqrt", "sqrtf", "fabs", "fabsf")]

    a, rms = rz.white_input(r, 2000)
    g = _guard_input(par)
    lim = par["acceleration_limit_m_s2"]
    si = np.array([np.nan, np.inf, -np.inf, 0.0, 1.0, -0.3, 1e-9, lim, -lim, 3 * lim,
                   1234.5678, 0.5 * 2 * lim / 2**31, -1.5 * 2 * lim / 2**31, 2 * lim])
    run = tg.qemu_run(tmp_path, r, t, rz.from_si(r, a), rz.from_si(r, g), si=si)
    # VABH_FROM_SI / VABH_TO_SI of the target are the host's (NaN to NaN, or the q31
    # sample the guard refuses), rounding and saturation included
    assert np.array_equal(run.from_si, rz.from_si(r, si).astype(run.from_si.dtype),
                          equal_nan=True)
    assert np.array_equal(run.to_si, rz.to_si(r, rz.from_si(r, si)), equal_nan=True)
    # the same arithmetic: bit for bit
    y, sat = rz.step_model(r, rz.from_si(r, a))
    assert np.array_equal(run.plain, y.astype(run.plain.dtype)) and run.state_saturated == sat == 0
    # against the float64 design: within its predicted error (and the 1e-4)
    ref = ex.reference_step(q, a)
    err = np.sqrt(np.mean((rz.to_si(r, run.plain) - ref) ** 2) / np.mean(ref**2))
    bound = 1e-10 if t.precision == "float64" else 3 * rz.predict(r, rms).relative
    assert err <= bound and (t.precision == "float64" or err <= rz.BOUND)
    # the guard, sample for sample
    model = tg.GuardModel(r, par)
    yg = np.array([model(v) for v in rz.from_si(r, g)])
    assert np.array_equal(run.guarded, yg.astype(run.guarded.dtype))
    assert run.input_faults == model.input_faults == 3
    assert run.clipped == model.saturated > 0
    assert run.diverged and model.diverged and not run.enabled
    f = rz.to_si(r, run.guarded)
    assert np.all(np.isfinite(f)) and np.max(np.abs(f)) <= par["force_limit_n"]
    stop = np.flatnonzero(f[3500:] == 0)[0] + 3500
    assert np.all(f[stop:] == 0)
    assert run.instructions_step > 0 and run.instructions_guarded > run.instructions_step


@needs_arm
def test_q31_saturation_on_the_target_is_the_models(tmp_path, q, par):
    """Beyond the range (a full-scale square wave at the low-pass section's resonance)
    the M3's states saturate as the host model's do, counted, bit for bit."""
    t = tg.target("cortex-m3")
    r = _realize(q, par, "q31")
    tg.write(r, t, par, tmp_path)
    lam = np.linalg.eigvals(np.eye(2) + r.design.E[-1])
    f_hz = abs(np.angle(lam[0])) * r.sample_rate_hz / (2 * np.pi)
    n = np.arange(1500)
    u = np.where(np.sin(2 * np.pi * f_hz * n / r.sample_rate_hz) >= 0, 2**31 - 1, -(2**31 - 1))
    run = tg.qemu_run(tmp_path, r, t, u, u[:10], n_timed=10)
    y, sat = rz.step_model(r, u)
    assert sat > 0 and run.state_saturated == sat
    assert np.array_equal(run.plain, y)


@needs_arm
def test_double_on_an_m4f_is_warned_and_is_software(tmp_path, q, par):
    """The M4F's FPU is single precision: a double export is warned about, and its object
    does call the software double routines the warning names."""
    t = tg.target("cortex-m4f")
    why = tg.precision_warning(t, "float64")
    assert why and "single precision only" in why and "__aeabi_" in why
    assert tg.precision_warning(t, "float32") is None
    tg.write(_realize(q, par, "float64"), t, par, tmp_path)
    assert any(s.startswith("__aeabi_d") for s in _compile(tmp_path, t))


def test_unknown_target_and_bad_options(tmp_path):
    with pytest.raises(DesignError, match="unknown target 'cortex-m0'.*cortex-m7"):
        tg.target("cortex-m0")
    for argv, msg in ((["--target", "cortex-a53"], "unknown target 'cortex-a53'"),
                      (["--target", "cortex-m4f", "--float32"], "drop --float32"),
                      (["--precision", "q31"], "--precision goes with --target")):
        r = subprocess.run([sys.executable, "-m", "vabh.cli", "export", *argv, "--out",
                            str(tmp_path / "x")], capture_output=True, text=True)
        assert r.returncode == 2 and msg in r.stderr, r.stderr
        assert not (tmp_path / "x").exists()


def test_vabh_export_target_reports_the_as_built_loop(tmp_path):
    """The command: files, the measured and predicted error, the loop beside the design."""
    import json
    page = "docs/guides/microcontroller-export.md"  # its two --target lines, as written
    r = run_doc_line(page, "--target cortex-m4f --out out/m4f", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "out" / "m4f" / "vabh_export.json").read_text())
    assert doc["precision"] == "float32" and doc["error"]["measured_relative"] <= rz.BOUND
    for m in doc["loop"]["attenuation"]:
        assert abs(m["design_db"] - m["built_db"]) < 1e-3
    assert doc["loop"]["delay_samples"] == 1  # a per-sample interrupt
    assert "as-built loop at 1 sample(s) of delay: stable" in r.stdout
    assert "measured" in r.stdout
    assert "vabh_example.c" in r.stdout and r.stderr == ""
    r = run_doc_line(page, "--target cortex-m7 --precision float32 --out out/m7f", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    m7 = json.loads((tmp_path / "out" / "m7f" / "vabh_export.json").read_text())
    assert m7["precision"] == "float32" and m7["target"] != doc["target"]
    assert m7["error"]["measured_relative"] <= rz.BOUND


@needs_arm
def test_q31_at_10_khz_on_the_m3_is_its_host_model(tmp_path, cfg, par):
    """At 10 kHz (what an M3 can run) the low-pass section's scale is below 2^-32, the
    general rounding path of the export: the M3 still equals the host model bit for bit,
    within the predicted error of float64."""
    from dataclasses import replace
    c = replace(cfg, sample_rate_hz=10e3)
    q10 = ct.synthesize(c)
    r = _realize(q10, par, "q31")
    assert int(np.min(r.shift)) < 32
    t = tg.target("cortex-m3")
    tg.write(r, t, controller_parameters(c), tmp_path)
    a, rms = rz.white_input(r, 2000)
    run = tg.qemu_run(tmp_path, r, t, rz.from_si(r, a), rz.from_si(r, a[:10]), n_timed=10)
    y, _ = rz.step_model(r, rz.from_si(r, a))
    assert np.array_equal(run.plain, y)
    ref = ex.reference_step(q10, a)
    err = np.sqrt(np.mean((rz.to_si(r, run.plain) - ref) ** 2) / np.mean(ref**2))
    assert err <= min(rz.BOUND, 3 * rz.predict(r, rms).relative)
