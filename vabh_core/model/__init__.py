"""The paper's model (Sections 2-3): structures as finite elements, their modes.

===============  ==============================================================
``fem``          Euler-Bernoulli frame elements (u, v, φ per node), assembly
``modes``        undamped normal modes of a sparse (K, M) pencil
``damping``      per-structure modal damping (Section 3.1)
``structures``   uniform beam, wedge, their assemblies, the experimental plant
``reduction``    Craig-Bampton reduction of the wedge (Section 4.4)
``formulation``  the ABH as a feedback on the host beam (Section 2.2)
``indicators``   f_cut and the indicators of Section 3.3
===============  ==============================================================

Depends on :mod:`vabh_core.params` and :mod:`vabh_core.errors` only.
"""

__all__ = ["fem", "modes", "damping", "structures", "reduction", "formulation", "indicators"]
