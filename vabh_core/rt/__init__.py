"""The hard loop (Section 4.3's real-time controller): per sample, in C.

============  =================================================================
``hardloop``  its Python side: the controller as the loop takes it, the plant
              twin's matrices, the ring drained into arrays, lateness figures,
              :func:`~hardloop.run_schedule` (``vabh simulate --loop rt``)
``_rtloop``   the C extension, the one seam (built from this folder's C sources)
============  =================================================================

The C, one primitive a file (as realtime_tools'): ``triple_buffer.h`` (controllers
in, wait-free), ``spsc_ring.h`` (samples and events out), ``thread_settings.h``
(memory lock, SCHED_FIFO, affinity), ``vabh_io.h`` (a backend's four functions),
``twin.h`` (the plant twin), ``vabh_sections.h`` (the sections and the guard, which
``vabh export`` writes too), ``coupled.h`` (float32 / q31), ``rt_loop.h`` (the loop),
``_rtloop.c`` (the seam); ``vabh_coefficients.h`` holds the nominal design's
coefficients alone (generated, linked by nothing).

Depends on :mod:`vabh_core.control`, :mod:`vabh_core.signals`,
:mod:`vabh_core.records` and the layers below.
"""

__all__ = ["hardloop"]
