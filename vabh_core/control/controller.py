"""The SISO VABH controller: Craig-Bampton wedge × low-pass, Tustin-discretized,
realized as parallel second-order sections (paper Sections 4.1 and 4.4).

The continuous controller ``Q(s) h_LP(s)`` (``h_LP`` of paper eq. 9) is split
into partial fractions from its *modal* form, never from polynomials: every
pole is known in closed form (each wedge mode and the low-pass), and the
residue of ``Q h`` at a mode pole is ``Res(Q) h(p)``, at a low-pass pole
``Q(q) Res(h)``. Each pole pair gives one real section
``(b1 s + b0) / (s^2 + a1 s + a0)``; the bilinear (Tustin) map is linear, so
the sum of the discretized sections is the discretized sum. This bypasses
python-control's ``tf``/``zpk`` routes, whose polynomial coefficients of
order 2 N_CB + 2 lose all accuracy at 100 kHz where the poles crowd z = 1.

Sign convention: ``Q`` is the force the wedge asks of the beam per unit
boundary acceleration; the force applied to the structure is ``-Q a``
(closed loop ``P / (1 + P Q)``, paper eq. 10).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DesignError
from ..model.reduction import CraigBampton, craig_bampton
from ..model.structures import wedge_frame
from ..params import Config, ControllerParams

Array = np.ndarray


@dataclass(frozen=True)
class ContinuousVabh:
    """Q(s) h_LP(s) gain as parallel continuous sections plus a direct term."""

    b1: Array
    b0: Array
    a1: Array
    a0: Array
    direct: float
    cb: CraigBampton
    f_lp_hz: float
    gain: float

    def freqresp(self, f_hz: Array) -> Array:
        """Controller response (N per m/s²) at ``f_hz``."""
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)[..., None]
        return self.direct + np.sum((self.b1 * s + self.b0) / (s**2 + self.a1 * s + self.a0),
                                    axis=-1)


@dataclass(frozen=True)
class DiscreteVabh:
    """Discrete VABH: ``y = d x + sum_k (b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) x``.

    Sections are strictly proper (their direct parts are gathered in ``d``);
    ``sos`` returns them in scipy's (n, 6) layout.
    """

    b1: Array
    b2: Array
    a1: Array
    a2: Array
    d: float
    sample_rate_hz: float
    continuous: ContinuousVabh | None = field(default=None, compare=False, repr=False)

    @property
    def n_sections(self) -> int:
        return len(self.a1)

    @property
    def order(self) -> int:
        return 2 * self.n_sections

    @property
    def sos(self) -> Array:
        n = self.n_sections
        return np.column_stack([np.zeros(n), self.b1, self.b2, np.ones(n), self.a1, self.a2])

    def freqresp(self, f_hz: Array) -> Array:
        """Response on the unit circle at ``f_hz``."""
        zi = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float)[..., None] / self.sample_rate_hz)
        return self.d + np.sum((self.b1 * zi + self.b2 * zi**2)
                               / (1 + self.a1 * zi + self.a2 * zi**2), axis=-1)

    def state_space(self) -> tuple[Array, Array, Array, Array]:
        """Block-diagonal (A, B, C, D), transposed direct form II per section."""
        n = self.n_sections
        A = np.zeros((2 * n, 2 * n))
        idx = 2 * np.arange(n)
        A[idx, idx] = -self.a1
        A[idx, idx + 1] = 1.0
        A[idx + 1, idx] = -self.a2
        B = np.zeros((2 * n, 1))
        B[idx, 0] = self.b1
        B[idx + 1, 0] = self.b2
        C = np.zeros((1, 2 * n))
        C[0, idx] = 1.0
        return A, B, C, np.array([[self.d]])

    def dc_gain(self) -> float:
        return float(self.d + np.sum((self.b1 + self.b2) / (1 + self.a1 + self.a2)))


def _pole_pair(omega: Array, xi: Array) -> tuple[Array, Array]:
    """Roots of s^2 + 2 xi omega s + omega^2 (complex pair or two real roots)."""
    disc = np.sqrt((xi**2 - 1).astype(complex))
    return omega * (-xi + disc), omega * (-xi - disc)


def _section(p1: Array, p2: Array, r1: Array, r2: Array) -> tuple[Array, ...]:
    """Real (b1, b0, a1, a0) of r1/(s - p1) + r2/(s - p2)."""
    return ((r1 + r2).real, (-(r1 * p2 + r2 * p1)).real, (-(p1 + p2)).real, (p1 * p2).real)


def continuous_vabh(cb: CraigBampton, *, f_lp_hz: float, gain: float = 1.0) -> ContinuousVabh:
    """Partial fractions of ``gain Q(s) h_LP(s)`` from the modal form of the wedge.

    Parameters
    ----------
    cb : CraigBampton
        Reduced wedge.
    f_lp_hz : float
        Low-pass corner (paper eq. 9); ``inf`` gives the bare wedge.
    gain : float
        Scalar gain on the force.
    """
    w, z, L2 = cb.omega, cb.xi, cb.L**2
    if np.any(np.abs(z - 1) < 1e-9):
        raise DesignError("a modal damping ratio of exactly 1 gives a double pole; use 0.999999")
    p1, p2 = _pole_pair(w, z)
    # Q(s) = m - sum L² + sum L² (2 xi w s + w²)/(s² + 2 xi w s + w²)
    num = lambda s: L2 * (2 * z * w * s + w**2)  # noqa: E731
    r1, r2 = num(p1) / (p1 - p2), num(p2) / (p2 - p1)
    d_q = cb.mass - L2.sum()
    if not np.isfinite(f_lp_hz):
        b1, b0, a1, a0 = _section(p1, p2, r1, r2)
        return ContinuousVabh(gain * b1, gain * b0, a1, a0, gain * d_q, cb, f_lp_hz, gain)
    wl = 2 * np.pi * f_lp_hz
    q1, q2 = _pole_pair(np.array([wl]), np.array([0.5]))
    if np.min(np.abs(np.concatenate([p1, p2])[:, None] - np.array([q1[0], q2[0]]))) < 1e-9 * wl:
        raise DesignError("a wedge mode coincides with the low-pass pole; move f_lp_hz")
    h = lambda s: wl**2 / (s**2 + wl * s + wl**2)  # noqa: E731
    b1, b0, a1, a0 = _section(p1, p2, r1 * h(p1), r2 * h(p2))
    qd = lambda s: d_q + np.sum(num(s) / (s**2 + 2 * z * w * s + w**2))  # noqa: E731
    rq1, rq2 = qd(q1[0]) * wl**2 / (q1[0] - q2[0]), qd(q2[0]) * wl**2 / (q2[0] - q1[0])
    lb1, lb0, la1, la0 = _section(q1, q2, np.array([rq1]), np.array([rq2]))
    return ContinuousVabh(gain * np.append(b1, lb1), gain * np.append(b0, lb0),
                          np.append(a1, la1), np.append(a0, la0), 0.0, cb, f_lp_hz, gain)


def tustin(c: ContinuousVabh, *, sample_rate_hz: float, prewarp_hz: float | None = None
           ) -> DiscreteVabh:
    """Bilinear discretization of each section, optionally prewarped at ``prewarp_hz``."""
    if prewarp_hz is not None and prewarp_hz >= sample_rate_hz / 2:
        raise DesignError(f"prewarp frequency {prewarp_hz} Hz is not below Nyquist")
    if prewarp_hz:
        wp = 2 * np.pi * prewarp_hz
        K = wp / np.tan(wp / (2 * sample_rate_hz))
    else:
        K = 2.0 * sample_rate_hz
    den0 = K**2 + c.a1 * K + c.a0
    a1 = (2 * c.a0 - 2 * K**2) / den0
    a2 = (K**2 - c.a1 * K + c.a0) / den0
    n0 = (c.b1 * K + c.b0) / den0
    n1 = 2 * c.b0 / den0
    n2 = (c.b0 - c.b1 * K) / den0
    # Strictly proper sections: move each section's direct part n0 into d.
    return DiscreteVabh(n1 - n0 * a1, n2 - n0 * a2, a1, a2, float(c.direct + n0.sum()),
                        sample_rate_hz, c)


def synthesize(cfg: Config, ctrl: ControllerParams | None = None) -> DiscreteVabh:
    """Full pipeline: wedge FE → Craig-Bampton → × low-pass → Tustin → sections.

    Examples
    --------
    >>> from vabh_core import params
    >>> q = synthesize(params.defaults())
    >>> q.order
    42
    """
    ctrl = cfg.controller if ctrl is None else ctrl
    if ctrl.f_lp_hz >= cfg.sample_rate_hz / 2:
        raise DesignError(f"f_lp_hz = {ctrl.f_lp_hz} is not below Nyquist "
                          f"({cfg.sample_rate_hz / 2} Hz)")
    fm = wedge_frame(cfg.beam, ctrl.abh, None)
    cb = craig_bampton(fm, n_cb=ctrl.n_cb, xi=ctrl.abh.damping_ratio)
    c = continuous_vabh(cb, f_lp_hz=ctrl.f_lp_hz, gain=ctrl.gain)
    return tustin(c, sample_rate_hz=cfg.sample_rate_hz,
                  prewarp_hz=ctrl.f_lp_hz if ctrl.prewarp else None)
