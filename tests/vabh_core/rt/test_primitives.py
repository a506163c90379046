"""The hard loop's C primitives, each by a small C program of its own (tests/vabh_core/rt/c)
built with warnings as errors (cbuild.FLAGS) and run here: the guards, the triple buffer,
the ring, the thread settings, the plant twin and the loop."""

import pytest

from .cbuild import CC, build_and_run

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")


def test_guard_clear_is_constant_time_and_changes_no_verdict(tmp_path):
    """A clear leaves the window's entries as they are (O(1)): filled with a huge value
    before each clear, the guard's forces, trips and sums equal bit for bit those of a
    guard whose window is zeroed, in float64, float32 and q31 (c/test_guard.c)."""
    out = build_and_run("test_guard", ["vabh_sections.c", "coupled.c"], tmp_path)
    assert out.startswith("ok")


def test_triple_buffer_hands_over_the_newest_slot_whole(tmp_path):
    """triple_buffer.h: the newest publish is taken, once; under two threads every slot
    taken is whole and newer than the last (c/test_triple_buffer.c)."""
    assert build_and_run("test_triple_buffer", [], tmp_path).startswith("ok")


def test_spsc_ring_delivers_every_entry_once_in_order(tmp_path):
    """spsc_ring.h, the one ring of samples and events: power-of-two capacity, full and
    empty, order across the wrap; two threads, 2e6 entries once each, in order
    (c/test_spsc_ring.c)."""
    assert build_and_run("test_spsc_ring", [], tmp_path).startswith("ok")


def test_thread_settings_are_had_or_refused_with_a_reason(tmp_path):
    """thread_settings.h: an affinity had holds (the thread is on that CPU alone); a CPU or
    a priority that cannot be had is refused, its reason named (c/test_thread_settings.c)."""
    assert "ok" in build_and_run("test_thread_settings", ["thread_settings.c"], tmp_path)


def test_twin_is_the_modal_plant_with_seeded_white_noise(tmp_path):
    """twin.h: the acceleration is the modal plant's (long double reference within 1e-13);
    the sensor noise is seeded, centred, of its RMS and white (c/test_twin.c)."""
    assert build_and_run("test_twin", ["twin.c"], tmp_path).startswith("ok")


def test_loop_writes_one_sample_late_and_swaps_where_published(tmp_path):
    """rt_loop.h on a pure gain backend under a direct term: f_{n+1} = e_{n+1} + u_n, the
    ring in order, a swap at its sample, a limits-only republish without one, the end an
    event (c/test_loop.c)."""
    out = build_and_run("test_loop", ["rt_loop.c", "vabh_sections.c", "coupled.c"],
                        tmp_path)
    assert out.startswith("ok")
