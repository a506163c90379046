"""excitation_generator: the excitation force (N) in blocks, ahead of the plant.

Outside the loop: it publishes blocks of ``publish_samples`` while it is less
than ``lead_samples`` ahead of the plant's simulated time (``/clock``), so the
plant never waits for it and nothing piles up (reliable QoS, flow control).
Excitation parameters can be changed at runtime; the new signal continues at
the next sample index.
"""

from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from vabh_core import params as vp
from vabh_core.errors import VabhError
from vabh_core.signals.excitation import Excitation

from .blocks import BlockPublisher, samples_at
from .parameters import check_overrides, declare
from .process import run_node, steady
from .qos import CLOCK_QOS, QosWatch

OWN = {k: vp.EXCITATION_NODE_SPECS[k]
       for k in ("publish_samples", "lead_samples", "wait_for_subscribers")}


class ExcitationGenerator(Node):
    NAME = "excitation_generator"

    def __init__(self, **kw) -> None:
        super().__init__(self.NAME, **kw)
        shared = declare(self, vp.SHARED_SPECS)
        ex = declare(self, vp.EXCITATION_SPECS)
        own = declare(self, OWN)
        check_overrides(self, set(vp.SHARED_SPECS) | set(vp.EXCITATION_SPECS) | set(OWN))
        self.cfg = vp.config_from_nodes({vp.SHARED: shared, "excitation_generator": ex})
        self.fs = self.cfg.sample_rate_hz
        self.gain = self.cfg.plant.force_gain_n_per_v
        self.flat = ex
        self.source = Excitation(self.cfg.excitation, self.fs)
        self.n_pub, self.lead = own["publish_samples"], max(own["lead_samples"],
                                                             own["publish_samples"])
        self.plant_at = 0
        self.n_subs = own["wait_for_subscribers"]
        self.qos = QosWatch(self)
        self.pub = BlockPublisher(self, "excitation", self.qos)
        self.qos.subscription(self, Clock, "/clock", self.on_clock, CLOCK_QOS)
        self.add_on_set_parameters_callback(self.on_set)
        # Keep offering the first blocks until the plant shows up (discovery).
        self.create_timer(0.05, self.fill, clock=steady(self))

    def on_clock(self, c: Clock) -> None:
        self.plant_at = samples_at(c.clock, self.fs)
        self.fill()

    def fill(self) -> None:
        if self.pub.get_subscription_count() < self.n_subs:
            return
        while self.source.position - self.plant_at < self.lead:
            start = self.source.position
            x = self.source.next(self.n_pub)
            self.pub.publish(start, self.fs, self.gain * x)

    def on_set(self, parameters) -> SetParametersResult:
        flat = dict(self.flat)
        try:
            for p in parameters:
                if p.name not in vp.EXCITATION_SPECS:  # flow-control keys are start-up only
                    raise vp.ParamsError(f"{p.name} cannot be changed while running")
                flat[p.name] = vp.EXCITATION_SPECS[p.name].check(p.name, p.value)
            cfg = vp.config_from_nodes({vp.SHARED: self.cfg.raw[vp.SHARED],
                                       "excitation_generator": flat})
            src = Excitation(cfg.excitation, self.fs, position=self.source.position)
        except VabhError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.flat, self.source = flat, src
        return SetParametersResult(successful=True)


def main() -> int:
    return run_node(ExcitationGenerator)


if __name__ == "__main__":
    raise SystemExit(main())
