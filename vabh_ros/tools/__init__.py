"""The command-line tools over a running system (``vabh param``, ``lifecycle``,
``watch``, ``replay``): each a small client of the nodes' standard interfaces.

=============  ================================================================
``param``      list, get and set through the standard parameter services
``lifecycle``  get and set a lifecycle node's state (``vabh_rt``)
``watch``      the live monitor's screen: configurations, FRF, attenuation
``replay``     a bag republished on its recorded topics, on simulated time
=============  ================================================================
"""

__all__ = ["param", "lifecycle", "watch", "replay"]
