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

import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from vabh_msgs.msg import ControllerState, SignalBlock

from vabh_core import params as vp
from vabh_core.control.configuration import Configuration, configure
from vabh_core.control.guard import Guard
from vabh_core.control.loop import BlockFilter, Bounds, controller_filter, discretize_plant
from vabh_core.errors import VabhError
from vabh_core.model.structures import experimental_plant

from .blocks import BlockPublisher, block_data, block_subscription, controller_state
from .parameters import StartupError, check_overrides, declare, disabled, io_overrides, refused
from .process import run_node, steady
from .qos import STATE_QOS, QosWatch

Running = tuple[Configuration, BlockFilter | None]  # a configuration and its filter (None: off)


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
            self.active, self.filter = self._make(0, flat)
        except VabhError as exc:
            raise StartupError(f"vabh_controller: initial configuration refused: {exc}") from exc
        self._pending: Running | None = None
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
        self.create_timer(1.0, self.publish_diagnostics, clock=steady(self))
        self.create_timer(0.05, self.check_watchdog, clock=steady(self))
        self.publish_state()

    # ------------------------------------------------------------------ configuration
    def _make(self, config_id: int, flat: dict, bounds: Bounds | None = None) -> Running:
        """The configuration at one block against the margin bounds, and its filter
        (vabh_core.control.configuration.configure; raises VabhError with the reason)."""
        c = configure(self.cfg, self.plant_d, flat, config_id=config_id,
                      bounds=self.bounds if bounds is None else bounds)
        return c, controller_filter(c.controller) if c.enabled else None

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
            base = self._pending[0] if self._pending is not None else self.active
            flat = dict(base.values)
        try:
            bounds = Bounds.of({**self.bounds.__dict__, **marg})
            for name, value in changes.items():
                spec = vp.CONTROLLER_SPECS.get(name)
                if spec is None:
                    raise vp.ParamsError(f"unknown parameter {name!r}")
                flat[name] = spec.check(name, value)
            new = self._make(base.config_id + 1, flat, bounds) if changes else None
            if new is None and marg:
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
                (self.active, self.filter), self._pending = pending, None
                self._effective = first
                self.guard.reset_window()
        if self.expected is not None and first > self.expected:
            self.gaps += 1  # continuity lost: restart the filter from zero state
            self._fault(f"gap: samples {self.expected}..{first - 1} missing")
        self.expected = first + len(a)
        if self.watchdog_tripped:  # the stall is over; a gap (above) has reset the filter
            self.watchdog_tripped = False
            self.get_logger().info(f"acceleration back at sample {first} after {idle_s:.2f} s")
            if self.status.startswith("fault: watchdog"):
                self.status = "ok"
                self.publish_diagnostics()
        reason = self.guard.input_fault(a, first)
        if reason is not None:
            self._fault(reason)
            y = np.zeros(len(a))
        elif self.filter is None:
            y = np.zeros(len(a))
        else:
            y = self.guard.limit(-self.filter.step(a))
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

    def _fault(self, reason: str) -> None:
        """Latch an input fault: zero force for this block, filter back to zero state."""
        if self.filter is not None:
            self.filter.reset()
        self.guard.latch(reason)
        self.status = f"fault: {reason}"
        self.get_logger().error(self.status)
        self.publish_state()

    def _disable(self, reason: str, first: int) -> None:
        with self._lock:
            self.active = self.active.with_values(self.active.config_id + 1, enabled=False)
            self.filter = None
            self._effective = first
        self.status = reason
        disabled(self, reason)  # the parameter follows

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
        self.state_pub.publish(controller_state(self.active, self._effective, self.fs,
                                                self.status))

    def publish_diagnostics(self) -> None:
        c = self.active
        gm, pm, dm = c.margin_values()
        st = DiagnosticStatus(name="vabh_controller", hardware_id="vabh")
        st.level = DiagnosticStatus.OK if self.status == "ok" else DiagnosticStatus.ERROR
        st.message = self.status
        st.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ("config_id", c.config_id), ("enabled", c.values["enabled"]),
            ("order", c.controller.order), ("gain_margin_db", gm), ("phase_margin_deg", pm),
            ("delay_margin_s", dm), ("faults", self.guard.input_faults),
            ("saturated_samples", self.guard.saturated), ("gaps", self.gaps),
            ("duplicates", self.duplicates), ("blocks", self.n_blocks))]
        self.qos.publish([st])


def main() -> int:
    return run_node(VabhController, split_io=True)


if __name__ == "__main__":
    raise SystemExit(main())
