"""Export the VABH for a microcontroller: Cortex-M7 (double), M4F (float), M3 (q31).

One C API for every target, in the target's sample type ``vabh_real``
(``double``, ``float`` or an ``int32_t`` q31 sample): ``vabh_reset``,
``vabh_step``, ``vabh_guard_init``, ``vabh_guard_clear``,
``vabh_step_guarded``, with ``VABH_FROM_SI(x)`` (an acceleration in m/s² to a
sample) and ``VABH_TO_SI(y)`` (a force sample to N). The controller is the
coupled form of :mod:`vabh_core.control.realization` in the target's arithmetic; the
guard is the per-sample guard of :mod:`vabh_core.control.export` (the rules of
:mod:`vabh_core.control.guard`) in the same arithmetic, its divergence window summed
exactly (integers) where a float sum would drift. Nothing calls libm.

:class:`GuardModel` is the C guard on the host, bit for bit;
:func:`qemu_run` cross-compiles an export with a driver and runs it under
``qemu-system-arm`` on the board QEMU models for the target (semihosting I/O,
``-icount shift=0``: the SysTick counts instructions, 40 to a tick).
"""

from __future__ import annotations

import datetime as _dt
import math
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import DesignError
from .realization import Q31_ONE, Realization

Array = np.ndarray


@dataclass(frozen=True)
class Target:
    """A Cortex-M core: its compiler flags, the QEMU board, what its FPU does fast."""

    name: str
    precision: str
    cflags: tuple[str, ...]
    machine: str
    clock_hz: float
    clock_note: str
    fast: tuple[str, ...]


TARGETS = {
    "cortex-m7": Target("cortex-m7", "float64", ("-mthumb", "-mcpu=cortex-m7", "-mfpu=fpv5-d16",
                                                 "-mfloat-abi=hard"), "mps2-an500", 600e6,
                        "600 MHz (i.MX RT1060)", ("float64", "float32", "q31")),
    "cortex-m4f": Target("cortex-m4f", "float32", ("-mthumb", "-mcpu=cortex-m4",
                                                   "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"),
                         "mps2-an386", 168e6, "168 MHz (STM32F407)", ("float32", "q31")),
    "cortex-m3": Target("cortex-m3", "q31", ("-mthumb", "-mcpu=cortex-m3", "-mfloat-abi=soft"),
                        "mps2-an385", 72e6, "72 MHz (STM32F103)", ("q31",)),
}
CC = "arm-none-eabi-gcc"
COMMON_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-pedantic")
SQUARE_BITS = 30      # float32 guard: the acceleration limit squared is 2^30 (an int32)
Q31_SQUARE_SHIFT = 12  # q31 guard: samples >> 12 squared (2^38 at most) in the window sum
MAX_WINDOW = 2**22    # samples of the divergence window the integer sums hold


def target(name: str) -> Target:
    """The target called ``name``; DesignError naming the known ones otherwise."""
    if name not in TARGETS:
        raise DesignError(f"unknown target {name!r} (one of {', '.join(TARGETS)})")
    return TARGETS[name]


def precision_warning(t: Target, precision: str) -> str | None:
    """Why ``precision`` is slow on ``t`` (None when its hardware does it)."""
    if precision in t.fast:
        return None
    what = {"float64": "double-precision", "float32": "floating-point"}[precision]
    fpu = "single precision only" if t.name == "cortex-m4f" else "none"
    return (f"{t.name} has no {what} FPU (FPU: {fpu}): {precision} runs in software routines "
            f"(__aeabi_*), tens of instructions per operation; its hardware's precision is "
            f"{t.precision}")


def build_line(t: Target) -> str:
    """The compile line of the exported controller for ``t``."""
    return " ".join([CC, *COMMON_FLAGS, *t.cflags, "-c", "vabh_controller.c"])


# ----------------------------------------------------------------------------- C text
def _f(v: float, precision: str) -> str:
    if precision == "float32":
        return repr(float(np.float32(v))) + "f"
    return repr(float(v))


def _lits(a: Array, precision: str) -> str:
    if precision == "q31":
        return ", ".join(str(int(v)) for v in np.ravel(a))
    return ", ".join(_f(v, precision) for v in np.ravel(a))


def _guard_limits(r: Realization, p: dict) -> tuple[str, str, str]:
    """The guard's default limits as literals of the sample type."""
    vals = [p["force_limit_n"], p["acceleration_limit_m_s2"], p["divergence_rms_m_s2"]]
    if r.precision != "q31":
        return tuple(_f(v, r.precision) for v in vals)  # type: ignore[return-value]
    scales = [r.output_scale, r.input_scale, r.input_scale]
    return tuple(str(int(min(2**31 - 1, round(v / s * Q31_ONE))))  # type: ignore[return-value]
                 for v, s in zip(vals, scales, strict=True))


_CTYPE = {"float64": "double", "float32": "float", "q31": "int32_t"}
_SUM = {"float64": "double", "float32": "int64_t", "q31": "int64_t"}


def _si_macros(r: Realization) -> str:
    if r.precision != "q31":
        return ("#define VABH_FROM_SI(x) ((vabh_real)(x))  /* m/s^2 -> sample (identity) */\n"
                "#define VABH_TO_SI(y) (y)                 /* sample -> N (identity) */")
    k = repr(Q31_ONE / r.input_scale)
    return f"""\
#define VABH_INPUT_FULL_SCALE_M_S2 {r.input_scale!r}  /* the acceleration of 2^31 */
#define VABH_OUTPUT_FULL_SCALE_N {r.output_scale!r}    /* the force of 2^31 */
/* m/s^2 -> sample, rounded, saturated; NaN -> INT32_MIN (the guard refuses it). */
static inline vabh_real vabh_from_si(double x)
{{
    double v = x * {k};
    if (x != x) {{
        return INT32_MIN;
    }}
    if (v >= 2147483647.0) {{
        return INT32_MAX;
    }}
    if (v <= -2147483647.0) {{
        return -INT32_MAX;
    }}
    return (vabh_real)(v >= 0 ? v + 0.5 : v - 0.5);
}}
#define VABH_FROM_SI(x) vabh_from_si(x)
#define VABH_TO_SI(y) ((double)(y) * (VABH_OUTPUT_FULL_SCALE_N / 2147483648.0))"""


def square_scale(acceleration_limit_m_s2: float) -> float:
    """float32 guard: the power of two that maps the limit squared to at most 2^30, so a
    square converts to an int32 in one instruction (the sum is an int64, exact)."""
    return 2.0 ** math.floor(SQUARE_BITS - math.log2(acceleration_limit_m_s2**2))


_HEADER = """\
/* vabh_controller.h -- discrete virtual acoustic black hole (VABH) for {target}.
 * Generated by vabh {version} on {date}. Do not edit: regenerate with
 * `vabh export --target {target}{precision_opt}`.
 *
 * One call of vabh_step (or vabh_step_guarded) per sample at VABH_SAMPLE_RATE_HZ:
 * an acceleration sample in, the control force sample on the structure out (-Q(z) a).
 * Samples are vabh_real ({ctype}); VABH_FROM_SI(m/s^2) and VABH_TO_SI(sample) in N convert.
 * Arithmetic: {precision}. Realization: direct term + {n} parallel second-order sections,
 * coupled form relative to 1 (x' = x + E x + B u, states scaled for |a| <= the
 * acceleration limit{q31_note}).
 * Build: {build}
 *   (no libm; -ffp-contract=off keeps the arithmetic the host model's, bit for bit)
 * Parameters:
{params}
 */
#ifndef VABH_CONTROLLER_H
#define VABH_CONTROLLER_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {{
#endif

#define VABH_TARGET "{target}"
#define VABH_PRECISION "{precision}"
#define VABH_SAMPLE_RATE_HZ {fs!r}
#define VABH_N_SECTIONS {n}
#define VABH_GENERATED "{date}"
{macros}
#ifndef VABH_WINDOW_CAPACITY
#define VABH_WINDOW_CAPACITY VABH_DIVERGENCE_WINDOW
#endif

typedef {ctype} vabh_real;
typedef {sum} vabh_sum;
{si}

typedef struct vabh_state vabh_state;
struct vabh_state {{
    vabh_real x1[VABH_N_SECTIONS];
    vabh_real x2[VABH_N_SECTIONS];
    long saturated;                  /* q31: states or force beyond full scale (saturated) */
}};

/* Zero the filter state (call once before the first vabh_step). */
void vabh_reset(vabh_state *s);

/* One sample: acceleration sample in, control force sample out. */
vabh_real vabh_step(vabh_state *s, vabh_real acceleration);

/* The safety rules (vabh_core.control.guard), per sample; limits in samples (VABH_FROM_SI). */
typedef struct vabh_guard vabh_guard;
struct vabh_guard {{
    vabh_real force_limit;           /* |force| is clipped here */
    vabh_real acceleration_limit;    /* beyond (or NaN): zero force, filter restarted */
    vabh_real divergence_rms;        /* RMS over the window beyond this: disabled */
    long window_len;                 /* samples of the window (<= VABH_WINDOW_CAPACITY) */
    int enabled;                     /* 0: zero force */
    long input_faults;               /* samples refused as input faults */
    long saturated;                  /* samples clipped */
    int diverged;                    /* set when the divergence rule disabled the VABH */
    long n;                          /* samples in the window so far */
    long pos;                        /* next slot of the window */
    vabh_sum ss;                     /* sum of squares over the window{sum_note} */
    vabh_sum window[VABH_WINDOW_CAPACITY];
}};

/* The guard with the params' limits and enable flag, empty window. */
void vabh_guard_init(vabh_guard *g);

/* Empty the divergence window (a new configuration starts with none). */
void vabh_guard_clear(vabh_guard *g);

/* One sample through the guard and the controller: control force sample, never NaN. */
vabh_real vabh_step_guarded(vabh_guard *g, vabh_state *s, vabh_real acceleration);

#ifdef __cplusplus
}}
#endif

#endif /* VABH_CONTROLLER_H */
"""

_STEP_FLOAT = """\
vabh_real vabh_step(vabh_state *s, vabh_real u)
{
    vabh_real y = vabh_d * u;
    const vabh_section *c = vabh_sections;
    int k;
    for (k = 0; k < VABH_N_SECTIONS; ++k, ++c) {
        const vabh_real x1 = s->x1[k], x2 = s->x2[k];
        y += c->c1 * x1 + c->c2 * x2;
        s->x1[k] = x1 + ((c->e11 * x1 + c->e12 * x2) + c->b1 * u);
        s->x2[k] = x2 + ((c->e21 * x1 + c->e22 * x2) + c->b2 * u);
    }
    return y;
}
"""

_STEP_Q31 = """\
static int32_t vabh_sat(int64_t v, long *count)
{{
    if (v > INT32_MAX) {{
        *count += 1;
        return INT32_MAX;
    }}
    if (v < INT32_MIN) {{
        *count += 1;
        return INT32_MIN;
    }}
    return (int32_t)v;
}}

/* products of 32-bit numbers in 64 bits; a state's update rounded (half up) at its
   section's scale 2^-F, the force at 2^-S; saturated and counted, never wrapped */
vabh_real vabh_step(vabh_state *s, vabh_real u)
{{
    int64_t y = (int64_t)vabh_d * u;
    const vabh_section *c = vabh_sections;
    int k;
    for (k = 0; k < VABH_N_SECTIONS; ++k, ++c) {{
        const int32_t x1 = s->x1[k], x2 = s->x2[k];
        const int f = c->shift;
        const int64_t half = (int64_t)1 << (f - 1);
        const int64_t a1 = (int64_t)c->e11 * x1 + (int64_t)c->e12 * x2 + (int64_t)c->b1 * u;
        const int64_t a2 = (int64_t)c->e21 * x1 + (int64_t)c->e22 * x2 + (int64_t)c->b2 * u;
        y += (int64_t)c->c1 * x1 + (int64_t)c->c2 * x2;
        s->x1[k] = vabh_sat((int64_t)x1 + {d1}, &s->saturated);
        s->x2[k] = vabh_sat((int64_t)x2 + {d2}, &s->saturated);
    }}
    return vabh_sat((y + ((int64_t)1 << (VABH_OUT_SHIFT - 1))) >> VABH_OUT_SHIFT, &s->saturated);
}}
"""
# every shift >= 32 (the usual case): the high word shifted, the same floor
_ROUND_HIGH = "((int32_t)((a{i} + half) >> 32) >> (f - 32))"
_ROUND_FULL = "((a{i} + half) >> f)"


_SQUARE = {
    "float64": ("sq = u * u;", "(g->ss > 0.0 ? g->ss : 0.0) > (double)g->n * "
                "(g->divergence_rms * g->divergence_rms)"),
    "float32": ("sq = (int32_t)(u * u * VABH_SQUARE_SCALE);",
                "g->ss > (int64_t)g->n * (g->divergence_rms < g->acceleration_limit ? "
                "(int32_t)(g->divergence_rms * g->divergence_rms * VABH_SQUARE_SCALE) "
                ": VABH_SQUARE_MAX)"),
    "q31": ("sq = (int64_t)(u >> VABH_SQUARE_SHIFT) * (u >> VABH_SQUARE_SHIFT);",
            "g->ss > (int64_t)g->n * ((int64_t)(g->divergence_rms >> VABH_SQUARE_SHIFT) "
            "* (g->divergence_rms >> VABH_SQUARE_SHIFT))"),
}

_FLOAT_NAN = """
        if (y != y) {
            y = 0;
        } else {"""

_GUARD = """\
void vabh_reset(vabh_state *s)
{{
    int k;
    for (k = 0; k < VABH_N_SECTIONS; ++k) {{
        s->x1[k] = 0;
        s->x2[k] = 0;
    }}
    s->saturated = 0;
}}

{guard_clear}

void vabh_guard_init(vabh_guard *g)
{{
    g->force_limit = {force_limit};
    g->acceleration_limit = {acceleration_limit};
    g->divergence_rms = {divergence_rms};
    g->window_len = VABH_DIVERGENCE_WINDOW;
    g->enabled = VABH_ENABLED;
    g->input_faults = 0;
    g->saturated = 0;
    g->diverged = 0;
    vabh_guard_clear(g);
}}

vabh_real vabh_step_guarded(vabh_guard *g, vabh_state *s, vabh_real u)
{{
    vabh_real y;
    vabh_sum sq;
    if (!(u <= g->acceleration_limit && u >= -g->acceleration_limit)) {{ /* NaN fails too */
        vabh_reset(s);
        g->input_faults += 1;
        return 0;
    }}
    if (!g->enabled) {{
        return 0;
    }}
    y = vabh_step(s, u);
    if (!(y <= g->force_limit && y >= -g->force_limit)) {{{nan}
            g->saturated += 1;
            y = y > 0 ? g->force_limit : -g->force_limit;
        }}
    }}
    /* the window's sum in the order of vabh_core.control.guard: add the new, drop the oldest */
    {square}
{guard_window}
    if (g->n == g->window_len && {diverged}) {{
        g->enabled = 0;
        g->diverged = 1;
        return 0;
    }}
    return y;
}}
"""


_NAN = {"q31": "\n        {", "float32": _FLOAT_NAN, "float64": _FLOAT_NAN}


def _macros(r: Realization, parameters: dict, window: int) -> list[str]:
    from .export import parameter_macros
    out = parameter_macros(parameters, window)
    if r.precision == "float32":
        scale = square_scale(parameters["acceleration_limit_m_s2"])
        out.append(f"#define VABH_SQUARE_SCALE {scale!r}f"
                   "  /* squares of accelerations in the window, as integers */")
        out.append(f"#define VABH_SQUARE_MAX ((int64_t)1 << {SQUARE_BITS + 1})")
    if r.precision == "q31":
        out.append(f"#define VABH_SQUARE_SHIFT {Q31_SQUARE_SHIFT}")
        out.append(f"#define VABH_OUT_SHIFT {r.out_shift}")
    return out


def c_sources(r: Realization, t: Target, parameters: dict, *, date: str | None = None,
              precision_opt: str = "") -> tuple[str, str]:
    """(header, source) of ``r`` for target ``t`` with the guard's ``parameters``."""
    date = date or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    fs = float(r.sample_rate_hz)
    window = max(1, int(round(parameters.get("divergence_window_s", 0.02) * fs)))
    if window > MAX_WINDOW:
        raise DesignError(f"divergence window of {window} samples: the exported guard holds "
                          f"at most {MAX_WINDOW}")
    shown = {k: v for k, v in parameters.items() if k not in ("wait_for_subscribers",
                                                              "watchdog_s", "loop.block_size")}
    q31_note = (f"; q31: 2^31 is {r.input_scale:g} m/s^2 in, {r.output_scale:g} N out"
                if r.precision == "q31" else "")
    sum_note = {"float64": "", "float32": " (integers: squares x VABH_SQUARE_SCALE)",
                "q31": " (integers: (sample >> VABH_SQUARE_SHIFT)^2)"}[r.precision]
    header = _HEADER.format(
        target=t.name, version=__version__, date=date, precision_opt=precision_opt,
        ctype=_CTYPE[r.precision], sum=_SUM[r.precision], precision=r.precision,
        n=r.n_sections, q31_note=q31_note, build=build_line(t), fs=fs,
        params="\n".join(f" *   {k} = {v}" for k, v in shown.items()),
        macros="\n".join(_macros(r, parameters, window)), si=_si_macros(r), sum_note=sum_note)
    return header, _source(r, parameters, date)


def _source(r: Realization, parameters: dict, date: str) -> str:
    from .export import GUARD_WINDOW_C, guard_clear_c  # the guard's C the exports share
    p = r.precision
    ct = _CTYPE[p]
    cols = (r.E[:, 0, 0], r.E[:, 0, 1], r.E[:, 1, 0], r.E[:, 1, 1], r.B[:, 0], r.B[:, 1],
            r.C[:, 0], r.C[:, 1])
    lines = [f"/* vabh_controller.c -- generated by vabh {__version__} on {date}; see "
             "vabh_controller.h. */", '#include "vabh_controller.h"', "",
             "/* one section: x' = x + E x + B u, force += C x */",
             f"typedef struct {{ {ct} e11, e12, e21, e22, b1, b2, c1, c2;"
             + (" int32_t shift;" if p == "q31" else "") + " } vabh_section;"]
    d = str(int(r.d)) if p == "q31" else _f(float(r.d), p)
    lines.append(f"static const {ct} vabh_d = {d};")
    rows = []
    for k in range(r.n_sections):
        vals = _lits(np.array([c[k] for c in cols]), p)
        if p == "q31":
            assert r.shift is not None
            vals += f", {int(r.shift[k])}"
        rows.append(f"    {{{vals}}}")
    lines.append("static const vabh_section vabh_sections[VABH_N_SECTIONS] = {\n"
                 + ",\n".join(rows) + "\n};")
    lines.append("")
    if p == "q31":
        assert r.shift is not None
        rnd = _ROUND_HIGH if int(np.min(r.shift)) >= 32 else _ROUND_FULL
        lines.append(_STEP_Q31.format(d1=rnd.format(i=1), d2=rnd.format(i=2)))
    else:
        lines.append(_STEP_FLOAT)
    fl, al, dr = _guard_limits(r, parameters)
    sq, div = _SQUARE[p]
    lines.append(_GUARD.format(force_limit=fl, acceleration_limit=al, divergence_rms=dr,
                               square=sq, diverged=div, nan=_NAN[p],
                               guard_clear=guard_clear_c("0"), guard_window=GUARD_WINDOW_C))
    return "\n".join(lines)


EXAMPLE = """\
/* vabh_example.c -- the per-sample call on a bare-metal board: adapt the marked lines.
 * Build with the controller: see the Build line in vabh_controller.h, plus your board's
 * startup code and linker script. */
#include "vabh_controller.h"

/* your board (ADC in m/s^2, DAC in N): these three are yours to write */
extern float board_read_acceleration_m_s2(void);
extern void board_write_force_n(float force_n);
extern void board_start_sampling(void (*isr)(void), double sample_rate_hz);

static vabh_state state;
static vabh_guard guard;

/* at VABH_SAMPLE_RATE_HZ, from the ADC's end of conversion (or a timer) */
static void sample_isr(void)
{
    const vabh_real a = VABH_FROM_SI(board_read_acceleration_m_s2());
    const vabh_real f = vabh_step_guarded(&guard, &state, a);
    board_write_force_n((float)VABH_TO_SI(f));
}

int main(void)
{
    vabh_reset(&state);
    vabh_guard_init(&guard);
    board_start_sampling(sample_isr, VABH_SAMPLE_RATE_HZ);
    for (;;) {
        /* guard.input_faults, guard.saturated, guard.diverged: report them as you can */
    }
}
"""


def write(r: Realization, t: Target, parameters: dict, out: Path, *,
          precision_opt: str = "") -> list[Path]:
    """Write vabh_controller.h/.c and vabh_example.c for ``t`` into ``out``."""
    header, source = c_sources(r, t, parameters, precision_opt=precision_opt)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "vabh_controller.h", out / "vabh_controller.c", out / "vabh_example.c"]
    for p, text in zip(paths, (header, source, EXAMPLE), strict=True):
        p.write_text(text)
    return paths


# ----------------------------------------------------------------------------- host guard
class GuardModel:
    """The exported ``vabh_step_guarded`` on the host, sample for sample and bit for bit."""

    def __init__(self, r: Realization, parameters: dict) -> None:
        from .realization import Q31Step
        self.r, self.p = r, r.precision
        fs = r.sample_rate_hz
        self.window_len = max(1, int(round(parameters.get("divergence_window_s", 0.02) * fs)))
        lims = _guard_limits(r, parameters)
        t = {"float64": np.float64, "float32": np.float32, "q31": int}[self.p]
        self.force_limit, self.acceleration_limit, self.divergence_rms = (
            t(float(v.rstrip("f"))) if self.p != "q31" else int(v) for v in lims)
        self.scale = np.float32(square_scale(parameters["acceleration_limit_m_s2"]))
        self.enabled = bool(parameters.get("enabled", True))
        self.input_faults = self.saturated = 0
        self.diverged = False
        self.q31 = Q31Step(r) if self.p == "q31" else None
        self._float_reset()
        self.n = self.pos = 0
        self.ss: float | int = 0
        self.window: list = [0] * self.window_len

    def _float_reset(self) -> None:
        t = np.float32 if self.p == "float32" else np.float64
        self.x1 = np.zeros(self.r.n_sections, t)
        self.x2 = np.zeros(self.r.n_sections, t)
        if self.q31 is not None:
            self.q31.reset()

    def _step(self, u: Any) -> Any:
        if self.q31 is not None:
            return self.q31(int(u))
        r = self.r
        t = self.x1.dtype.type
        E, B, C = (np.asarray(a, t) for a in (r.E, r.B, r.C))
        terms = np.concatenate([[t(r.d) * u], C[:, 0] * self.x1 + C[:, 1] * self.x2])
        y = np.add.accumulate(terms)[-1]
        x1, x2 = self.x1, self.x2
        self.x1 = x1 + ((E[:, 0, 0] * x1 + E[:, 0, 1] * x2) + B[:, 0] * u)
        self.x2 = x2 + ((E[:, 1, 0] * x1 + E[:, 1, 1] * x2) + B[:, 1] * u)
        return y

    def _square(self, u: Any) -> Any:
        if self.p == "float64":
            return u * u
        if self.p == "float32":
            return int(np.float32(np.float32(u * u) * self.scale))
        v = int(u) >> Q31_SQUARE_SHIFT
        return v * v

    def _diverged(self) -> bool:
        if self.p == "float64":
            return bool(max(self.ss, 0.0) > float(self.n) * (self.divergence_rms**2))
        if self.p == "float32":
            if self.divergence_rms < self.acceleration_limit:
                thr = int(np.float32(np.float32(self.divergence_rms * self.divergence_rms)
                                     * self.scale))
            else:
                thr = 1 << (SQUARE_BITS + 1)
            return self.ss > self.n * thr
        v = int(self.divergence_rms) >> Q31_SQUARE_SHIFT
        return self.ss > self.n * v * v

    def __call__(self, u: Any) -> Any:
        zero = 0 if self.p == "q31" else self.x1.dtype.type(0)
        if not (u <= self.acceleration_limit and u >= -self.acceleration_limit):
            self._float_reset()
            self.input_faults += 1
            return zero
        if not self.enabled:
            return zero
        y = self._step(u)
        if not (y <= self.force_limit and y >= -self.force_limit):
            if y != y:
                y = zero
            else:
                self.saturated += 1
                y = self.force_limit if y > 0 else -self.force_limit
        sq = self._square(u)
        self.ss += sq
        self.n += 1
        if self.n > self.window_len:
            self.ss -= self.window[self.pos]
            self.n = self.window_len
        self.window[self.pos] = sq
        self.pos = (self.pos + 1) % self.window_len
        if self.n == self.window_len and self._diverged():
            self.enabled, self.diverged = False, True
            return zero
        return y


# ----------------------------------------------------------------------------- QEMU
def toolchain_missing() -> str | None:
    """Why the cross toolchain or QEMU cannot run here (None: both are installed)."""
    missing = [p for p in (CC, "qemu-system-arm") if shutil.which(p) is None]
    if not missing:
        specs = subprocess.run([CC, "-print-file-name=rdimon.specs"], capture_output=True,
                               text=True).stdout.strip()
        if not Path(specs).is_file():
            missing.append("newlib (rdimon.specs)")
    if missing:
        return (f"{' and '.join(missing)} not installed (make setup installs "
                "gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm as root)")
    return None


_STARTUP = """\
#include <stdint.h>
#include <stdlib.h>
extern int main(void);
extern void initialise_monitor_handles(void);
extern uint32_t __bss_start__, __bss_end__, __stack_top__;
void _init(void) {}
void _fini(void) {}
void reset_handler(void)
{
    uint32_t *p;
#if defined(__ARM_FP)
    *(volatile uint32_t *)0xE000ED88 |= 0xFu << 20;  /* CPACR: CP10, CP11 full access */
    __asm__ volatile ("dsb\\n isb");
#endif
    for (p = &__bss_start__; p < &__bss_end__; ++p) {
        *p = 0;
    }
    initialise_monitor_handles();
    exit(main());
}
static void hang(void) { for (;;) {} }
__attribute__((section(".isr_vector"), used))
void (*const vectors[16])(void) = {
    (void (*)(void))&__stack_top__, reset_handler, hang, hang, hang, hang, hang, 0, 0, 0, 0,
    hang, hang, 0, hang, hang
};
"""

_LINKER = """\
MEMORY { FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
         RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M }
SECTIONS {
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
  .text : { *(.text*) *(.rodata*) KEEP(*(.init)) KEEP(*(.fini)) } > FLASH
  .ARM.exidx : { *(.ARM.exidx*) } > FLASH
  .data : { *(.data*) } > RAM
  .bss : { __bss_start__ = .; *(.bss*) *(COMMON) . = ALIGN(4); __bss_end__ = .; } > RAM
  end = .; __end__ = .;
  __stack_top__ = ORIGIN(RAM) + LENGTH(RAM);
}
"""

_DRIVER = """\
#include <stdio.h>
#include <string.h>
#include <stdint.h>
#include "vabh_controller.h"
#include "vabh_input.h"
#define SYST_CSR (*(volatile uint32_t *)0xE000E010)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018)
static vabh_state s;
static vabh_guard g;
static volatile vabh_real sink;
static vabh_real sample(const vabh_bits *in, long i)
{
    vabh_real v;
    memcpy(&v, &in[i], sizeof v);
    return v;
}
static void put(vabh_real y)
{
    vabh_bits b = 0;
    memcpy(&b, &y, sizeof y);
    printf("%08lx%08lx\\n", (unsigned long)((uint64_t)b >> 32), (unsigned long)(b & 0xffffffffu));
}
static uint32_t ticks(int which, long n)
{
    uint32_t t0, t1;
    long i;
    SYST_CVR = 0;
    t0 = SYST_CVR;
    for (i = 0; i < n; ++i) {
        const vabh_real u = sample(plain_in, i % N_PLAIN);
        sink = which == 0 ? u : which == 1 ? vabh_step(&s, u) : vabh_step_guarded(&g, &s, u);
    }
    t1 = SYST_CVR;
    return (t0 - t1) & 0xFFFFFFu;
}
int main(void)
{
    long i;
    SYST_RVR = 0xFFFFFF;
    SYST_CVR = 0;
    SYST_CSR = 5;
    vabh_reset(&s);
    vabh_guard_init(&g);
    printf("ticks %lu %lu %lu %ld\\n", (unsigned long)ticks(0, N_TIMED),
           (unsigned long)ticks(1, N_TIMED), (unsigned long)ticks(2, N_TIMED), (long)N_TIMED);
    vabh_reset(&s);
    for (i = 0; i < N_PLAIN; ++i) {
        put(vabh_step(&s, sample(plain_in, i)));
    }
    printf("state %ld\\n", s.saturated);
    vabh_reset(&s);
    vabh_guard_init(&g);
    for (i = 0; i < N_GUARD; ++i) {
        put(vabh_step_guarded(&g, &s, sample(guard_in, i)));
    }
    printf("guard %ld %ld %d %d %ld\\n", g.input_faults, g.saturated, g.diverged, g.enabled,
           s.saturated);
    printf("si\\n");
    for (i = 0; i < N_SI; ++i) {
        double x, back;
        uint64_t b;
        memcpy(&x, &si_in[i], sizeof x);
        put(VABH_FROM_SI(x));
        back = VABH_TO_SI(VABH_FROM_SI(x));
        memcpy(&b, &back, sizeof b);
        printf("%08lx%08lx\\n", (unsigned long)(b >> 32), (unsigned long)(b & 0xffffffffu));
    }
    return 0;
}
"""


def _bits(r: Realization, u: Array) -> tuple[str, list[str]]:
    if r.precision == "float64":
        return "uint64_t", [f"0x{int(v):016x}u" for v in np.asarray(u, np.float64).view(np.uint64)]
    if r.precision == "float32":
        return "uint32_t", [f"0x{int(v):08x}u" for v in np.asarray(u, np.float32).view(np.uint32)]
    return "uint32_t", [f"0x{int(v) & 0xffffffff:08x}u" for v in u]


def _from_bits(r: Realization, words: list[int]) -> Array:
    a = np.array(words, np.uint64)
    if r.precision == "float64":
        return a.view(np.float64)
    if r.precision == "float32":
        return a.astype(np.uint32).view(np.float32)
    return a.astype(np.uint32).view(np.int32).astype(np.int64)


@dataclass(frozen=True)
class QemuRun:
    """What the target printed: force samples of the plain and the guarded runs, the
    counters, instructions per call (SysTick at 40 instructions a tick), and
    ``VABH_FROM_SI`` of the SI values asked for with ``VABH_TO_SI`` of each."""

    plain: Array
    guarded: Array
    state_saturated: int
    input_faults: int
    clipped: int
    diverged: bool
    enabled: bool
    instructions_step: float
    instructions_guarded: float
    from_si: Array
    to_si: Array


def qemu_run(export_dir: Path, r: Realization, t: Target, plain: Array, guarded: Array, *,
             si: Array | None = None, n_timed: int = 500, timeout_s: float = 120.0) -> QemuRun:
    """Cross-compile the export in ``export_dir`` with a driver that steps ``plain`` and,
    guarded, ``guarded`` (samples of the target's type) and converts ``si`` (m/s², default
    a zero), run it under QEMU, parse it."""
    si = np.zeros(1) if si is None else np.asarray(si, float)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        ctype, pw = _bits(r, plain)
        _, gw = _bits(r, guarded)
        sw = [f"0x{int(v):016x}u" for v in np.asarray(si, np.float64).view(np.uint64)]
        (d / "vabh_input.h").write_text(
            f"typedef {ctype} vabh_bits;\n#define N_PLAIN {len(pw)}\n#define N_GUARD {len(gw)}\n"
            f"#define N_TIMED {n_timed}\n#define N_SI {len(si)}\n"
            f"static const uint64_t si_in[] = {{{', '.join(sw)}}};\n"
            f"static const vabh_bits plain_in[] = {{{', '.join(pw)}}};\n"
            f"static const vabh_bits guard_in[] = {{{', '.join(gw)}}};\n")
        (d / "driver.c").write_text(_DRIVER)
        (d / "startup.c").write_text(_STARTUP)
        (d / "link.ld").write_text(_LINKER)
        obj = d / "vabh_controller.o"
        subprocess.run([CC, *COMMON_FLAGS, *t.cflags, "-c", str(export_dir / "vabh_controller.c"),
                        "-o", str(obj)], check=True, capture_output=True, text=True)
        elf = d / "prog.elf"
        subprocess.run([CC, "-std=c99", "-O2", *t.cflags, "--specs=rdimon.specs", "-nostartfiles",
                        "-T", str(d / "link.ld"), f"-I{export_dir}", f"-I{d}",
                        str(d / "startup.c"), str(d / "driver.c"), str(obj), "-o", str(elf)],
                       check=True, capture_output=True, text=True)
        run = subprocess.run(["qemu-system-arm", "-M", t.machine, "-nographic", "-monitor",
                              "none", "-serial", "none", "-icount", "shift=0",
                              "-semihosting-config", "enable=on,target=native", "-kernel",
                              str(elf)], capture_output=True, text=True, timeout=timeout_s,
                             check=True)
    return _parse(r, run.stdout, len(plain), len(guarded), len(si))


def _parse(r: Realization, text: str, n_plain: int, n_guard: int, n_si: int) -> QemuRun:
    lines = text.split()
    i = lines.index("ticks")
    t_base, t_step, t_guard, n = (int(v) for v in lines[i + 1:i + 5])
    j = i + 5
    plain = _from_bits(r, [int(w, 16) for w in lines[j:j + n_plain]])
    j += n_plain
    assert lines[j] == "state"
    sat = int(lines[j + 1])
    j += 2
    guarded = _from_bits(r, [int(w, 16) for w in lines[j:j + n_guard]])
    j += n_guard
    assert lines[j] == "guard"
    faults, clipped, diverged, enabled, _ = (int(v) for v in lines[j + 1:j + 6])
    j += 6
    assert lines[j] == "si"
    words = [int(w, 16) for w in lines[j + 1:j + 1 + 2 * n_si]]
    per = 40.0 / n
    return QemuRun(plain, guarded, sat, faults, clipped, bool(diverged), bool(enabled),
                   (t_step - t_base) * per, (t_guard - t_base) * per,
                   _from_bits(r, words[0::2]), np.array(words[1::2], np.uint64).view(np.float64))


def object_symbols(obj: Path) -> list[str]:
    """Undefined symbols of an object file (arm-none-eabi-nm -u)."""
    out = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True, text=True,
                         check=True).stdout
    return [ln.split()[-1] for ln in out.splitlines() if ln.strip()]
