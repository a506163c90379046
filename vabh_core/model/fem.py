"""Euler-Bernoulli frame elements (u, v, φ per node) and their assembly.

Consistent mass and stiffness of a straight element whose section varies along
its axis. The section's rigidities are integrated with Gauss-Legendre
quadrature of ``n_gauss`` points on each element: for the paper's power-law
wedge with an integer exponent m the integrands are polynomials of degree
3m + 2 at most, so ``n_gauss >= (3m + 3) / 2`` integrates them exactly (no
piecewise-constant thickness). Rotary inertia and shear are neglected, as the
Euler-Bernoulli assumptions of the paper (Section 3.1) require.

The damping layers on both faces (paper Table 1) are kept as a separate
stiffness ``K_layer`` so that the damping construction can weigh each mode by
the strain energy it stores in the layer (see :mod:`vabh_core.model.damping`).

DOF numbering: node ``i`` owns global DOFs ``3 i + (0, 1, 2)`` = (u, v, φ).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

DOFS_PER_NODE = 3
U, V, PHI = 0, 1, 2

Array = np.ndarray


@dataclass(frozen=True)
class Layer:
    """Two identical damping layers of thickness ``h_d`` bonded on both faces."""

    h_d: float
    E_d: float
    rho_d: float


@dataclass(frozen=True)
class Section:
    """Rectangular section of width ``b`` whose thickness ``h(x)`` may vary.

    Parameters
    ----------
    E, rho : float
        Young's modulus (Pa) and density (kg/m³) of the beam material.
    b : float
        Width (m).
    thickness : callable
        ``h(x)`` in m for global abscissae ``x`` (vectorized).
    layer : Layer, optional
        Damping layers on both faces, uniform thickness.
    """

    E: float
    rho: float
    b: float
    thickness: Callable[[Array], Array]
    layer: Layer | None = None

    def rigidities(self, x: Array) -> tuple[Array, Array, Array, Array, Array]:
        """Return (EA, EI, ρA) of the beam and (EA, EI) of the layers at ``x``.

        The layers' bending rigidity uses the parallel-axis theorem about the
        mid-plane, which stays the neutral axis because the layers are symmetric.
        """
        h = self.thickness(x)
        EA = self.E * self.b * h
        EI = self.E * self.b * h**3 / 12.0
        rhoA = self.rho * self.b * h
        if self.layer is None:
            zero = np.zeros_like(h)
            return EA, EI, rhoA, zero, zero
        ly = self.layer
        EA_d = 2.0 * ly.E_d * self.b * ly.h_d * np.ones_like(h)
        EI_d = 2.0 * ly.E_d * self.b * (ly.h_d**3 / 12.0 + ly.h_d * (h / 2 + ly.h_d / 2) ** 2)
        rhoA = rhoA + 2.0 * ly.rho_d * self.b * ly.h_d
        return EA, EI, rhoA, EA_d, EI_d


def uniform_thickness(h0: float) -> Callable[[Array], Array]:
    """Constant thickness ``h0``."""
    return lambda x: np.full_like(np.asarray(x, dtype=float), h0)


def abh_thickness(h0: float, L: float, L_abh: float, m: float) -> Callable[[Array], Array]:
    """Power-law wedge h(x) = h0 ((L + L_ABH - x) / L_ABH)^m (paper eq. 1)."""
    return lambda x: h0 * ((L + L_abh - np.asarray(x, dtype=float)) / L_abh) ** m


def _shape_functions(xi: Array, le: Array) -> tuple[Array, Array, Array, Array]:
    """Axial N, dN/dx and Hermite H, d²H/dx² at ξ ∈ [0, 1] for elements of length ``le``.

    Returned arrays have shape (n_el, n_gauss, 6) over element DOFs (u1, v1, φ1, u2, v2, φ2).
    """
    n_el, n_g = le.shape[0], xi.shape[0]
    z = np.zeros((n_el, n_g))
    X = np.broadcast_to(xi, (n_el, n_g))
    Le = le[:, None] * np.ones((1, n_g))
    N = np.stack([1 - X, z, z, X, z, z], axis=-1)
    dN = np.stack([-1 / Le, z, z, 1 / Le, z, z], axis=-1)
    H = np.stack(
        [z, 1 - 3 * X**2 + 2 * X**3, Le * (X - 2 * X**2 + X**3),
         z, 3 * X**2 - 2 * X**3, Le * (-(X**2) + X**3)], axis=-1)
    d2H = np.stack(
        [z, (-6 + 12 * X) / Le**2, (-4 + 6 * X) / Le,
         z, (6 - 12 * X) / Le**2, (-2 + 6 * X) / Le], axis=-1)
    return N, dN, H, d2H


def element_matrices(
    x_nodes: Array, section: Section, *, n_gauss: int = 6
) -> tuple[Array, Array, Array]:
    """Consistent element matrices of a chain of frame elements.

    Parameters
    ----------
    x_nodes : array of shape (n_el + 1,)
        Increasing node abscissae (m).
    section : Section
        Section properties along the axis.
    n_gauss : int
        Gauss-Legendre points per element.

    Returns
    -------
    Me, Ke, Ke_layer : arrays of shape (n_el, 6, 6)
        Mass (beam + layers), stiffness (beam + layers) and the layers' part of it.
    """
    x_nodes = np.asarray(x_nodes, dtype=float)
    le = np.diff(x_nodes)
    g, w = np.polynomial.legendre.leggauss(n_gauss)
    xi, w = (g + 1) / 2, w / 2
    x = x_nodes[:-1, None] + le[:, None] * xi[None, :]
    EA, EI, rhoA, EA_d, EI_d = section.rigidities(x)
    N, dN, H, d2H = _shape_functions(xi, le)
    jac = le[:, None] * w[None, :]

    def integrate(f: Array, A: Array) -> Array:
        return np.einsum("eg,egi,egj->eij", f * jac, A, A)

    Me = integrate(rhoA, N) + integrate(rhoA, H)
    Ke_layer = integrate(EA_d, dN) + integrate(EI_d, d2H)
    Ke = integrate(EA, dN) + integrate(EI, d2H) + Ke_layer
    return Me, Ke, Ke_layer


def assemble(element_mats: Array, n_nodes: int) -> sp.csr_matrix:
    """Assemble (n_el, 6, 6) element matrices of a chain into a sparse global matrix."""
    n_el = element_mats.shape[0]
    dofs = (np.arange(n_el)[:, None] * DOFS_PER_NODE + np.arange(2 * DOFS_PER_NODE)[None, :])
    rows = np.repeat(dofs[:, :, None], 6, axis=2)
    cols = np.repeat(dofs[:, None, :], 6, axis=1)
    n = n_nodes * DOFS_PER_NODE
    A = sp.coo_matrix((element_mats.ravel(), (rows.ravel(), cols.ravel())), shape=(n, n))
    return A.tocsr()


@dataclass(frozen=True)
class FrameModel:
    """Assembled, unconstrained frame: sparse M, K, K_layer over 3 DOFs per node."""

    x_nodes: Array
    M: sp.csr_matrix
    K: sp.csr_matrix
    K_layer: sp.csr_matrix

    @property
    def n_dofs(self) -> int:
        return self.M.shape[0]

    def rigid_modes(self) -> Array:
        """The free frame's rigid motions: u translation, v translation, rotation about node 0.

        Columns of shape (n_dofs, 3), exact (``K R = 0`` up to the rounding of ``K``).
        """
        x = self.x_nodes - self.x_nodes[0]
        R = np.zeros((self.n_dofs, 3))
        R[U::DOFS_PER_NODE, 0] = 1.0
        R[V::DOFS_PER_NODE, 1] = 1.0
        R[V::DOFS_PER_NODE, 2] = x
        R[PHI::DOFS_PER_NODE, 2] = 1.0
        return R


def frame(x_nodes: Array, section: Section, *, n_gauss: int = 6) -> FrameModel:
    """Assemble a chain of frame elements on ``x_nodes`` with the given section.

    Examples
    --------
    >>> import numpy as np
    >>> s = Section(E=210e9, rho=7800.0, b=0.02, thickness=uniform_thickness(0.006))
    >>> f = frame(np.linspace(0.0, 1.0, 11), s)
    >>> f.M.shape
    (33, 33)
    """
    Me, Ke, Kd = element_matrices(x_nodes, section, n_gauss=n_gauss)
    n = len(x_nodes)
    return FrameModel(np.asarray(x_nodes, float), assemble(Me, n), assemble(Ke, n), assemble(Kd, n))
