"""vabh_core: synthesis library for the virtual acoustic black hole (VABH).

Pure numpy/scipy/python-control; never imports ROS. The layers, bottom to top
(every import points down; ``tests/vabh_core/test_layers.py`` holds the rule):

==============  =============================================================
``params``      params files: load, validate, the parameter tables (``Spec``)
``errors``      every error class, all derived from :class:`errors.VabhError`
``text``        counts, durations and sample counts as reports print them
``records``     rosbag2 bags of a run: writer, reader, the two MCAP readers
``model``       the paper's model: FE frame, modes, damping, structures,
                Craig-Bampton, the feedback formulation, indicators
``control``     the VABH and its loop: controller, discrete loop and margins,
                guard, one design and its verdict, realizations, exports
``signals``     excitation, the twin's sensors, FRF estimation, modal
                identification
``rt``          the hard loop: the C loop per sample and its Python side
``workflows``   what writes files and figures: schedules, simulate, analysis,
                monitor, identify a bag, studies, the paper, robustness,
                optimization, the Dask cluster
==============  =============================================================

Import a module from its layer, e.g. ``from vabh_core.control import design``.
"""

__version__ = "0.1.0"

__all__ = ["params", "errors", "text", "records", "model", "control", "signals", "rt",
           "workflows"]
