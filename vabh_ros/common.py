"""What every vabh node shares: QoS, parameter declaration from vabh_core's
specs, block messages, executor loop and clean shutdown on SIGINT/SIGTERM."""

from __future__ import annotations

import contextlib
import copy
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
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
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # the graph's name of an endpoint whose node it has not seen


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
        node.create_timer(0.2, self._tick, clock=STEADY)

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




def block_subscription(node: Node, topic: str, callback: Any, watch: QosWatch, *,
                       raw: bool = False) -> Any:
    """A SignalBlock subscription with vabh's QoS, overridable and watched."""
    return watch.subscription(node, SignalBlock, topic, callback, copy.copy(BLOCK_SUB_QOS),
                              raw=raw, qos_overriding_options=OVERRIDABLE)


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
    overrides = node._parameter_overrides
    for name, spec in specs.items():
        ov = overrides.get(name)
        if ov is not None and isinstance(spec.default, float) and type(ov.value) is int:
            overrides[name] = Parameter(name, value=float(ov.value))  # -p x:=2 for a double
        # an empty list has no ROS type of its own: declare it a double array, unset
        default = Parameter.Type.DOUBLE_ARRAY if spec.default == [] else spec.default
        try:
            node.declare_parameter(name, default, descriptor(name, spec))
        except (rclpy.exceptions.InvalidParameterValueException,
                rclpy.exceptions.InvalidParameterTypeException) as exc:
            raise StartupError(f"{node.get_name()}: {name}: {exc}") from exc
    values = {}
    for name, spec in specs.items():
        try:
            v = node.get_parameter(name).value
        except rclpy.exceptions.ParameterUninitializedException:
            v = spec.default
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
        self.pub = watch.publisher(node, SignalBlock, topic, copy.copy(BLOCK_QOS),
                                   qos_overriding_options=OVERRIDABLE)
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


_NO_WAIT = Duration(seconds=0)


def wait_for_acks(publishers: Sequence[Any], timeout_s: float, *, poll_s: float = 0.0005
                  ) -> bool:
    """True once every subscriber of every rclpy publisher in ``publishers`` has
    acknowledged what it was sent, False after ``timeout_s``. Polled with a zero timeout
    and a sleep between: rclpy's own wait holds the interpreter while it waits, which
    starved a node's other threads (a set's synthesis took 30 s instead of 1 s)."""
    end = time.monotonic() + timeout_s
    pending = list(publishers)
    while True:
        pending = [p for p in pending if not p.wait_for_all_acked(_NO_WAIT)]
        if not pending:
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(poll_s)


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


def spin(nodes: list[Node], stopper: Stopper, *, background: Sequence[Node] = (),
         until: Any = None) -> None:
    """Spin ``nodes`` on one EventsExecutor in a spin_once loop (its spin() ignores
    signals, ROS_NOTES) until stopped, or until ``until()`` is true; ``background``
    nodes (configuration, parameter services) get a SingleThreadedExecutor in a
    thread of their own."""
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
        while rclpy.ok() and not stopper.stop and not (until is not None and until()):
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


def refused(node: Node, exc: Exception, flat: dict, changes: dict) -> Any:
    """A refused parameter change: logged, and its reason for the caller; an unstable
    loop names the settings it was computed with."""
    from rcl_interfaces.msg import SetParametersResult

    from vabh_core.errors import MarginError, UnstableLoopError

    reason = str(exc)
    if isinstance(exc, UnstableLoopError | MarginError):
        reason = f"{exc} {vp.settings_text(flat, changes)}"
    node.get_logger().warn(f"parameter change refused: {reason}")
    return SetParametersResult(successful=False, reason=reason)


def answered(ex: Any, call: Any, *, timeout_s: float, retry_s: float = 1.0) -> Any:
    """The result of an idempotent service call (``call()`` returns its future), asked
    again every ``retry_s`` until one is answered, or None after ``timeout_s``.

    A client's ``wait_for_service`` sees the server's endpoints; the server can see the
    client's reply reader later, and a reply it sends before then is dropped ("failed to
    send response (timeout): client will not receive response", seen on a loaded
    machine). A read asked again costs nothing, so the first calls are reads.
    """
    end = time.monotonic() + timeout_s
    while True:
        fut = call()
        ex.spin_until_future_complete(fut, timeout_sec=max(0.0, min(retry_s,
                                                                     end - time.monotonic())))
        if fut.done():
            return fut.result()
        fut.cancel()
        if time.monotonic() >= end:
            return None


def parameters_answer(ex: Any, client: Any, *, timeout_s: float = 30.0) -> bool:
    """Once a node's parameter services are seen: a read of them is answered (see
    :func:`answered`), so that a set, which cannot be asked twice, is too."""
    return answered(ex, lambda: client.get_parameters(["use_sim_time"]),
                    timeout_s=timeout_s) is not None


@contextlib.contextmanager
def cli_node(name: str) -> Iterator[tuple[Node, Any]]:
    """A command-line tool's own node and executor, shut down on the way out."""
    rclpy.init()
    node = rclpy.create_node(name)
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def command_line_overrides(node_name: str, argv: Sequence[str] | None = None
                           ) -> list[Parameter]:
    """The ``-p NAME:=VALUE`` (or ``-p NODE:NAME:=VALUE``) of the command line's ROS args.

    ROS 2's rule is that these override every params file, but rcl keeps them as
    ``/**`` entries, so a node-specific key of a params file beats them. Handing
    them to the node as its own ``parameter_overrides`` restores the rule. Values
    are read as YAML, as rcl reads them.
    """
    import yaml

    argv = list(sys.argv if argv is None else argv)
    out: dict[str, Parameter] = {}
    inside = False
    for i, a in enumerate(argv):
        if a == "--ros-args":
            inside = True
        elif a == "--":
            inside = False
        elif inside and a in ("-p", "--param") and i + 1 < len(argv) and ":=" in argv[i + 1]:
            key, text = argv[i + 1].split(":=", 1)
            node, _, name = key.rpartition(":")
            if node and node.lstrip("/") != node_name:
                continue
            try:
                value = yaml.safe_load(text) if text else ""
            except yaml.YAMLError:
                value = text
            out[name] = Parameter(name, value=value)
    return list(out.values())


def section_overrides(argv: Sequence[str], sections: Sequence[str], specs: dict
                      ) -> list[Parameter]:
    """The ``sections`` of the params files on the command line (``--params-file``), as
    overrides of this node's own names in ``specs``, later sections winning: a node that
    reads another node's section (vabh_rt the controller's, the monitor the excitation's)
    with the same file the loop runs on."""
    from pathlib import Path

    import yaml

    argv = list(argv)
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]
    out: dict[str, Any] = {}
    for section in sections:
        for f in files:
            try:
                doc = yaml.safe_load(Path(f).read_text()) or {}
            except (OSError, yaml.YAMLError):
                continue  # rcl reports an unreadable file itself
            body = (doc.get(section) or doc.get("/" + section) or {}).get("ros__parameters")
            for k, v in vp.flatten(body or {}).items():
                if k in specs:
                    out[k] = v
    return [Parameter(k, value=v) for k, v in out.items()]


STATE_SUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                           history=HistoryPolicy.KEEP_LAST, depth=100,
                           durability=DurabilityPolicy.VOLATILE)


def state_subscriptions(node: Node, callback: Any) -> list[Any]:
    """``controller_state`` twice: transient local, for the configurations so far from a
    latched publisher (vabh's), and volatile, which a publisher with rclpy's default QoS
    matches (it cannot serve the first). A message may come on both: the callback is
    idempotent (a state is known by its ``config_id``). The first's refusal of a
    volatile publisher is expected and silenced."""
    from vabh_msgs.msg import ControllerState

    quiet = SubscriptionEventCallbacks(incompatible_qos=lambda _i: None,
                                       use_default_callbacks=False)
    return [node.create_subscription(ControllerState, "controller_state", callback, qos,
                                     event_callbacks=quiet)
            for qos in (copy.copy(STATE_QOS), copy.copy(STATE_SUB_QOS))]


def run_node(factory, *, split_io: bool = False,
             overrides: list[Parameter] | None = None) -> int:
    """Console-script body: build the node, spin until SIGINT/SIGTERM, exit code.
    ``overrides``: the node's parameter overrides (default: the ``-p`` of the command
    line, :func:`command_line_overrides`)."""
    stopper = init()
    try:
        node = factory(parameter_overrides=command_line_overrides(factory.NAME)
                       if overrides is None else overrides)
    except (StartupError, vp.ParamsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        if split_io:  # message path on node.io, parameters on node
            spin([node.io], stopper, background=[node])
        else:
            spin([node], stopper, until=getattr(node, "finished", None))
        close = getattr(node, "close", None)
        if close:
            close()
    finally:
        if split_io:
            node.io.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0

