"""The exported C controller, compiled here, equals vabh_core's discrete VABH."""

import ctypes
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
import scipy.signal as sig

from vabh_core.control import controller as ct
from vabh_core.control import export as ex

from ...conftest import run_doc_line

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
    r = run_doc_line("docs/guides/microcontroller-export.md", "--float32 --out out/export32",
                     cwd=tmp_path)  # as the guide writes it
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "export32" / "vabh_controller.c").exists()
    if err_c > ex.FLOAT32_BOUND:
        assert "warning" in r.stderr
    assert "relative RMS error" in r.stdout


def test_json_export(tmp_path, cfg):
    q = ct.synthesize(cfg)
    ex.export(cfg, q, tmp_path, fmt="json")
    doc = json.loads((tmp_path / "vabh_controller.json").read_text())
    assert doc["sample_rate_hz"] == 100000.0 and len(doc["sections"]) == q.n_sections
    assert doc["direct"] == q.d and doc["parameters"]["n_cb"] == 20


def test_the_guides_c_and_json_exports_as_written(tmp_path, cfg):
    """docs/guides/microcontroller-export.md's first two lines, as written: the files of
    the in-process export, but for the time each says it was generated."""
    page = "docs/guides/microcontroller-export.md"
    for fmt in ("c", "json"):
        r = run_doc_line(page, f"--params params/nominal.yaml --format {fmt} --out out/export",
                         cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    ex.export(cfg, ct.synthesize(cfg), tmp_path / "here", fmt="c")
    ex.export(cfg, ct.synthesize(cfg), tmp_path / "here", fmt="json")
    written = sorted(p.name for p in (tmp_path / "here").iterdir())
    assert {"vabh_controller.c", "vabh_controller.h", "vabh_controller.json"} <= set(written)
    for name in written:
        shown, here = (re.sub(r"\d{4}-\d\d-\d\dT[\d:]+[+-]\d\d:\d\d", "WHEN",
                              (d / name).read_text())
                       for d in (tmp_path / "out" / "export", tmp_path / "here"))
        assert shown == here, name



def _guarded(tmp_path, cfg, q):
    """The compiled vabh_step_guarded with its guard, as a per-sample function."""
    ex.export(cfg, q, tmp_path, fmt="c")
    lib = tmp_path / "libvabh_guarded.so"
    subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-shared",
                    "-fPIC", str(tmp_path / "vabh_controller.c"), "-o", str(lib), "-lm"],
                   check=True)
    h = (tmp_path / "vabh_controller.h").read_text()
    window = int(h.split("#define VABH_DIVERGENCE_WINDOW ")[1].split()[0])
    fields = [("force_limit_n", ctypes.c_double), ("acceleration_limit_m_s2", ctypes.c_double),
              ("divergence_rms_m_s2", ctypes.c_double), ("window_len", ctypes.c_long),
              ("enabled", ctypes.c_int),
              ("input_faults", ctypes.c_long), ("saturated", ctypes.c_long),
              ("diverged", ctypes.c_int), ("n", ctypes.c_long), ("pos", ctypes.c_long),
              ("ss", ctypes.c_double), ("window", ctypes.c_double * window)]
    G = type("G", (ctypes.Structure,), {"_fields_": fields})
    so = ctypes.CDLL(str(lib))
    so.vabh_step_guarded.restype = ctypes.c_double
    so.vabh_step_guarded.argtypes = [ctypes.POINTER(G), ctypes.c_void_p, ctypes.c_double]
    g = G()
    so.vabh_guard_init(ctypes.byref(g))
    state = ctypes.create_string_buffer(2 * q.n_sections * 8)
    so.vabh_reset(state)
    return (lambda a: so.vabh_step_guarded(ctypes.byref(g), state, a)), g, window


def _python_guarded(q, x, guard, *, enabled=True):
    """vabh_core.control.guard around the exported filter, one-sample blocks (the node's rules)."""
    b1, b2, a1, a2, d = q.b1, q.b2, q.a1, q.a2, q.d
    s1, s2 = np.zeros(q.n_sections), np.zeros(q.n_sections)
    out, on = np.zeros(len(x)), enabled
    for i, a in enumerate(x):
        blk = np.array([a])
        if guard.input_fault(blk, i) is not None:
            guard.latch("fault")
            s1[:], s2[:] = 0.0, 0.0
            continue
        if not on:
            continue
        yk = s1.copy()
        y = d * a + yk.sum()
        s1, s2 = b1 * a - a1 * yk + s2, b2 * a - a2 * yk
        f = guard.limit(np.array([-y]))[0]
        if guard.diverged(blk) is not None:
            on = False
            continue
        out[i] = f
    return out, on


def test_guarded_step_equals_the_guard_sample_for_sample(tmp_path, cfg):
    """Non-finite input, a spike beyond the limit, saturation and divergence: the C entry
    point gives what the node's guard gives with one-sample blocks."""
    from vabh_core.control.guard import Guard

    q = ct.synthesize(cfg)
    step, g, window = _guarded(tmp_path, cfg, q)
    c = cfg.raw["vabh_controller"]
    assert window == round(c["divergence_window_s"] * cfg.sample_rate_hz)
    rng = np.random.default_rng(3)
    x = rng.standard_normal(12000)
    x[1000] = np.nan
    x[2000] = np.inf
    x[3000] = 2 * c["acceleration_limit_m_s2"]  # a spike: refused, not clipped
    x[4000:4100] *= 2000.0                      # forces beyond the limit: clipped
    x[8000:] *= np.linspace(1.0, 3000.0, 4000)  # a loop running away: disabled
    y_c = np.array([step(float(v)) for v in x])
    ref = Guard(force_limit=c["force_limit_n"], acceleration_limit=c["acceleration_limit_m_s2"],
                divergence_rms=c["divergence_rms_m_s2"], window=window)
    y_py, on = _python_guarded(q, x, ref)
    assert np.all(np.isfinite(y_c))
    # same operations in the same order: equal up to the compiler's FMA contractions
    assert np.max(np.abs(y_c - y_py)) <= 1e-12 * np.max(np.abs(y_py))
    assert g.input_faults == ref.input_faults == 3
    assert g.saturated == ref.saturated > 0
    assert g.diverged == 1 and g.enabled == 0 and not on
    assert np.max(np.abs(y_c)) <= c["force_limit_n"]
    first_zero = np.flatnonzero(y_c[8000:] == 0)[0] + 8000
    assert np.all(y_c[first_zero:] == 0)  # disabled stays disabled


def test_header_has_no_ros_keys_and_a_cpp_guard(tmp_path, cfg):
    q = ct.synthesize(cfg)
    ex.export(cfg, q, tmp_path, fmt="c")
    h = (tmp_path / "vabh_controller.h").read_text()
    for ros_only in ("VABH_WAIT_FOR_SUBSCRIBERS", "VABH_WATCHDOG_S", "VABH_LOOP_BLOCK_SIZE"):
        assert ros_only not in h
    assert 'extern "C"' in h and "vabh_step_guarded" in h
    if shutil.which("g++"):  # the header compiles as C++ too
        (tmp_path / "use.cpp").write_text('#include "vabh_controller.h"\nint main() {\n'
                                          "  vabh_state s; vabh_reset(&s); return 0; }\n")
        subprocess.run(["g++", "-Wall", "-Werror", "-c", str(tmp_path / "use.cpp"), "-o",
                        str(tmp_path / "use.o")], check=True, cwd=tmp_path)


def test_a_users_main_links_with_the_headers_build_line(tmp_path, cfg):
    """The header's Build line (libm included: the guard calls sqrt) compiles and links a
    user's main.c, as written; the program's force is vabh_core's."""
    import shlex
    q = ct.synthesize(cfg)
    ex.export(cfg, q, tmp_path, fmt="c")
    line = next(ln for ln in (tmp_path / "vabh_controller.h").read_text().splitlines()
                if ln.startswith(" * Build: "))[len(" * Build: "):]
    assert line == ex.BUILD_LINE and line.endswith("-lm")
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "vabh_controller.h"\n'
        "int main(void) {\n  vabh_state s; vabh_guard g; int i;\n"
        "  vabh_reset(&s); vabh_guard_init(&g);\n"
        "  for (i = 0; i < 200; ++i)\n"
        "    printf(\"%.17g\\n\", vabh_step_guarded(&g, &s, i % 7 - 3.0));\n"
        "  return 0;\n}\n")
    words = shlex.split(line)
    assert words[0] == "cc"
    subprocess.run([CC, *words[1:]], cwd=tmp_path, check=True)
    out = subprocess.run([str(tmp_path / "main")], capture_output=True, text=True, check=True)
    y = np.array([float(v) for v in out.stdout.split()])
    x = np.arange(200) % 7 - 3.0
    assert np.max(np.abs(y - ex.reference_step(q, x))) <= 1e-12 * np.max(np.abs(y))
