"""vabh_ros.process over real DDS: serve_pending, the rescue of what an executor left in
a node's readers, and the node's spin with it."""

import os
import time

import rclpy
import rclpy.executors
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock

from vabh_ros.blocks import samples_at, set_time
from vabh_ros.process import serve_pending
from vabh_ros.qos import CLOCK_QOS


def _until(cond, timeout_s=30.0):
    end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < end:
        time.sleep(0.01)
    return cond()


def test_serve_pending_handles_waiting_messages_and_requests_in_order_once():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("serve_pending_probe", context=ctx)
        node.declare_parameter("gain", 1.0)
        got: list[int] = []
        # a topic of its own: a /clock of another test's node (one still closing) in this
        # domain would add readers and messages
        topic = f"serve_pending_{os.getpid()}"
        node.create_subscription(Clock, topic, lambda c: got.append(
            samples_at(c.clock, 1000.0)), CLOCK_QOS)
        user = rclpy.create_node("serve_pending_user", context=ctx)
        pub = user.create_publisher(Clock, topic, CLOCK_QOS)
        client = AsyncParameterClient(user, "serve_pending_probe")
        assert _until(lambda: pub.get_subscription_count() == 1 and client.services_are_ready())
        assert serve_pending(node) == 0  # nothing waits
        for k in (10, 20, 30):
            c = Clock()
            set_time(c.clock, k / 1000.0)
            pub.publish(c)
        assert pub.wait_for_all_acked(Duration(seconds=30))
        user_ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        user_ex.add_node(user)
        # the set waits in the probe's reader (the probe is spun by nobody), asked until
        # it is there: a request sent before the service saw the client may be lost
        fut = client.set_parameters([Parameter("gain", value=2.0)])
        served = 0
        end = time.monotonic() + 30
        while not fut.done() and time.monotonic() < end:
            served += serve_pending(node)
            user_ex.spin_once(timeout_sec=0.05)
        assert fut.done() and fut.result().results[0].successful
        assert node.get_parameter("gain").value == 2.0
        assert got == [10, 20, 30] and served == 4  # each once, in order
        assert serve_pending(node) == 0
        user_ex.shutdown()
        user.destroy_node()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
