"""Craig-Bampton reduction of the wedge for the SISO VABH (paper Section 4.4).

The VABH measures v̈_B and applies the vertical force only, so the wedge's
u_B and φ_B are held at zero and v_B is the single master DOF. Its axial DOFs
are left out: the symmetric straight wedge does not couple them to v.

With v_B the only master and the rest of the wedge free, the constraint mode
``Psi = -K_II^{-1} K_IB`` is the rigid translation, so the reduced stiffness
has no boundary term and the reduced model is the classic base-driven modal
form (fixed-interface modes ``omega_k`` with participations ``L_k``)::

    Q(s) = f / v̈_B = m - sum_k L_k^2 s^2 / (s^2 + 2 xi omega_k s + omega_k^2),

``m`` the wedge mass (rigid at DC, Q(0) = m). The damping ratio ``xi_ABH`` is
put on every fixed-interface mode (documented choice: the virtual wedge has no
damping layer, Section 4.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import DesignError
from .fem import DOFS_PER_NODE, U, V, FrameModel
from .modes import normal_modes

Array = np.ndarray


@dataclass(frozen=True)
class CraigBampton:
    """Reduced wedge: total mass, fixed-interface modes and their participation."""

    mass: float
    omega: Array
    L: Array
    xi: Array
    psi_rigidity: float

    @property
    def n_cb(self) -> int:
        return len(self.omega)

    def dynamic_mass(self, s: Array) -> Array:
        """Q(s) = force / boundary acceleration (continuous, no low-pass)."""
        s = np.asarray(s, dtype=complex)[..., None]
        w, z = self.omega, self.xi
        return self.mass - np.sum(self.L**2 * s**2 / (s**2 + 2 * z * w * s + w**2), axis=-1)


def siso_partition(fm: FrameModel) -> tuple[Array, int]:
    """Internal DOFs (bending, all nodes but the base) and the master v_B of a wedge frame."""
    kinds = np.arange(fm.n_dofs) % DOFS_PER_NODE
    nodes = np.arange(fm.n_dofs) // DOFS_PER_NODE
    internal = np.flatnonzero((kinds != U) & (nodes > 0))
    return internal, V


def craig_bampton(fm: FrameModel, *, n_cb: int, xi: float) -> CraigBampton:
    """Reduce the wedge frame to its base translation and ``n_cb`` fixed-interface modes.

    Parameters
    ----------
    fm : FrameModel
        Free-free wedge whose node 0 is the boundary with the beam.
    n_cb : int
        Number of fixed-interface modes kept (N_CB).
    xi : float
        Modal damping ratio of every kept mode (xi_ABH).

    Returns
    -------
    CraigBampton
    """
    I, B = siso_partition(fm)
    n_int = len(I)
    if n_cb > n_int:
        raise DesignError(f"n_cb = {n_cb} exceeds the wedge's {n_int} internal DOFs")
    M, K = fm.M.tocsr(), fm.K.tocsr()
    M_II, K_II = M[np.ix_(I, I)].tocsc(), K[np.ix_(I, I)].tocsc()
    M_IB = M[I, B].toarray().ravel()
    K_IB = K[I, B].toarray().ravel()
    psi = -spla.spsolve(K_II, K_IB)
    omega, Phi = normal_modes(M_II, K_II, f_max_hz=np.inf, n_max=n_cb)
    if len(omega) < n_cb:
        raise DesignError(f"only {len(omega)} fixed-interface modes found, {n_cb} asked")
    mass = float(M[B, B] + 2 * M_IB @ psi + psi @ (M_II @ psi))
    L = Phi.T @ (M_IB + M_II @ psi)
    # Residual boundary stiffness of the constraint mode: zero for a rigid translation.
    k_bb = float(K[B, B] + K_IB @ psi)
    return CraigBampton(mass, omega, L, np.full(n_cb, float(xi)), k_bb / max(K[B, B], 1e-300))


def fixed_interface_matrices(fm: FrameModel) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """M_II and K_II of the SISO partition (for tests and studies)."""
    I, _ = siso_partition(fm)
    return fm.M[np.ix_(I, I)].tocsc(), fm.K[np.ix_(I, I)].tocsc()
