"""The hard loop (Section 4.3's real-time controller): per sample, in C.

============  =================================================================
``hardloop``  its Python side: the controller as the loop takes it, the plant
              twin's matrices, the ring drained into arrays, lateness figures,
              :func:`~hardloop.run_schedule` (``vabh simulate --loop rt``)
``_rtloop``   the C extension, the one seam (built from this folder's C sources)
============  =================================================================

Depends on :mod:`vabh_core.control`, :mod:`vabh_core.signals`,
:mod:`vabh_core.records` and the layers below.
"""

__all__ = ["hardloop"]
