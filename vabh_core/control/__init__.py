"""The VABH and its loop (Section 4): from a configuration to a checked controller.

=================  ==============================================================
``controller``     the SISO VABH: Craig-Bampton wedge × low-pass, Tustin-discretized
``loop``           the discrete closed loop with a delay: simulation, stability,
                   margins, :class:`~loop.Bounds` and :class:`~loop.Verdict`
``guard``          the safety rules (NaN, clipping, divergence), independent of ROS
``design``         one design and :func:`~design.check`: synthesis, stability, margins
``configuration``  the frozen :class:`~configuration.Configuration` both controllers
                   run, from :func:`~configuration.configure`, the one configuration path
``realization``    direct and coupled forms in float64, float32 and q31
``export``         C99 or JSON of the discrete VABH
``targets``        Cortex-M7 / M4F / M3 exports with their guard
=================  ==============================================================

Depends on :mod:`vabh_core.model` and the top modules.
"""

__all__ = ["controller", "loop", "guard", "design", "configuration", "realization", "export",
           "targets"]
