"""params: a mistyped key is named with the keys it is closest to."""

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
