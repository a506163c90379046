"""The exported C controller, compiled here, equals vabh_core's discrete VABH."""

import ctypes
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import scipy.signal as sig

from vabh_core import controller as ct
from vabh_core import export as ex

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")


def _build(tmp_path, cfg, q, float32=False):
    ex.export(cfg, q, tmp_path, fmt="c", float32=float32)
    lib = tmp_path / "libvabh.so"
    subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-shared",
                    "-fPIC", str(tmp_path / "vabh_controller.c"), "-o", str(lib)], check=True)
    so = ctypes.CDLL(str(lib))
    so.vabh_step.restype = ctypes.c_double
    so.vabh_step.argtypes = [ctypes.c_void_p, ctypes.c_double]
    state = ctypes.create_string_buffer(2 * q.n_sections * (4 if float32 else 8))
    so.vabh_reset(state)
    return lambda x: np.array([so.vabh_step(state, float(v)) for v in x])


def _reference(q, x):
    """vabh_core's discrete sections filtered by scipy (lfilter), as a control force."""
    y = q.d * np.asarray(x, float)
    for b1, b2, a1, a2 in zip(q.b1, q.b2, q.a1, q.a2, strict=True):
        y = y + sig.lfilter([0.0, b1, b2], [1.0, a1, a2], x)
    return -y


def test_c_double_equals_core(tmp_path, cfg):
    q = ct.synthesize(cfg)
    step = _build(tmp_path, cfg, q)
    rng = np.random.default_rng(7)
    x = rng.standard_normal(5000)
    imp = np.zeros(3000)
    imp[0] = 1.0
    x = np.concatenate([x, imp])
    y_c = step(x)
    y_core = ex.reference_step(q, x)  # vabh_core's difference equations, double
    # the same difference equations in the same order: only the C compiler's contraction
    # (FMA) choices differ, rounding amplified ~1e4 by poles near z = 1
    assert np.max(np.abs(y_c - y_core)) <= 1e-12 * np.max(np.abs(y_core))
    # an independent filter (scipy lfilter per section, other summation order): the
    # poles within 1e-3..1e-4 of z = 1 amplify rounding by ~1e4, hence 1e-10 here
    y_ref = _reference(q, x)
    assert np.max(np.abs(y_c - y_ref)) <= 1e-10 * np.max(np.abs(y_ref))
    # the header carries the sample rate and parameters as macros
    h = (tmp_path / "vabh_controller.h").read_text()
    assert "#define VABH_SAMPLE_RATE_HZ 100000.0" in h and "#define VABH_N_CB 20" in h
    assert "typedef struct vabh_state vabh_state;" in h


def test_float32_error_is_measured_and_warned(tmp_path, cfg):
    q = ct.synthesize(cfg)
    step = _build(tmp_path, cfg, q, float32=True)
    x = np.random.default_rng(0).standard_normal(20000)
    y32, y64 = step(x), _reference(q, x)
    err_c = np.sqrt(np.mean((y32 - y64) ** 2) / np.mean(y64**2))
    # the numpy mirror of the float build predicts the compiled error's size
    # an error of float rounding is random: its RMS estimate agrees within a factor, not digits
    assert ex.float32_error(q) == pytest.approx(err_c, rel=0.5)
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "export", "--format", "c", "--float32",
                        "--out", str(tmp_path / "f32")], capture_output=True, text=True, check=True)
    if err_c > ex.FLOAT32_BOUND:
        assert "warning" in r.stderr
    assert "relative RMS error" in r.stdout


def test_json_export(tmp_path, cfg):
    q = ct.synthesize(cfg)
    ex.export(cfg, q, tmp_path, fmt="json")
    doc = json.loads((tmp_path / "vabh_controller.json").read_text())
    assert doc["sample_rate_hz"] == 100000.0 and len(doc["sections"]) == q.n_sections
    assert doc["direct"] == q.d and doc["parameters"]["n_cb"] == 20
