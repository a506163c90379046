"""vabh_ros.blocks over real DDS: take_pending, the timer's way to a message that no
callback took."""

import time

import rclpy
import rclpy.experimental
from rosgraph_msgs.msg import Clock

from vabh_ros.blocks import samples_at, set_time, take_pending
from vabh_ros.qos import CLOCK_QOS


def test_take_pending_takes_the_newest_waiting_message_once():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("take_pending_probe", context=ctx)
        got: list[int] = []
        sub = node.create_subscription(Clock, "/clock", lambda c: got.append(
            samples_at(c.clock, 1000.0)), CLOCK_QOS)
        pub = node.create_publisher(Clock, "/clock", CLOCK_QOS)
        end = time.monotonic() + 30
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.01)
        assert take_pending(sub) is None  # nothing waits
        for k in (10, 20, 30):
            c = Clock()
            set_time(c.clock, k / 1000.0)
            pub.publish(c)
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
        newest = take_pending(sub)  # none spun: all three wait in the reader
        assert newest is not None and samples_at(newest.clock, 1000.0) == 30
        assert take_pending(sub) is None  # taken, not left for another
        ex = rclpy.experimental.EventsExecutor(context=ctx)
        ex.add_node(node)
        ex.spin_once(timeout_sec=0.2)
        assert got == []  # and no callback sees them again
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
