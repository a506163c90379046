"""QoS of the vabh topics, and the watch that names a peer whose QoS does not match.

Publishers offer the most, subscriptions ask the least a lockstep loop needs, so a
user's node with rclpy's defaults works on either side (docs/ros/topics.md).
"""

from __future__ import annotations

import copy
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration, Infinite
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSCompatibility,
    QoSPolicyKind,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
)
from rclpy.qos_overriding_options import QoSOverridingOptions

from vabh_core.params import QOS_OVERRIDES

from .process import steady

# (reliable + transient local), which serves every kind of subscription: rclpy's
# default (reliable, volatile), qos_profile_sensor_data (best effort) and
# transient local. Subscriptions request the least a lockstep loop needs
# (reliable, volatile), so a publisher with rclpy's default QoS feeds them; a
# best-effort source needs ``qos_overrides./TOPIC.subscription.reliability``.
# No block is lost at start-up because every loop publisher holds its first
# block until its peers have matched (``wait_for_subscribers``), and reliable
# delivery with deep histories carries the rest.
BLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
BLOCK_SUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                           history=HistoryPolicy.KEEP_LAST, depth=1000,
                           durability=DurabilityPolicy.VOLATILE)
# The configuration is a state: a late subscriber gets the last ones (latched).
STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=100)
HELD_CLOCK_S = 1.0  # a held (or done) block loop says its /clock again at this wall period
# Overridable per topic from a params file, the ROS way:
#   qos_overrides./acceleration.subscription.reliability: best_effort
OVERRIDABLE = QoSOverridingOptions(policy_kinds=(QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                                                 QoSPolicyKind.RELIABILITY,
                                                 QoSPolicyKind.DURABILITY))
QOS_PREFIX = QOS_OVERRIDES  # qos_overrides./TOPIC.<publisher|subscription>.POLICY
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # the graph's name of an endpoint whose node it has not seen


STATE_SUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                           history=HistoryPolicy.KEEP_LAST, depth=100,
                           durability=DurabilityPolicy.VOLATILE)


class QosWatch:
    """Incompatible QoS between a node's topics and their peers: logged once per topic
    and policy, published on ``/diagnostics`` at once, kept for the node's diagnostics.

    DDS tells: each watched entity gets rclpy's incompatible-QoS event callback and
    nothing else (``events``), which gives the policy; the peers that offer or ask
    for less are then named from the ROS graph. The callback runs only when a
    match is refused, never per message; a steady 0.2 s timer names the peers once
    the graph shows them, and clears a problem (logged, OK on ``/diagnostics``)
    once the graph shows no incompatible peer left, e.g. a DAQ driver restarted
    with the right QoS. (rclpy's default event callbacks are off: they log a bare
    warning of their own.)
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.entities: dict[tuple[str, str], Any] = {}  # (topic, side): publisher|subscription
        # (topic, side, policy): the status published and when it was last reported
        self.problems: dict[tuple[str, str, str], tuple[DiagnosticStatus, float]] = {}
        self.diag = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # refusals not yet named, with their give-up time; written by the event
        # callbacks (on the message path's executor), handled on this node's timer
        self.pending: dict[tuple[str, str, str], float] = {}
        self.lock = threading.Lock()
        self.cleared: list[DiagnosticStatus] = []  # OK statuses not yet published
        node.create_timer(0.2, self._tick, clock=steady(node))

    def _tick(self) -> None:
        self._name_peers()
        for key, (st, since) in list(self.problems.items()):
            topic, side, _ = key
            if any(k[:2] == (topic, side) for k in self.pending) \
                    or time.monotonic() - since < 2.0 \
                    or self._incompatible_peers(topic, side):
                continue  # (2 s: the graph may not show a peer DDS already refused)
            del self.problems[key]
            text = f"QoS on {topic}: no incompatible peer left"
            self.node.get_logger().info(text)
            self.cleared.append(DiagnosticStatus(name=st.name, hardware_id="vabh",
                                                 level=DiagnosticStatus.OK, message=text))
        if self.cleared:
            self.publish()

    def events(self, topic: str, side: str) -> Any:
        """The event callbacks of ``topic``'s ``side`` ("publisher" or "subscription")."""
        def refused(info: Any) -> None:
            self.refused(topic, side, QoSPolicyKind(info.last_policy_kind).name)

        if side == "subscription":
            return SubscriptionEventCallbacks(incompatible_qos=refused,
                                              use_default_callbacks=False)
        return PublisherEventCallbacks(incompatible_qos=refused, use_default_callbacks=False)

    def subscription(self, node: Node, msg_type: Any, topic: str, callback: Any, qos: Any,
                     **kw: Any) -> Any:
        """``node.create_subscription`` with the watch's event callback, watched."""
        name = node.resolve_topic_name(topic)
        sub = node.create_subscription(msg_type, topic, callback, qos,
                                       event_callbacks=self.events(name, "subscription"), **kw)
        self.entities[(name, "subscription")] = sub
        return sub

    def publisher(self, node: Node, msg_type: Any, topic: str, qos: Any, **kw: Any) -> Any:
        """``node.create_publisher`` with the watch's event callback, watched."""
        name = node.resolve_topic_name(topic)
        pub = node.create_publisher(msg_type, topic, qos,
                                    event_callbacks=self.events(name, "publisher"), **kw)
        self.entities[(name, "publisher")] = pub
        return pub

    def refused(self, topic: str, side: str, policy: str) -> None:
        """DDS refused a match on ``topic`` by ``policy``: reported by the timer once
        the graph names the peers (it can lag behind DDS by a moment), or after 2 s
        without."""
        with self.lock:
            self.pending[(topic, side, policy)] = time.monotonic() + 2.0

    def _name_peers(self) -> None:
        with self.lock:
            pending = list(self.pending.items())
        for key, give_up in pending:
            peers = self._incompatible_peers(*key[:2])
            if (peers and not any(p.startswith(UNKNOWN_NODE) for p in peers)) \
                    or time.monotonic() > give_up:
                with self.lock:
                    if self.pending.get(key) == give_up:  # not refused again meanwhile
                        del self.pending[key]
                self._report(*key, peers or ["a peer"])

    def _incompatible_peers(self, topic: str, side: str) -> list[str]:
        """Node names of the peers whose QoS the graph shows incompatible with ours."""
        entity = self.entities.get((topic, side))
        if entity is None:
            return []
        ours = as_matched(entity.qos_profile)
        peers = (self.node.get_publishers_info_by_topic(topic) if side == "subscription"
                 else self.node.get_subscriptions_info_by_topic(topic))
        bad = set()
        for info in peers:
            pub, sub = (info.qos_profile, ours) if side == "subscription" \
                else (ours, info.qos_profile)
            if qos_check_compatible(pub, sub)[0] == QoSCompatibility.ERROR:
                bad.add(info.node_name)
        return sorted(bad)

    def _report(self, topic: str, side: str, policy: str, peers: list[str]) -> None:
        other = "publisher" if side == "subscription" else "subscription"
        key = (topic, side, policy)
        text = (f"incompatible QoS on {topic}: {other}(s) of {', '.join(peers)} do not match "
                f"this node's {side} (policy {policy}); no message flows between them")
        if key not in self.problems:
            overridable = policy in {k.name for k in OVERRIDABLE.policy_kinds}
            hint = (f"override with qos_overrides.{topic}.{side}.{policy.lower()}" if overridable
                    else f"{policy.lower()} is not overridable here: change the peer's")
            self.node.get_logger().warn(f"{text} ({hint})")
        elif self.problems[key][0].message == text:
            return
        st = DiagnosticStatus(name=f"{self.node.get_name()}: qos {topic} {side}",
                              hardware_id="vabh", level=DiagnosticStatus.WARN, message=text)
        st.values = [KeyValue(key="topic", value=topic), KeyValue(key="policy", value=policy),
                     KeyValue(key="peers", value=", ".join(peers))]
        self.problems[key] = (st, time.monotonic())
        self.publish()

    def publish(self, extra: list[DiagnosticStatus] | None = None) -> None:
        arr = DiagnosticArray(status=[*(extra or []), *(st for st, _ in self.problems.values()),
                                      *self.cleared])
        self.cleared = []
        if not arr.status:
            return
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.diag.publish(arr)


def as_matched(qos: QoSProfile) -> QoSProfile:
    """``qos`` as DDS matches it: an endpoint's own ``qos_profile`` is what was
    asked for, with deadline, liveliness and its lease left "unspecified", which
    ``qos_check_compatible`` reads as an offer below the infinite ones the graph
    reports for every peer (a false LIVELINESS mismatch with rclpy's defaults)."""
    out = copy.copy(qos)
    if out.deadline == Duration():
        out.deadline = Infinite
    if out.liveliness == LivelinessPolicy.SYSTEM_DEFAULT:
        out.liveliness = LivelinessPolicy.AUTOMATIC
    if out.liveliness_lease_duration == Duration():
        out.liveliness_lease_duration = Infinite
    return out
