"""Studies: a refused case reports its largest stable delay."""

from vabh_core.control import loop as lp
from vabh_core.control.design import design
from vabh_core.model import structures as st
from vabh_core.workflows import study


def test_study_reports_largest_stable_delay_for_refused_cases(cfg):
    r = study.run(cfg, "n_cb", [5], None, progress=False)
    e = r["values"][0]
    assert not e["stable"] and "unstable" in e["reason"]
    k = round(e["max_stable_delay_s"] * cfg.sample_rate_hz)
    assert k < cfg.block_size  # refused at the bench's delay, yet stable up to k samples
    q = design(cfg.with_controller(n_cb=5), delay_samples=1, delay_search=False).controller
    plant_d = lp.discretize_plant(st.experimental_plant(cfg), cfg.sample_rate_hz)
    assert lp.max_pole_magnitude(plant_d, q, k) < 1 <= lp.max_pole_magnitude(plant_d, q, k + 1)
    short = study.run(cfg, "n_cb", [5], None, progress=False, delay_s=1 / cfg.sample_rate_hz)
    assert short["values"][0]["stable"] and short["delay_s"] == 1 / cfg.sample_rate_hz
