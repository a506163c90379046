"""The software rig behind ``vabh bench``: the nodes as processes over real DDS.

=============  ================================================================
``runs``       :func:`~runs.run`: a schedule over the nodes (separate processes,
               composed, or on two hosts), recorded, stopped cleanly, analyzed;
               its summary lines; :class:`~runs.LinkFaults`
``sequencer``  the run's own node: follows ``/clock``, sets the controller's
               parameters at the segment boundaries, ends the plant's run
``hosts``      two network hosts on one machine (veth + bridge in the test's
               loopback namespace), with link faults
=============  ================================================================
"""

from .runs import (
    FRESH_PROCESS,
    LOOPS,
    NETNS_FLAG,
    NODES,
    RT_NODES,
    BenchError,
    LinkFaults,
    analysis_lines,
    in_loopback_netns,
    last_error_line,
    monitor_line,
    netns_command,
    run,
    summary_line,
)

__all__ = ["FRESH_PROCESS", "LOOPS", "NETNS_FLAG", "NODES", "RT_NODES", "BenchError",
           "LinkFaults", "analysis_lines", "in_loopback_netns", "last_error_line", "monitor_line",
           "netns_command", "run", "summary_line"]
