"""bag_recorder: every block and controller state into a rosbag2 (MCAP) bag.

Raw (serialized) subscriptions: the CDR bytes go straight to the bag with
``rosbags``, nothing is deserialized on the way (a Python subscriber handles a
few thousand messages a second). Each message's log time is the node's clock
when it arrived: with ``use_sim_time`` the simulated time of ``/clock``, as
``ros2 bag record --use-sim-time`` does, so the bag's duration is the simulated
duration and tools plot the run on its own time axis. ``/clock`` and
``/diagnostics`` are recorded too when asked (``record_clock``,
``record_diagnostics``), and the monitor's FRF and attenuation (``record_monitor``).
SIGINT/SIGTERM close the bag cleanly; every ``flush_s``
(steady time) the pending messages go to disk, so a recorder killed outright
leaves a bag that reads up to its last flushed message.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosbags.rosbag2 import WriterError
from rosgraph_msgs.msg import Clock
from vabh_msgs.msg import Attenuation, ControllerState, FrequencyResponse

from vabh_core import params as vp
from vabh_core.records.bags import (
    ATTENUATION,
    CLOCK,
    CLOCK_TOPIC,
    CONTROLLER_STATE,
    DIAGNOSTICS,
    DIAGNOSTICS_TOPIC,
    FORCE_TOPIC,
    FREQUENCY_RESPONSE,
    MONITOR_ATTENUATION,
    MONITOR_FRF,
    SIGNAL_BLOCK,
    SIGNAL_TOPICS,
    STATE_TOPIC,
    BagError,
    BagWriter,
    params_document,
)

from .blocks import block_subscription
from .parameters import StartupError, check_overrides, declare
from .process import run_node, steady
from .qos import CLOCK_QOS, STATE_QOS, QosWatch

OWN = vp.RECORDER_SPECS


class BagRecorder(Node):
    NAME = "bag_recorder"

    def __init__(self, **kw) -> None:
        super().__init__(self.NAME, **kw)
        declare(self, vp.SHARED_SPECS)
        own = declare(self, OWN)
        check_overrides(self, set(vp.SHARED_SPECS) | set(OWN))
        try:
            self.writer = BagWriter(own["bag_path"], storage=own["storage"],
                                    compression=own["compression"])
        except (OSError, WriterError, BagError) as exc:  # exit 2 with the reason, at once
            raise StartupError(f"bag_recorder: cannot open the bag {own['bag_path']}: "
                               f"{exc}") from exc
        if own["loop_delay_samples"]:
            self.writer.set_loop_delay(own["loop_delay_samples"])
        doc = run_document(sys.argv, own=own)
        if doc is not None:  # the run's whole params document, for analysis and replay
            self.writer.set_params(doc)
        if own["schedule_json"]:
            try:
                self.writer.set_schedule(json.loads(own["schedule_json"]))
            except ValueError as exc:
                raise StartupError(f"bag_recorder: schedule_json: not JSON: {exc}") from exc
        self.counts: dict[str, int] = {}
        self.qos = QosWatch(self)
        for topic in (*SIGNAL_TOPICS, FORCE_TOPIC):  # force: when the plant measures it
            block_subscription(self, topic, self._cb(topic, SIGNAL_BLOCK), self.qos, raw=True)
        self._subscribe(ControllerState, STATE_TOPIC, CONTROLLER_STATE, STATE_QOS)
        if own["record_clock"]:
            self._subscribe(Clock, CLOCK_TOPIC, CLOCK, CLOCK_QOS)
        if own["record_diagnostics"]:
            self._subscribe(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS, 100)
        if own["record_monitor"]:
            for cls, topic, msgtype in ((FrequencyResponse, MONITOR_FRF, FREQUENCY_RESPONSE),
                                        (Attenuation, MONITOR_ATTENUATION, ATTENUATION)):
                self._subscribe(cls, topic, msgtype, STATE_QOS)
        self.create_timer(own["flush_s"], self.writer.flush, clock=steady(self))

    def _subscribe(self, cls: type, topic: str, msgtype: str, qos) -> None:
        self.qos.subscription(self, cls, topic, self._cb(topic, msgtype), qos, raw=True)

    def _cb(self, topic: str, msgtype: str) -> Callable[[bytes], None]:
        self.counts[topic] = 0
        clock = self.get_clock()

        def write(data: bytes) -> None:
            self.writer.write_raw(topic, msgtype, clock.now().nanoseconds, data)
            self.counts[topic] += 1
        return write

    def close(self) -> None:
        self.writer.close()
        self.get_logger().info(f"bag closed: {self.counts}")


def run_document(argv: list[str], *, own: dict | None = None) -> dict | None:
    """The run's whole params document: the ``--params-file`` files of the command line's
    ROS args merged in their order (a later file's key wins, as rcl takes them), the
    recorder's own values (``own``, its ``-p`` included) in its section, validated and
    completed with the defaults (:func:`vabh_core.records.bags.params_document`); None without a
    file, or when they do not load (the nodes say why)."""
    import yaml

    files, inside = [], False
    for i, a in enumerate(argv):
        if a == "--ros-args":
            inside = True
        elif a == "--":
            inside = False
        elif inside and a == "--params-file" and i + 1 < len(argv):
            files.append(argv[i + 1])
    if not files:
        return None
    sections: dict[str, dict] = {}
    try:
        for f in files:
            for node, body in (yaml.safe_load(Path(f).read_text()) or {}).items():
                name = node if node == vp.SHARED else str(node).lstrip("/")
                sections.setdefault(name, {}).update(
                    vp.flatten((body or {}).get("ros__parameters") or {}))
        sections.setdefault(BagRecorder.NAME, {}).update(own or {})
        return params_document(vp.config_from_nodes(sections))
    except (OSError, yaml.YAMLError, AttributeError, vp.ParamsError):
        return None


def main() -> int:
    return run_node(BagRecorder)


if __name__ == "__main__":
    raise SystemExit(main())
