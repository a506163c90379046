"""A node's process: ROS initialized without its signal handlers, spun until
SIGINT/SIGTERM, its exit code."""

from __future__ import annotations

import signal
import sys
import threading
import traceback
import weakref
from collections.abc import Sequence
from typing import Any

import rclpy
import rclpy.executors
import rclpy.experimental
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription

from vabh_core import params as vp

_STEADY: weakref.WeakKeyDictionary[Node, Clock] = weakref.WeakKeyDictionary()


def steady(node: Node) -> Clock:
    """The node's own steady clock, for timers that must run when sim time stops. One a
    node, not one a process: the EventsExecutor warns past 7 timers on one clock ("the
    number of timers associated with this clock is large"), which composed nodes reach."""
    if node not in _STEADY:
        _STEADY[node] = Clock(clock_type=ClockType.STEADY_TIME)
    return _STEADY[node]


RESCUE_S = 0.1  # how often what the EventsExecutor left in a reader is taken (serve_pending)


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
    thread of their own. A stop then winds the nodes up (:func:`wind_up`: at most
    DRAIN_S more, after the background thread's end, at most 5 s)."""
    ex = rclpy.experimental.EventsExecutor()
    rescued = {n.get_name(): 0 for n in nodes}
    for n in nodes:  # the timer before the node joins the executor: it sees every entity
        n.create_timer(RESCUE_S, _rescuer(n, rescued), clock=steady(n))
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
        try:
            if thread is not None:
                thread.join(timeout=5.0)  # the services stop before the message path winds up
            wind_up(nodes, background)
            for n in nodes:
                if rescued[n.get_name()]:
                    n.get_logger().info(f"{rescued[n.get_name()]} message(s) or request(s) "
                                        "taken by the rescue timer, not by the executor "
                                        "(serve_pending)")
        finally:
            if bg is not None:
                bg.shutdown()
            ex.shutdown()


DRAIN_S = 3.0  # at a stop: how long a node waits for its subscribers to have its last messages
_NOT_DRAINED = ("/rosout", "/parameter_events")  # the logs' and parameters' own: not the run's


def wind_up(nodes: Sequence[Node], background: Sequence[Node] = (), *,
            timeout_s: float = DRAIN_S) -> bool:
    """At a stop: what waits in the readers of ``nodes`` is handled (a controller answers
    the block that came with the SIGINT, a recorder writes it; a node with a ``stopping``
    flag has it set first: the plant steps no further), then every reliable publisher of
    them and of ``background`` waits until its subscribers have acknowledged all it sent,
    at most ``timeout_s`` (a lost packet is sent again meanwhile). So with its consumers
    stopped last (the bench stops the recorder last) a run loses no message to the stop.
    False (and said in the log) when a subscriber did not acknowledge in time, or the
    nodes were gone already (a stop that raced the process's shutdown)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    from .blocks import unacknowledged  # blocks -> qos -> process: imported when used

    for n in nodes:
        if hasattr(n, "stopping"):
            n.stopping = True
    for _ in range(10):  # composed nodes feed one another: until a pass takes nothing
        try:
            if not sum(serve_pending(n) for n in nodes):
                break
        except Exception:  # a callback's bug at the stop: said, and the stop goes on
            traceback.print_exc()
            break
    try:
        pubs = [p for n in (*nodes, *background) for p in list(n.publishers)
                if p.topic_name not in _NOT_DRAINED]
        late = unacknowledged(pubs, timeout_s, poll_s=0.005)
        if late:
            topics = ", ".join(sorted({p.topic_name for p in late}))
            nodes[0].get_logger().warn(f"stopped with messages on {topics} not acknowledged "
                                       f"by every subscriber within {timeout_s:g} s")
    except (InvalidHandle, _rclpy.RCLError):  # destroyed or shut down meanwhile
        return False
    return not late


def serve_pending(node: Node) -> int:
    """Handle what waits in ``node``'s readers and no callback took: each message through
    its subscription's callback, each request through its service, in arrival order;
    how many.

    rclpy's EventsExecutor takes as many messages (requests) as the middleware's event
    counted; should the count fall short, the rest waits until the next one arrives, and
    in a lockstep loop none does (a run stalled with the generator short of a /clock the
    plant had sent). Called from a timer of the same executor, so never beside the
    entity's own callback; with nothing left over it costs one empty take per entity."""
    n = 0
    try:
        for sub in list(node.subscriptions):
            while True:
                with sub.handle:
                    info = sub.handle.take_message(sub.msg_type, sub.raw)
                if info is None:
                    break
                with_info = sub._callback_type is Subscription.CallbackType.WithMessageInfo
                sub.callback(*(info if with_info else info[:1]))
                n += 1
        for srv in list(node.services):
            types: Any = srv.srv_type  # a generated service class: Request and Response
            while True:
                with srv.handle:
                    request, header = srv.handle.service_take_request(types.Request)
                if header is None:
                    break
                srv.send_response(srv.callback(request, types.Response()), header)
                n += 1
    except InvalidHandle:  # destroyed while shutting down: nothing left to serve
        pass
    return n


def _rescuer(node: Node, counts: dict[str, int]):
    def rescue() -> None:
        counts[node.get_name()] += serve_pending(node)
    return rescue


def _spin_bg(ex, stopper: Stopper) -> None:
    while rclpy.ok() and not stopper.stop:
        try:
            ex.spin_once(timeout_sec=0.05)
        except Exception:
            if not rclpy.ok() or stopper.stop:
                return  # shutdown raced with the wait: nothing left to serve
            # a callback's bug: said in the node's log, and the services go on serving
            traceback.print_exc()



def run_node(factory, *, split_io: bool = False,
             overrides: list[Parameter] | None = None) -> int:
    """Console-script body: build the node, spin until SIGINT/SIGTERM, close it (its
    ``close()``, if it has one, however the spin ends), exit code.
    ``split_io``: the message path on ``node.io``, spun here, the node's parameters and
    lifecycle on a thread of their own (vabh_controller, vabh_rt).
    ``overrides``: the node's parameter overrides (default: the ``-p`` of the command
    line, :func:`command_line_overrides`)."""
    from .parameters import StartupError, command_line_overrides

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
    finally:
        close = getattr(node, "close", None)
        if close:
            close()
        if split_io:
            node.io.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
