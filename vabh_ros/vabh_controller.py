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
controller untouched. A block with a non-finite sample gets zero force, the
filter state is reset and the fault is latched in the status.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from vabh_msgs.msg import ControllerState, SignalBlock

from vabh_core import params as vp
from vabh_core.controller import DiscreteVabh, synthesize
from vabh_core.errors import VabhError
from vabh_core.loop import BlockFilter, check_stable, controller_filter, discretize_plant, margins
from vabh_core.structures import experimental_plant

from .common import (
    BLOCK_QOS,
    STATE_QOS,
    StartupError,
    block,
    block_data,
    check_overrides,
    declare,
    run_node,
)


@dataclass
class Config:
    config_id: int
    flat: dict
    controller: DiscreteVabh | None
    filter: BlockFilter | None
    margins: tuple[float | None, float | None, float | None]


class VabhController(Node):
    def __init__(self, **kw) -> None:
        super().__init__("vabh_controller", **kw)
        shared = declare(self, vp.SHARED_SPECS)
        flat = declare(self, vp.CONTROLLER_SPECS)
        self.n_subs = declare(self, {"wait_for_subscribers": vp.WAIT_SPEC})["wait_for_subscribers"]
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
        self.faults = 0
        self.status = "ok"
        self.n_blocks = 0
        self.state_pub = self.create_publisher(ControllerState, "controller_state", STATE_QOS)
        self.diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.io = Node("vabh_controller_io", start_parameter_services=False)
        self.pub = self.io.create_publisher(SignalBlock, "control_force", BLOCK_QOS)
        self.io.create_subscription(SignalBlock, "acceleration", self.on_acceleration, BLOCK_QOS)
        self.add_on_set_parameters_callback(self.on_set)
        self.create_timer(1.0, self.publish_diagnostics)
        self.publish_state()

    # ------------------------------------------------------------------ configuration
    def _make(self, config_id: int, flat: dict) -> Config:
        """Synthesize and check a configuration (raises VabhError with the reason)."""
        cfg = self.cfg.with_controller(**flat)
        q = synthesize(cfg)
        delay = cfg.block_size
        check_stable(self.plant_d, q, delay)
        m = margins(self.plant_d, q, delay)
        ctrl = q if flat["enabled"] else None
        return Config(config_id, dict(flat), q,
                      controller_filter(ctrl) if ctrl is not None else None,
                      (m.gain_margin_db, m.phase_margin_deg, m.delay_margin_s))

    def on_set(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters}
        ro = sorted(set(changes) & (set(vp.SHARED_SPECS) | {"wait_for_subscribers"}))
        if ro:
            return SetParametersResult(successful=False,
                                       reason=f"read-only while running: {', '.join(ro)}")
        with self._lock:
            base = (self._pending or self.active)
            flat = dict(base.flat)
        try:
            for name, value in changes.items():
                spec = vp.CONTROLLER_SPECS.get(name)
                if spec is None:
                    raise vp.ParamsError(f"unknown parameter {name!r}")
                flat[name] = spec.check(name, value)
            new = self._make(base.config_id + 1, flat)
        except VabhError as exc:
            self.get_logger().warn(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._pending = new
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ message path
    def on_acceleration(self, m: SignalBlock) -> None:
        first = int(m.first_sample)
        with self._lock:
            if self._pending is not None:
                self.active, self._pending = self._pending, None
                self._effective = first
                swapped = True
            else:
                swapped = False
        if swapped:
            self.publish_state()
        a = block_data(m)
        c = self.active
        if c.filter is None:
            y = np.zeros(len(a))
        elif not np.all(np.isfinite(a)):
            y = np.zeros(len(a))
            c.filter.reset()
            self.faults += 1
            self.status = f"fault: non-finite acceleration in block at sample {first}"
            self.get_logger().error(self.status)
        else:
            y = -c.filter.step(a)
        if self.n_blocks == 0:
            self._await_subscribers()
        self.pub.publish(block(first, m.sample_rate, y))
        self.n_blocks += 1

    def _await_subscribers(self, timeout_s: float = 30.0) -> None:
        """Once, before the first block: hold the loop until plant and recorder listen."""
        end = time.monotonic() + timeout_s
        while self.pub.get_subscription_count() < self.n_subs and time.monotonic() < end:
            time.sleep(0.01)

    # ------------------------------------------------------------------ status
    def publish_state(self) -> None:
        c = self.active
        s = ControllerState()
        t = self._effective / self.fs
        s.header.stamp.sec = int(t)
        s.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000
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
            ("delay_margin_s", c.margins[2]), ("faults", self.faults),
            ("blocks", self.n_blocks))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag.publish(arr)


def main() -> int:
    return run_node(VabhController, split_io=True)


if __name__ == "__main__":
    raise SystemExit(main())
