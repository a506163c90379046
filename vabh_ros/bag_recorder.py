"""bag_recorder: every block and controller state into a rosbag2 (MCAP) bag.

Raw (serialized) subscriptions: the CDR bytes go straight to the bag with
``rosbags``, nothing is deserialized on the way (a Python subscriber handles a
few thousand messages a second). SIGINT/SIGTERM close the bag cleanly; every
``flush_s`` the pending messages go to disk, so a recorder killed outright
leaves a bag that reads up to its last flushed message.
"""

from __future__ import annotations

import time

from rclpy.node import Node
from vabh_msgs.msg import ControllerState, SignalBlock

from vabh_core import params as vp
from vabh_core.bags import CONTROLLER_STATE, SIGNAL_BLOCK, SIGNAL_TOPICS, STATE_TOPIC, BagWriter

from .common import BLOCK_QOS, STATE_QOS, check_overrides, declare, run_node

OWN = vp.RECORDER_SPECS


class BagRecorder(Node):
    def __init__(self, **kw) -> None:
        super().__init__("bag_recorder", **kw)
        declare(self, vp.SHARED_SPECS)
        own = declare(self, OWN)
        check_overrides(self, set(vp.SHARED_SPECS) | set(OWN))
        self.writer = BagWriter(own["bag_path"], storage=own["storage"])
        self.counts = dict.fromkeys((*SIGNAL_TOPICS, STATE_TOPIC), 0)
        for topic in SIGNAL_TOPICS:
            self.create_subscription(SignalBlock, topic, self._cb(topic, SIGNAL_BLOCK), BLOCK_QOS,
                                     raw=True)
        self.create_subscription(ControllerState, STATE_TOPIC,
                                 self._cb(STATE_TOPIC, CONTROLLER_STATE), STATE_QOS, raw=True)
        self.create_timer(own["flush_s"], self.writer.flush)

    def _cb(self, topic: str, msgtype: str):
        def write(data: bytes) -> None:
            self.writer.write_raw(topic, msgtype, time.time_ns(), data)
            self.counts[topic] += 1
        return write

    def close(self) -> None:
        self.writer.close()
        self.get_logger().info(f"bag closed: {self.counts}")


def main() -> int:
    return run_node(BagRecorder)


if __name__ == "__main__":
    raise SystemExit(main())
