"""The paper's feedback formulation equals the assembled structure."""

import numpy as np
import pytest

from vabh_core import formulation as fo
from vabh_core import indicators as ind
from vabh_core import structures as st


def _sub(A, i):
    return A[np.ix_(i, i)]


def _closed(c, abh, vabh):
    beam = st.beam_part(c.beam, None, f_max_hz=c.damping_f_max_hz)
    wedge = st.wedge_part(c.beam, abh, c.layer, f_max_hz=c.damping_f_max_hz)
    fb = beam.free
    P = fo.plant_state_space(_sub(beam.frame.M.toarray(), fb), _sub(beam.damping.matrix(), fb),
                             _sub(beam.frame.K.toarray(), fb))
    n = wedge.frame.n_dofs
    keep = np.setdiff1d(np.arange(n), [0, 2]) if vabh else np.arange(n)
    bw = np.array([0]) if vabh else np.array([0, 1, 2])
    Q = fo.wedge_feedback(_sub(wedge.frame.M.toarray(), keep), _sub(wedge.damping.matrix(), keep),
                          _sub(wedge.frame.K.toarray(), keep), bw)
    kinds = np.array([1]) if vabh else np.array([0, 1, 2])
    b = np.searchsorted(fb, 3 * c.beam.n_elements + kinds)
    return fo.close_loop(P, Q, b, len(fb)), int(b[0] if vabh else b[1])


@pytest.mark.parametrize("vabh, tol", [(False, 1e-5), (True, 1e-7)])
def test_feedback_equals_assembled(coarse, vabh, tol):
    c, abh = coarse
    f = np.geomspace(1.0, 1000.0, 40)
    m = st.beam_with_abh(c, abh, layer=True, vabh=vabh)
    X = ind.frf_direct(m, m.dofs["tip"], [m.dofs["tip"]], f)[:, 0]
    cl, i = _closed(c, abh, vabh)
    H = cl.freqresp(f, rows=[i], cols=[i])[:, 0, 0]
    err = np.max(np.abs(H - X)) / np.max(np.abs(X))
    assert err < tol
