"""vabh_controller: the discrete VABH, one block of acceleration in, one block of
control force out (same first_sample; the plant applies it one block later).

Runtime parameters go through the standard parameter services. A change is
validated and re-synthesized in the parameter callback of the ``vabh_controller``
node, spun by its own executor in its own thread; the message path lives on a
second node of the process, ``vabh_controller_io``, spun alone (rclpy's
MultiThreadedExecutor served ~12 blocks/s in a spin_once loop here). The new
controller is swapped in at the next block boundary, starting from zero state,
and announced on ``controller_state`` (transient local) with the first sample
it applies to. A rejected change returns the reason and leaves the running
controller untouched. Faults follow :mod:`vabh_core.control.guard`: a bad input block
gets zero force and a reset filter (latched fault, resumes on the next clean
block); a diverging loop disables the VABH; the force is saturated at
``force_limit_n``; a gap in ``first_sample`` resets the filter, a duplicate or
out-of-order block is dropped, both counted; ``watchdog_s`` (steady time)
without acceleration is reported as a fault (nothing is published while
nothing arrives). The filter state is reset when continuity is lost, not
when time passes: a block that continues at the expected ``first_sample``
after a stall (a lockstep loop waiting for a link) resumes from the state it
left, so the run stays exact; one that does not is a gap and restarts from zero.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from vabh_msgs.msg import ControllerState, SignalBlock

from vabh_core import params as vp
from vabh_core.control.controller import DiscreteVabh
from vabh_core.control.design import check
from vabh_core.control.guard import Guard
from vabh_core.control.loop import BlockFilter, Bounds, Verdict, controller_filter, discretize_plant
from vabh_core.errors import VabhError
from vabh_core.model.structures import experimental_plant

from .blocks import BlockPublisher, block_data, block_subscription, set_time
from .parameters import StartupError, check_overrides, declare, io_overrides, refused
from .process import STEADY, run_node
from .qos import STATE_QOS, QosWatch


@dataclass
class Config:
    config_id: int
    flat: dict
    controller: DiscreteVabh | None
    filter: BlockFilter | None
    margins: tuple[float | None, float | None, float | None]
    verdict: Verdict | None = None


class VabhController(Node):
    NAME = "vabh_controller"

    def __init__(self, **kw) -> None:
        super().__init__(self.NAME, **kw)
        shared = declare(self, vp.SHARED_SPECS)
        flat = declare(self, vp.CONTROLLER_SPECS)
        self.n_subs = declare(self, {"wait_for_subscribers": vp.WAIT_SPEC})["wait_for_subscribers"]
        safety = declare(self, vp.SAFETY_SPECS)
        self.bounds = Bounds.of(declare(self, vp.MARGIN_SPECS))
        check_overrides(self, set(vp.SHARED_SPECS) | set(vp.CONTROLLER_NODE_SPECS))
        self.cfg = vp.config_from_nodes({vp.SHARED: shared, "vabh_controller": flat})
        self.fs = self.cfg.sample_rate_hz
        self.plant_d = discretize_plant(experimental_plant(self.cfg), self.fs)
        self._lock = threading.Lock()
        try:
            self.active = self._make(0, flat)
        except VabhError as exc:
            raise StartupError(f"vabh_controller: initial configuration refused: {exc}") from exc
        self._pending: Config | None = None
        self._effective = 0
        self.status = "ok"
        self.n_blocks = 0
        self.guard = Guard()
        self._apply_safety(safety)
        self.expected: int | None = None  # next first_sample
        self.gaps = self.duplicates = 0
        self.last_rx = time.monotonic()
        self.watchdog_tripped = False
        self.qos = QosWatch(self)
        self.state_pub = self.qos.publisher(self, ControllerState, "controller_state", STATE_QOS)
        # the message path: its own node, with this node's QoS overrides and use_sim_time
        self.io = Node("vabh_controller_io", start_parameter_services=False,
                       parameter_overrides=io_overrides(self))
        self.pub = BlockPublisher(self.io, "control_force", self.qos)
        block_subscription(self.io, "acceleration", self.on_acceleration, self.qos)
        self.add_on_set_parameters_callback(self.on_set)
        # steady clocks: diagnostics and the watchdog go on when simulated time stops
        self.create_timer(1.0, self.publish_diagnostics, clock=STEADY)
        self.create_timer(0.05, self.check_watchdog, clock=STEADY)
        self.publish_state()

    # ------------------------------------------------------------------ configuration
    def _make(self, config_id: int, flat: dict, bounds: Bounds | None = None) -> Config:
        """Synthesize and check a configuration at one block against the margin bounds
        (vabh_core.control.design.check; raises VabhError with the reason)."""
        q, v = check(self.cfg.with_controller(**flat), self.plant_d,
                     bounds=self.bounds if bounds is None else bounds)
        v.raise_if_refused()
        m = v.margins
        ctrl = q if flat["enabled"] else None
        return Config(config_id, dict(flat), q,
                      controller_filter(ctrl) if ctrl is not None else None,
                      (m.gain_margin_db, m.phase_margin_deg, m.delay_margin_s), v)

    def on_set(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters}
        ro = sorted(set(changes) & (set(vp.SHARED_SPECS) | {"wait_for_subscribers"}))
        if ro:
            return SetParametersResult(successful=False,
                                       reason=f"read-only while running: {', '.join(ro)}")
        safety = {k: v for k, v in changes.items() if k in vp.SAFETY_SPECS}
        try:
            safety = {k: vp.SAFETY_SPECS[k].check(k, v) for k, v in safety.items()}
        except vp.ParamsError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        marg = {k: v for k, v in changes.items() if k in vp.MARGIN_SPECS}
        changes = {k: v for k, v in changes.items()
                   if k not in vp.SAFETY_SPECS and k not in vp.MARGIN_SPECS}
        with self._lock:
            base = (self._pending or self.active)
            flat = dict(base.flat)
        try:
            bounds = Bounds.of({**self.bounds.__dict__, **marg})
            for name, value in changes.items():
                spec = vp.CONTROLLER_SPECS.get(name)
                if spec is None:
                    raise vp.ParamsError(f"unknown parameter {name!r}")
                flat[name] = spec.check(name, value)
            new = self._make(base.config_id + 1, flat, bounds) if changes else None
            if new is None and marg and base.verdict is not None:
                # new bounds alone: the configuration that runs must keep them
                base.verdict.with_bounds(bounds).raise_if_refused()
        except VabhError as exc:
            return refused(self, exc, {**flat, **marg}, {**changes, **marg})
        with self._lock:
            if new is not None:
                self._pending = new
            self.bounds = bounds
        self._apply_safety(safety)
        return SetParametersResult(successful=True)

    def _apply_safety(self, values: dict) -> None:
        g = self.guard
        fs = self.fs
        for k, v in values.items():
            if k == "force_limit_n":
                g.force_limit = v
            elif k == "acceleration_limit_m_s2":
                g.acceleration_limit = v
            elif k == "divergence_rms_m_s2":
                g.divergence_rms = v
            elif k == "divergence_window_s":
                g.window = max(1, int(round(v * fs)))
                g.reset_window()
            elif k == "watchdog_s":
                self.watchdog_s = v

    # ------------------------------------------------------------------ message path
    def on_acceleration(self, m: SignalBlock) -> None:
        first = int(m.first_sample)
        a = block_data(m)
        now = time.monotonic()
        idle_s, self.last_rx = now - self.last_rx, now
        if self.expected is not None and first < self.expected:
            self.duplicates += 1  # duplicate or out of order: never merged, never answered
            self.get_logger().warn(f"block at {first} while expecting {self.expected}: dropped")
            return
        with self._lock:
            pending, swapped = self._pending, self._pending is not None
            if pending is not None:
                self.active, self._pending = pending, None
                self._effective = first
                self.guard.reset_window()
        c = self.active
        if self.expected is not None and first > self.expected:
            self.gaps += 1  # continuity lost: restart the filter from zero state
            self._fault(f"gap: samples {self.expected}..{first - 1} missing", c)
        self.expected = first + len(a)
        if self.watchdog_tripped:  # the stall is over; a gap (above) has reset the filter
            self.watchdog_tripped = False
            self.get_logger().info(f"acceleration back at sample {first} after {idle_s:.2f} s")
            if self.status.startswith("fault: watchdog"):
                self.status = "ok"
                self.publish_diagnostics()
        reason = self.guard.input_fault(a, first)
        if reason is not None:
            self._fault(reason, c)
            y = np.zeros(len(a))
        elif c.filter is None:
            y = np.zeros(len(a))
        else:
            y = self.guard.limit(-c.filter.step(a))
            rms = self.guard.diverged(a)
            if rms is not None:
                self._disable(f"disabled: acceleration RMS {rms:.3g} m/s^2 over "
                              f"{self.guard.window} samples beyond "
                              f"{self.guard.divergence_rms:g} (loop diverging)", first)
                y = np.zeros(len(a))
                swapped = True
        if swapped:
            self.publish_state()
        if self.n_blocks == 0:
            self._await_subscribers()
        self.pub.publish(first, m.sample_rate, y)
        self.n_blocks += 1

    def _fault(self, reason: str, c: Config) -> None:
        """Latch an input fault: zero force for this block, filter back to zero state."""
        if c.filter is not None:
            c.filter.reset()
        self.guard.latch(reason)
        self.status = f"fault: {reason}"
        self.get_logger().error(self.status)
        self.publish_state()

    def _disable(self, reason: str, first: int) -> None:
        with self._lock:
            c = self.active
            flat = {**c.flat, "enabled": False}
            self.active = Config(c.config_id + 1, flat, c.controller, None, c.margins,
                                 c.verdict)
            self._effective = first
        self.status = reason
        self.get_logger().error(reason)
        # the parameter follows, so that enabling again is an ordinary change
        threading.Thread(target=lambda: self.set_parameters(
            [Parameter("enabled", value=False)]), daemon=True).start()

    def check_watchdog(self) -> None:
        if (self.watchdog_s > 0 and self.n_blocks and not self.watchdog_tripped
                and time.monotonic() - self.last_rx > self.watchdog_s):
            self.watchdog_tripped = True
            reason = f"watchdog: no acceleration for {self.watchdog_s:g} s"
            self.guard.latch(reason)
            self.status = (f"fault: {reason}; no output until it returns (a contiguous block "
                           "resumes the filter, a gap restarts it)")
            self.get_logger().error(self.status)
            self.publish_state()
            self.publish_diagnostics()  # at once: a stall shorter than the 1 s period is seen too

    def _await_subscribers(self, timeout_s: float = 30.0) -> None:
        """Once, before the first block: hold the loop until plant and recorder listen."""
        end = time.monotonic() + timeout_s
        while self.pub.get_subscription_count() < self.n_subs and time.monotonic() < end:
            time.sleep(0.01)

    # ------------------------------------------------------------------ status
    def publish_state(self) -> None:
        c = self.active
        s = ControllerState()
        set_time(s.header.stamp, self._effective / self.fs)
        s.config_id = c.config_id
        s.enabled = bool(c.flat["enabled"])
        s.parameters = json.dumps(c.flat)
        s.order = c.controller.order if c.controller is not None else 0
        nan = math.nan
        s.gain_margin_db, s.phase_margin_deg, s.delay_margin_s = (
            nan if v is None else float(v) for v in c.margins)
        s.effective_from_sample = int(self._effective)
        s.status = self.status
        self.state_pub.publish(s)

    def publish_diagnostics(self) -> None:
        c = self.active
        st = DiagnosticStatus(name="vabh_controller", hardware_id="vabh")
        st.level = DiagnosticStatus.OK if self.status == "ok" else DiagnosticStatus.ERROR
        st.message = self.status
        st.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ("config_id", c.config_id), ("enabled", c.flat["enabled"]),
            ("order", c.controller.order if c.controller else 0),
            ("gain_margin_db", c.margins[0]), ("phase_margin_deg", c.margins[1]),
            ("delay_margin_s", c.margins[2]), ("faults", self.guard.input_faults),
            ("saturated_samples", self.guard.saturated), ("gaps", self.gaps),
            ("duplicates", self.duplicates), ("blocks", self.n_blocks))]
        self.qos.publish([st])


def main() -> int:
    return run_node(VabhController, split_io=True)


if __name__ == "__main__":
    raise SystemExit(main())
