"""Per-structure modal damping (paper Section 3.1: "the damping matrix of each
structure is built such that the considered resonance frequencies have all the
same modal damping ratio").

Construction (documented choice). For each structure separately, take its
undamped modes ``Phi`` (mass-normalized) up to ``f_max_hz`` — the *considered*
modes — and set

    C = M Phi diag(2 xi_i omega_i) Phi^T M,

so that ``Phi^T C Phi = diag(2 xi_i omega_i)`` and the modes above ``f_max_hz``
stay undamped and uncoupled from the considered ones. Where a damping layer is
present, ``xi_i`` is the modal-strain-energy mix of the structure's and the
layer's ratios,

    xi_i = (xi phi_i^T K_s phi_i + xi_d phi_i^T K_d phi_i) / (phi_i^T K phi_i),

so a mode that strains the layer much (the thin part of the wedge) is damped
near ``xi_d``, the mechanism behind the ABH effect. Rigid-body modes get none.
``C`` is kept as its low-rank factor ``U diag(d) U^T`` (``U = M Phi``): it is
symmetric positive semi-definite by construction, the mechanical system stays
passive, and FRFs and feedback formulations never need the dense matrix.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import ParamsError
from .modes import normal_modes

Array = np.ndarray


@dataclass(frozen=True)
class ModalDamping:
    """Damping matrix ``C = U diag(d) U^T`` with the modes it was built from."""

    U: Array
    d: Array
    omega: Array
    xi: Array

    def matrix(self) -> Array:
        """The dense damping matrix."""
        return (self.U * self.d) @ self.U.T

    def restricted(self, rows: Array) -> ModalDamping:
        """The same damping seen on a subset of DOFs (the others held at zero)."""
        return ModalDamping(self.U[rows], self.d, self.omega, self.xi)


def _per_mode(xi: float | Sequence[float], n: int, xi_rest: float | None) -> Array:
    if isinstance(xi, int | float):
        return np.full(n, float(xi))
    xs = np.asarray(xi, dtype=float)
    if len(xs) >= n:
        return xs[:n]
    if xi_rest is None:
        raise ValueError(f"{len(xs)} modal damping ratios given for {n} modes and no xi_rest")
    return np.concatenate([xs, np.full(n - len(xs), xi_rest)])


def modal_damping(
    M: sp.spmatrix,
    K: sp.spmatrix,
    *,
    xi: float | Sequence[float],
    f_max_hz: float,
    K_layer: sp.spmatrix | None = None,
    xi_layer: float = 0.0,
    xi_rest: float | None = None,
    rigid_tol_hz: float = 1e-3,
    rigid: Array | None = None,
) -> ModalDamping:
    """Build the modal damping of one structure.

    Parameters
    ----------
    M, K : sparse (n, n)
        Mass and total stiffness of the structure with its own boundary conditions.
    xi : float or sequence
        Modal damping ratio of the structure's material, or one ratio per mode in
        ascending frequency (then ``xi_rest`` for the modes beyond the list).
    f_max_hz : float
        Highest natural frequency that is damped (the considered modes).
    K_layer, xi_layer : sparse, float
        Stiffness part of a damping layer and its damping ratio (strain-energy mix).
    rigid : array (n, r), optional
        The rigid-body modes of a free structure (undamped, at frequency 0).

    Returns
    -------
    ModalDamping

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> M = sp.identity(2, format="csr"); K = sp.diags([1.0, 4.0]).tocsr()
    >>> D = modal_damping(M, K, xi=0.1, f_max_hz=10.0)
    >>> np.allclose(D.matrix(), np.diag([0.2, 0.4]))
    True
    """
    omega, Phi = normal_modes(M, K, f_max_hz=f_max_hz, rigid=rigid)
    ratios = _per_mode(xi, len(omega), xi_rest)
    if K_layer is not None and K_layer.nnz:
        e_layer = np.einsum("ij,ij->j", Phi, K_layer @ Phi)
        e_total = np.einsum("ij,ij->j", Phi, K @ Phi)
        frac = np.divide(e_layer, e_total, out=np.zeros_like(e_total), where=e_total > 0)
        ratios = (1 - frac) * ratios + frac * xi_layer
    ratios = np.where(omega < 2 * np.pi * rigid_tol_hz, 0.0, ratios)
    return ModalDamping(U=M @ Phi, d=2 * ratios * omega, omega=omega, xi=ratios)


@dataclass(frozen=True)
class DampingMatch:
    """Which identified mode gave each model mode its damping ratio.

    ``identified[k]`` is the index of the identified mode matched to model mode
    ``k`` (-1: none, the default ratio), ``xi`` the ratios in use.
    """

    f_model_hz: Array
    xi: Array
    identified: Array
    f_identified_hz: Array

    def rows(self, f_max_hz: float | None = None) -> list[dict]:
        """(FE frequency, identified frequency, ξ used, source) per model mode."""
        out = []
        for k, (f, z, i) in enumerate(zip(self.f_model_hz, self.xi, self.identified,
                                          strict=True)):
            if f_max_hz is not None and f > f_max_hz and i < 0:
                continue
            out.append({"mode": k + 1, "fe_frequency_hz": float(f),
                        "identified_frequency_hz": float(self.f_identified_hz[i]) if i >= 0
                        else None, "damping_ratio": float(z),
                        "source": f"identified mode at {self.f_identified_hz[i]:g} Hz" if i >= 0
                        else "default (plant.modal_damping_rest)"})
        return out


def match_identified(f_model_hz: Array, f_identified_hz: Sequence[float],
                     xi_identified: Sequence[float], *, rel_tol: float,
                     xi_rest: float) -> DampingMatch:
    """Give each model mode the damping of the identified mode nearest in frequency.

    Every identified mode must find a model mode within ``rel_tol`` of its
    frequency, and no two identified modes may claim the same model mode: a
    damping ratio that lands nowhere, or twice, is a wrong identification or a
    wrong model, and is refused. Model modes left unmatched get ``xi_rest``.

    Raises
    ------
    ParamsError
        Naming the identified frequency that matches no mode, or the pair that
        match the same one.

    Examples
    --------
    >>> m = match_identified(np.array([10.0, 31.0, 80.0]), [30.0], [0.05], rel_tol=0.1,
    ...                      xi_rest=0.02)
    >>> m.xi.tolist(), m.identified.tolist()
    ([0.02, 0.05, 0.02], [-1, 0, -1])
    """
    f = np.asarray(f_model_hz, float)
    xi = np.full(len(f), float(xi_rest))
    owner = np.full(len(f), -1)
    for i, (fi, zi) in enumerate(zip(f_identified_hz, xi_identified, strict=True)):
        k = int(np.argmin(np.abs(f - fi))) if len(f) else -1
        if k < 0 or abs(f[k] - fi) > rel_tol * fi:
            near = f"nearest FE mode {f[k]:.4g} Hz" if k >= 0 else "no FE mode"
            raise ParamsError(f"plant.identified_frequencies_hz: no FE bending mode within "
                              f"{100 * rel_tol:g} % of the identified {fi:g} Hz ({near})")
        if owner[k] >= 0:
            raise ParamsError(f"plant.identified_frequencies_hz: {f_identified_hz[owner[k]]:g} "
                              f"Hz and {fi:g} Hz both match the FE mode at {f[k]:.4g} Hz")
        owner[k], xi[k] = i, zi
    return DampingMatch(f, xi, owner, np.asarray(f_identified_hz, float))
