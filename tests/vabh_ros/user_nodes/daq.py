"""A user's DAQ node, written as a user would: rclpy defaults, no vabh code.

Publishes acceleration blocks (seeded noise) on ``acceleration`` with the
default QoS (or ``qos_profile_sensor_data`` with --best-effort), waits for the
controller's answer on ``control_force`` after each block, listens to
``/diagnostics``, and writes what it got as JSON.

    python daq.py OUT.json [--best-effort] [--blocks N] [--answer-timeout S]
"""

import argparse
import json
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from vabh_msgs.msg import SignalBlock

ap = argparse.ArgumentParser()
ap.add_argument("out")
ap.add_argument("--best-effort", action="store_true")
ap.add_argument("--blocks", type=int, default=40)
ap.add_argument("--block-size", type=int, default=20)
ap.add_argument("--answer-timeout", type=float, default=5.0)
args = ap.parse_args()

rclpy.init()
node = Node("user_daq")
pub = node.create_publisher(SignalBlock, "acceleration",
                            qos_profile_sensor_data if args.best_effort else 10)
forces = {}
diagnostics = []
node.create_subscription(SignalBlock, "control_force",
                         lambda m: forces.__setitem__(m.first_sample, list(m.data)), 10)
node.create_subscription(DiagnosticArray, "/diagnostics",
                         lambda m: diagnostics.extend(s.message for s in m.status), 10)


def spin_for(cond, seconds):
    end = time.monotonic() + seconds
    while not cond() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    return cond()


# the controller in the graph, then matched if the QoS allow (a best-effort DAQ is not)
spin_for(lambda: node.count_subscribers("acceleration") > 0, 60.0)
matched = spin_for(lambda: pub.get_subscription_count() > 0, 10.0)
spin_for(lambda: False, 1.0)  # let discovery settle on both sides
rng = np.random.default_rng(7)
sent = []
for k in range(args.blocks if matched else 0):
    m = SignalBlock()
    m.header.stamp = node.get_clock().now().to_msg()
    m.first_sample = k * args.block_size
    m.sample_rate = 100000.0
    m.data = rng.standard_normal(args.block_size).tolist()
    pub.publish(m)
    sent.append(list(m.data))
    if not spin_for(lambda k=k: k * args.block_size in forces, args.answer_timeout):
        break
spin_for(lambda: False, 1.5)  # /diagnostics comes once a second
with open(args.out, "w") as f:
    json.dump({"matched": matched, "sent": sent, "forces": forces,
               "diagnostics": diagnostics}, f)
node.destroy_node()
rclpy.try_shutdown()
