"""vabh_rt: the supervisor of the hard loop, a managed (lifecycle) node.

The loop is C (:mod:`vabh_core.rt.hardloop`): one sample per iteration at one sample
of delay, in a thread that never waits on Python or DDS. This node owns what
is not hard: parameters, validation and synthesis, topics and diagnostics, as
ros2_control's controller manager does around its real-time loop.

Lifecycle (the standard ``change_state`` / ``get_state`` services, or
``vabh lifecycle set vabh_rt activate``): *configure* builds the controller,
the plant twin (or opens the DAQ backend) and allocates the loop; *activate*
starts it (once ``wait_for_subscribers`` nodes listen on ``acceleration``);
*deactivate* pauses it; *cleanup* stops and frees it. With ``autostart`` (the
default) it configures and activates itself.

Parameters: those of ``vabh_controller`` (a params file's ``vabh_controller``
and ``excitation_generator`` sections are read too, so the files work
unchanged), changed at runtime through the parameter services with the same
checks (stability and the margin bounds ``min_gain_margin_db`` and
``min_delay_margin_s`` at the loop's real delay: one sample) and handed to the loop
through its wait-free buffer; the loop applies them at a sample boundary with
a zero state and the node announces the exact sample on ``controller_state``.
Samples leave in ``SignalBlock`` messages of ``samples_per_message`` on
``excitation``, ``acceleration`` and ``control_force`` (the same topics and
QoS as the block loop), with ``/clock`` (the loop owns time). Publishing waits
for every subscriber to acknowledge, so a slow recorder slows the loop in free
pace (the ring fills, the loop waits) and costs drops, counted, in realtime
pace: nothing is lost unseen.
"""

from __future__ import annotations

import sys
import threading
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from vabh_msgs.msg import ControllerState

from vabh_core import params as vp
from vabh_core.control.configuration import Configuration, configure
from vabh_core.control.loop import Bounds, discretize_plant
from vabh_core.errors import VabhError
from vabh_core.model.structures import experimental_plant
from vabh_core.records.bags import SIGNAL_TOPICS
from vabh_core.rt import hardloop

from .blocks import BlockPublisher, controller_state, set_time, wait_for_acks
from .parameters import (
    StartupError,
    check_overrides,
    command_line_overrides,
    declare,
    disabled,
    io_overrides,
    refused,
    section_overrides,
)
from .process import run_node, steady
from .qos import CLOCK_QOS, STATE_QOS, QosWatch

LOOP_DELAY = 1  # samples: the force of sample n acts from sample n + 1
STATIC = set(vp.SHARED_SPECS) | set(vp.EXCITATION_SPECS) | (
    set(vp.RT_SPECS) - {"duration_s", "hold_at_sample"})
DRAIN_S = 0.005
ACK_S = 2.0  # longest wait for the subscribers to acknowledge a batch


class VabhRt(LifecycleNode):
    NAME = "vabh_rt"

    def __init__(self, **kw: Any) -> None:
        super().__init__(self.NAME, **kw)
        shared = declare(self, vp.SHARED_SPECS)
        self.values = declare(self, vp.RT_NODE_SPECS)
        check_overrides(self, set(vp.SHARED_SPECS) | set(vp.RT_NODE_SPECS))
        ctrl = {k: v for k, v in self.values.items() if k in vp.CONTROLLER_SPECS}
        exc = {k: v for k, v in self.values.items() if k in vp.EXCITATION_SPECS}
        self.cfg = vp.config_from_nodes({vp.SHARED: shared, "vabh_controller": ctrl,
                                         "excitation_generator": exc})
        self.fs = self.cfg.sample_rate_hz
        self.plant = experimental_plant(self.cfg)  # the as-built check's attenuation
        self.plant_d = discretize_plant(self.plant, self.fs)
        self.qos = QosWatch(self)
        # the message path on a node (and thread) of its own: a synthesis on a parameter
        # change never holds the publishing back (a burst would overrun depth-10 readers)
        self.io = Node(f"{self.NAME}_io", start_parameter_services=False,
                       parameter_overrides=io_overrides(self))
        self.pubs = {t: BlockPublisher(self.io, t, self.qos) for t in SIGNAL_TOPICS}
        self.clock = self.qos.publisher(self.io, Clock, "/clock", CLOCK_QOS)
        self.io.create_timer(DRAIN_S, self._tick, clock=steady(self.io))
        self.state_pub = self.qos.publisher(self, ControllerState, "controller_state",
                                            STATE_QOS)
        self.loop: hardloop.HardLoop | None = None
        self.configs: dict[int, Configuration] = {}
        self.active_id = -1
        self.next_id = 0
        self.status = "unconfigured"
        self.started = False
        self._lock = threading.Lock()
        self._pending: list[hardloop.Drained] = []
        self._pending_n = 0
        self.published = 0  # the samples published, as /clock says them (diagnostics too)
        self._ended = False
        self._wait: Any = None
        self.lifecycle = "unconfigured"  # the lifecycle state, for the diagnostics
        self.waiting: tuple[int, int] | None = None  # active, not started: (matched, needed)
        self.add_on_set_parameters_callback(self.on_set)
        self.create_timer(1.0, self.publish_diagnostics, clock=steady(self))
        if self.values["autostart"]:
            self.trigger_configure()
            if self.loop is None:
                raise StartupError(f"vabh_rt: {self.status}")
            self.trigger_activate()

    # ------------------------------------------------------------------ configurations
    def _make(self, config_id: int, flat: dict, bounds: Bounds | None = None) -> Configuration:
        """The configuration (controller and safety values) at the loop's delay against the
        margin bounds (vabh_core.control.configuration.configure), then as the loop stores
        it (:meth:`_check_built`); raises VabhError with the reason."""
        c = configure(self.cfg, self.plant_d, flat, config_id=config_id,
                      delay_samples=LOOP_DELAY,
                      bounds=Bounds.of(self.values) if bounds is None else bounds)
        if c.enabled:
            self._check_built(c)
        return c

    def _check_built(self, c: Configuration) -> None:
        """float32 / q31: the loop with the controller as stored keeps the bounds and the
        attenuation (vabh_core.rt.hardloop.check_as_built; raises VabhError with the figures)."""
        cfg = self.cfg.with_controller(**c.controller_values())
        hardloop.check_as_built(cfg, c.controller, c.verdict, self.values["arithmetic"],
                              safety=hardloop.safety_of(dict(c.values)), plant=self.plant,
                              plant_d=self.plant_d, bounds=c.verdict.bounds,
                              delay_samples=LOOP_DELAY)

    def _tuple(self, config_id: int, c: Configuration,
               apply_from: int = -1) -> hardloop.LoopController:
        flat = dict(c.values)
        return hardloop.loop_controller(config_id, c.controller, enabled=flat["enabled"],
                                       safety=hardloop.safety_of(flat), sample_rate_hz=self.fs,
                                       apply_from=apply_from,
                                       arithmetic=self.values["arithmetic"])

    def _flat(self) -> dict:
        return {k: v for k, v in self.values.items()
                if k in vp.CONTROLLER_SPECS or k in vp.SAFETY_SPECS}

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        v = self.values
        try:
            c = self._make(0, self._flat())
            backend = None if v["backend"] == "twin" else v["backend"]
            self.loop = hardloop.HardLoop(
                self.cfg, self._tuple(0, c, 0), plant_d=self.plant_d, backend=backend,
                backend_args=v["backend_args"], pace=v["pace"], ring_capacity=v["ring_size"],
                end_sample=int(round(v["duration_s"] * self.fs)),
                fifo_priority=v["fifo_priority"], cpu=v["cpu"],
                sensor_noise_m_s2=v["sensor_noise_m_s2"], noise_seed=v["noise_seed"])
        except VabhError as exc:
            self.status = f"configure failed: {exc}"
            self.get_logger().error(self.status)
            return TransitionCallbackReturn.FAILURE
        if v["lock_memory"]:
            why = hardloop._ext().lock_memory()
            if why:
                self.get_logger().warn(f"lock_memory: {why}; running without it")
        self.loop.hold(v["hold_at_sample"])
        self.configs = {0: c}
        self.next_id = 1
        self.status = "ok"
        self.lifecycle = "inactive"
        self.get_logger().info(f"configured: {v['pace']} pace, {self.fs:g} Hz, one sample of "
                               f"delay, backend {v['backend']}, order {c.controller.order}, "
                               f"arithmetic {v['arithmetic']}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.loop is None:
            return TransitionCallbackReturn.FAILURE
        self.lifecycle = "active"
        if self.started:
            self.loop.pause(False)
        elif self._wait is None:
            self._wait = self.create_timer(0.01, self._start_when_heard, clock=steady(self))
            self._start_when_heard()
        self.publish_diagnostics()  # at once: a `vabh lifecycle set` reads it
        return TransitionCallbackReturn.SUCCESS

    def _start_when_heard(self) -> None:
        """Start the loop once ``wait_for_subscribers`` listen on ``acceleration``; till
        then say so (logged once, and in the diagnostics with the count matched)."""
        matched = self.pubs["acceleration"].get_subscription_count()
        needed = self.values["wait_for_subscribers"]
        if matched < needed or self.loop is None:
            if self.waiting is None:
                self.get_logger().info(f"active, {waiting_text(matched, needed)}: the loop "
                                       "starts once they listen (wait_for_subscribers)")
            self.waiting = (matched, needed)
            return
        assert self._wait is not None
        self.destroy_timer(self._wait)
        self._wait = None
        if self.waiting is not None:
            self.get_logger().info(f"{matched} subscriber(s) matched: the loop starts")
        self.waiting = None
        for w in self.loop.start():
            self.get_logger().warn(f"{w}; running without it")
        self.started = True

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.loop is not None:
            self.loop.pause(True)
        self.lifecycle = "inactive"
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.close()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.close()
        return TransitionCallbackReturn.SUCCESS

    def close(self) -> None:
        """Stop the loop, publish what it made, free it."""
        with self._lock:
            if self.loop is None:
                return
            self.loop.stop()
            self._drain_once(self.loop, final=True)
            self.loop = None
            self.started = False
        if self._wait is not None:
            self.destroy_timer(self._wait)
            self._wait = None
        self.status = "unconfigured"
        self.lifecycle = "unconfigured"
        self.waiting = None

    # ------------------------------------------------------------------ the message path
    def _tick(self) -> None:
        with self._lock:
            if self.loop is not None and self.started:
                self._drain_once(self.loop, final=False)

    def _drain_once(self, loop: hardloop.HardLoop, *, final: bool) -> None:
        done = final or loop.finished  # read first: what is drained after it is everything
        d = loop.drain()
        if len(d.sample):
            self._pending.append(d)
            self._pending_n += len(d.sample)
        for kind, cid, n in loop.events():
            self._event(kind, cid, n)
        self._publish(flush=done)
        if done and not self._ended and loop.finished:
            self._ended = True
            self.get_logger().info(f"loop ended: {loop.sample} samples "
                                   f"({loop.sample / self.fs:g} s)")

    def _publish(self, *, flush: bool) -> None:
        """Whole messages of consecutive samples; a short one only before a gap or at the end."""
        spm = self.values["samples_per_message"]
        n = self._pending_n
        if not n or (n < spm and not flush):
            return
        d = hardloop.Drained(*(np.concatenate([getattr(p, f) for p in self._pending])
                             for f in ("sample", "excitation", "acceleration", "force")))
        cuts = [0, *(np.flatnonzero(np.diff(d.sample) != 1) + 1).tolist(), n]  # drops: gaps
        done = 0
        for s0, s1 in zip(cuts[:-1], cuts[1:], strict=True):
            for i in range(s0, s1, spm):
                j = min(i + spm, s1)
                if j - i < spm and s1 == n and not flush:
                    break
                first = int(d.sample[i])
                self.pubs["excitation"].publish(first, self.fs, d.excitation[i:j])
                self.pubs["acceleration"].publish(first, self.fs, d.acceleration[i:j])
                self.pubs["control_force"].publish(first, self.fs, d.force[i:j])
                done = j
        rest = slice(done, n)
        self._pending = [hardloop.Drained(d.sample[rest], d.excitation[rest],
                                        d.acceleration[rest], d.force[rest])]
        self._pending_n = n - done
        if done:
            c = Clock()
            self.published = int(d.sample[done - 1]) + 1
            set_time(c.clock, self.published / self.fs)
            self.clock.publish(c)
            # flow control: a subscriber that cannot keep up holds the publisher back
            wait_for_acks([p.pub for p in self.pubs.values()], ACK_S)

    def _event(self, kind: int, cid: int, n: int) -> None:
        if kind == hardloop.EVENT_SWAP:
            self.active_id = cid
            self.publish_state(cid, n)
        elif kind == hardloop.EVENT_DIVERGED:
            self.status = (f"disabled: acceleration RMS beyond "
                           f"{self.values['divergence_rms_m_s2']:g} m/s^2 (loop diverging) at "
                           f"sample {n}")
            self.configs[cid] = self.configs[cid].with_values(enabled=False)
            self.publish_state(cid, n)
            disabled(self, self.status)  # the parameter follows
        elif kind == hardloop.EVENT_IO_ERROR:
            self.status = f"fault: the backend failed at sample {n}; the loop stopped"
            self.get_logger().error(self.status)
        elif kind == hardloop.EVENT_END:
            self.get_logger().info(f"reached duration_s: {n} samples ({n / self.fs:g} s)")

    # ------------------------------------------------------------------ parameters
    def on_set(self, parameters: list) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters}
        if self.loop is not None:
            ro = sorted(set(changes) & STATIC)
            if ro:
                return SetParametersResult(successful=False,
                                           reason=f"read-only while configured: {', '.join(ro)}")
        try:
            for k, v in changes.items():
                if k in vp.RT_NODE_SPECS:
                    changes[k] = vp.RT_NODE_SPECS[k].check(k, v)
        except vp.ParamsError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        loop = self.loop
        if loop is None:  # taken at the next configure
            self.values.update(changes)
            return SetParametersResult(successful=True)
        if "hold_at_sample" in changes:
            loop.hold(changes["hold_at_sample"])
        if "duration_s" in changes:
            loop.end(int(round(changes["duration_s"] * self.fs)))
        flat = {**self._flat(), **{k: v for k, v in changes.items()
                                   if k in vp.CONTROLLER_SPECS or k in vp.SAFETY_SPECS}}
        bounds = Bounds.of({**self.values, **changes})
        if any(k in vp.MARGIN_SPECS for k in changes) and not any(
                k in vp.CONTROLLER_SPECS for k in changes):
            try:  # new bounds alone: the newest configuration must keep them
                self.configs[self.next_id - 1].verdict.with_bounds(bounds).raise_if_refused()
            except VabhError as exc:
                return refused(self, exc, {**flat, **changes}, changes)
        if any(k in vp.CONTROLLER_SPECS for k in changes):
            try:
                cid = self.next_id
                c = self._make(cid, flat, bounds)
                loop.publish(self._tuple(cid, c))
            except VabhError as exc:
                return refused(self, exc, flat, changes)
            self.configs[cid] = c
            self.next_id += 1
        elif any(k in vp.SAFETY_SPECS for k in changes):
            cid = max(self.active_id, 0)
            c = self.configs[cid].with_values(**changes)
            try:
                if c.enabled:  # q31 is scaled by the limits: stored anew
                    self._check_built(c)
                loop.publish(self._tuple(cid, c))  # same config: the limits only
            except VabhError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.configs[cid] = c
        self.values.update(changes)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ status
    def publish_state(self, cid: int, sample: int) -> None:
        c = self.configs[cid]
        self.state_pub.publish(controller_state(
            c, sample, self.fs, self.status, order=c.controller.order if c.enabled else 0))

    def loop_figures(self) -> dict:
        loop = self.loop  # read once: cleanup may set it to None meanwhile
        return loop.stats() if loop is not None else {}

    def publish_diagnostics(self) -> None:
        st = DiagnosticStatus(name=self.NAME, hardware_id="vabh")
        st.level, st.message = self.condition()
        fig = self.loop_figures()
        keys = ("samples", "simulated_s", "real_time_factor", "late", "late_share",
                "late_min_us", "late_mean_us", "late_p99_us", "late_max_us", "late_overflow",
                "compute_median_ns", "compute_max_ns", "ring_drops", "ring_waits", "swaps",
                "input_faults", "saturated", "state_saturated", "diverged")
        st.values = [KeyValue(key="config_id", value=str(self.active_id)),
                     KeyValue(key="pace", value=str(self.values["pace"])),
                     KeyValue(key="loop_delay_samples", value=str(LOOP_DELAY)),
                     KeyValue(key="arithmetic", value=str(self.values["arithmetic"])),
                     KeyValue(key="published_samples", value=str(self.published))]
        st.values += [KeyValue(key=k, value=str(fig[k])) for k in keys if k in fig]
        if self.waiting is not None:
            st.values += [KeyValue(key="matched_subscribers", value=str(self.waiting[0])),
                          KeyValue(key="wait_for_subscribers", value=str(self.waiting[1]))]
        self.qos.publish([st])

    def condition(self) -> tuple[bytes, str]:
        """The diagnostics' level and message: a fault first, then the lifecycle (inactive:
        the loop does not run; active and waiting for subscribers), else ok."""
        sample = self.loop.sample if self.loop is not None else 0
        if self.status != "ok":
            return DiagnosticStatus.ERROR, self.status
        if self.lifecycle == "inactive":
            return DiagnosticStatus.WARN, ("inactive: the loop is paused at sample "
                                           f"{sample}" if self.started else
                                           "inactive: configured, the loop not started "
                                           "(activate starts it)")
        if self.waiting is not None:
            return DiagnosticStatus.WARN, f"active, {waiting_text(*self.waiting)}"
        return DiagnosticStatus.OK, "ok"


def waiting_text(matched: int, needed: int) -> str:
    """``waiting for 1 subscriber (0 matched) on /acceleration``."""
    return (f"waiting for {needed} subscriber{'s' if needed != 1 else ''} ({matched} "
            "matched) on /acceleration")


def main() -> int:
    # the controller's and the excitation's sections of the same file; vabh_rt's and -p win
    overrides = {p.name: p for p in section_overrides(
        sys.argv, ("vabh_controller", "excitation_generator", "vabh_rt"), vp.RT_NODE_SPECS)}
    overrides.update({p.name: p for p in command_line_overrides(VabhRt.NAME)})
    return run_node(VabhRt, split_io=True, overrides=list(overrides.values()))


if __name__ == "__main__":
    raise SystemExit(main())
