"""Indicators of Section 3.3 for no ABH, full ABH and VABH (assembled Models).

* FRF by modal superposition: the undamped modes up to ``f_basis_hz``, the
  damping projected on them (it couples them: per-structure damping is not
  proportional for the assembly), complex modes of that projection, plus the
  static residual of the modes left out. :func:`frf_direct` solves
  ``(K - ω² M + jω C) x = f`` exactly (sparse LU and a Woodbury update for the
  low-rank C) to check it.
* natural frequencies and damping ratios from the same damped eigenproblem;
* ``f_cut`` (paper eq. 5), energy ratio Γ (eq. 11), reflection coefficient
  |R| by the wave decomposition of Denis et al. (2015).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from .modes import normal_modes
from .structures import Model

Array = np.ndarray


def f_cut(h0: float, L_abh: float, E: float, rho: float) -> float:
    """Cut-on frequency of the ABH, paper eq. (5) (Aklouche et al. 2016)."""
    return h0 / (2 * np.pi * L_abh**2) * np.sqrt(40 * E / (12 * rho))


@dataclass(frozen=True)
class ModalSolution:
    """Complex modes of a Model projected on its undamped modes up to ``f_basis_hz``."""

    model: Model
    Phi: Array
    omega: Array
    lam: Array
    V: Array
    Vinv: Array

    @property
    def r(self) -> int:
        return len(self.omega)

    def damped(self, f_max_hz: float = np.inf) -> tuple[Array, Array]:
        """Natural frequencies (Hz) and damping ratios of the underdamped modes."""
        lam = self.lam[self.lam.imag > 0]
        w = np.abs(lam)
        order = np.argsort(w)
        lam, w = lam[order], w[order]
        keep = w <= 2 * np.pi * f_max_hz
        return w[keep] / (2 * np.pi), (-lam.real / w)[keep]

    def response(self, in_dof: int, out_dofs: Array, f_hz: Array, *,
                 residual: bool = True) -> Array:
        """Receptance x_out / f_in, shape (n_f, n_out)."""
        out_dofs = np.atleast_1d(out_dofs)
        r = self.r
        b = np.concatenate([np.zeros(r), self.Phi[in_dof]])
        g = self.Vinv @ b
        s = 2j * np.pi * np.asarray(f_hz, float)[:, None]
        modal = (g / (s - self.lam))  # (n_f, 2r)
        X = modal @ (self.Phi[out_dofs] @ self.V[:r]).T
        if residual:
            e = np.zeros(self.model.n)
            e[in_dof] = 1.0
            static = spla.spsolve(self.model.K.tocsc(), e)
            static -= self.Phi @ (self.Phi[in_dof] / self.omega**2)
            X = X + static[out_dofs][None, :]
        return X


def modal_solution(model: Model, *, f_basis_hz: float) -> ModalSolution:
    """Project ``model`` on its undamped modes up to ``f_basis_hz`` and solve the
    damped eigenproblem of the projection (state form, 2 r)."""
    omega, Phi = normal_modes(model.M, model.K, f_max_hz=f_basis_hz)
    r = len(omega)
    W = Phi.T @ model.U
    Cm = (W * model.d) @ W.T
    A = np.block([[np.zeros((r, r)), np.eye(r)], [-np.diag(omega**2), -Cm]])
    lam, V = np.linalg.eig(A)
    return ModalSolution(model, Phi, omega, lam, V, np.linalg.inv(V))


def frf_direct(model: Model, in_dof: int, out_dofs: Array, f_hz: Array) -> Array:
    """Exact receptance by ``(K - ω² M + jω U D U^T) x = e_in`` (Woodbury on the low rank)."""
    out_dofs = np.atleast_1d(out_dofs)
    K, M = model.K.tocsc().astype(complex), model.M.tocsc().astype(complex)
    Uc = model.U.astype(complex)
    e = np.zeros(model.n, complex)
    e[in_dof] = 1.0
    out = np.empty((len(f_hz), len(out_dofs)), complex)
    for i, f in enumerate(np.asarray(f_hz, float)):
        w = 2 * np.pi * f
        lu = spla.splu((K - w**2 * M).tocsc())
        Ze, ZU = lu.solve(e), lu.solve(Uc)
        keep = model.d > 0
        if keep.any():
            Uk, ZUk = Uc[:, keep], ZU[:, keep]
            S = np.diag(1.0 / (1j * w * model.d[keep])) + Uk.T @ ZUk
            x = Ze - ZUk @ np.linalg.solve(S, Uk.T @ Ze)
        else:
            x = Ze
        out[i] = x[out_dofs]
    return out


def energy_ratio(model: Model, sol: ModalSolution, in_dof: int, f_hz: Array, *,
                 x_split: float | None = None) -> Array:
    """Γ(f) in dB, paper eq. (11): mean quadratic velocity of the wedge (region 1,
    or ``x > x_split``) over that of the beam."""
    V = sol.response(in_dof, model.v_dofs, f_hz)  # velocity ∝ jω x: the ratio drops jω
    wedge = (model.x_v > x_split) if x_split is not None else (model.region == 1)
    beam = ~wedge
    num = np.mean(np.abs(V[:, wedge]) ** 2, axis=1)
    den = np.mean(np.abs(V[:, beam]) ** 2, axis=1)
    return 10 * np.log10(np.sqrt(num / den))


def reflection_coefficient(
    model: Model, sol: ModalSolution, f_hz: Array, *, EI: float, rhoA: float,
    x_exc: float, x_meas: tuple[float, float], n_points: int = 24,
) -> Array:
    """|R| of the termination beyond ``x_meas`` (Denis et al. 2015).

    The transverse field between the excitation and the termination is fitted,
    per frequency and by least squares on ``n_points`` nodes, with the four
    waves of the uniform beam ``A e^{-ikx} + B e^{ikx} + C e^{-kx} + D e^{k x}``
    (``k⁴ = ω² ρA / EI``); ``|R| = |B / A|``.
    """
    xv = model.x_v
    i_exc = int(model.v_dofs[np.argmin(np.abs(xv - x_exc))])
    sel = np.flatnonzero((xv >= x_meas[0]) & (xv <= x_meas[1]))
    sel = sel[np.linspace(0, len(sel) - 1, min(n_points, len(sel))).astype(int)]
    x = xv[sel] - x_meas[0]
    W = sol.response(i_exc, model.v_dofs[sel], f_hz)
    R = np.empty(len(f_hz))
    span = x_meas[1] - x_meas[0]
    for i, f in enumerate(np.asarray(f_hz, float)):
        k = (((2 * np.pi * f) ** 2) * rhoA / EI) ** 0.25
        basis = np.column_stack([np.exp(-1j * k * x), np.exp(1j * k * x),
                                 np.exp(-k * x), np.exp(k * (x - span))])
        coef, *_ = np.linalg.lstsq(basis, W[i], rcond=None)
        R[i] = abs(coef[1] / coef[0])
    return R
