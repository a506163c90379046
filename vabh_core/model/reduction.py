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

from ..errors import DesignError
from .fem import DOFS_PER_NODE, FrameModel, U, V
from .modes import normal_modes

Array = np.ndarray


@dataclass(frozen=True)
class CraigBampton:
    """Reduced wedge: total mass, fixed-interface modes and their participation."""

    mass: float
    omega: Array
    L: Array
    xi: Array
    psi_residual: float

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
    # The constraint mode of v_B is the rigid translation (v = 1, φ = 0). Set it
    # exactly: solving K_II psi = -K_IB loses ~1e-8 to the wedge's 1e18 stiffness
    # contrast between base and tip.
    psi = (I % DOFS_PER_NODE == V).astype(float)
    omega, Phi = normal_modes(M_II, K_II, f_max_hz=np.inf, n_max=n_cb)
    if len(omega) < n_cb:
        raise DesignError(f"only {len(omega)} fixed-interface modes found, {n_cb} asked")
    mass = float(M[B, B] + 2 * M_IB @ psi + psi @ (M_II @ psi))
    L = Phi.T @ (M_IB + M_II @ psi)
    # Residual elastic force of the rigid translation (round-off): recorded for tests.
    resid = np.linalg.norm(K_II @ psi + K_IB) / np.linalg.norm(K_IB)
    return CraigBampton(mass, omega, L, np.full(n_cb, float(xi)), float(resid))
