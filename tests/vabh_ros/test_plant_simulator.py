"""plant_simulator over real DDS, with a user's plain rclpy node on /clock."""

import sys
import time
from contextlib import ExitStack
from pathlib import Path

import rclpy
import rclpy.executors
from rosgraph_msgs.msg import Clock

from vabh_core import params
from vabh_ros.blocks import samples_at

from .conftest import started

BIN = Path(sys.executable).parent
HOLD = 2000  # samples: the loop stands here until the value changes


def _spin_until(ex, cond, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    return cond()


def test_a_held_loop_tells_a_late_clock_subscriber_where_it_stands(small_params, tmp_path):
    """A user's default /clock subscription made after the loop reached its hold hears
    the hold's time within seconds (before, a late one heard nothing until the next step,
    which no one would take: the bench waited 180 s for a first step so)."""
    fs = params.load(small_params).sample_rate_hz
    one = ["-p", "wait_for_subscribers:=1"]  # no recorder: the next node in the loop only
    nodes = {"excitation_generator": one, "vabh_controller": one,
             "plant_simulator": [*one, "-p", f"hold_at_sample:={HOLD}"]}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    with ExitStack() as stack:
        for name, extra in nodes.items():
            stack.enter_context(started([str(BIN / name), "--ros-args", "--params-file",
                                         str(small_params), *extra], tmp_path / f"{name}.log"))
        try:
            node = rclpy.create_node("user_clock_listener", context=ctx)
            ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            early: list[int] = []
            node.create_subscription(Clock, "/clock",
                                     lambda c: early.append(samples_at(c.clock, fs)), 10)
            # the controller's first synthesis on a loaded machine: up to the bench's START_S
            assert _spin_until(ex, lambda: HOLD in early, 180.0), early[-3:]
            late: list[int] = []
            node.create_subscription(Clock, "/clock",
                                     lambda c: late.append(samples_at(c.clock, fs)), 10)
            assert _spin_until(ex, lambda: late, 10.0), "no /clock to a late subscriber"
            assert set(late) == {HOLD} and max(early) == HOLD  # held: said again, not moved
            ex.shutdown()
            node.destroy_node()  # its readers gone with it: the next test's domain is clean
        finally:
            rclpy.try_shutdown(context=ctx)
