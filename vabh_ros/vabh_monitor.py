"""vabh_monitor: the running loop's FRF and attenuation, live, once a period.

It listens beside the loop and is never part of it: ``excitation`` and
``acceleration`` are raw subscriptions with best-effort QoS (which every
publisher matches: vabh's loops, a DAQ driver with rclpy's default QoS or
``qos_profile_sensor_data``), so no publisher ever waits for it, and the
callbacks only queue the bytes. A worker thread of its own decodes them,
estimates each whole period (:mod:`vabh_core.workflows.monitor`), computes the model's
prediction of each new configuration and publishes; a figure is drawn by a
third thread. A block lost on the way is a gap: that period is skipped and
said so, never mixed.

Publishes (latched: transient local, keep last 10; a late viewer gets the last):

- ``~/frf`` (``vabh_msgs/FrequencyResponse``): the current configuration's FRF,
  with the baseline's and the prediction's magnitudes on the same lines;
- ``~/attenuation`` (``vabh_msgs/Attenuation``): each baseline resonance's
  attenuation, measured, predicted, its standard error, and the change since
  the previous configuration;
- ``/diagnostics``: a summary once a period, and every skipped period.

The run's multisine is read from the ``excitation_generator`` section of the
params file (as vabh_rt does), the plant from ``/**``; ``out_dir`` gets
``frf.png`` each period and ``monitor.json`` (every configuration's last
estimate, what was skipped, how the monitor kept up) at the end.
"""

from __future__ import annotations

import collections
import copy
import json
import math
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from vabh_msgs.msg import Attenuation, FrequencyResponse, SignalBlock

from vabh_core import params as vp
from vabh_core.errors import VabhError
from vabh_core.records.bags import BagError, signal_block_from_cdr
from vabh_core.workflows.analysis import predict_closed_loop
from vabh_core.workflows.monitor import Event, OnlineFRF, State, baseline_from_bag

from .blocks import set_time, state_subscriptions
from .parameters import (
    StartupError,
    check_overrides,
    command_line_overrides,
    declare,
    section_overrides,
)
from .process import run_node, steady
from .qos import OVERRIDABLE, QosWatch

SPECS = {**vp.EXCITATION_SPECS, **vp.MONITOR_SPECS}
SIGNAL_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                        history=HistoryPolicy.KEEP_LAST, depth=10000,
                        durability=DurabilityPolicy.VOLATILE)
OUT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
IDLE_S = 0.5  # no new signal for this long: estimate what is whole without the hold


def db(x: np.ndarray) -> list[float]:
    with np.errstate(divide="ignore"):
        return [float(v) for v in 20 * np.log10(np.abs(x))]


class VabhMonitor(Node):
    NAME = "vabh_monitor"

    def __init__(self, name: str = NAME, **kw: Any) -> None:
        super().__init__(name, **kw)
        shared = declare(self, vp.SHARED_SPECS)
        own = declare(self, SPECS)
        check_overrides(self, set(vp.SHARED_SPECS) | set(SPECS))
        exc = {k: v for k, v in own.items() if k in vp.EXCITATION_SPECS}
        self.cfg = vp.config_from_nodes({vp.SHARED: shared, "excitation_generator": exc})
        self.own = own
        self.fs = self.cfg.sample_rate_hz
        try:
            self.core = OnlineFRF(sample_rate_hz=self.fs, excitation=self.cfg.excitation,
                                  method=own["method"], settle_s=own["settle_s"],
                                  update_s=own["update_s"], nperseg=own["nperseg"],
                                  average_periods=own["average_periods"],
                                  hold_s=own["hold_s"], f_max_hz=own["f_max_hz"])
        except VabhError as exc_:
            raise StartupError(f"{name}: {exc_}") from exc_
        self.plant_d = None
        if own["predict"] or own["baseline"] == "model":
            from vabh_core.control.loop import discretize_plant
            from vabh_core.model.structures import experimental_plant

            self.plant_d = discretize_plant(experimental_plant(self.cfg), self.fs)
            self.core.open_loop = self.plant_d.freqresp(self.core.f_hz)
        if own["baseline"] == "model" and self.core.open_loop is not None:
            self.core.set_baseline(self.core.open_loop, "model (the params' plant)")
        elif own["baseline"] != "run":
            try:
                H = baseline_from_bag(own["baseline"], self.cfg, self.core)
            except (BagError, VabhError, OSError) as exc_:
                raise StartupError(f"{name}: baseline: {exc_}") from exc_
            self.core.set_baseline(H, f"bag {own['baseline']}")
        self.out_dir = Path(own["out_dir"]) if own["out_dir"] else None
        self.queue: collections.deque = collections.deque()
        self.wake = threading.Event()
        self.stopping = False
        self.counts = {"excitation": 0, "acceleration": 0, "controller_state": 0}
        self.stats: dict[str, Any] = {"max_queue": 0, "max_step_s": 0.0, "estimates": 0,
                                      "worst_lag_samples": 0}
        self.last_rx = time.monotonic()
        self.last_event = ""
        self.notes: collections.deque = collections.deque(maxlen=20)
        self.qos = QosWatch(self)
        qos = copy.copy(SIGNAL_QOS)
        qos.depth = own["depth"]
        for topic in ("excitation", "acceleration"):
            self.qos.subscription(self, SignalBlock, topic, self._on_block(topic),
                                  copy.copy(qos), raw=True, qos_overriding_options=OVERRIDABLE)
        state_subscriptions(self, self._on_state)
        self.frf_pub = self.qos.publisher(self, FrequencyResponse, "~/frf", OUT_QOS)
        self.att_pub = self.qos.publisher(self, Attenuation, "~/attenuation", OUT_QOS)
        self.plot_slot: list[Any] = []
        self.plotted: Any = None  # the estimate frf.png shows
        self.plot_wake = threading.Event()
        # predictions (a synthesis each) from a thread of their own: estimates never wait
        self.pool: Any = None
        self.to_predict: collections.deque = collections.deque()
        self.predict_wake = threading.Event()
        threading.Thread(target=self._predictor, daemon=True).start()
        self.worker = threading.Thread(target=self._work, name="vabh_monitor", daemon=True)
        self.worker.start()
        self.plotter: threading.Thread | None = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.plotter = threading.Thread(target=self._plotter, daemon=True)
            self.plotter.start()
        self.create_timer(1.0, self._heartbeat, clock=steady(self))
        self.get_logger().info(
            f"monitoring at {self.fs:g} Hz: {self.core.method}, {self.core.n_period} samples "
            f"a period, {len(self.core.f_hz)} lines, settling {own['settle_s']:g} s")

    # ------------------------------------------------------------------ message path
    def _on_block(self, topic: str) -> Any:
        q, wake, counts = self.queue, self.wake, self.counts

        def cb(raw: bytes) -> None:  # the bytes only: decoding is the worker's
            q.append((topic, raw))
            counts[topic] += 1
            wake.set()
        return cb

    def _on_state(self, m: Any) -> None:
        self.queue.append(("controller_state", m))
        self.counts["controller_state"] += 1
        self.wake.set()

    # ------------------------------------------------------------------ worker
    def _work(self) -> None:
        while not self.stopping:
            self.wake.wait(0.1)
            self.wake.clear()
            try:
                self._drain(flush=time.monotonic() - self.last_rx > IDLE_S)
            except Exception as exc:  # never let the worker die silently
                self.get_logger().error(f"monitor step failed: {exc!r}")
                self.notes.append(f"error: {exc!r}")

    def _drain(self, *, flush: bool) -> None:
        q = self.queue
        self.stats["max_queue"] = max(self.stats["max_queue"], len(q))
        events: list[Event] = []
        t0 = time.monotonic()
        while q:
            topic, item = q.popleft()
            if topic == "controller_state":
                st = State.from_msg(item)
                new = st.config_id not in self.core.records
                events += self.core.add_state(st)
                if new and self.own["predict"]:
                    self.to_predict.append(st)
                    self.predict_wake.set()
                continue
            self.last_rx = t0
            try:
                first, _rate, data = signal_block_from_cdr(item)
            except (BagError, ValueError, struct.error) as exc:  # a message that is no block
                events.append(Event("note", None, f"{topic}: unreadable block: {exc}"))
                continue
            ev = self.core.add_block(topic, first, data)
            if ev is not None:
                events.append(ev)
        events += self.core.step(flush=flush)
        if events:
            self.stats["max_step_s"] = max(self.stats["max_step_s"], time.monotonic() - t0)
        for e in events:
            self._publish(e)

    def _delay(self) -> int:
        d = self.own["loop_delay_samples"]
        if d:
            return d
        pubs = self.get_publishers_info_by_topic(self.resolve_topic_name("controller_state"))
        return 1 if any(p.node_name == "vabh_rt" for p in pubs) else self.cfg.block_size

    def _predictor(self) -> None:
        while not self.stopping:
            if not self.predict_wake.wait(0.2):
                continue
            self.predict_wake.clear()
            while self.to_predict:
                self._predict(self.to_predict.popleft())

    def _predict(self, st: State) -> None:
        """The model's closed loop for ``st``, synthesized in a process of its own: a
        synthesis holds the interpreter for a second or more, which would delay the
        estimates (and the view in ``vabh watch``) by as much."""
        if not self.own["predict"] or self.plant_d is None:
            return
        if not st.enabled:
            if self.core.open_loop is not None:
                self.core.predictions[st.config_id] = self.core.open_loop
            return
        flat = {k: v for k, v in st.parameters.items() if k in vp.CONTROLLER_SPECS}
        if self.pool is None:
            import concurrent.futures
            import multiprocessing

            # a fork server: a fork of this process (DDS threads running) could hang
            self.pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("forkserver"))
        try:
            T = self.pool.submit(predict_closed_loop, self.cfg, flat, self.plant_d,
                                 self._delay(), self.core.f_hz).result()
            self.core.predictions[st.config_id] = T
        except Exception as exc:  # a refused configuration, a worker that died
            self.notes.append(f"config {st.config_id}: no prediction: {exc}")

    # ------------------------------------------------------------------ publishing
    def _publish(self, e: Event) -> None:
        if e.kind != "estimate":
            self.notes.append(e.text)
            self.last_event = e.text
            level = DiagnosticStatus.WARN if e.kind in ("skip", "retract") else DiagnosticStatus.OK
            self._diagnostics(level, e.text)
            if e.kind != "note":
                self.get_logger().warn(e.text)
            return
        est = e.estimate
        assert est is not None
        self.stats["estimates"] += 1
        ends = [r.end or 0 for r in self.core.rings.values()]
        self.stats["worst_lag_samples"] = max(self.stats["worst_lag_samples"],
                                              min(ends) - est.end_sample)
        m = FrequencyResponse()
        set_time(m.header.stamp, est.end_sample / self.fs)
        m.config_id, m.enabled, m.method = est.state.config_id, est.state.enabled, est.method
        m.periods, m.first_sample, m.end_sample = est.periods, est.first_sample, est.end_sample
        m.frequency_hz = [float(f) for f in est.f_hz]
        m.magnitude = [float(v) for v in np.abs(est.H)]
        m.magnitude_db = db(est.H)
        m.phase_deg = [float(v) for v in np.degrees(np.angle(est.H))]
        m.coherence = [float(v) for v in np.nan_to_num(est.coherence, nan=0.0)]
        m.baseline_magnitude_db = db(est.baseline_H) if est.baseline_H is not None else []
        m.predicted_magnitude_db = db(est.predicted) if est.predicted is not None else []
        self.frf_pub.publish(m)
        a = Attenuation()
        a.header.stamp = m.header.stamp
        a.config_id, a.enabled, a.periods = est.state.config_id, est.state.enabled, est.periods
        base = self.core.baseline()
        a.baseline_config_id = int(self.core.baseline_id or 0)
        rows = e.attenuation
        a.frequency_hz = [r["frequency_hz"] for r in rows]
        a.measured_db = [r["attenuation_db"] for r in rows]
        a.predicted_db = [r.get("predicted_db", math.nan) for r in rows]
        a.std_error_db = [r.get("std_error_db", math.nan) for r in rows]
        a.change_db = [r.get("change_db", math.nan) for r in rows]
        a.parameters = json.dumps(est.state.parameters)
        self.att_pub.publish(a)
        what = ", ".join(f"{r['frequency_hz']:.0f} Hz {r['attenuation_db']:+.2f} dB"
                         for r in rows[:4])
        self._diagnostics(DiagnosticStatus.OK,
                          f"config {est.state.config_id} ({'on' if est.state.enabled else 'off'}"
                          f"): {est.periods} period(s)"
                          + (f"; {what}" if what else
                             "; no baseline yet" if base is None else ""), rows)
        if self.out_dir is not None:
            self.plot_slot[:] = [est]
            self.plot_wake.set()

    def _diagnostics(self, level: int, message: str, rows: list[dict] | None = None) -> None:
        st = DiagnosticStatus(name=self.get_name(), hardware_id="vabh", level=level,
                              message=message)
        c = self.core
        st.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ("skipped_periods", c.skipped), ("skip_reasons", json.dumps(c.skip_reasons)),
            ("last_event", self.last_event),
            ("baseline", (c.baseline() or (None, None, "none yet"))[2]),
            ("gaps_samples", json.dumps({s: r.missing for s, r in c.rings.items()})),
            ("received", json.dumps(self.counts)),
            ("received_to_sample", min((r.end or 0) for r in c.rings.values())),
            ("worst_lag_samples", self.stats["worst_lag_samples"]),
            ("queue", len(self.queue)))]
        for r in rows or []:
            st.values.append(KeyValue(key=f"mode {r['mode']} ({r['frequency_hz']:.1f} Hz) dB",
                                      value=f"{r['attenuation_db']:.2f}"))
        self.qos.publish([st])

    def _heartbeat(self) -> None:
        if not self.core.states:
            self._diagnostics(DiagnosticStatus.WARN if self.counts["acceleration"] else
                              DiagnosticStatus.OK,
                              "waiting for controller_state (the configuration)"
                              if self.counts["acceleration"] else "waiting for signals")

    def _plotter(self) -> None:
        from vabh_core.workflows.figures import LIVE_FRF_MIN_S, live_frf

        while not self.stopping:
            if not self.plot_wake.wait(0.2):
                continue
            time.sleep(LIVE_FRF_MIN_S)  # the latest estimate after the pause, not each one
            self.plot_wake.clear()
            if self.plot_slot and self.out_dir is not None and not self.stopping:
                self._plot(live_frf, self.plot_slot[0])

    def _plot(self, live_frf: Any, est: Any) -> None:
        assert self.out_dir is not None
        if est is self.plotted:  # drawn already: a render costs seconds on a loaded machine
            return
        st = est.state
        live_frf(self.out_dir / "frf.png", est.f_hz, db(est.H),
                 baseline_db=db(est.baseline_H) if est.baseline_H is not None else None,
                 predicted_db=db(est.predicted) if est.predicted is not None else None,
                 title=f"config {st.config_id} ({'on' if st.enabled else 'off'}), "
                 f"{est.periods} period(s), to t = {est.end_sample / self.fs:.2f} s")
        self.plotted = est

    # ------------------------------------------------------------------ end
    def close(self) -> None:
        self.stopping = True
        self.worker.join(timeout=10.0)
        if self.plotter is not None:
            self.plotter.join(timeout=10.0)
        self._drain(flush=True)
        if self.pool is not None:
            self.pool.shutdown(wait=False, cancel_futures=True)
        summary = {**self.core.summary(), "received": self.counts, "stats": self.stats}
        if self.out_dir is not None:
            from vabh_core.workflows.figures import live_frf

            if self.plot_slot:
                self._plot(live_frf, self.plot_slot[0])
            (self.out_dir / "monitor.json").write_text(json.dumps(summary, indent=2,
                                                                  default=str))
        self.get_logger().info(f"monitor closed: {self.stats['estimates']} estimates, "
                               f"{self.core.skipped} periods skipped")


def overrides(argv: list[str], name: str = VabhMonitor.NAME) -> list[Any]:
    """The excitation's section of the params files, then the monitor's own, then ``-p``."""
    out = {p.name: p for p in section_overrides(argv, ("excitation_generator", name), SPECS)}
    out.update({p.name: p for p in command_line_overrides(name, argv)})
    return list(out.values())


def main() -> int:
    return run_node(VabhMonitor, overrides=overrides(sys.argv))


if __name__ == "__main__":
    raise SystemExit(main())
