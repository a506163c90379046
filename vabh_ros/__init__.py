"""vabh_ros: the rclpy nodes of the VABH loop, the rig that runs them, the tools.

Nodes only move data, parameters and state; every computation is vabh_core's.

========================  =======================================================
nodes                     ``plant_simulator``, ``excitation_generator``,
                          ``vabh_controller`` (block loop), ``vabh_rt`` (the hard
                          loop's lifecycle node), ``vabh_monitor``,
                          ``bag_recorder``; ``composed`` (the loop in one process)
                          and ``pingpong`` (round-trip latency)
``qos``                   the topics' QoS and :class:`~qos.QosWatch`
``blocks``                SignalBlock and controller_state messages
``parameters``            parameters declared from vabh_core's ``Spec`` tables
``process``               a node's process: init, spin, signals, exit code
``clients``               service calls asked again until answered
``rig``                   ``vabh bench``: the nodes as processes, one or two hosts
``tools``                 ``vabh param``, ``lifecycle``, ``watch``, ``replay``
========================  =======================================================
"""
