"""Undamped normal modes of a sparse (K, M) pencil, accurate in the low modes.

Why not ``scipy.linalg.eigh(K, M)``: a fine beam mesh has eigenvalues spanning
twelve decades (1e3 to 1e15 rad²/s² at 400 elements), and a dense solver's
error is ``eps * lambda_max`` whatever the eigenvalue, so the lowest modes
came out with a relative error near 1e-5 that changed with the BLAS kernel
(OpenBLAS picks one per CPU). Shifting the pencil (``K + |sigma| M``, the
usual trick for singular ``K``) is no cure either: adding ``M`` rounds away
the exact cancellations of the assembled ``K`` (row sums of the rigid motions)
and costs about 1e-6.

What is done instead: the modes are those of the *flexibility* ``F``, the
inverse of the unshifted ``K``, whose largest eigenvalues ``1 / lambda`` are
the low modes and are found to a relative accuracy of the order of ``eps``
times ``lambda / lambda_1``. ``F`` is applied through a sparse LU of ``K``
without pivoting (``K`` is symmetric positive definite, so none is needed, and
the elimination keeps the element-by-element structure of the rounding). A
free structure (singular ``K``) passes its rigid-body modes ``R``; then
``F = P^T G P`` (Géradin & Rixen, *Mechanical Vibrations*, §2.3, inertia
relief): ``G`` is the inverse of ``K`` held at a statically determinate set of
DOFs and ``P = I - M R R^T`` removes the rigid part of a load, so ``F M``
has the flexible modes' ``1 / lambda`` and zero on ``R``; the rigid modes are
returned exactly, with frequency 0.

Small pencils (``n <= DENSE_LIMIT``) take the dense symmetric problem
``M F M phi = nu M phi``; large ones ARPACK in mode 3 with ``F`` as its
operator and a fixed start vector, so every process computes the same modes.
Measured on the paper's 400-element cantilever: the four lowest frequencies
agree with beam theory to the mesh's own error, and between OpenBLAS kernels
(default, Haswell, Prescott, Sandybridge) to 1e-11 (``bench/modes.py``).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

Array = np.ndarray
DENSE_LIMIT = 1000  # dense LAPACK on the flexibility below: fast enough and as accurate


class Flexibility:
    """``F = P^T G P``: the inverse of ``K`` on the loads that ``R`` leaves in equilibrium.

    Parameters
    ----------
    M, K : sparse (n, n)
        Mass (positive definite) and stiffness (positive semi-definite).
    R : array (n, r)
        Rigid-body modes (``K R = 0``), M-orthonormal; ``r = 0`` for a supported structure.
    """

    def __init__(self, M: sp.csc_matrix, K: sp.csc_matrix, R: Array) -> None:
        n = M.shape[0]
        self.R, self.MR = R, M @ R
        held = _determinate_dofs(R)
        self.free = np.setdiff1d(np.arange(n), held)
        Kf = K[np.ix_(self.free, self.free)].tocsc()
        try:
            self.lu = spla.splu(Kf, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                options={"SymmetricMode": True})
        except RuntimeError as exc:
            raise ValueError("the stiffness matrix is singular: pass the structure's "
                             "rigid-body modes (rigid=...)") from exc
        self.n = n

    def apply(self, x: Array) -> Array:
        """``F x`` for a vector or the columns of a matrix."""
        y = x - self.MR @ (self.R.T @ x) if self.R.shape[1] else x
        z = np.zeros(x.shape)
        z[self.free] = self.lu.solve(np.ascontiguousarray(y[self.free]))
        return z - self.R @ (self.MR.T @ z) if self.R.shape[1] else z


def _determinate_dofs(R: Array) -> Array:
    """The first DOFs, in order, that fix every rigid motion (``R[dofs]`` invertible)."""
    chosen: list[int] = []
    for i in range(R.shape[0]):
        if len(chosen) == R.shape[1]:
            break
        if np.linalg.matrix_rank(R[chosen + [i]]) > len(chosen):
            chosen.append(i)
    return np.array(chosen, dtype=int)


def _m_orthonormal(M: sp.csc_matrix, R: Array) -> Array:
    if R.shape[1] == 0:
        return R
    L = np.linalg.cholesky(R.T @ (M @ R))
    return sla.solve_triangular(L, R.T, lower=True).T


def normal_modes(
    M: sp.spmatrix | Array, K: sp.spmatrix | Array, *, f_max_hz: float, n_max: int | None = None,
    rigid: Array | None = None,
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
    rigid : array (n, r), optional
        A basis of the rigid-body modes (``K R = 0``) when ``K`` is singular.

    Returns
    -------
    omega : array (m,)
        Natural angular frequencies (rad/s), ascending; the rigid-body modes first, at 0.
    Phi : array (n, m)
        Modes with ``Phi.T @ M @ Phi = I``.

    Examples
    --------
    >>> import numpy as np
    >>> w, Phi = normal_modes(np.eye(2), np.diag([4.0, 1.0]), f_max_hz=1.0)
    >>> w.tolist()
    [1.0, 2.0]
    """
    Ms, Ks = sp.csc_matrix(M), sp.csc_matrix(K)
    n = Ms.shape[0]
    R = _m_orthonormal(Ms, np.zeros((n, 0)) if rigid is None else np.asarray(rigid, float))
    w2_max = (2 * np.pi * f_max_hz) ** 2
    F = Flexibility(Ms, Ks, R)
    n_flex = n - R.shape[1]
    if n_max is not None and n_max <= R.shape[1]:
        return np.zeros(n_max), R[:, :n_max]
    want = None if n_max is None else n_max - R.shape[1]
    if n <= DENSE_LIMIT:
        nu, Phi = _dense(Ms, F, n_flex, w2_max)
    else:
        nu, Phi = _arpack(Ms, Ks, F, w2_max, want, n_flex)
    keep = nu * w2_max >= 1.0  # lambda = 1 / nu <= w2_max
    lam, Phi = 1.0 / nu[keep], Phi[:, keep]
    if want is not None:
        lam, Phi = lam[:want], Phi[:, :want]
    Phi = Phi / np.sqrt(np.einsum("ij,ij->j", Phi, Ms @ Phi))
    omega = np.concatenate([np.zeros(R.shape[1]), np.sqrt(lam)])
    return omega, np.hstack([R, Phi])


def _dense(M: sp.csc_matrix, F: Flexibility, n_flex: int,
           w2_max: float) -> tuple[Array, Array]:
    """``M F M phi = nu M phi`` for ``nu >= 1 / w2_max`` (at most ``n_flex``), descending."""
    Md = M.toarray()
    A = Md @ F.apply(Md)
    A = (A + A.T) / 2  # symmetric to round-off; eigh reads one triangle
    nu, Phi = sla.eigh(A, Md, subset_by_value=(0.5 / w2_max, np.inf))
    order = np.argsort(nu)[::-1][:n_flex]
    nu, Phi = nu[order], Phi[:, order]
    pos = nu > 0
    return nu[pos], Phi[:, pos]


def _arpack(M: sp.csc_matrix, K: sp.csc_matrix, F: Flexibility, w2_max: float,
            want: int | None, n_flex: int) -> tuple[Array, Array]:
    n = M.shape[0]
    op = spla.LinearOperator((n, n), matvec=F.apply, dtype=float)
    k = min(32 if want is None else want + 2, n_flex - 1)
    while True:
        # mode 3 with sigma = 0 and F as inv(K): ARPACK iterates F M, returns 1 / nu.
        # A fixed start vector: ARPACK's random one makes runs (and processes) differ.
        lam, Phi = spla.eigsh(K, k=k, M=M, sigma=0.0, OPinv=op, which="LM",
                              v0=np.ones(n) / np.sqrt(n), tol=1e-14)
        nu = 1.0 / lam
        order = np.argsort(nu)[::-1]
        nu, Phi = nu[order], Phi[:, order]
        enough = nu[-1] * w2_max < 1.0 or (want is not None and k >= want)
        if enough or k >= n_flex - 1:
            return nu, Phi
        k = min(2 * k, n_flex - 1)
