"""Service clients of vabh's tools: a call asked again until answered, a tool's node."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

import rclpy
import rclpy.executors
from rclpy.node import Node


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
    """Once a node's parameter services are seen: a read of them and an empty set are
    answered (see :func:`answered`), so that a set, which cannot be asked twice, is too.

    Each service has its own reply topic, matched on its own: a read answered says
    nothing of the set's reply path. An empty set changes nothing (no callback runs),
    so it is asked again like a read (rmw_fastrtps issue 842: the set's reply lost on a
    loaded machine, after the reads had been answered)."""
    end = time.monotonic() + timeout_s
    if answered(ex, lambda: client.get_parameters(["use_sim_time"]),
                timeout_s=timeout_s) is None:
        return False
    return answered(ex, lambda: client.set_parameters([]),
                    timeout_s=max(0.0, end - time.monotonic())) is not None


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
