"""What every vabh node shares: QoS, parameter declaration from vabh_core's
specs, block messages, executor loop and clean shutdown on SIGINT/SIGTERM."""

from __future__ import annotations

import signal
import sys
import threading
from typing import Any

import numpy as np
import rclpy
import rclpy.exceptions
import rclpy.executors
import rclpy.experimental
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from vabh_msgs.msg import SignalBlock

from vabh_core import params as vp

# Transient local: a node that is discovered late (the plant, the controller or the
# recorder) still gets the blocks published before it matched, so start-up order
# neither deadlocks the lockstep loop nor loses the first blocks of the bag.
BLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=100)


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
        lo = float(spec.lo) if spec.lo is not None else -float("inf")
        hi = float(spec.hi) if spec.hi is not None else float("inf")
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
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
    unknown = sorted(set(node._parameter_overrides) - known - {"use_sim_time"})
    if unknown:
        raise StartupError(f"{node.get_name()}: unknown parameter(s) {', '.join(unknown)}")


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

    def __init__(self, node: Node, topic: str) -> None:
        self.pub = node.create_publisher(SignalBlock, topic, BLOCK_QOS)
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


def spin(nodes: list[Node], stopper: Stopper, *, background: list[Node] = ()) -> None:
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
        if thread is not None:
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

