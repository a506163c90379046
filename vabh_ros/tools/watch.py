"""``vabh watch``: the running loop in the terminal, live (rich).

It shows what a monitor publishes (``~/attenuation``, ``~/frf``) with the
loop's ``controller_state`` and ``/diagnostics``: the configuration and its
parameters (what changed since the last set), its margins and status, the
attenuation of each baseline resonance (measured, its standard error,
predicted, change since the last set) updated each period, every
configuration's last figures side by side, and the faults and notes of every
node. By default it runs its own monitor (a :class:`VabhMonitor` named
``vabh_watch`` in this process, fed by the params file); ``--attach NAME``
shows a ``vabh_monitor`` already running instead. ``--plot FILE`` refreshes a
PNG of the FRF (baseline, current, prediction) each period.

Works against any loop on the ROS domain: nodes started by hand, a bench,
a user's own nodes publishing ``SignalBlock`` and ``ControllerState``.
"""

from __future__ import annotations

import collections
import contextlib
import json
import math
import os
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rich import box
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text
from vabh_msgs.msg import Attenuation, FrequencyResponse

from ..blocks import state_subscriptions

LATCHED = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
LEVELS = {DiagnosticStatus.OK: "ok", DiagnosticStatus.WARN: "WARN",
          DiagnosticStatus.ERROR: "ERROR", DiagnosticStatus.STALE: "stale"}
# A node that publishes its status each second (vabh_rt, vabh_controller, a monitor) and
# has not for this long is shown gone: killed, hung, or its host cut off.
GONE_S = 5.0


class View(Node):
    """The watch's subscriptions and what they said last (callbacks only store)."""

    def __init__(self, monitor: str, *, plot: Path | None = None) -> None:
        super().__init__("vabh_watch_view")
        self.monitor = monitor.strip("/")
        self.lock = threading.Lock()
        self.states: dict[int, Any] = {}
        self.att: dict[int, Any] = {}       # config -> last Attenuation
        self.frf: Any = None
        self.diag: dict[str, DiagnosticStatus] = {}
        self.heard: dict[str, list[float]] = {}  # status name -> its last two arrivals
        self.log: Path | None = None  # where the nodes' log lines go (run)
        self.notes: collections.deque = collections.deque(maxlen=6)
        self.plot = plot
        self.plot_wake = threading.Event()
        self.create_subscription(Attenuation, f"/{self.monitor}/attenuation", self._att, LATCHED)
        self.create_subscription(FrequencyResponse, f"/{self.monitor}/frf", self._frf, LATCHED)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 100)
        state_subscriptions(self, self._state)
        if plot is not None:
            threading.Thread(target=self._plotter, daemon=True).start()

    def _att(self, m: Any) -> None:
        with self.lock:
            self.att[int(m.config_id)] = m

    def _frf(self, m: Any) -> None:
        with self.lock:
            self.frf = m
        self.plot_wake.set()

    def _state(self, m: Any) -> None:
        with self.lock:
            old = self.states.get(int(m.config_id))
            self.states[int(m.config_id)] = m
        if old is not None and old.status != m.status and m.status != "ok":
            self.notes.append(f"config {m.config_id}: {m.status}")

    def _diag(self, m: Any) -> None:
        with self.lock:
            for st in m.status:
                prev = self.diag.get(st.name)
                self.diag[st.name] = st
                self.heard[st.name] = [*self.heard.get(st.name, [])[-1:], time.monotonic()]
                if st.level != DiagnosticStatus.OK and (prev is None or prev.message
                                                        != st.message):
                    self.notes.append(f"{st.name}: {st.message}")

    def _plotter(self) -> None:
        from vabh_core.workflows.figures import LIVE_FRF_MIN_S, live_frf

        while True:
            if not self.plot_wake.wait(0.5):
                continue
            time.sleep(LIVE_FRF_MIN_S)  # the latest estimate after the pause, not each one
            self.plot_wake.clear()
            with self.lock:
                m = self.frf
            if m is None or self.plot is None:
                continue
            live_frf(self.plot, list(m.frequency_hz), list(m.magnitude_db),
                     baseline_db=list(m.baseline_magnitude_db),
                     predicted_db=list(m.predicted_magnitude_db),
                     title=f"config {m.config_id} ({'on' if m.enabled else 'off'}), "
                     f"{m.periods} period(s)")

    # ------------------------------------------------------------------ rendering
    def render(self) -> Group:
        with self.lock:
            states = dict(self.states)
            att = dict(self.att)
            diag = dict(self.diag)
            heard = {k: list(v) for k, v in self.heard.items()}
            frf = self.frf
            notes = list(self.notes)
        mon = diag.get(self.monitor)
        head = Text(f"vabh watch · monitor /{self.monitor}", style="bold")
        if frf is not None:
            head.append(f" · {frf.method} · estimated to sample {frf.end_sample}")
        if mon is not None:
            got = {kv.key: kv.value for kv in mon.values}.get("received_to_sample")
            if got is not None:
                head.append(f" · signal to sample {got}")
        parts: list[Any] = [head]
        if not states:
            parts.append(Text("waiting for controller_state ..."))
        else:
            cid = max(states, key=lambda k: (states[k].effective_from_sample, k))
            parts += self._config(states, cid)
            parts.append(self._table(att.get(cid), cid))
            parts.append(self._history(states, att))
        if mon is not None:
            parts.append(Text(f"monitor: {mon.message}"))
        parts.append(self._diagnostics(diag, notes, heard))
        if self.log is not None:
            parts.append(Text(f"node logs: {self.log}", style="dim"))
        return Group(*parts)

    def _config(self, states: dict, cid: int) -> list[Any]:
        s = states[cid]
        params = json.loads(s.parameters or "{}")
        prev = [k for k in states if k < cid]
        before = json.loads(states[max(prev)].parameters or "{}") if prev else {}
        changed = {k for k, v in params.items() if before.get(k, v) != v}
        line = Text(f"config {cid}  VABH {'on' if s.enabled else 'off'}  from sample "
                    f"{s.effective_from_sample}  status {s.status}", style="bold cyan")
        marg = Text(f"margins: gain {_num(s.gain_margin_db, 'dB')}  phase "
                    f"{_num(s.phase_margin_deg, 'deg')}  delay "
                    f"{_num(s.delay_margin_s * 1e6, 'us')}")
        ptext = Text("parameters: ")
        for k in sorted(params):
            ptext.append(f"{k}={params[k]}  ", style="bold yellow" if k in changed else "")
        return [line, marg, ptext]

    def _table(self, a: Any, cid: int) -> Any:
        if a is None:
            return Text(f"config {cid}: no estimate yet (settling, then one whole period)")
        t = Table(box=box.SIMPLE)
        for col in ("mode", "f (Hz)", "measured (dB)", "+-", "predicted (dB)", "change (dB)"):
            t.add_column(col, justify="right")
        if not len(a.frequency_hz):
            return Text(f"config {cid}: {a.periods} period(s); no baseline resonances yet")
        for k, f in enumerate(a.frequency_hz):
            t.add_row(str(k + 1), f"{f:.2f}", f"{a.measured_db[k]:.2f}",
                      _num(a.std_error_db[k]), _num(a.predicted_db[k]), _num(a.change_db[k]))
        return Group(Text(f"attenuation, config {cid}, {a.periods} period(s)", style="bold"), t)

    def _history(self, states: dict, att: dict) -> Any:
        ids = sorted(att)
        if not ids:
            return Text("")
        n = max(len(att[i].frequency_hz) for i in ids)
        t = Table(box=box.SIMPLE)
        t.add_column("config", justify="right")
        t.add_column("vabh")
        t.add_column("periods", justify="right")
        ref = att[ids[-1]] if len(att[ids[-1]].frequency_hz) == n else att[ids[0]]
        for k in range(n):
            f = ref.frequency_hz[k] if k < len(ref.frequency_hz) else math.nan
            t.add_column(f"{f:.0f} Hz", justify="right")
        for i in ids:
            a = att[i]
            t.add_row(f"#{i}", "on" if a.enabled else "off", str(a.periods),
                      *[f"{v:.2f}" for v in a.measured_db])
        return Group(Text("history: each configuration's last estimate (dB)"), t)

    def _diagnostics(self, diag: dict, notes: list[str],
                     heard: dict[str, list[float]] | None = None) -> Any:
        t = Table(box=box.SIMPLE, show_header=False)
        t.add_column("node")
        t.add_column("level")
        t.add_column("message", overflow="fold")
        heard = heard or {}
        for name in sorted(diag):
            st = diag[name]
            age = silent_s(name, heard)
            if age is not None:
                t.add_row(name, "GONE", f"no diagnostics for {age:.0f} s (last: "
                          f"{LEVELS.get(st.level, str(st.level))}, {st.message})"[:160],
                          style="bold red")
                continue
            t.add_row(name, LEVELS.get(st.level, str(st.level)), st.message[:160])
        for n in notes:
            t.add_row("note", "", n[:160])
        return Group(Text("diagnostics", style="bold"), t)


def silent_s(name: str, heard: dict[str, list[float]]) -> float | None:
    """How long a node that publishes its status periodically has been silent, when that
    is beyond GONE_S (else None). Periodic: heard at least twice. A node's event statuses
    (``NODE: qos ...``) go with their node's own."""
    own = name.split(":")[0]
    times = heard.get(own, [])
    if len(times) < 2:
        return None
    age = time.monotonic() - times[-1]
    return age if age > GONE_S else None


def _num(v: float, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.2f}" + (f" {unit}" if unit else "")


def run(*, params_file: Path | None, attach: str | None, plot: Path | None,
        overrides: dict[str, Any], refresh_hz: float = 4.0, duration_s: float = 0.0,
        console: Console | None = None) -> int:
    """The watch until Ctrl-C (or ``duration_s``): its own monitor unless ``attach``. On a
    terminal, the nodes' log lines go to a file (named below the view and at the end)."""
    from ..process import init

    stopper = init()
    nodes: list[Node] = []
    log = log_file() if os.isatty(2) else None  # a terminal's log lines would cut the view
    with _stderr_to(log):
        code = _watch(stopper, nodes, params_file=params_file, attach=attach, plot=plot,
                      overrides=overrides, refresh_hz=refresh_hz, duration_s=duration_s,
                      console=console, log=log)
    if log is not None:
        print(f"vabh watch: the nodes' log lines are in {log}")
    return code


def log_file() -> Path:
    """Where the watch's nodes log while the view is on the terminal (ROS_LOG_DIR, as ROS
    puts its own logs, else ~/.ros/log)."""
    base = Path(os.environ.get("ROS_LOG_DIR") or Path.home() / ".ros" / "log")
    return base / f"vabh_watch_{os.getpid()}.log"


@contextlib.contextmanager
def _stderr_to(path: Path | None) -> Iterator[None]:
    """File descriptor 2 into ``path`` (rclpy's and DDS's log lines are written there
    from C, below Python) while the view is drawn; as it was afterwards."""
    if path is None:
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stderr.flush()
    saved = os.dup(2)
    with open(path, "a") as fh:
        os.dup2(fh.fileno(), 2)
    try:
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)


def _watch(stopper: Any, nodes: list[Node], *, params_file: Path | None, attach: str | None,
           plot: Path | None, overrides: dict[str, Any], refresh_hz: float, duration_s: float,
           console: Console | None, log: Path | None) -> int:
    import rclpy
    from rclpy.parameter import Parameter

    from vabh_core import params as vp

    from ..parameters import StartupError
    from ..process import spin
    from ..vabh_monitor import VabhMonitor

    monitor = None
    try:
        if attach is None:
            argv = ["--params-file", str(params_file)] if params_file else []
            from ..parameters import section_overrides
            from ..vabh_monitor import overrides as monitor_overrides

            # in-process, rcl applies no params file: the shared section, then the
            # monitor's own sections as the node reads them
            ov = {p.name: p for p in section_overrides(argv, ("/**",), vp.SHARED_SPECS)}
            ov.update({p.name: p for p in monitor_overrides(argv)})
            ov.update({k: Parameter(k, value=v) for k, v in overrides.items()})
            try:
                monitor = VabhMonitor("vabh_watch", parameter_overrides=list(ov.values()))
            except (StartupError, vp.ParamsError) as exc:
                print(f"vabh watch: error: {exc}")
                return 2
            nodes.append(monitor)
        view = View(attach or "vabh_watch", plot=plot)
        view.log = log
        nodes.append(view)
        console = console or Console()
        end = time.monotonic() + duration_s if duration_s else math.inf
        # drawn only here, at refresh_hz (no refresh thread of rich's own beside it)
        # stderr not redirected into the view: it goes to the log file (run), not above
        with Live(view.render(), console=console, auto_refresh=False, screen=False,
                  redirect_stderr=False) as live:
            t = threading.Thread(target=spin, args=(nodes, stopper), daemon=True)
            t.start()
            while not stopper.stop and time.monotonic() < end:
                time.sleep(1 / refresh_hz)
                live.update(view.render(), refresh=True)
            stopper.stop = True
            t.join(timeout=5)
        return 0
    finally:
        if monitor is not None:
            monitor.close()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
