"""vabh_ros: rclpy nodes of the VABH loop, the bag recorder and the bench runner.

Nodes only move data, parameters and state; every computation is vabh_core's.
"""
