"""Undamped normal modes of a sparse (K, M) pencil.

Small pencils are solved densely; large ones with ARPACK in shift-invert mode
about a slightly negative shift, which factors K + |σ| M even when K is
singular (free-free structures with rigid-body modes). ARPACK starts from a
fixed vector so that every process computes the same modes, bit for bit.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

Array = np.ndarray
DENSE_LIMIT = 1000  # dense LAPACK below: exact to round-off and fast enough


def normal_modes(
    M: sp.spmatrix | Array, K: sp.spmatrix | Array, *, f_max_hz: float, n_max: int | None = None
) -> tuple[Array, Array]:
    """Mass-normalized modes with natural frequency up to ``f_max_hz``.

    Parameters
    ----------
    M, K : sparse or dense (n, n)
        Symmetric mass (positive definite) and stiffness (positive semi-definite).
    f_max_hz : float
        Highest natural frequency kept (Hz).
    n_max : int, optional
        Keep at most this many modes.

    Returns
    -------
    omega : array (r,)
        Natural angular frequencies (rad/s), ascending; rigid-body modes give 0.
    Phi : array (n, r)
        Modes with ``Phi.T @ M @ Phi = I``.
    """
    n = M.shape[0]
    w2_max = (2 * np.pi * f_max_hz) ** 2
    if n <= DENSE_LIMIT:
        Md = sp.csc_matrix(M).toarray()
        Kd = sp.csc_matrix(K).toarray()
        lam, Phi = sla.eigh(Kd, Md)
    else:
        lam, Phi = _sparse_modes(sp.csc_matrix(M), sp.csc_matrix(K), w2_max, n_max)
    keep = lam <= w2_max
    lam, Phi = lam[keep], Phi[:, keep]
    if n_max is not None:
        lam, Phi = lam[:n_max], Phi[:, :n_max]
    return np.sqrt(np.clip(lam, 0.0, None)), Phi


def _sparse_modes(M: sp.csc_matrix, K: sp.csc_matrix, w2_max: float,
                  n_max: int | None) -> tuple[Array, Array]:
    n = M.shape[0]
    sigma = -((2 * np.pi * 0.1) ** 2)
    k = min(32 if n_max is None else n_max + 2, n - 2)
    lu = spla.splu((K - sigma * M).tocsc())
    op = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    while True:
        # fixed start vector: ARPACK's random one makes runs (and processes) differ
        lam, Phi = spla.eigsh(K, k=k, M=M, sigma=sigma, OPinv=op, which="LM",
                              v0=np.ones(n) / np.sqrt(n), tol=1e-14)
        order = np.argsort(lam)
        lam, Phi = lam[order], Phi[:, order]
        enough = lam[-1] > w2_max or (n_max is not None and k >= n_max)
        if enough or k >= n - 2:
            break
        k = min(2 * k, n - 2)
    # ARPACK's vectors are M-orthonormal up to its tolerance; renormalize exactly.
    Phi = Phi / np.sqrt(np.einsum("ij,ij->j", Phi, M @ Phi))
    return lam, Phi
