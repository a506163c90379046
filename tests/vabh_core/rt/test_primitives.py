"""The hard loop's C primitives, each by a small C program of its own built with warnings
as errors (cbuild.FLAGS) and run here: the guards, ..."""

import pytest

from .cbuild import CC, build_and_run

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")


def test_guard_clear_is_constant_time_and_changes_no_verdict(tmp_path):
    """A clear leaves the window's entries as they are (O(1)): filled with a huge value
    before each clear, the guard's forces, trips and sums equal bit for bit those of a
    guard whose window is zeroed, in float64, float32 and q31 (c/test_guard.c)."""
    out = build_and_run("test_guard", ["vabh_controller.c", "coupled.c"], tmp_path)
    assert out.startswith("ok")
