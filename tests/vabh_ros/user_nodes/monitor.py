"""A user's monitor node, written as a user would: rclpy defaults, no vabh code.

Subscribes to every vabh topic with the default QoS (depth 10), or with
``qos_profile_sensor_data`` (--sensor-data), prints "ready", and writes the
first_sample of every block (and the number of other messages) it received
once every block topic has begun and nothing has come for IDLE seconds (with
--publishers-gone: and the block topics' publishers have gone), or on SIGINT/SIGTERM.

    python monitor.py OUT.json [--sensor-data] [--idle S] [--publishers-gone]
"""

import argparse
import json
import signal
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from vabh_msgs.msg import ControllerState, SignalBlock

ap = argparse.ArgumentParser()
ap.add_argument("out")
ap.add_argument("--sensor-data", action="store_true")
ap.add_argument("--idle", type=float, default=10.0)
ap.add_argument("--publishers-gone", action="store_true",
                help="idle counts only once the block topics have no publisher left")
args = ap.parse_args()

rclpy.init()
node = Node("user_monitor_be" if args.sensor_data else "user_monitor")
qos = qos_profile_sensor_data if args.sensor_data else 10
blocks = {t: [] for t in ("excitation", "acceleration", "control_force")}
counts = {"controller_state": 0, "/clock": 0, "/diagnostics": 0}
for t in blocks:
    node.create_subscription(SignalBlock, t, lambda m, t=t: blocks[t].append(m.first_sample), qos)
for t, cls in (("controller_state", ControllerState), ("/clock", Clock),
               ("/diagnostics", DiagnosticArray)):
    node.create_subscription(cls, t, lambda m, t=t: counts.__setitem__(t, counts[t] + 1), qos)
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
print("ready", flush=True)
# The run is over once every block topic has begun (the excitation's first blocks can
# come seconds before the plant is up) and nothing came for --idle seconds; with
# --publishers-gone, only once their publishers have gone too: a pause between two
# segments (a set being synthesized, on a loaded machine for seconds) is not the end.
# Ten minutes at most.
start, last, seen = time.monotonic(), time.monotonic(), 0
try:
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.1)
        n = sum(map(len, blocks.values()))
        if n != seen:
            seen, last = n, time.monotonic()
        now = time.monotonic()
        over = (all(blocks.values()) and now - last > args.idle
                and not (args.publishers_gone and any(node.count_publishers(t) for t in blocks)))
        if over or now - start > 600.0:
            break
# rclpy's SIGINT handler shuts the context down: spin_once then raises
# ExternalShutdownException, or the KeyboardInterrupt arrives between two spins
except (KeyboardInterrupt, ExternalShutdownException):
    pass
with open(args.out, "w") as f:
    json.dump({"blocks": blocks, "counts": counts}, f)
