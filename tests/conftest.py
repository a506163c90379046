import warnings
from dataclasses import replace

import pytest
from scipy.linalg import LinAlgWarning

from vabh_core import params


@pytest.fixture(scope="session")
def cfg():
    return params.load("params/nominal.yaml")


@pytest.fixture(scope="session")
def coarse(cfg):
    """The paper's structures on a coarse mesh (10 + 20 elements), Section 3 damping."""
    c = replace(cfg, beam=replace(cfg.beam, n_elements=10))
    abh = replace(cfg.controller.abh, n_elements=20, damping_ratio=cfg.beam.damping_ratio)
    return c, abh


@pytest.fixture(autouse=True)
def _quiet_linalg():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        yield
