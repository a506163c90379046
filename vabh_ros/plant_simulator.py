"""plant_simulator: the experimental plant, stepped in lockstep; owns simulated time.

Block k (samples kB .. kB+B-1) is computed only when the excitation for block
k and the control force of block k-1 are in (block -1: zero), so the loop
delay is exactly one block whatever the wall clock does. Publishes
``acceleration`` and ``/clock`` (every ``clock_every_blocks`` blocks: each
/clock message costs every Python subscriber a callback; and whenever it waits for
excitation, which the generator sends up to ``lead_samples`` ahead of the last /clock
it saw, so that no value of the two stalls the loop); ``real_time_factor`` 0 runs as fast as
possible, 1 paces to the wall clock; ``duration_s`` > 0 stops after that much
simulated time; ``hold_at_sample`` > 0 waits before the block that starts
there (a /clock says where) until the value changes, so that whoever holds the
loop can change the controller on an exact sample. The /clock of a hold (and of the
end) comes once the controller's answer to the last block before it is in, so that a
set made then, or a stop, follows every block before it. While held or done it says the
same /clock again each second (as a paused simulator does): a node that subscribes
late, or whose match came after the loop reached the hold, learns where the loop
stands instead of waiting for a step that no one will take. It owns the clock: its own
``use_sim_time`` stays false (it never reads ROS time), every other node may
follow ``/clock``.
"""

from __future__ import annotations

import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from vabh_msgs.msg import SignalBlock

from vabh_core import params as vp
from vabh_core.control.loop import discretize_plant, plant_filter
from vabh_core.model.structures import experimental_plant
from vabh_core.records.bags import FORCE_TOPIC
from vabh_core.signals.sensors import acceleration_rng, force_rng

from .blocks import BlockPublisher, block_data, block_subscription, set_time, wait_for_acks
from .parameters import check_overrides, declare
from .process import run_node, steady
from .qos import CLOCK_QOS, HELD_CLOCK_S, QosWatch

OWN = vp.PLANT_SPECS
CLOSE_S = 5.0  # exit_at_end: how long the end's /clock waits for the last block's answer


class PlantSimulator(Node):
    NAME = "plant_simulator"

    def __init__(self, **kw) -> None:
        super().__init__(self.NAME, **kw)
        shared = declare(self, vp.SHARED_SPECS)
        own = declare(self, OWN)
        check_overrides(self, set(vp.SHARED_SPECS) | set(OWN))
        cfg = vp.config_from_nodes({vp.SHARED: shared})
        self.fs, self.B = cfg.sample_rate_hz, cfg.block_size
        self.rtf, self.n_end = own["real_time_factor"], int(round(own["duration_s"] * self.fs))
        self.hold = own["hold_at_sample"]
        self.exit_at_end = own["exit_at_end"]
        self.n_subs = own["wait_for_subscribers"]
        self.clock_every = own["clock_every_blocks"]
        self.extra = own["extra_delay_blocks"] * self.B
        self.noise = own["sensor_noise_m_s2"]
        self.rng = acceleration_rng(own["noise_seed"])
        self.force_noise = own["force_noise_n"]
        self.force_rng = force_rng(own["noise_seed"])
        self.started = False
        self._done_reported = False
        self._closing_clock = -1  # the k whose hold/end /clock was said (once, at closing)
        self._starved_clock = -1  # the k whose /clock was said waiting for excitation
        self._done_at = float("inf")  # when the end was reached (monotonic)
        self.stopping = False
        self.filter = plant_filter(discretize_plant(experimental_plant(cfg), self.fs))
        self.k = 0
        self._exc = np.zeros(0)  # excitation samples from index _exc_start on
        self._exc_start = 0
        self._ctrl: dict[int, np.ndarray] = {}
        self._t0 = None
        self.qos = QosWatch(self)
        self.pub = BlockPublisher(self, "acceleration", self.qos)
        self.force_pub = BlockPublisher(self, FORCE_TOPIC, self.qos) \
            if own["measure_force"] else None
        self.clock = self.qos.publisher(self, Clock, "/clock", CLOCK_QOS)
        block_subscription(self, "excitation", self.on_excitation, self.qos)
        block_subscription(self, "control_force", self.on_control, self.qos)
        self.add_on_set_parameters_callback(self.on_set)
        # wall-clock timers (steady: a use_sim_time from a /** section would freeze them on
        # the plant's own /clock, which stands still exactly when they are needed)
        self._wait_timer = self.create_timer(0.05, self.step, clock=steady(self))
        self.create_timer(HELD_CLOCK_S, self._idle_clock, clock=steady(self))
        self.get_logger().info(f"plant: {len(self.filter.x) // 2} modes, fs {self.fs:g} Hz, "
                               f"block {self.B} samples")

    def on_set(self, parameters) -> SetParametersResult:
        """duration_s and real_time_factor may change while running (the bench ends runs so)."""
        new = {}
        for p in parameters:
            if p.name not in OWN:
                return SetParametersResult(successful=False,
                                           reason=f"{p.name} cannot be changed while running")
            try:
                new[p.name] = OWN[p.name].check(p.name, p.value)
            except vp.ParamsError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if "duration_s" in new:
            self.n_end = int(round(new["duration_s"] * self.fs))
        if "wait_for_subscribers" in new:
            self.n_subs = new["wait_for_subscribers"]
        if "real_time_factor" in new:
            self.rtf, self._t0 = new["real_time_factor"], None
        if "hold_at_sample" in new:
            was_held = self.held()
            self.hold = new["hold_at_sample"]
            if was_held and not self.held():
                self._t0 = None  # paced again from here: no burst to make up the hold
                # every input of the next block is in already: nothing else would step
                self._resume = self.create_timer(0.0, self._resume_once)
        return SetParametersResult(successful=True)

    def finished(self) -> bool:
        """Done, asked to exit then, the end said on /clock (once the loop closed, or
        CLOSE_S after the end without the controller's last answer), and every subscriber
        has every block (run_node ends)."""
        if not (self.exit_at_end and self.done()):
            return False
        if self._closing_clock != self.k:
            if time.monotonic() - self._done_at < CLOSE_S:
                return False
            self.get_logger().warn(f"no answer to the last block in {CLOSE_S:g} s: the end "
                                   "said on /clock without it")
            self._closing_clock = self.k
            self._publish_clock()
        return wait_for_acks([self.pub.pub], 5.0)

    def held(self) -> bool:
        """At the hold: the next block starts at ``hold_at_sample``."""
        return self.hold > 0 and self.k * self.B >= self.hold

    def _resume_once(self) -> None:
        self.destroy_timer(self._resume)
        self.step()

    def done(self) -> bool:
        return self.n_end > 0 and self.k * self.B >= self.n_end

    def closed(self) -> bool:
        """The controller's answer to the last block published is in: every block before
        sample k*B has had both halves of the loop. A hold's (the end's) /clock waits for
        this, so that whoever acts on it (sets the controller, stops the nodes) does so
        after the controller has answered every block before it."""
        return self.k == 0 or (self.k - 1) * self.B in self._ctrl

    def on_excitation(self, m: SignalBlock) -> None:
        first, d = int(m.first_sample), block_data(m)
        end = self._exc_start + len(self._exc)
        if first != end:
            self.get_logger().warn(f"excitation block at {first} while expecting {end}: dropped")
            return
        used = self.k * self.B - self._exc_start  # consumed samples are trimmed here
        self._exc = np.concatenate([self._exc[used:], d])
        self._exc_start += used
        self.step()

    def on_control(self, m: SignalBlock) -> None:
        self._ctrl[int(m.first_sample)] = block_data(m)
        self.step()

    def step(self) -> None:
        if self.stopping:  # at a stop (process.wind_up): the messages that wait, no new block
            return
        if not self.started:
            if self.pub.get_subscription_count() < self.n_subs:
                return
            # the measured force: everyone but the controller listens (the recorder)
            if self.force_pub is not None and \
                    self.force_pub.get_subscription_count() < self.n_subs - 1:
                return
            self.started = True
            self._wait_timer.cancel()
        while True:
            if self.done() or self.held():
                if self.done():
                    self._report_done()
                if self.closed() and self._closing_clock != self.k:
                    self._closing_clock = self.k
                    self._publish_clock()
                return
            start = self.k * self.B
            off = start - self._exc_start
            if off + self.B > len(self._exc):
                self._starved()
                return
            f_exc = self._exc[off:off + self.B]
            prev = start - self.B
            if prev >= 0 and prev not in self._ctrl:
                return
            # lockstep on block k-1's force; apply the one extra_delay_blocks older
            u = self._ctrl.pop(prev - self.extra, None)
            f = f_exc + u if u is not None else f_exc
            if self.rtf > 0:
                self._pace(start)
            a = self.filter.step(f)
            if self.noise > 0:  # the sensor's noise: what the controller and the bag see
                a = a + self.noise * self.rng.standard_normal(self.B)
            self.pub.publish(start, self.fs, a)
            if self.force_pub is not None:  # what the impedance head measures
                fm = f + self.force_noise * self.force_rng.standard_normal(self.B) \
                    if self.force_noise > 0 else f
                self.force_pub.publish(start, self.fs, fm)
            self.k += 1
            if self.k % self.clock_every == 0 and not self.done() and not self.held():
                self._publish_clock()  # at a hold or the end: once the loop is closed (above)

    def _starved(self) -> None:
        """Short of excitation for block k: /clock now (once a block). The generator leads
        the last /clock it saw by ``lead_samples``; with ``clock_every_blocks`` blocks longer
        than that lead, both would wait for the other."""
        if self.k > 0 and self._starved_clock != self.k:
            self._starved_clock = self.k
            self._publish_clock()

    def _publish_clock(self) -> None:
        c = Clock()
        set_time(c.clock, self.k * self.B / self.fs)
        self.clock.publish(c)

    def _idle_clock(self) -> None:
        if self.started and (self.held() or self.done()) and self.closed():
            self._publish_clock()

    def _report_done(self) -> None:
        if not self._done_reported:
            self._done_reported = True
            self._done_at = time.monotonic()
            self.get_logger().info(f"reached duration_s: {self.k * self.B} samples "
                                   f"({self.k * self.B / self.fs:g} s) simulated")

    def _pace(self, start: int) -> None:
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now - start / self.fs / self.rtf
        lag = self._t0 + start / self.fs / self.rtf - now
        if lag > 0:
            time.sleep(lag)


def main() -> int:
    return run_node(PlantSimulator)


if __name__ == "__main__":
    raise SystemExit(main())
