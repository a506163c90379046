"""Modal identification of a driving-point accelerance: LSCF poles chosen on a
stabilization diagram, LSFD modal constants with the poles fixed.

* **Poles**: the least-squares complex-frequency (LSCF) estimator, Guillaume et
  al., "A poly-reference implementation of the least-squares complex frequency
  domain estimator", IMAC 2003: a common-denominator rational model in
  ``Omega = exp(-j w dt)``, ``dt = 1 / (2 f_hi)``, with real coefficients; the
  numerator is eliminated from the normal equations (reduced ``M = T - S^T R^-1 S``),
  the denominator's last coefficient fixed to 1. The normal matrices are built once
  at the highest order; every lower order takes their leading blocks.
* **Stabilization**: a pole at order n is *stable* when order n - 2 has one within
  :data:`STABLE` (relative change of frequency, damping ratio and modal constant);
  a mode is *physical* when it stays stable over :data:`PERSIST` consecutive orders.
  The order chosen is the lowest that holds the most physical modes (or ``n_modes``).
* **Modal constants** (LSFD, poles fixed): real ``A_k = phi_k^2`` of
  ``H = sum_k A_k s^2 / (s^2 + 2 xi_k w_k s + w_k^2) + R_lo + R_hi s^2``: real
  (mass-normalized, proportionally damped) modes, as the plant model takes them.
  ``R_lo`` stands for the modes below the band, ``R_hi s^2`` for those above it.

No maintained Python library gives LSCF with automatic order selection and real
modal constants with residuals (sdypy-ema's LSCF is interactive pole picking;
the tests use it as an independent check of the poles).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import IdentificationError

Array = np.ndarray

#: relative change between orders n - 2 and n below which a pole is stable
STABLE = {"frequency": 0.002, "damping": 0.05, "modal_constant": 0.05}
#: consecutive stable orders that make a mode physical
PERSIST = 3
XI_MAX = 0.3  # poles more damped than this are not structural modes


@dataclass
class Pole:
    frequency_hz: float
    damping_ratio: float
    modal_constant: float = float("nan")
    stable: bool = False


@dataclass
class Mode:
    """An identified mode: frequency, damping ratio, modal constant ``A = phi^2`` (1/kg),
    and their scatter over the orders where the mode is stable (and the fit's error of A)."""

    frequency_hz: float
    damping_ratio: float
    modal_constant_per_kg: float
    frequency_std_hz: float = 0.0
    damping_std: float = 0.0
    modal_constant_std: float = 0.0
    stable_orders: int = 0


@dataclass
class Identification:
    modes: list[Mode]
    bands: list[Band]  # each with its stabilization diagram and order
    why: str
    residual_lo: float
    residual_hi: float
    f_hz: Array
    H: Array
    H_fit: Array
    band_hz: tuple[float, float]
    notes: list[str] = field(default_factory=list)

    @property
    def fit_error(self) -> Array:
        """|H_fit - H| / |H| per line."""
        return np.abs(self.H_fit - self.H) / np.abs(self.H)


# ----------------------------------------------------------------------------- LSCF
def lscf(f_hz: Array, H: Array, *, max_order: int, weight: Array | None = None,
         f_ref_hz: float | None = None) -> dict[int, Array]:
    """Continuous-time poles ``s`` of the LSCF model at every even order up to ``max_order``.

    Parameters
    ----------
    f_hz, H : the FRF's lines and values.
    max_order : highest denominator order (even).
    weight : per-line weight (e.g. 1 / standard error of H); 1 by default.
    f_ref_hz : ``dt = 1 / (2 f_ref_hz)`` (default: the highest line).

    Returns
    -------
    {order: poles (rad/s, complex, every root of the denominator)}

    Examples
    --------
    >>> f = np.linspace(1, 100, 400); s = 2j * np.pi * f
    >>> H = s**2 / (s**2 + 2 * 0.01 * 2 * np.pi * 40 * s + (2 * np.pi * 40) ** 2)
    >>> p = lscf(f, H, max_order=2)[2]
    >>> round(float(abs(p[0]) / (2 * np.pi)), 6)
    40.0
    """
    w = np.ones(len(f_hz)) if weight is None else np.asarray(weight, float)
    dt = 1.0 / (2.0 * (f_ref_hz or float(np.max(f_hz))))
    n = max_order
    Om = np.exp(-1j * 2 * np.pi * np.asarray(f_hz)[:, None] * dt * np.arange(n + 1))
    X = w[:, None] * Om
    Y = -(w * H)[:, None] * Om
    R = (X.conj().T @ X).real
    S = (X.conj().T @ Y).real
    T = (Y.conj().T @ Y).real
    out = {}
    for k in range(2, n + 1, 2):
        Rk, Sk = R[:k + 1, :k + 1], S[:k + 1, :k + 1]
        M = T[:k + 1, :k + 1] - Sk.T @ np.linalg.solve(Rk, Sk)
        # least squares, not solve: above the data's own order M is singular (exactly, for
        # noiseless data in the model's class; which orders raise depends on the BLAS kernel)
        a = np.linalg.lstsq(M[:k, :k], -M[:k, k], rcond=None)[0]
        roots = np.roots(np.append(a, 1.0)[::-1])
        out[k] = -np.log(roots.astype(complex)) / dt
    return out


def physical(poles: Array, band_hz: tuple[float, float]) -> Array:
    """The poles that can be structural modes: positive imaginary part, natural frequency
    inside the band, damping ratio in (0, XI_MAX); sorted by frequency."""
    p = poles[poles.imag > 0]
    f = np.abs(p) / (2 * np.pi)
    xi = -p.real / np.abs(p)
    keep = (f >= band_hz[0]) & (f <= band_hz[1]) & (xi > 0) & (xi < XI_MAX)
    p = p[keep]
    return p[np.argsort(np.abs(p))]


# ----------------------------------------------------------------------------- LSFD
def _basis(f_hz: Array, omega: Array, xi: Array, zoh_hz: float | None) -> Array:
    s = 2j * np.pi * np.asarray(f_hz)[:, None]
    if zoh_hz is None:
        cols = s**2 / (s**2 + 2 * xi * omega * s + omega**2)
    else:  # each mode's exact ZOH discretization, A = 1 (it is linear in A = b^2)
        from ..control.loop import discretize_plant
        from ..model.structures import PlantModal

        pd = discretize_plant(PlantModal(omega, xi, np.ones(len(omega))), zoh_hz)
        cols = pd.mode_responses(f_hz) + 1.0  # + its share b^2 = 1 of the feedthrough
    return np.hstack([cols, np.ones((len(f_hz), 1)), s**2 / np.max(np.abs(s)) ** 2])


def lsfd(f_hz: Array, H: Array, omega: Array, xi: Array, *, weight: Array | None = None,
         zoh_hz: float | None = None, with_std: bool = True
         ) -> tuple[Array, float, float, Array, Array | None]:
    """Real modal constants with the poles fixed, and the two residual terms.

    ``zoh_hz``: the FRF is of a sampled loop whose force is held over each sample (a DAC,
    the plant twin): each mode's column is then its exact zero-order-hold response at
    that sample rate, as vabh discretizes the plant, so that the identified modal model
    discretizes back to the measured FRF (the hold's half-sample lag would otherwise bias
    the constants by up to pi f / fs: 1.4 % at 440 Hz and 100 kHz).

    Returns
    -------
    A : modal constants (1/kg), one per mode
    R_lo, R_hi : residuals (``R_hi`` multiplies ``s^2``)
    H_fit : the model at ``f_hz``
    A_std : standard error of each A from the fit's residual
    """
    w = np.ones(len(f_hz)) if weight is None else np.asarray(weight, float)
    G = _basis(f_hz, omega, xi, zoh_hz)
    J = np.vstack([(w[:, None] * G).real, (w[:, None] * G).imag])
    y = np.concatenate([(w * H).real, (w * H).imag])
    x, *_ = np.linalg.lstsq(J, y, rcond=None)
    scale = np.max(np.abs(2j * np.pi * np.asarray(f_hz))) ** 2
    m = len(omega)
    std = None
    if with_std:
        r = y - J @ x
        cov = np.linalg.pinv(J.T @ J) * float(r @ r) / max(1, len(y) - len(x))
        std = np.sqrt(np.maximum(np.diag(cov)[:m], 0.0))
    return x[:m], float(x[m]), float(x[m + 1] / scale), G @ x, std


# ----------------------------------------------------------------------------- diagram
def _poles_with_constants(f_hz: Array, H: Array, p: Array, weight: Array | None,
                          zoh_hz: float | None) -> list[Pole]:
    if not len(p):
        return []
    om, xi = np.abs(p), -p.real / np.abs(p)
    A, *_ = lsfd(f_hz, H, om, xi, weight=weight, zoh_hz=zoh_hz, with_std=False)
    return [Pole(float(o / (2 * np.pi)), float(z), float(a)) for o, z, a in zip(om, xi, A,
                                                                              strict=True)]


def _mark_stable(prev: list[Pole], cur: list[Pole]) -> None:
    for q in cur:
        if not prev:
            return
        near = min(prev, key=lambda r: abs(r.frequency_hz - q.frequency_hz))
        q.stable = (abs(near.frequency_hz - q.frequency_hz) < STABLE["frequency"] * q.frequency_hz
                    and abs(near.damping_ratio - q.damping_ratio)
                    < STABLE["damping"] * q.damping_ratio
                    and abs(near.modal_constant - q.modal_constant)
                    < STABLE["modal_constant"] * abs(q.modal_constant))


def _persistent(diagram: list[list[Pole]], i: int) -> list[Pole]:
    """The poles of order i that stay stable over PERSIST orders from i on."""
    if i + PERSIST > len(diagram):
        return []
    out = []
    for q in diagram[i]:
        f = q.frequency_hz
        if q.stable and all(any(r.stable and abs(r.frequency_hz - f) < STABLE["frequency"] * f
                                for r in diagram[j]) for j in range(i + 1, i + PERSIST)):
            out.append(q)
    return out


def _scatter(diagram: list[list[Pole]], q: Pole) -> tuple[float, float, float, int]:
    """Std of f, xi, A of the stable poles of every order matching ``q``."""
    f = q.frequency_hz
    rows = [min(d, key=lambda r: abs(r.frequency_hz - f)) for d in diagram if d]
    rows = [r for r in rows if r.stable and abs(r.frequency_hz - f) < STABLE["frequency"] * f]
    if len(rows) < 2:
        return 0.0, 0.0, 0.0, len(rows)
    a = np.array([[r.frequency_hz, r.damping_ratio, r.modal_constant] for r in rows])
    s = a.std(axis=0, ddof=1)
    return float(s[0]), float(s[1]), float(s[2]), len(rows)


#: each LSCF band spans at most this ratio of frequencies: in a wider one the low modes'
#: poles crowd near z = 1 and move with the noise (17 Hz lost in 1-1500 Hz at 1e-4 noise)
BAND_RATIO = 8.0


def sub_bands(lo: float, hi: float) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """(fit band, own band) pairs from the top down, each own band ``BAND_RATIO`` wide; the
    fit band overlaps its neighbours so that a mode at an edge is fitted whole (and taken
    from the band that owns it)."""
    out, top = [], hi
    while True:
        bottom = max(lo, top / BAND_RATIO)
        out.append(((max(lo, bottom / 1.5), min(hi, top * 1.25)), (bottom, top)))
        if bottom <= lo:
            return out
        top = bottom


@dataclass
class Band:
    fit_hz: tuple[float, float]
    own_hz: tuple[float, float]
    orders: list[int]
    diagram: list[list[Pole]]
    order: int | None
    why: str


def _band(f: Array, h: Array, w: Array | None, fit: tuple[float, float],
          own: tuple[float, float], max_order: int, zoh_hz: float | None
          ) -> tuple[Band, list[Pole]]:
    sel = (f >= fit[0]) & (f <= fit[1])
    fb, hb = f[sel], h[sel]
    wb = None if w is None else w[sel]
    top = min(max_order, 2 * (len(fb) // 8))  # four lines per coefficient at least
    if top < 2:
        return Band(fit, own, [], [], None, f"{len(fb)} lines: too few to fit"), []
    poles = lscf(fb, hb, max_order=top, weight=wb, f_ref_hz=fit[1])
    orders = sorted(poles)
    diagram = [_poles_with_constants(fb, hb, physical(poles[k], fit), wb, zoh_hz)
               for k in orders]
    for i in range(1, len(diagram)):
        _mark_stable(diagram[i - 1], diagram[i])
    mine = [[q for q in _persistent(diagram, i) if own[0] <= q.frequency_hz < own[1]
             or (own[1] == fit[1] and q.frequency_hz == own[1])]
            for i in range(len(diagram))]
    counts = [len(m) for m in mine]
    if not counts or max(counts) == 0:
        return Band(fit, own, orders, diagram, None, "no mode stable over "
                    f"{PERSIST} orders up to order {top}"), []
    i = counts.index(max(counts))
    return Band(fit, own, orders, diagram, orders[i], f"order {orders[i]}: the lowest holding "
                f"the most modes stable over {PERSIST} orders ({counts[i]})"), mine[i]


def identify(f_hz: Array, H: Array, *, band_hz: tuple[float, float] | None = None,
             max_order: int = 60, n_modes: int | None = None,
             weight: Array | None = None, zoh_hz: float | None = None) -> Identification:
    """Modes of the accelerance ``H`` at ``f_hz`` (see the module doc).

    The band is split into :func:`sub_bands`, each with its own stabilization diagram
    and order; the modes of every band then share one LSFD over the whole band.

    Parameters
    ----------
    f_hz, H : FRF lines (Hz) and accelerance (m/s²/N).
    band_hz : lines used (default: all).
    max_order : highest LSCF order of each band's stabilization diagram.
    n_modes : keep this many modes, those of the highest peaks ``A / (2 xi)`` (default: all
        the stable ones).
    weight : per-line weight, e.g. 1 / standard error of H.
    zoh_hz : sample rate of a loop whose force is held over each sample (see :func:`lsfd`).

    Raises
    ------
    IdentificationError : no physical mode, or fewer than ``n_modes``.
    """
    f_hz, H = np.asarray(f_hz, float), np.asarray(H, complex)
    lo, hi = band_hz or (float(f_hz[0]), float(f_hz[-1]))
    sel = (f_hz >= lo) & (f_hz <= hi) & np.isfinite(H)
    f, h = f_hz[sel], H[sel]
    w = None if weight is None else np.asarray(weight, float)[sel]
    if w is not None:
        w = w / np.median(w)
    if len(f) < 16:
        raise IdentificationError(f"{len(f)} lines in {lo:g}-{hi:g} Hz: too few to identify")
    bands, chosen = [], []
    for fit, own in sub_bands(lo, hi):
        b, found = _band(f, h, w, fit, own, max_order, zoh_hz)
        bands.append(b)
        chosen += found
    chosen.sort(key=lambda q: q.frequency_hz)
    if not chosen:
        raise IdentificationError(f"no mode is stable over {PERSIST} orders up to order "
                                  f"{max_order} in {lo:g}-{hi:g} Hz (noise, or raise "
                                  "max_order)")
    why = (f"per band, the lowest order holding the most modes stable over {PERSIST} "
           f"orders; stable: frequency {100 * STABLE['frequency']:g} %, damping "
           f"{100 * STABLE['damping']:g} %, modal constant "
           f"{100 * STABLE['modal_constant']:g} % between orders n-2 and n")
    if n_modes is not None:
        if len(chosen) < n_modes:
            raise IdentificationError(f"n_modes {n_modes}: {len(chosen)} stable modes up to "
                                      f"order {max_order}")
        chosen = sorted(sorted(chosen, key=lambda q: -q.modal_constant / q.damping_ratio)
                        [:n_modes], key=lambda q: q.frequency_hz)
        why += f"; the {n_modes} of highest peak A / (2 xi) kept (n_modes)"
    om = np.array([2 * np.pi * q.frequency_hz for q in chosen])
    xi = np.array([q.damping_ratio for q in chosen])
    A, r_lo, r_hi, H_fit, A_std = lsfd(f, h, om, xi, weight=w, zoh_hz=zoh_hz)
    assert A_std is not None
    modes: list[Mode] = []
    for q, a, sa in zip(chosen, A, A_std, strict=True):
        b = next(b for b in bands if b.own_hz[0] <= q.frequency_hz <= b.own_hz[1])
        sf, sx, sA, n_st = _scatter(b.diagram, q)
        modes.append(Mode(q.frequency_hz, q.damping_ratio, float(a), sf, sx,
                          float(np.hypot(sA, sa)), n_st))
    return Identification(modes, bands, why, r_lo, r_hi, f, h, H_fit, (lo, hi))
