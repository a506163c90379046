"""vabh identify refuses a fit that does not describe its data, and says what the
lines' spacing cannot resolve (issue 26, item 9).

The runs are ``vabh simulate``'s (the small setup of ``test_identify``: 5 kHz, lines
0.25 Hz apart in 5-400 Hz, noise on both sensors); the truth is the plant they were
simulated with.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core import params
from vabh_core.errors import IdentificationError
from vabh_core.model.structures import experimental_plant
from vabh_core.workflows import simulate
from vabh_core.workflows.identify_bag import MAX_FIT_ERROR, identify_bag
from vabh_core.workflows.schedule import Segment

from ..signals.test_identify import _small_doc

SHIPPED = Path(__file__).resolve().parents[3] / "bags"


def _bag(tmp_path: Path, doc: dict, *, enabled: bool = False, periods: int = 3
         ) -> tuple[Path, str]:
    doc = copy.deepcopy(doc)
    doc["/**"]["ros__parameters"]["loop"]["block_size"] = 5
    # stable at this 5 kHz loop's 1 ms delay, with margins smaller than the rig's bounds
    ctrl = doc.setdefault("vabh_controller", {}).setdefault("ros__parameters", {})
    ctrl.update(min_gain_margin_db=0.0, min_delay_margin_s=0.0)
    text = yaml.safe_dump(doc, sort_keys=False)
    cfg = params.parse(text)
    bag = tmp_path / ("on" if enabled else "off")
    off = {} if enabled else {"gain": 0.0}  # off: no VABH at all (stable at any delay)
    simulate.run(cfg, [Segment("run", {"enabled": enabled, **off}, cfg.excitation.period_s,
                               periods)], bag, progress=False)
    return bag, text


def test_a_fit_that_does_not_describe_the_data_is_refused_and_writes_nothing(tmp_path):
    """Two modes for a band that holds six: the fit misses most lines by far more than
    the bound; refused with the quantity, its value and the bound, nothing written."""
    bag, text = _bag(tmp_path, _small_doc())
    out = tmp_path / "id"
    with pytest.raises(IdentificationError,
                       match=r"median error per line \|H_fit - H\| / \|H\| is .* \(at most 0\.1\)"):
        identify_bag(bag, params.parse(text), params_text=text, out=out, n_modes=2)
    assert not out.exists()
    # the same data with every stable mode passes (its noise, 3 % a line, is the floor)
    r = identify_bag(bag, params.parse(text), params_text=text, out=out)
    assert r["fit_error_median"] < MAX_FIT_ERROR / 2 and (out / "plant.yaml").exists()
    assert not r["resolution"]["unidentified_peaks"]  # 0.25 Hz lines resolve every mode
    # nothing but the bag: its own params give the multisine, and plant.yaml is the run's
    # params document with the identified plant
    alone = identify_bag(bag, None, out=tmp_path / "alone")
    assert alone["modes"] == r["modes"]
    run_cfg = params.load(tmp_path / "alone" / "plant.yaml")
    assert run_cfg.excitation == params.parse(text).excitation
    assert run_cfg.plant.model == "modal" and len(run_cfg.plant.modal_frequencies_hz) == \
        len(r["modes"])


def test_closed_loop_run_with_the_total_force_identifies_the_plant(tmp_path):
    """The VABH on for the whole run: a/f over the total force on the structure is still
    the plant's FRF, so the fit passes and finds the true modes (and says it was closed)."""
    bag, text = _bag(tmp_path, _small_doc(), enabled=True)
    r = identify_bag(bag, params.parse(text), params_text=text)
    assert any("closed loop" in n for n in r["notes"])
    assert r["fit_error_median"] <= MAX_FIT_ERROR
    truth = experimental_plant(params.parse(text))
    f_id = np.array([m["frequency_hz"] for m in r["modes"]])
    for f in truth.frequency_hz[truth.frequency_hz < 380]:
        assert np.min(np.abs(f_id / f - 1)) < 1e-3


def test_shipped_bag_names_the_resonances_its_lines_cannot_resolve():
    """2 Hz lines: the modes at 17, 30 and 79 Hz (half-power bandwidths 0.90, 1.08 and
    0.44 Hz) fall between lines; each is named with the least damping the lines resolve
    there, df / (2 f)."""
    cfg = params.load(SHIPPED / "short_multisine.yaml")
    r = identify_bag(SHIPPED / "nominal_off_on", cfg,
                     params_text=(SHIPPED / "short_multisine.yaml").read_text())
    res = r["resolution"]
    assert res["line_spacing_hz"] == pytest.approx(1 / cfg.excitation.period_s)
    truth = experimental_plant(cfg)
    narrow = [f for f, xi in zip(truth.frequency_hz, truth.xi, strict=True)
              if 2 * xi * f < res["line_spacing_hz"] and f < 150]
    missed = [m["frequency_hz"] for m in res["unidentified_peaks"]]
    assert len(missed) == len(narrow) == 3
    for f, g in zip(narrow, missed, strict=True):  # the peak lies on a line next to the mode
        assert abs(f - g) <= res["line_spacing_hz"]
    for m in res["unidentified_peaks"]:
        assert m["least_damping_ratio"] == pytest.approx(res["line_spacing_hz"]
                                                         / (2 * m["frequency_hz"]))
    assert sum("not identified" in n for n in res["notes"]) == 3
