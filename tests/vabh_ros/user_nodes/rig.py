"""A user's own rig, written as a user would: rclpy defaults, no vabh code.

Publishes a periodic multisine and the response of a two-resonance system to it
as SignalBlocks on ``excitation`` and ``acceleration``, and ControllerStates on
``controller_state``, all with the default QoS: the controller off, then on from
sample ``--switch`` (its effect: the response halved, so 6.02 dB at every
resonance). One block of both signals is never sent (``--drop``). Listens to the
monitor's ``/vabh_monitor/attenuation`` (default QoS) and writes the last message
of each configuration as JSON.

    python rig.py OUT.json [--drop BLOCK]
"""

import argparse
import json
import time

import numpy as np
import rclpy
import scipy.signal as sig
from rclpy.node import Node
from vabh_msgs.msg import Attenuation, ControllerState, SignalBlock

ap = argparse.ArgumentParser()
ap.add_argument("out")
ap.add_argument("--drop", type=int, default=-1)
args = ap.parse_args()

FS, N_PERIOD, BLOCK = 2000.0, 1000, 100  # a 0.5 s period: lines 2 Hz apart
SWITCH, TOTAL = 8000, 16000
rng = np.random.default_rng(7)
spec = np.zeros(N_PERIOD // 2 + 1, complex)
spec[1:201] = np.exp(2j * np.pi * rng.random(200))  # 2 .. 400 Hz
period = np.fft.irfft(spec, N_PERIOD)
x = np.tile(period / np.abs(period).max(), TOTAL // N_PERIOD)
b1, a1 = sig.iirpeak(60.0, 30.0, fs=FS)
b2, a2 = sig.iirpeak(200.0, 30.0, fs=FS)
y = sig.lfilter(b1, a1, x) + sig.lfilter(b2, a2, x)
y[SWITCH:] *= 0.5  # the controller's effect

rclpy.init()
node = Node("users_rig")
exc = node.create_publisher(SignalBlock, "excitation", 10)
acc = node.create_publisher(SignalBlock, "acceleration", 10)
state = node.create_publisher(ControllerState, "controller_state", 10)
got = {}
node.create_subscription(Attenuation, "/vabh_monitor/attenuation",
                         lambda m: got.__setitem__(m.config_id, {
                             "periods": m.periods, "frequency_hz": list(m.frequency_hz),
                             "measured_db": list(m.measured_db)}), 10)
end = time.monotonic() + 60
while (acc.get_subscription_count() < 1 or state.get_subscription_count() < 1
       or node.count_publishers("/vabh_monitor/attenuation") < 1) and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)


def announce(cid, enabled, first):
    m = ControllerState()
    m.config_id, m.enabled, m.effective_from_sample, m.status = cid, enabled, first, "ok"
    m.parameters = json.dumps({"enabled": enabled})
    state.publish(m)


announce(0, False, 0)
for k, lo in enumerate(range(0, TOTAL, BLOCK)):
    if lo == SWITCH:
        announce(1, True, SWITCH)
    if k != args.drop:
        for pub, data in ((exc, x), (acc, y)):
            m = SignalBlock()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(lo / FS * 1e9), 10**9)
            m.first_sample, m.sample_rate = lo, FS
            m.data = data[lo:lo + BLOCK].tolist()
            pub.publish(m)
    rclpy.spin_once(node, timeout_sec=0.0)
    time.sleep(0.01)
end = time.monotonic() + 20
while time.monotonic() < end and got.get(1, {}).get("periods", 0) < 3:
    rclpy.spin_once(node, timeout_sec=0.1)
with open(args.out, "w") as fh:
    json.dump(got, fh)
node.destroy_node()
rclpy.shutdown()
