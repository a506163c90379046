"""params: a mistyped key is named with the keys it is closest to, every error names its key,
and the truncation held as a fraction of the wedge."""

from dataclasses import replace

import pytest

from vabh_core import params
from vabh_core.errors import ParamsError


@pytest.mark.parametrize(("node", "key", "meant"), [
    ("vabh_controller", "n_bc", "'n_cb'"),
    ("vabh_controller", "abh.lenght_m", "'abh.length_m'"),
    ("vabh_controller", "abh.n_elments", "'abh.n_elements'"),
    ("plant_simulator", "duration", "'duration_s'"),
])
def test_an_unknown_key_in_a_params_file_says_what_it_may_have_meant(node, key, meant):
    *groups, last = key.split(".")
    tree: dict = {last: 1}
    for g in reversed(groups):
        tree = {g: tree}
    text = params.yaml.safe_dump({node: {"ros__parameters": tree}})
    with pytest.raises(ParamsError, match=f"unknown parameter '{key}'; did you mean .*{meant}"):
        params.parse(text)


def test_a_name_close_to_nothing_gets_no_guess():
    with pytest.raises(ParamsError) as e:
        params.parse("vabh_controller:\n  ros__parameters:\n    zzzz_qqq: 1\n")
    assert "did you mean" not in str(e.value)


def test_a_runtime_change_of_an_unknown_name_says_what_it_may_have_meant(cfg):
    with pytest.raises(ParamsError, match="did you mean 'gain'"):
        cfg.with_controller(gian=2.0)


def test_params_errors_name_the_key():
    with pytest.raises(ParamsError, match="unknown parameter 'abh.lenght_m'"):
        params.parse("vabh_controller:\n  ros__parameters:\n    abh:\n      lenght_m: 1.0\n")
    with pytest.raises(ParamsError, match="n_cb"):
        params.parse("vabh_controller:\n  ros__parameters:\n    n_cb: -3\n")
    with pytest.raises(ParamsError, match="not valid YAML"):
        params.parse("a: [1, 2\n")
    with pytest.raises(ParamsError, match="must be finite"):
        params.parse("vabh_controller:\n  ros__parameters:\n    f_lp_hz: .nan\n")
    with pytest.raises(ParamsError, match="expected a boolean"):
        params.parse("vabh_controller:\n  ros__parameters:\n    enabled: 3\n")


def test_truncation_longer_than_wedge_refused_unless_fractional(cfg):
    with pytest.raises(ParamsError, match="truncation_fraction"):
        cfg.with_controller(**{"abh.length_m": 0.01})
    c = cfg.with_controller(**{"abh.truncation_fraction": 0.5, "abh.length_m": 0.01})
    assert c.controller.abh.x0_m == pytest.approx(0.005)
    with pytest.raises(ParamsError, match="truncation_fraction"):
        cfg.with_controller(**{"abh.truncation_fraction": 1.5})


def test_runtime_length_change_keeps_the_fraction(cfg):
    c = cfg.with_controller(**{"abh.truncation_fraction": 0.01})
    c2 = c.with_controller(**{"abh.length_m": 2.0})
    assert c2.controller.abh.x0_m == pytest.approx(0.02)
    assert replace(c2.controller.abh, truncation_fraction=0.0).x0_m == 0.01
