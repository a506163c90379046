"""Signals and estimation: what excites the rig, what it measures, what that tells.

==============  ===============================================================
``excitation``  multisine (Schroeder phases), sine, sweep, band-limited noise
``sensors``     the plant twin's measured acceleration and force, seeded noise
``estimation``  FRFs: multisine line ratios, H1/H2 with coherence
``identify``    modal identification of a driving-point accelerance (LSCF/LSFD)
==============  ===============================================================

Depends on :mod:`vabh_core.control` (the discrete plant), :mod:`vabh_core.model`
and the top modules.
"""

__all__ = ["excitation", "sensors", "estimation", "identify"]
