"""A user's listener, written as a user would, that asks for more than vabh offers:
a 10 ms deadline on ``control_force``. Spins for SECONDS, then exits.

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
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
