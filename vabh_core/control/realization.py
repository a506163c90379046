"""Realizations of the discrete VABH that keep the design in float32 and fixed point.

At 100 kHz the controller's poles sit 2e-5 to 1e-3 inside z = 1. The direct
form stores ``a1 = -2 r cos θ``, a number close to -2 whose float32 rounding
(6e-8 relative) moves θ² ≈ 1e-7 by tens of percent: the float32 direct form
is another controller (:func:`vabh_core.control.export.float32_error`: 4.4e-2).

**The coupled form relative to 1** (chosen here): each section's state
matrix is written ``A = I + E`` with, for a pole pair ``σ ± jω``, ``E =
[[σ-1, ω], [-ω, σ-1]]`` (two real poles: ``E = diag(p1-1, p2-1)``), and one
sample is ``x' = x + (E x + B u)``, ``y = D u + Σ C x``. Every stored number
(``σ-1``, ``ω``, ``B``, ``C``) is a small quantity held to the arithmetic's
*relative* precision, so the poles move by 1e-7 of their distance to z = 1,
not of 1; the cost is 8 multiplications a section instead of the direct
form's 4. The delta operator keeps the same numbers but couples them through
the direct form's polynomial, whose sensitivity to its coefficients grows
with the section's Q; the coupled form's does not. Each state is scaled by
the L1 norm of its impulse response from the input, times the acceleration
limit (the largest acceleration the guard lets through), so no state can
exceed full scale on the design's input range.

Three arithmetics, each with a host model that is the C code's arithmetic
(bit for bit when the C compiler neither contracts nor reorders):

* ``float64`` and ``float32``: IEEE binary64/binary32, the numpy model
  evaluates the same operations in the same order at that precision;
* ``q31``: 32-bit states, coefficients and samples, 64-bit products and
  sums; a section's coefficients share a power-of-two scale ``2^-F``, the
  outputs' a scale ``2^-S``; a state is rounded (half up) and saturated,
  never wrapped, and saturations are counted. The sample is the acceleration
  over ``2 × acceleration_limit`` and the force over ``2 × force_limit`` (one
  bit of headroom, so the guard still sees a spike beyond its limit); the
  model is int64 integer arithmetic.

:func:`predict` gives each realization's error against the float64 design on
a white acceleration: coefficient quantization exactly (as-built minus
design response, integrated over frequency) and rounding noise from each
state's noise gain (observability Gramian) and signal power (controllability
Gramian); :func:`measure` runs the host model and compares.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from ..errors import DesignError
from .controller import DiscreteVabh

Array = np.ndarray
PRECISIONS = ("float64", "float32", "q31")
BOUND = 1e-4          # relative RMS output error the float32 and q31 realizations must reach
L1_MARGIN = 1.0625    # states scaled for 1/16 more than the input range
MANTISSA_BITS = 30    # q31 coefficients: |m| < 2^30, so three 32x32 products fit in 63 bits
# roundoff noise of binary floating point: 0.180 * 2^(-2p) x^2 (Kollar & Widrow), p = 24 / 53
FLOAT_NOISE = {"float32": 0.180 * 2.0**-48, "float64": 0.180 * 2.0**-106}
Q31_ONE = 2.0**31


@dataclass(frozen=True)
class Sections:
    """Coupled-form sections in float64: ``x' = x + E x + B u``, ``y = d u + Σ C x``.

    ``E`` is (n, 2, 2), ``B`` and ``C`` (n, 2). ``u`` is the acceleration in
    m/s² and ``y`` the control force on the structure in N (``-Q a``); the
    states are scaled so that ``|x| <= 1 / L1_MARGIN`` whenever ``|u| <=
    input_range_m_s2``.
    """

    E: Array
    B: Array
    C: Array
    d: float
    sample_rate_hz: float
    input_range_m_s2: float

    @property
    def n_sections(self) -> int:
        return len(self.E)

    def freqresp(self, f_hz: Array) -> Array:
        """Force per acceleration on the unit circle, from ``E`` (``z - 1`` computed
        as ``expm1``: nothing is subtracted from 1)."""
        w = 2 * np.pi * np.asarray(f_hz, float)[:, None] / self.sample_rate_hz
        return self.d + _sections_response(self.E, self.B, self.C, np.expm1(1j * w))

    def direct_form(self) -> DiscreteVabh:
        """The same controller as :class:`DiscreteVabh` (``Q``, the force being ``-Q a``)."""
        E, B, C = self.E, self.B, -self.C
        a1 = -(2.0 + E[:, 0, 0] + E[:, 1, 1])
        a2 = (1.0 + E[:, 0, 0]) * (1.0 + E[:, 1, 1]) - E[:, 0, 1] * E[:, 1, 0]
        b1 = C[:, 0] * B[:, 0] + C[:, 1] * B[:, 1]
        b2 = (C[:, 0] * (E[:, 0, 1] * B[:, 1] - (1.0 + E[:, 1, 1]) * B[:, 0])
              + C[:, 1] * (E[:, 1, 0] * B[:, 0] - (1.0 + E[:, 0, 0]) * B[:, 1]))
        return DiscreteVabh(b1, b2, a1, a2, -self.d, self.sample_rate_hz)


def _sections_response(E: Array, B: Array, C: Array, zm1: Array) -> Array:
    """``Σ_k C_k ((z-1) I - E_k)^-1 B_k`` with ``zm1 = z - 1`` (lines x 1)."""
    p = zm1 - E[:, 0, 0]
    s = zm1 - E[:, 1, 1]
    det = p * s - E[:, 0, 1] * E[:, 1, 0]
    x0 = (s * B[:, 0] + E[:, 0, 1] * B[:, 1]) / det
    x1 = (E[:, 1, 0] * B[:, 0] + p * B[:, 1]) / det
    return np.sum(C[:, 0] * x0 + C[:, 1] * x1, axis=-1)


def _coupled(b1: float, b2: float, a1: float, a2: float) -> tuple[Array, Array, Array]:
    """(E, B, C) of ``(b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``, unscaled."""
    delta = 1.0 + a1 / 2.0                     # 1 - σ, exact (a1 is near -2)
    w2 = (a2 - 1.0) + 2.0 * delta - delta**2   # ω² = a2 - σ², without forming σ²
    sigma = 1.0 - delta
    if w2 > 0:
        w = float(np.sqrt(w2))
        E = np.array([[-delta, w], [-w, -delta]])
        return E, np.array([1.0, 0.0]), np.array([b1, -(b2 + b1 * sigma) / w])
    h = float(np.sqrt(-w2))
    if h < 1e-9:
        raise DesignError(f"a section has a double real pole at z = {sigma:.9g}: no coupled "
                          "form (change the wedge damping)")
    p1, p2 = sigma + h, sigma - h
    E = np.diag([-delta + h, -delta - h])
    return E, np.array([1.0, 1.0]), np.array([(b1 * p1 + b2) / (2 * h), -(b1 * p2 + b2) / (2 * h)])


def state_l1_norms(E: Array, B: Array, *, tol: float = 1e-13) -> Array:
    """L1 norms of the impulse responses from the input to each state (closed form).

    A pole pair ``r e^{±jθ}`` with ``B = [1, 0]``: ``Σ r^k |cos kθ|`` and
    ``Σ r^k |sin kθ|``, summed until ``r^k`` is below ``tol`` (the tail is
    bounded and added); real poles: ``|B_i| / (1 - |p_i|)``. Up to 2^16 terms
    the sums are taken term by term; longer ones by runs of ``k`` over which the
    cosine keeps its sign, each run a geometric series (:func:`_abs_cos_sum`):
    the slowest section at 100 kHz has 1.6e6 terms but 190 runs.

    Raises
    ------
    DesignError
        A pole on or outside the unit circle: no scaling holds a bounded input.
    """
    if E[0, 1] == 0 and E[1, 0] == 0:
        p = 1.0 + np.diag(E)
        if np.any(np.abs(p) >= 1):
            raise DesignError(f"a controller pole sits at |z| = {np.max(np.abs(p)):.9f} >= 1: "
                              "its states grow without bound on any input")
        return np.abs(B) / (1.0 - np.abs(p))
    s, w = 1.0 + E[0, 0], E[0, 1]
    r, th = float(np.hypot(s, w)), abs(float(np.arctan2(w, s)))  # the sums are even in θ
    if r >= 1:
        raise DesignError(f"a controller pole pair sits at |z| = {r:.9f} >= 1: its states "
                          "grow without bound on any input")
    n = int(np.ceil(np.log(tol) / np.log(r))) + 1
    tail = r**n / (1 - r)
    if n <= 1 << 16:  # a few ms, and exact where runs are short or the poles nearly real
        k = np.arange(n)
        rk = np.exp(k * np.log(r))
        return np.array([np.sum(rk * np.abs(np.cos(k * th))),
                         np.sum(rk * np.abs(np.sin(k * th)))]) + tail
    return np.array([_abs_cos_sum(r, th, n, 0.0), _abs_cos_sum(r, th, n, np.pi / 2)]) + tail


def _abs_cos_sum(r: float, th: float, n: int, phi: float) -> float:
    """``Σ_{k<n} r^k |cos(kθ - φ)|`` for ``0 < θ < π``: between two zeros of the cosine
    the sign holds, and ``Σ_{a<=k<e} r^k cos(kθ - φ) = Re e^{-jφ} (z^a - z^e) / (1 - z)``,
    ``z = r e^{jθ}`` (``1 - z`` from ``expm1``: ``r cos θ`` is within 1e-5 of 1)."""
    m = np.arange(max(int(np.floor(((n - 1) * th - phi - np.pi / 2) / np.pi)), -1) + 1)
    zeros = np.ceil((phi + np.pi / 2 + m * np.pi) / th)
    edges = np.concatenate([[0.0], zeros[(zeros > 0) & (zeros < n)], [float(n)]])
    a, e = edges[:-1], edges[1:]
    u = complex(np.log(r), th)
    one_minus_z = -(np.expm1(u.real) * np.cos(th) - 2 * np.sin(th / 2) ** 2
                    + 1j * r * np.sin(th))
    runs = ((np.exp(a * u) - np.exp(e * u)) * np.exp(-1j * phi) / one_minus_z).real
    return float(np.sum(np.sign(np.cos(0.5 * (a + e - 1) * th - phi)) * runs))


def coupled_sections(q: DiscreteVabh, input_range_m_s2: float) -> Sections:
    """The coupled form of ``q``, each state scaled by its L1 norm times the input range.

    The force is ``-Q a``: ``C`` and ``d`` carry the sign.
    """
    if not (np.isfinite(input_range_m_s2) and input_range_m_s2 > 0):
        raise DesignError(f"input range {input_range_m_s2!r} m/s^2 must be finite and > 0")
    n = q.n_sections
    E, B, C = np.zeros((n, 2, 2)), np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        e, b, c = _coupled(float(q.b1[k]), float(q.b2[k]), float(q.a1[k]), float(q.a2[k]))
        t = state_l1_norms(e, b) * input_range_m_s2 * L1_MARGIN
        t = np.where(t > 0, t, 1.0)
        E[k] = e * t[None, :] / t[:, None]      # T^-1 E T
        B[k] = b / t
        C[k] = -c * t
    return Sections(E, B, C, -float(q.d), float(q.sample_rate_hz), float(input_range_m_s2))


# ----------------------------------------------------------------------------- as stored
@dataclass(frozen=True)
class Realization:
    """A controller as a target stores and runs it.

    ``precision`` float64 / float32: ``E``, ``B``, ``C``, ``d`` hold the stored
    values (float32 values widened exactly to float64), input and output in SI.
    ``q31``: they hold integer mantissas (int64 arrays of int32 values);
    ``shift`` (per section) and ``out_shift`` are the powers of two of the
    coefficients, ``input_scale`` / ``output_scale`` the SI values of 2^31
    (``2 × acceleration_limit``, ``2 × force_limit``).
    """

    precision: str
    design: Sections
    E: Array
    B: Array
    C: Array
    d: float | int
    shift: Array | None = None
    out_shift: int = 0
    input_scale: float = 1.0
    output_scale: float = 1.0

    @property
    def n_sections(self) -> int:
        return self.design.n_sections

    @property
    def sample_rate_hz(self) -> float:
        return self.design.sample_rate_hz

    def as_built(self) -> Sections:
        """The stored coefficients as float64 sections in SI (what the target runs,
        rounding noise aside)."""
        if self.precision != "q31":
            return Sections(self.E, self.B, self.C, float(self.d), self.sample_rate_hz,
                            self.design.input_range_m_s2)
        assert self.shift is not None
        f = 2.0 ** -self.shift.astype(float)
        g = 2.0 ** -float(self.out_shift)
        # normalized: x' = x + E x + B u/Xs;  force/Fs = d u/Xs + C x
        return Sections(self.E * f[:, None, None], self.B * f[:, None] / self.input_scale,
                        self.C * g * self.output_scale,
                        float(self.d) * g * self.output_scale / self.input_scale,
                        self.sample_rate_hz, self.design.input_range_m_s2)


def realize(q: DiscreteVabh, precision: str, *, acceleration_limit_m_s2: float,
            force_limit_n: float) -> Realization:
    """Store the coupled form of ``q`` in ``precision`` (float64, float32 or q31).

    Raises
    ------
    DesignError
        Unknown precision, or a q31 scaling that cannot hold the input range.
    """
    s = coupled_sections(q, acceleration_limit_m_s2)
    if precision == "float64":
        return Realization("float64", s, s.E, s.B, s.C, s.d)
    if precision == "float32":
        f = lambda a: np.asarray(a, np.float32).astype(float)  # noqa: E731
        return Realization("float32", s, f(s.E), f(s.B), f(s.C), float(np.float32(s.d)))
    if precision == "q31":
        return _realize_q31(s, 2.0 * acceleration_limit_m_s2, 2.0 * force_limit_n)
    raise DesignError(f"unknown precision {precision!r} (one of {', '.join(PRECISIONS)})")


def _shift_for(values: Array, limit: float, what: str) -> int:
    """Largest F with ``max|v| 2^F < limit`` (rounded mantissas included), at most 62."""
    m = float(np.max(np.abs(values)))
    if m == 0:
        return 62
    f = min(62, int(np.floor(np.log2(limit / m))))
    while f > 0 and np.max(np.abs(np.round(values * 2.0**f))) >= limit:
        f -= 1
    if f < 1:
        raise DesignError(f"q31 cannot hold the input range: {what} reach {m:.3g} of full "
                          f"scale (at most {limit / 2:.3g} fit its 64-bit sums)")
    return f


def _realize_q31(s: Sections, xs: float, fs: float) -> Realization:
    """Integer mantissas of the normalized sections (sample = SI / scale × 2^31)."""
    n = s.n_sections
    Bn = s.B * xs                        # per unit normalized input
    Cn = s.C / fs                        # to normalized force
    dn = s.d * xs / fs
    shift = np.zeros(n, np.int64)
    E, B = np.zeros((n, 2, 2), np.int64), np.zeros((n, 2), np.int64)
    for k in range(n):
        f = _shift_for(np.concatenate([s.E[k].ravel(), Bn[k]]), 2.0**MANTISSA_BITS,
                       f"section {k}'s coefficients")
        shift[k] = f
        E[k] = np.round(s.E[k] * 2.0**f).astype(np.int64)
        B[k] = np.round(Bn[k] * 2.0**f).astype(np.int64)
    out = np.append(Cn.ravel(), dn)
    # the force sum: every product < 2^61, all of them < 2^62 (never wraps)
    total = float(np.sum(np.abs(out)))
    g = min(_shift_for(out, 2.0**MANTISSA_BITS, "the output coefficients"),
            int(np.floor(np.log2(2.0**31 / total))))
    if g < 1:
        raise DesignError(f"q31 cannot hold the input range: a full-scale input reaches "
                          f"{total:.3g} x the force's full scale in the output sum")
    C = np.round(Cn * 2.0**g).astype(np.int64)
    d = int(np.round(dn * 2.0**g))
    return Realization("q31", s, E, B, C, d, shift, g, xs, fs)


# ----------------------------------------------------------------------------- host models
def from_si(r: Realization, a: Array) -> Array:
    """Accelerations (m/s²) as the target's samples (``VABH_FROM_SI``)."""
    a = np.asarray(a, float)
    if r.precision == "float64":
        return a.copy()
    if r.precision == "float32":
        return a.astype(np.float32)
    v = a * (Q31_ONE / r.input_scale)
    out = np.where(v >= 0, v + 0.5, v - 0.5)
    with np.errstate(invalid="ignore"):
        out = np.clip(np.nan_to_num(out, nan=0.0), -(Q31_ONE - 1), Q31_ONE - 1)
    q = np.trunc(out).astype(np.int64)
    q[np.isnan(a)] = -(2**31)
    return q


def to_si(r: Realization, y: Array) -> Array:
    """Force samples as N (``VABH_TO_SI``)."""
    if r.precision == "q31":
        return np.asarray(y, float) * (r.output_scale / Q31_ONE)
    return np.asarray(y).astype(float)


def step_model(r: Realization, u: Array) -> tuple[Array, int]:
    """The target's ``vabh_step`` on samples ``u`` from zero state: (force samples,
    saturations counted). The C code's operations, in its order and precision."""
    if r.precision == "q31":
        return _step_q31(r, np.asarray(u, np.int64))
    t: Any = np.float32 if r.precision == "float32" else np.float64
    e11, e12, e21, e22 = (np.asarray(r.E[:, i, j], t) for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)))
    b1, b2 = np.asarray(r.B[:, 0], t), np.asarray(r.B[:, 1], t)
    c1, c2 = np.asarray(r.C[:, 0], t), np.asarray(r.C[:, 1], t)
    d = t(r.d)
    x1: Any = np.zeros(r.n_sections, t)
    x2: Any = np.zeros(r.n_sections, t)
    y = np.empty(len(u), t)
    terms = np.empty(r.n_sections + 1, t)
    for i, ui in enumerate(np.asarray(u, t)):
        terms[0] = d * ui
        terms[1:] = c1 * x1 + c2 * x2
        y[i] = np.add.accumulate(terms)[-1]
        x1, x2 = x1 + ((e11 * x1 + e12 * x2) + b1 * ui), x2 + ((e21 * x1 + e22 * x2) + b2 * ui)
    return y, 0


def _sat(v: Array) -> tuple[Array, int]:
    lo, hi = -(2**31), 2**31 - 1
    n = int(np.count_nonzero((v < lo) | (v > hi)))
    return np.clip(v, lo, hi), n


class Q31Step:
    """The q31 ``vabh_step`` one sample at a time, state kept (int64 integer math)."""

    def __init__(self, r: Realization) -> None:
        assert r.shift is not None
        self.r = r
        self.half = np.int64(1) << (r.shift - 1)
        self.reset()

    def reset(self) -> None:
        self.x1 = np.zeros(self.r.n_sections, np.int64)
        self.x2 = np.zeros(self.r.n_sections, np.int64)
        self.saturated = 0

    def __call__(self, u: int) -> int:
        r, x1, x2 = self.r, self.x1, self.x2
        u64 = np.int64(u)
        terms = r.C[:, 0] * x1 + r.C[:, 1] * x2
        y = int(r.d) * int(u) + int(np.sum(terms))  # integer sums: any order is exact
        a1 = r.E[:, 0, 0] * x1 + r.E[:, 0, 1] * x2 + r.B[:, 0] * u64
        a2 = r.E[:, 1, 0] * x1 + r.E[:, 1, 1] * x2 + r.B[:, 1] * u64
        assert r.shift is not None
        n1, s1 = _sat(x1 + ((a1 + self.half) >> r.shift))
        n2, s2 = _sat(x2 + ((a2 + self.half) >> r.shift))
        self.x1, self.x2 = n1, n2
        out = (y + (1 << (r.out_shift - 1))) >> r.out_shift
        so = int(out < -(2**31) or out > 2**31 - 1)
        self.saturated += s1 + s2 + so
        return int(min(max(out, -(2**31)), 2**31 - 1))


def _step_q31(r: Realization, u: Array) -> tuple[Array, int]:
    step = Q31Step(r)
    y = np.array([step(int(v)) for v in u], np.int64)
    return y, step.saturated


# ----------------------------------------------------------------------------- errors
def _integration_grid(s: Sections) -> Array:
    """Normalized frequencies in (0, π], dense across each section's resonance."""
    lam = np.linalg.eigvals(np.eye(2)[None] + s.E)       # (n, 2)
    th = np.abs(np.angle(lam)).ravel()
    bw = np.maximum(1.0 - np.abs(lam).ravel(), 1e-9)
    parts = [np.geomspace(1e-8, np.pi, 20000)]
    for t, b in zip(th, bw, strict=True):
        parts.append(t + b * np.linspace(-40.0, 40.0, 1601))
    w = np.unique(np.concatenate(parts))
    return w[(w > 0) & (w <= np.pi)]


def _h2(s: Sections, w: Array, other: Sections | None = None) -> float:
    """(1/π) ∫_0^π |H|² dω (or of the difference with ``other``), per unit white input."""
    f = w * s.sample_rate_hz / (2 * np.pi)
    h = s.freqresp(f) - (other.freqresp(f) if other is not None else 0.0)
    return float(np.trapezoid(np.abs(h) ** 2, w) / np.pi)


def direct_form_error(q: DiscreteVabh, *, dtype: type = np.float32) -> float:
    """Predicted relative RMS error (steady state, white input) of the direct form with its
    coefficients rounded to ``dtype``: coefficient quantization, ``||H_built - H||₂ /
    ||H||₂``, both responses in extended precision (the direct form's denominators are
    ~1e-9 near z = 1). Rounding noise is left out: the coefficients dominate."""
    t = np.dtype(dtype).type
    r = lambda a: np.asarray(a, t).astype(float)  # noqa: E731
    built = DiscreteVabh(r(q.b1), r(q.b2), r(q.a1), r(q.a2), float(t(q.d)), q.sample_rate_hz)
    w = _integration_grid(coupled_sections(q, 1.0))
    zi = np.exp(-1j * w.astype(np.longdouble)[:, None])

    def resp(x: DiscreteVabh) -> Array:
        return x.d + np.sum((x.b1 * zi + x.b2 * zi**2) / (1 + x.a1 * zi + x.a2 * zi**2),
                            axis=-1)

    h, hb = resp(q), resp(built)
    num = np.trapezoid(np.abs(hb - h).astype(float) ** 2, w)
    return float(np.sqrt(num / np.trapezoid(np.abs(h).astype(float) ** 2, w)))


def _gramians(E: Array, B: Array, C: Array) -> tuple[Array, Array]:
    """Diagonals of the controllability and observability Gramians of each section."""
    wc, wo = np.zeros((len(E), 2)), np.zeros((len(E), 2))
    for k in range(len(E)):
        A = np.eye(2) + E[k]
        wc[k] = np.diag(sla.solve_discrete_lyapunov(A, np.outer(B[k], B[k])))
        wo[k] = np.diag(sla.solve_discrete_lyapunov(A.T, np.outer(C[k], C[k])))
    return wc, wo


@dataclass(frozen=True)
class ErrorPrediction:
    """Predicted output error (N RMS) of a realization on a white acceleration of
    ``input_rms_m_s2``, against the float64 design."""

    precision: str
    input_rms_m_s2: float
    output_rms_n: float
    coefficient_n: float
    rounding_n: float

    @property
    def total_n(self) -> float:
        return float(np.hypot(self.coefficient_n, self.rounding_n))

    @property
    def relative(self) -> float:
        return self.total_n / self.output_rms_n


def predict(r: Realization, input_rms_m_s2: float) -> ErrorPrediction:
    """Predicted error of ``r`` on a white acceleration of ``input_rms_m_s2`` (m/s²).

    Coefficients: ``σ_u² (1/π) ∫ |H_built - H_design|² dω``. Rounding, float:
    each state's update rounds at the state's size, ``0.180 2^-2p E[x_i²]``
    (``E[x_i²]`` from the controllability Gramian), times its noise gain to the
    output (observability Gramian), plus the input's cast and the output
    sum's roundings; q31: a rounding of 1/12 LSB² per state, the output's and
    the input's.
    """
    s, b = r.design, r.as_built()
    w = _integration_grid(s)
    su2 = input_rms_m_s2**2
    h2 = _h2(s, w)
    coef2 = su2 * _h2(b, w, s)
    if r.precision == "q31":
        lsb2 = 2.0**-62 / 12
        var = lsb2 * float(np.sum(_q31_noise_gains(r)))  # normalized force units
        round2 = var * r.output_scale**2 + lsb2 * r.input_scale**2 * h2 + \
            lsb2 * r.output_scale**2
    else:
        k = FLOAT_NOISE[r.precision]
        wc, wo = _gramians(b.E, b.B, b.C)
        states = k * su2 * float(np.sum(wc * wo))
        round2 = states + k * su2 * h2 * (r.n_sections + 2)
    return ErrorPrediction(r.precision, input_rms_m_s2, float(np.sqrt(su2 * h2)),
                           float(np.sqrt(coef2)), float(np.sqrt(round2)))


def _q31_noise_gains(r: Realization) -> Array:
    """Noise gain from a unit error on each normalized state to the normalized force."""
    assert r.shift is not None
    f = 2.0 ** -r.shift.astype(float)
    E = r.E * f[:, None, None]
    C = r.C * 2.0 ** -float(r.out_shift)
    _, wo = _gramians(E, np.ones((len(E), 2)), C)
    return wo


def measure(r: Realization, a: Array, reference: Array) -> float:
    """Relative RMS error of the host model's force on ``a`` against ``reference`` (N)."""
    y, _ = step_model(r, from_si(r, a))
    f = to_si(r, y)
    return float(np.sqrt(np.mean((f - reference) ** 2) / np.mean(reference**2)))


def white_input(r: Realization | str, n: int, *, seed: int = 0) -> tuple[Array, float]:
    """The test acceleration of a precision and its RMS (m/s², before clipping).

    White. For a float, 1 m/s² RMS (its relative error does not depend on the level).
    For q31 (``r`` a Realization), the largest level the fixed point is scaled for:
    a fifth of the acceleration limit, or less so that the force's RMS is a quarter
    of its limit (fixed point's error is relative to its full scale), clipped at the
    limit.
    """
    p = r if isinstance(r, str) else r.precision
    x = np.random.default_rng(seed).standard_normal(n)
    if p != "q31":
        return x, 1.0
    assert isinstance(r, Realization), "q31: pass the Realization"
    lim = r.design.input_range_m_s2
    gain = np.sqrt(_h2(r.design, _integration_grid(r.design)))   # N RMS per m/s² RMS
    rms = float(min(lim / 5, r.output_scale / 2 / 4 / gain))
    return np.clip(x * rms, -lim, lim), rms


# ----------------------------------------------------------------------------- closed loop
ATTENUATION_LOSS_DB = 0.1  # the as-built loop may lose at most this at any resonance


@dataclass(frozen=True)
class LoopCheck:
    """The closed loop with the as-built controller beside the float64 design.

    ``attenuation`` lists (mode, frequency_hz, design dB, as-built dB or None when
    unstable); ``problems`` says why the as-built controller is refused (empty: fine).
    """

    design_max_pole: float
    built_max_pole: float
    delay_samples: int
    design_margins: Any
    built_margins: Any
    attenuation: list[tuple[int, float, float, float | None]]
    problems: list[str]

    @property
    def worst_loss_db(self) -> float:
        losses = [a - b for _, _, a, b in self.attenuation if b is not None]
        return max(losses) if losses else float("inf")


def loop_check(cfg: Any, q: DiscreteVabh, built: DiscreteVabh, *,
               max_loss_db: float = ATTENUATION_LOSS_DB, reference: Any = None,
               delay_samples: int | None = None) -> LoopCheck:
    """Stability, margins and attenuation per resonance of the loop with ``built`` (the
    controller as stored) beside ``q`` (the float64 design), at ``delay_samples`` of
    loop delay (default: the params' block) (:func:`vabh_core.control.design.design`;
    ``reference``: that design of ``q`` at that delay, to reuse)."""
    from ..errors import UnstableLoopError
    from .design import design
    from .loop import max_pole_magnitude

    d = design(cfg, controller=q, delay_search=False, delay_samples=delay_samples) \
        if reference is None else reference
    problems: list[str] = []
    try:
        b = design(cfg, plant=d.plant, plant_d=d.plant_d, controller=built, delay_search=False,
                   delay_samples=d.delay_samples)
    except UnstableLoopError as exc:
        r = max_pole_magnitude(d.plant_d, built, d.delay_samples)
        att: list[tuple[int, float, float, float | None]] = [
            (a.mode, a.frequency_hz, a.attenuation_db, None) for a in d.attenuation]
        return LoopCheck(d.max_pole_magnitude, r, d.delay_samples, d.margins, None, att,
                         [f"the as-built loop is unstable: {exc}"])
    att = [(a.mode, a.frequency_hz, a.attenuation_db, x.attenuation_db)
           for a, x in zip(d.attenuation, b.attenuation, strict=True)]
    for mode, f, a0, a1 in att:
        assert a1 is not None
        if a0 - a1 > max_loss_db:
            problems.append(f"resonance {mode} ({f:.1f} Hz): attenuation {a1:.3f} dB as built "
                            f"against {a0:.3f} dB designed, {a0 - a1:.3f} dB lost "
                            f"(more than {max_loss_db:g} dB)")
    return LoopCheck(d.max_pole_magnitude, b.max_pole_magnitude, d.delay_samples, d.margins,
                     b.margins, att, problems)
