"""Figures: what their titles say."""


def test_delay_figure_says_what_it_shows():
    from vabh_core.workflows.figures import delay_title

    stable = [{"delay_s": t, "stable": True} for t in (1e-5, 5e-4, 1e-3)]
    assert delay_title(stable) == "stable at every delay shown (up to 1000 µs)"
    assert delay_title([*stable, {"delay_s": 2e-3, "stable": False}]) == \
        "unstable delays shaded grey"
