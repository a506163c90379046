"""The paper's feedback formulation equals the assembled structure."""

import pytest

from vabh_core.model import formulation as fo


@pytest.mark.parametrize("vabh, tol", [(False, 1e-5), (True, 1e-7)])
def test_feedback_equals_assembled(coarse, vabh, tol):
    """Paper eqs. (3)-(8) closed as a feedback = the assembled structure (coarse mesh).

    Measured: ~1.8e-6 (full) and ~6e-9 (VABH) of the largest receptance; the
    dense companion matrices M^-1 K lose digits as the mesh is refined
    (2.5e-3 at 50 + 100 elements). The bounds are about five times the measured
    value, and the same under the default, Haswell, Prescott and Sandybridge kernels.
    """
    c, abh = coarse
    assert fo.equivalence_error(c, abh, vabh=vabh) < tol
