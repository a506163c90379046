"""A user's listener, written as a user would, that asks for more than vabh offers:
a 10 ms deadline on ``control_force``. Spins until a publisher of it is in the graph
(60 s at most: a loaded machine starts the controller slowly), then SECONDS more.

    python strict_listener.py SECONDS
"""

import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from vabh_msgs.msg import SignalBlock

rclpy.init()
node = Node("user_strict")
node.create_subscription(SignalBlock, "control_force", lambda m: None,
                         QoSProfile(depth=10, deadline=Duration(seconds=0.01)))
end = time.monotonic() + 60.0
while node.count_publishers("control_force") == 0 and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
