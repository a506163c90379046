"""What every vabh node shares: QoS, parameter declaration from vabh_core's
specs, block messages, executor loop and clean shutdown on SIGINT/SIGTERM."""

from __future__ import annotations

import copy
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
import rclpy
import rclpy.exceptions
import rclpy.executors
import rclpy.experimental
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration, Infinite
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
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
from vabh_msgs.msg import SignalBlock

from vabh_core import params as vp

# QoS of the vabh topics (README, "Topics and QoS"). Publishers offer the most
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
# Overridable per topic from a params file, the ROS way:
#   qos_overrides./acceleration.subscription.reliability: best_effort
OVERRIDABLE = QoSOverridingOptions(policy_kinds=(QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                                                 QoSPolicyKind.RELIABILITY,
                                                 QoSPolicyKind.DURABILITY))
QOS_PREFIX = "qos_overrides."
STEADY = Clock(clock_type=ClockType.STEADY_TIME)  # timers that must run when sim time stops


class QosWatch:
    """Incompatible QoS between a node's topics and their peers: logged once per topic
    and policy, published on ``/diagnostics`` at once, kept for the node's diagnostics.

    Found from the ROS graph by a steady 1 s timer: every peer endpoint's QoS
    against ours with rclpy's ``qos_check_compatible``, naming the policy and the
    peer's node. Not with rclpy's incompatible-QoS event callbacks: an event
    handler on the EventsExecutor that spins the message path halved the loop's
    blocks/s here (bench/loop.py's lockstep, separate processes: 712 against 1300
    blocks/s without handlers), while the graph tells the same off the message
    path. The watched entities get no event handlers at all for that reason.
    """

    def __init__(self, node: Node, *, period_s: float = 1.0) -> None:
        self.node = node
        self.entities: list[tuple[str, str, Any]] = []  # (topic, side, publisher|subscription)
        self.problems: dict[str, DiagnosticStatus] = {}
        self.diag = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        node.create_timer(period_s, self.check, clock=STEADY)

    def watch(self, topic: str, side: str, entity: Any) -> Any:
        self.entities.append((topic, side, entity))
        return entity

    def check(self) -> None:
        for topic, side, entity in self.entities:
            ours = as_matched(entity.qos_profile)
            peers = (self.node.get_publishers_info_by_topic(topic) if side == "subscription"
                     else self.node.get_subscriptions_info_by_topic(topic))
            bad = []
            for info in peers:
                pub, sub = (info.qos_profile, ours) if side == "subscription" \
                    else (ours, info.qos_profile)
                if qos_check_compatible(pub, sub)[0] == QoSCompatibility.ERROR:
                    bad.append((incompatible_policy(pub, sub), info.node_name))
            for policy in sorted({b[0] for b in bad}):
                self._report(topic, side, policy, sorted(n for pol, n in bad if pol == policy))

    def _report(self, topic: str, side: str, policy: str, peers: list[str]) -> None:
        other = "publisher" if side == "subscription" else "subscription"
        key = f"{topic} {side} {policy}"
        text = (f"incompatible QoS on {topic}: {other}(s) of {', '.join(peers)} do not match "
                f"this node's {side} (policy {policy}); no message flows between them")
        if key not in self.problems:
            self.node.get_logger().warn(text + f" (override with qos_overrides.{topic}."
                                        f"{side}.{policy.lower()})")
        elif self.problems[key].message == text:
            return
        st = DiagnosticStatus(name=f"{self.node.get_name()}: qos {topic} {side}",
                              hardware_id="vabh", level=DiagnosticStatus.WARN, message=text)
        st.values = [KeyValue(key="topic", value=topic), KeyValue(key="policy", value=policy),
                     KeyValue(key="peers", value=", ".join(peers))]
        self.problems[key] = st
        self.publish()

    def publish(self, extra: list[DiagnosticStatus] | None = None) -> None:
        arr = DiagnosticArray(status=[*(extra or []), *self.problems.values()])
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


def incompatible_policy(pub: QoSProfile, sub: QoSProfile) -> str:
    """The policy by which ``pub`` offers less than ``sub`` requests."""
    if pub.reliability == ReliabilityPolicy.BEST_EFFORT and \
            sub.reliability == ReliabilityPolicy.RELIABLE:
        return "RELIABILITY"
    if pub.durability == DurabilityPolicy.VOLATILE and \
            sub.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return "DURABILITY"
    if pub.deadline > sub.deadline:
        return "DEADLINE"
    return "LIVELINESS"


NO_EVENTS_SUB = SubscriptionEventCallbacks(use_default_callbacks=False)
NO_EVENTS_PUB = PublisherEventCallbacks(use_default_callbacks=False)


def block_subscription(node: Node, topic: str, callback: Any, watch: QosWatch, *,
                       raw: bool = False) -> Any:
    """A SignalBlock subscription with vabh's QoS, overridable and watched."""
    sub = node.create_subscription(SignalBlock, topic, callback, copy.copy(BLOCK_SUB_QOS),
                                   raw=raw, qos_overriding_options=OVERRIDABLE,
                                   event_callbacks=NO_EVENTS_SUB)
    return watch.watch(node.resolve_topic_name(topic), "subscription", sub)


class StartupError(Exception):
    """A node cannot start with the parameters it was given."""


def descriptor(name: str, spec: vp.Spec) -> ParameterDescriptor:
    """ROS parameter descriptor (range, unit, description) from a vabh_core Spec."""
    d = ParameterDescriptor(name=name, description=f"{spec.description}"
                            + (f" [{spec.unit}]" if spec.unit else ""))
    if isinstance(spec.default, bool | str | list):
        return d
    if isinstance(spec.default, int):
        lo = int(spec.lo) if spec.lo is not None else -(2**63)
        hi = int(spec.hi) if spec.hi is not None else 2**63 - 1
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=0)]
    else:
        f_lo = float(spec.lo) if spec.lo is not None else -float("inf")
        f_hi = float(spec.hi) if spec.hi is not None else float("inf")
        d.floating_point_range = [FloatingPointRange(from_value=f_lo, to_value=f_hi, step=0.0)]
    return d


def declare(node: Node, specs: dict[str, vp.Spec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their validated values.

    Raises StartupError naming the key for an override of an unknown name or a bad value.
    """
    for name, spec in specs.items():
        try:
            node.declare_parameter(name, spec.default, descriptor(name, spec))
        except (rclpy.exceptions.InvalidParameterValueException,
                rclpy.exceptions.InvalidParameterTypeException) as exc:
            raise StartupError(f"{node.get_name()}: {name}: {exc}") from exc
    values = {}
    for name, spec in specs.items():
        v = node.get_parameter(name).value
        try:
            values[name] = spec.check(name, list(v) if isinstance(v, tuple | list | np.ndarray)
                                      else v)
        except vp.ParamsError as exc:
            raise StartupError(f"{node.get_name()}: {exc}") from exc
    return values


def check_overrides(node: Node, known: set[str]) -> None:
    """Refuse parameter overrides (params file, -p) that no spec declares."""
    unknown = sorted(k for k in set(node._parameter_overrides) - known - {"use_sim_time"}
                     if not k.startswith(QOS_PREFIX))
    if unknown:
        raise StartupError(f"{node.get_name()}: unknown parameter(s) {', '.join(unknown)}")


def io_overrides(node: Node) -> list[Parameter]:
    """The overrides a helper node of ``node`` (its message path) must share with it:
    the QoS overrides of the topics it holds, and ``use_sim_time``."""
    return [p for name, p in node._parameter_overrides.items()
            if name.startswith(QOS_PREFIX) or name == "use_sim_time"]


def set_time(stamp, t_s: float) -> None:
    """Write ``t_s`` seconds into a builtin_interfaces/Time (sec, nanosec)."""
    stamp.sec, stamp.nanosec = divmod(int(round(t_s * 1e9)), 1_000_000_000)


def samples_at(stamp, sample_rate: float) -> int:
    """Sample index of a builtin_interfaces/Time."""
    return int(round((stamp.sec + stamp.nanosec * 1e-9) * sample_rate))


def block(first_sample: int, sample_rate: float, data: np.ndarray) -> SignalBlock:
    m = SignalBlock()
    set_time(m.header.stamp, first_sample / sample_rate)
    m.first_sample = int(first_sample)
    m.sample_rate = float(sample_rate)
    m.data = data.astype(np.float64, copy=False)
    return m


class BlockPublisher:
    """Publishes SignalBlocks from one reused message (publish serializes at once):
    building a message and its header costs more than the numerics of a block."""

    def __init__(self, node: Node, topic: str, watch: QosWatch) -> None:
        self.pub = node.create_publisher(SignalBlock, topic, copy.copy(BLOCK_QOS),
                                         qos_overriding_options=OVERRIDABLE,
                                         event_callbacks=NO_EVENTS_PUB)
        watch.watch(node.resolve_topic_name(topic), "publisher", self.pub)
        self.msg = SignalBlock()

    def publish(self, first_sample: int, sample_rate: float, data: np.ndarray) -> None:
        m = self.msg
        set_time(m.header.stamp, first_sample / sample_rate)
        m.first_sample = first_sample
        m.sample_rate = sample_rate
        m.data = data
        self.pub.publish(m)

    def get_subscription_count(self) -> int:
        return self.pub.get_subscription_count()


def block_data(m: SignalBlock) -> np.ndarray:
    return np.asarray(m.data, dtype=np.float64)


class Stopper:
    """SIGINT/SIGTERM set a flag so the loop ends and the node cleans up."""

    def __init__(self) -> None:
        self.stop = False
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, *_: object) -> None:
        self.stop = True


def init() -> Stopper:
    rclpy.init(args=sys.argv, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    return Stopper()


def spin(nodes: list[Node], stopper: Stopper, *, background: Sequence[Node] = ()) -> None:
    """Spin ``nodes`` on one EventsExecutor in a spin_once loop (its spin() ignores
    signals, ROS_NOTES) until stopped; ``background`` nodes (configuration,
    parameter services) get a SingleThreadedExecutor in a thread of their own."""
    ex = rclpy.experimental.EventsExecutor()
    for n in nodes:
        ex.add_node(n)
    bg = thread = None
    if background:
        bg = rclpy.executors.SingleThreadedExecutor()
        for n in background:
            bg.add_node(n)
        thread = threading.Thread(target=_spin_bg, args=(bg, stopper), daemon=True)
        thread.start()
    try:
        while rclpy.ok() and not stopper.stop:
            ex.spin_once(timeout_sec=0.05)
    finally:
        stopper.stop = True
        if thread is not None and bg is not None:
            thread.join(timeout=5.0)
            bg.shutdown()
        ex.shutdown()


def _spin_bg(ex, stopper: Stopper) -> None:
    while rclpy.ok() and not stopper.stop:
        try:
            ex.spin_once(timeout_sec=0.05)
        except Exception:  # shutdown raced with the wait: nothing left to serve
            return


def run_node(factory, *, split_io: bool = False) -> int:
    """Console-script body: build the node, spin until SIGINT/SIGTERM, exit code."""
    stopper = init()
    try:
        node = factory()
    except (StartupError, vp.ParamsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        if split_io:  # message path on node.io, parameters on node
            spin([node.io], stopper, background=[node])
        else:
            spin([node], stopper)
        close = getattr(node, "close", None)
        if close:
            close()
    finally:
        if split_io:
            node.io.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0

