"""The plant twin's sensors: the measured acceleration and force, with seeded white noise.

The plant node and ``vabh simulate`` draw the same samples: one stream per sensor, from
``noise_seed`` (the acceleration's as it always was, the force's from ``[1, seed]``),
drawn in sample order, so the block size does not change them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

Array = np.ndarray


def acceleration_rng(seed: int) -> np.random.Generator:
    """The acceleration sensor's noise stream."""
    return np.random.default_rng(seed)


def force_rng(seed: int) -> np.random.Generator:
    """The force sensor's noise stream (independent of the acceleration's)."""
    return np.random.default_rng([1, seed])


def acceleration_noise(plant_section: dict[str, Any], n: int) -> Array | None:
    """The acceleration sensor's noise over a whole run of ``n`` samples (None: none).
    It is part of the loop: the controller sees the measured acceleration."""
    p = plant_section
    if p["sensor_noise_m_s2"] <= 0:
        return None
    return p["sensor_noise_m_s2"] * acceleration_rng(p["noise_seed"]).standard_normal(n)


def measured_force(plant_section: dict[str, Any], applied: Array) -> Array | None:
    """The force on the structure as the impedance head measures it (None unless
    ``measure_force``): ``applied`` (excitation + control force) plus its noise."""
    p = plant_section
    if not p["measure_force"]:
        return None
    if p["force_noise_n"] <= 0:
        return applied.copy()
    return applied + p["force_noise_n"] * force_rng(p["noise_seed"]).standard_normal(
        len(applied))
