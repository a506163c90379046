"""text: counts and durations as the reports print them."""

import pytest

from vabh_core.text import duration, plural, samples


@pytest.mark.parametrize(("n", "out"), [(0, "0 periods"), (1, "1 period"), (2, "2 periods")])
def test_plural(n, out):
    assert plural(n, "period") == out


@pytest.mark.parametrize(("t", "out"), [(908e-6, "908 µs"), (1.1e-3, "1.1 ms"), (1e-5, "10 µs"),
                                        (33.4e-6, "33.4 µs"), (2.5, "2.5 s"), (0.0, "0 s"),
                                        (-2e-4, "-200 µs"), (999.96e-6, "1 ms"),
                                        (1234.5, "1230 s"), (float("inf"), "inf s")])
def test_duration_has_no_exponent_and_the_unit_a_reader_expects(t, out):
    assert duration(t) == out


def test_a_delay_in_samples_and_in_time():
    assert samples(1, 1e5) == "1 sample (10 µs)"
    assert samples(20, 1e5) == "20 samples (200 µs)"
