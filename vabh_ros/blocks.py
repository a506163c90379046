"""The loop's messages: SignalBlock built, published from one reused message, read,
stamped on the run's simulated time; controller_state built from a configuration and
subscribed the two ways a publisher can offer it."""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from vabh_msgs.msg import ControllerState, SignalBlock

from .qos import BLOCK_QOS, BLOCK_SUB_QOS, OVERRIDABLE, STATE_QOS, STATE_SUB_QOS, QosWatch

if TYPE_CHECKING:
    from vabh_core.control.configuration import Configuration


def block_subscription(node: Node, topic: str, callback: Any, watch: QosWatch, *,
                       raw: bool = False) -> Any:
    """A SignalBlock subscription with vabh's QoS, overridable and watched."""
    return watch.subscription(node, SignalBlock, topic, callback, copy.copy(BLOCK_SUB_QOS),
                              raw=raw, qos_overriding_options=OVERRIDABLE)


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


def controller_state(c: Configuration, effective_from_sample: int, sample_rate: float,
                     status: str, *, order: int | None = None) -> ControllerState:
    """The ``controller_state`` message of configuration ``c`` (both controller nodes'):
    stamped at the sample it takes effect from, its controller values as JSON, its margins
    (NaN where infinite), ``order`` (default the controller's) and ``status``."""
    s = ControllerState()
    set_time(s.header.stamp, effective_from_sample / sample_rate)
    s.config_id = c.config_id
    s.enabled = c.enabled
    s.parameters = json.dumps(c.controller_values())
    s.order = c.controller.order if order is None else order
    s.gain_margin_db, s.phase_margin_deg, s.delay_margin_s = (
        math.nan if v is None else float(v) for v in c.margin_values())
    s.effective_from_sample = int(effective_from_sample)
    s.status = status
    return s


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
    return not unacknowledged(publishers, timeout_s, poll_s=poll_s)


def unacknowledged(publishers: Sequence[Any], timeout_s: float, *, poll_s: float = 0.0005
                   ) -> list[Any]:
    """The publishers of ``publishers`` whose subscribers have not all acknowledged what
    they were sent after ``timeout_s`` (:func:`wait_for_acks`); empty once they have."""
    end = time.monotonic() + timeout_s
    pending = list(publishers)
    while True:
        pending = [p for p in pending if not p.wait_for_all_acked(_NO_WAIT)]
        if not pending or time.monotonic() >= end:
            return pending
        time.sleep(poll_s)


def block_data(m: SignalBlock) -> np.ndarray:
    return np.asarray(m.data, dtype=np.float64)


def state_subscriptions(node: Node, callback: Any) -> list[Any]:
    """``controller_state`` twice: transient local, for the configurations so far from a
    latched publisher (vabh's), and volatile, which a publisher with rclpy's default QoS
    matches (it cannot serve the first). A message may come on both: the callback is
    idempotent (a state is known by its ``config_id``). The first's refusal of a
    volatile publisher is expected and silenced."""
    quiet = SubscriptionEventCallbacks(incompatible_qos=lambda _i: None,
                                       use_default_callbacks=False)
    return [node.create_subscription(ControllerState, "controller_state", callback, qos,
                                     event_callbacks=quiet)
            for qos in (copy.copy(STATE_QOS), copy.copy(STATE_SUB_QOS))]
