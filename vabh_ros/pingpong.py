"""Bare rclpy ping-pong of SignalBlock messages: the baseline of bench/loop.py.

``python -m vabh_ros.pingpong ping|pong|both N SIZE``: ``ping`` publishes a block,
waits for ``pong`` to echo it, N times, and prints round trips per second;
``both`` runs the two nodes in one process on one executor (composed).
"""

from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
import rclpy.executors
import rclpy.experimental
from rclpy.node import Node
from vabh_msgs.msg import SignalBlock

from .blocks import block
from .qos import BLOCK_QOS, BLOCK_SUB_QOS


class Pong(Node):
    def __init__(self) -> None:
        super().__init__("pong")
        self.pub = self.create_publisher(SignalBlock, "pong", BLOCK_QOS)
        self.create_subscription(SignalBlock, "ping", self.pub.publish, BLOCK_SUB_QOS)


class Ping(Node):
    def __init__(self, n: int, size: int) -> None:
        super().__init__("ping")
        self.n, self.k, self.data = n, 0, np.zeros(size)
        self.pub = self.create_publisher(SignalBlock, "ping", BLOCK_QOS)
        self.create_subscription(SignalBlock, "pong", self.on_pong, BLOCK_SUB_QOS)
        self.t0 = 0.0
        self.t1: float | None = None

    def start(self) -> None:
        self.t0 = time.perf_counter()
        self.pub.publish(block(0, 1.0, self.data))

    def on_pong(self, _m) -> None:
        self.k += 1
        if self.k >= self.n:
            self.t1 = time.perf_counter()
            return
        self.pub.publish(block(self.k, 1.0, self.data))


def main() -> int:
    role, n, size = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    rclpy.init()
    ex = rclpy.experimental.EventsExecutor()
    nodes: list[Node] = []
    if role in ("pong", "both"):
        nodes.append(Pong())
    ping = Ping(n, size) if role in ("ping", "both") else None
    if ping:
        nodes.append(ping)
    for nd in nodes:
        ex.add_node(nd)
    deadline = time.monotonic() + 120
    if ping:
        while ping.pub.get_subscription_count() < 1 or ping.count_publishers("pong") < 1:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        ping.start()
        while ping.t1 is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        if ping.t1 is None:
            print("vabh: error: ping-pong did not finish", file=sys.stderr)
            return 1
        print(f"{n / (ping.t1 - ping.t0):.1f}")
    else:
        import contextlib

        with contextlib.suppress(rclpy.executors.ExternalShutdownException, KeyboardInterrupt):
            while time.monotonic() < deadline and rclpy.ok():
                ex.spin_once(timeout_sec=0.05)
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
