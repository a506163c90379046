"""Workflows: what a ``vabh`` command runs, writing files, figures and reports.

================  =============================================================
``schedule``      run schedules: segments of settling and whole periods
``simulate``      ``vabh simulate``: a schedule offline, into a bag
``analysis``      a run's bag: segments, FRFs, attenuation against prediction
``coverage``      which plant modes an analysis measured, and why not the others
``monitor``       online FRF and attenuation, one period at a time
``identify_bag``  ``vabh identify``: the rig's plant from a bag, as a params file
``study``         parametric studies (Section 5.2)
``paper``         ``vabh paper``: Sections 3-5 recomputed beside the paper's figures
``robust``        ``vabh robust``: a fixed VABH over the plant's uncertainty
``optimize``      ``vabh optimize``: the best VABH for a rig
``figures``       matplotlib figures (Agg)
``cluster``       where evaluations run: in-process pool or a Dask cluster
================  =============================================================

The top layer: it may import every other.
"""

__all__ = ["schedule", "simulate", "analysis", "coverage", "monitor", "identify_bag", "study",
           "paper", "robust", "optimize", "figures", "cluster"]
