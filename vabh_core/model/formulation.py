"""The paper's state-space formulation of the ABH as a feedback (Section 2.2).

``plant_state_space`` is eq. (3)-(4): states [x, ẋ] of the beam, outputs
[x, ẋ, ẍ]. ``wedge_feedback`` is eq. (7)-(8): states [x_I, x_B, ẋ_I, ẋ_B],
input ẍ_B, and output ``G^tb x + H^tb ẍ_B`` exactly as printed, which is the
force the beam applies *to the wedge*; by Newton's third law (eq. 2b) the
force on the beam is its negative, so the interconnection is a negative
feedback. ``close_loop`` wires them, including the algebraic loop through the
plant's acceleration feedthrough ``H^b`` and the wedge's ``H^tb``.

These are dense, literal matrices: use them on coarse meshes to check that the
feedback formulation equals the assembled structure. Production code uses the
sparse and modal forms of :mod:`vabh_core.model.structures` and
:mod:`vabh_core.model.reduction`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla

if TYPE_CHECKING:
    from ..params import AbhParams, Config

Array = np.ndarray


@dataclass(frozen=True)
class StateSpace:
    A: Array
    B: Array
    C: Array
    D: Array

    def freqresp(self, f_hz: Array, rows: Array | None = None, cols: Array | None = None
                 ) -> Array:
        """Response (n_f, n_out, n_in) by one dense LU solve a frequency.

        The matrix is balanced first (diagonal similarity): the companion form
        with M^-1 K spans many decades and loses digits unbalanced.
        """
        B = self.B if cols is None else self.B[:, cols]
        C = self.C if rows is None else self.C[rows]
        D = self.D if rows is None else self.D[rows]
        D = D if cols is None else D[:, cols]
        Ab, (T, _) = sla.matrix_balance(self.A, permute=False, separate=True)
        B, C = B / T[:, None], C * T[None, :]
        n = self.A.shape[0]
        out = np.empty((len(f_hz), C.shape[0], B.shape[1]), complex)
        for i, f in enumerate(np.asarray(f_hz, float)):
            A = -Ab.astype(complex)
            A[np.diag_indices(n)] += 2j * np.pi * f
            out[i] = C @ np.linalg.solve(A, B) + D
        return out


def plant_state_space(M: Array, C: Array, K: Array) -> StateSpace:
    """E^b, F^b, G^b, H^b of paper eq. (4): outputs [x; ẋ; ẍ]."""
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    Z, I = np.zeros((n, n)), np.eye(n)
    E = np.block([[Z, I], [-Mi @ K, -Mi @ C]])
    F = np.vstack([Z, Mi])
    G = np.block([[I, Z], [Z, I], [-Mi @ K, -Mi @ C]])
    H = np.vstack([Z, Z, Mi])
    return StateSpace(E, F, G, H)


def wedge_feedback(M: Array, C: Array, K: Array, boundary: Array) -> StateSpace:
    """E^tb, F^tb, G^tb, H^tb of paper eq. (8) for the DOFs ``boundary`` of the wedge.

    States [x_I, x_B, ẋ_I, ẋ_B]; input ẍ_B; output the force the beam applies
    to the wedge (negate it for f_tb→b).
    """
    n = M.shape[0]
    B = np.asarray(boundary)
    I = np.setdiff1d(np.arange(n), B)
    p = lambda A, r, c: A[np.ix_(r, c)]  # noqa: E731
    Mii_inv = np.linalg.inv(p(M, I, I))
    nI, nB = len(I), len(B)
    ZI, ZB = np.zeros((nI, nI)), np.zeros((nB, nB))
    A_K = -Mii_inv @ np.hstack([p(K, I, I), p(K, I, B)])
    A_C = -Mii_inv @ np.hstack([p(C, I, I), p(C, I, B)])
    E = np.block([
        [ZI, np.zeros((nI, nB)), np.eye(nI), np.zeros((nI, nB))],
        [np.zeros((nB, nI)), ZB, np.zeros((nB, nI)), np.eye(nB)],
        [A_K, A_C],
        [np.zeros((nB, 2 * (nI + nB)))],
    ])
    F = np.vstack([np.zeros((nI + nB, nB)), -Mii_inv @ p(M, I, B), np.eye(nB)])
    MbiMii = p(M, B, I) @ Mii_inv
    G = np.hstack([
        p(K, B, I) - MbiMii @ p(K, I, I), p(K, B, B) - MbiMii @ p(K, I, B),
        p(C, B, I) - MbiMii @ p(C, I, I), p(C, B, B) - MbiMii @ p(C, I, B)])
    H = p(M, B, B) - MbiMii @ p(M, I, B)
    return StateSpace(E, F, G, H)


def close_loop(plant: StateSpace, wedge: StateSpace, b_dofs: Array, n_dofs: int) -> StateSpace:
    """Plant + wedge feedback at the plant DOFs ``b_dofs``: external force → plant outputs.

    The wedge's input is the plant's ẍ at ``b_dofs``; the force it returns is
    subtracted from the plant's input there (Newton's third law).
    """
    b = np.asarray(b_dofs)
    acc_rows = 2 * n_dofs + b
    S = np.zeros((n_dofs, len(b)))
    S[b, np.arange(len(b))] = 1.0
    Ga, Hf = plant.C[acc_rows], plant.D[acc_rows]
    Ha = Hf @ S
    W = np.linalg.inv(np.eye(len(b)) + Ha @ wedge.D)
    # a_B = W (Ga x - Ha Gc xc + Hf f);  f_fb = -Gc xc - Hc a_B
    aB_x, aB_c, aB_f = W @ Ga, -W @ Ha @ wedge.C, W @ Hf
    fb_x, fb_c, fb_f = -wedge.D @ aB_x, -wedge.C - wedge.D @ aB_c, -wedge.D @ aB_f
    A = np.block([[plant.A + plant.B @ S @ fb_x, plant.B @ S @ fb_c],
                  [wedge.B @ aB_x, wedge.A + wedge.B @ aB_c]])
    Bm = np.vstack([plant.B + plant.B @ S @ fb_f, wedge.B @ aB_f])
    Cm = np.hstack([plant.C + plant.D @ S @ fb_x, plant.D @ S @ fb_c])
    Dm = plant.D + plant.D @ S @ fb_f
    return StateSpace(A, Bm, Cm, Dm)


def equivalence_error(cfg: Config, abh: AbhParams, *, vabh: bool = False,
                      f_hz: Array | None = None) -> float:
    """Plant closed with the literal wedge feedback vs the assembled beam + wedge.

    Builds the paper's E^b.. and E^tb.. densely from the same parts (and the
    same damping) as :func:`vabh_core.model.structures.beam_with_abh`, closes the loop
    at the boundary (all three DOFs, or v only for the VABH) and returns the
    largest difference of the tip receptance over 1-1000 Hz, relative to its
    largest value. Meant for coarse meshes (dense matrices).
    """
    from . import indicators, structures

    f_hz = np.geomspace(1.0, 1000.0, 40) if f_hz is None else f_hz
    beam = structures.beam_part(cfg.beam, None, f_max_hz=cfg.damping_f_max_hz)
    wedge = structures.wedge_part(cfg.beam, abh, cfg.layer, f_max_hz=cfg.damping_f_max_hz)
    sub = lambda A, i: A[np.ix_(i, i)]  # noqa: E731
    fb = beam.free
    P = plant_state_space(sub(beam.frame.M.toarray(), fb), sub(beam.damping.matrix(), fb),
                          sub(beam.frame.K.toarray(), fb))
    n = wedge.frame.n_dofs
    keep = np.setdiff1d(np.arange(n), [0, 2]) if vabh else np.arange(n)
    Q = wedge_feedback(sub(wedge.frame.M.toarray(), keep), sub(wedge.damping.matrix(), keep),
                       sub(wedge.frame.K.toarray(), keep),
                       np.array([0]) if vabh else np.array([0, 1, 2]))
    kinds = np.array([1]) if vabh else np.array([0, 1, 2])
    b = np.searchsorted(fb, 3 * cfg.beam.n_elements + kinds)
    cl = close_loop(P, Q, b, len(fb))
    tip = int(b[0] if vabh else b[1])
    H = cl.freqresp(f_hz, rows=np.array([tip]), cols=np.array([tip]))[:, 0, 0]
    m = structures.beam_with_abh(cfg, abh, layer=True, vabh=vabh)
    X = indicators.frf_direct(m, m.dofs["tip"], np.array([m.dofs["tip"]]), f_hz)[:, 0]
    return float(np.max(np.abs(H - X)) / np.max(np.abs(X)))
