"""The bench's own node: follows /clock, sets the controller's parameters at the
segment boundaries through the parameter services, ends the plant's run."""

from __future__ import annotations

import time
from collections.abc import Callable

import rclpy
import rclpy.executors
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from tqdm import tqdm
from vabh_msgs.msg import ControllerState

from vabh_core import params as vp
from vabh_core.workflows.schedule import segment_samples

from ..blocks import samples_at
from ..clients import answered
from ..qos import CLOCK_QOS, HELD_CLOCK_S, STATE_QOS

STALL_S = 60.0  # one host: no simulated progress for this long ends the run
# Discovery and the first matches (across a link, on a loaded machine) may take
# longer than a short link timeout: before the first step only this limit applies.
# Every wait also ends as soon as a node exits (with its own reason), so a generous
# limit costs nothing when something is wrong: a node synthesizing its first
# configuration on a loaded machine took more than 45 s to answer.
START_S = 180.0
ANSWER_S = 120.0  # a node's parameter services, once seen, answer a read within this


def _typed(name: str, value):
    spec = vp.CONTROLLER_SPECS.get(name) or vp.PLANT_SPECS.get(name)
    return spec.check(name, value) if spec else value


def numbers(figures: dict[str, str]) -> dict:
    """Diagnostics values (strings on the wire) as what they are: int, float, bool, None."""
    out: dict = {}
    for k, v in figures.items():
        if v in ("None", "True", "False"):
            out[k] = {"None": None, "True": True, "False": False}[v]
            continue
        for cast in (int, float):
            try:
                out[k] = cast(v)
                break
            except ValueError:
                out[k] = v
    return out


def exited(procs) -> dict[str, int]:
    """The nodes of ``procs`` whose process has exited, with their exit codes."""
    return {p.name: p.popen.returncode for p in procs if p.popen.poll() is not None}


class _Driver:
    def __init__(self, cfg: vp.Config, ctrl_node: str = "vabh_controller",
                 loop_node: str = "plant_simulator", procs=()) -> None:
        self.fs = cfg.sample_rate_hz
        self.procs = list(procs)  # every wait ends as soon as one of them exits
        self.node = rclpy.create_node("vabh_bench")
        self.now = 0
        self.states: list[ControllerState] = []
        self.node.create_subscription(Clock, "/clock", self._clock, CLOCK_QOS)
        self.node.create_subscription(ControllerState, "controller_state", self.states.append,
                                      STATE_QOS)
        # who is still heard: the plant by its /clock, the controller by its diagnostics
        self.heard = {"plant": time.monotonic(), "controller": time.monotonic()}
        self.ctrl_node = ctrl_node
        self.loop_figures: dict[str, str] = {}  # the last diagnostics of the loop's owner
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diagnostics, 10)
        self.ctrl = AsyncParameterClient(self.node, ctrl_node)
        self.loop_node = loop_node
        self.silent: str | None = None  # a host a set gave up on, not heard (set())
        self.link: LinkControl | None = None  # taken down and up on its schedule in any wait
        self.plant = AsyncParameterClient(self.node, loop_node)
        self.ex = rclpy.executors.SingleThreadedExecutor()
        self.ex.add_node(self.node)

    def _clock(self, c: Clock) -> None:
        self.now = samples_at(c.clock, self.fs)
        self.heard["plant"] = time.monotonic()

    def _diagnostics(self, m: DiagnosticArray) -> None:
        for s in m.status:
            if s.name == self.ctrl_node:
                self.heard["controller"] = time.monotonic()
                if s.name == "vabh_rt":
                    self.loop_figures = {kv.key: kv.value for kv in s.values}
                    # the loop's /clock, said again: a free-paced loop can have published
                    # its whole run before this node's /clock subscription was matched
                    published = self.loop_figures.get("published_samples", "")
                    if published.isdigit() and int(published) > self.now:
                        self.now = int(published)
                        self.heard["plant"] = time.monotonic()

    def spin_until(self, cond, timeout_s: float) -> bool:
        """True once ``cond()``; False after ``timeout_s`` or as soon as a node exits. The
        link keeps its schedule meanwhile (a set made while it is down is answered once it
        is up again)."""
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end or exited(self.procs):
                return False
            self.ex.spin_once(timeout_sec=0.02)
            if self.link is not None:
                self.link.step(self.now)
        return True

    def answers(self, client: AsyncParameterClient, timeout_s: float = ANSWER_S) -> bool:
        """A read and an empty set of ``client``'s node answered (as
        clients.parameters_answer, each asked every second), False after ``timeout_s`` or
        once a node has exited."""
        end = time.monotonic() + timeout_s
        for call in (lambda: client.get_parameters(["use_sim_time"]),
                     lambda: client.set_parameters([])):
            while answered(self.ex, call, timeout_s=1.0) is None:
                if time.monotonic() >= end or exited(self.procs):
                    return False
        return True

    def silent_hosts(self, limit_s: float) -> list[str]:
        """The hosts not heard from for more than ``limit_s`` (wall seconds), sorted."""
        t = time.monotonic()
        return sorted(h for h, seen in self.heard.items() if t - seen > limit_s)

    def set(self, client: AsyncParameterClient, values: dict, *,
            silent_s: float | None = None) -> list:
        """The set's (accepted, reason) per value. With ``silent_s``, a set to the block
        loop's plant gives up once the plant has not been heard for that long (a held
        plant says its /clock each HELD_CLOCK_S): ``self.silent`` then names it."""
        fut = client.set_parameters([Parameter(k, value=_typed(k, v)) for k, v in values.items()])
        limit = None if silent_s is None or self.loop_node != "plant_simulator" else \
            max(silent_s, 3 * HELD_CLOCK_S)

        def gone() -> bool:
            return limit is not None and time.monotonic() - self.heard["plant"] > limit
        self.spin_until(lambda: fut.done() or gone(), ANSWER_S)
        if not fut.done():
            if gone():
                self.silent = "plant"
                return [(False, f"the plant not heard for {limit:g} s")]
            return [(False, f"no answer from the parameter service in {ANSWER_S:g} s")]
        return [(r.successful, r.reason) for r in fut.result().results]


class LinkControl:
    """A link the bench takes down at a simulated time, for a wall-clock while."""

    def __init__(self, name: str, set_link: Callable[[bool], None], *, down_at_sample: int,
                 down_s: float) -> None:
        self.name, self._set = name, set_link
        self.down_at, self.down_s = down_at_sample, down_s
        self.down_since: float | None = None
        self.log: list[dict] = []

    def step(self, now_sample: int) -> None:
        t = time.monotonic()
        if self.down_since is None and not self.log and now_sample >= self.down_at:
            self._set(False)
            self.down_since = t
            self.log.append({"down_at_sample": now_sample, "wall": t})
        elif self.down_since is not None and t - self.down_since >= self.down_s:
            self.restore()

    def restore(self) -> None:
        """The link up again, if this took it down."""
        if self.down_since is not None:
            self._set(True)
            self.log.append({"up_after_s": time.monotonic() - self.down_since})
            self.down_since = None


def _next_segment(d: _Driver, cfg: vp.Config, seg, at: int, *, last: bool,
                  events: dict, stall_s: float) -> bool:
    """With the plant held at sample ``at``: set the segment's parameters, release the
    hold (at the segment's end, or the run's end for the last one), and check that an
    accepted set took effect at ``at``. False when the run cannot go on."""
    # the new configuration is the one with a higher id: a state published again (a fault,
    # the watchdog during a long hold) is not it. The one running is known first (its state
    # is latched): a bench whose state subscription matched late took the first for the new
    if not d.spin_until(lambda: bool(d.states), ANSWER_S):
        events["died"] = exited(d.procs) or (f"no controller_state from {d.ctrl_node} in "
                                             f"{ANSWER_S:g} s (before the set of {seg.name!r})")
        return False
    last_id = max(st.config_id for st in d.states)
    t_set = time.monotonic()
    res = d.set(d.ctrl, seg.set)
    t_answer = time.monotonic() - t_set
    accepted = all(ok for ok, _ in res)
    end = at + segment_samples(seg, cfg)
    release = ({"duration_s": end / d.fs, "hold_at_sample": 0} if last
               else {"hold_at_sample": end})
    held = [why for ok, why in d.set(d.plant, release, silent_s=stall_s) if not ok]
    if d.silent:  # a host gone (a link down): a stall, named as one
        events.update(stalled_at_sample=at, stall_s=stall_s, started=True,
                      silent_hosts=sorted({d.silent, *d.silent_hosts(stall_s)}))
        return False
    if held:
        events["died"] = exited(d.procs) or (f"the plant did not leave its hold at sample "
                                             f"{at}: {'; '.join(held)}")
        return False
    def new() -> list:
        return [st for st in d.states if st.config_id > last_id]
    if accepted and not d.spin_until(lambda: bool(new()), ANSWER_S):
        events["died"] = exited(d.procs) or (f"accepted set of {seg.name!r} never took effect "
                                             f"(no new configuration in {ANSWER_S:g} s)")
        return False
    start = new()[0].effective_from_sample if accepted else at
    events["sets"].append({"segment": seg.name, "set": seg.set, "accepted": accepted,
                           "reasons": [r for _, r in res if r],
                           "effective_from_sample": start, "planned_sample": at,
                           "answer_s": round(t_answer, 3),
                           "landed_s": round(time.monotonic() - t_set, 3)})
    if start != at:
        events["died"] = (f"set of {seg.name!r} took effect at sample {start}, "
                          f"not at the planned {at}")
        return False
    return True


def drive(cfg: vp.Config, schedule, bounds: list[int], procs, *, progress: bool,
          stop: dict, stall_s: float = STALL_S, link: LinkControl | None = None,
          loop: str = "block") -> dict:
    """Run the schedule until its end or ``stop["flag"]``; return the events.

    ``stall_s`` without progress of simulated time stops the run (the hosts not
    heard from for that long are named; before the loop's first step, at least
    ``START_S``); ``link`` is taken down and up on its
    schedule.
    """
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    ctrl, owner = ("vabh_rt", "vabh_rt") if loop == "rt" else ("vabh_controller",
                                                                "plant_simulator")
    d = _Driver(cfg, ctrl, owner, procs=procs)
    d.link = link
    events: dict = {"sets": []}
    ms = d.fs / 1000  # the bar counts whole simulated milliseconds (no float residue)
    bar = tqdm(total=int(bounds[-1] / ms), unit="sim ms", disable=not progress,
               mininterval=1.0, desc="bench", leave=False)
    try:
        ok = d.spin_until(lambda: d.ctrl.services_are_ready() and d.plant.services_are_ready()
                          or stop["flag"], START_S)
        if not ok or not stop["flag"] and not all(d.answers(c) for c in (d.ctrl, d.plant)):
            # a node that exited says why itself (its log); else name what did not answer
            events["died"] = exited(procs) or (
                f"nodes did not come up within {START_S:g} s" if not ok
                else f"the nodes' parameter services did not answer within {ANSWER_S:g} s")
            return events
        end = bounds[0]  # the plant holds here (run_params_file) until the next set is in
        seg = 0
        last_progress, last_now = time.monotonic(), d.now  # first: the first clock that moves
        first = None
        while not stop["flag"]:
            d.ex.spin_once(timeout_sec=0.02)
            if link is not None:
                link.step(d.now)
            dead = exited(procs)
            if dead:
                events["died"] = dead
                break
            if d.now != last_now:
                last_progress, last_now = time.monotonic(), d.now
                if first is None:
                    first = (last_progress, d.now)
                    bar.reset(total=bar.total)  # the ETA from the loop's pace, not start-up's
                bar.update(int(d.now / ms) - bar.n)
            elif d.now < end and time.monotonic() - last_progress > (
                    limit := stall_s if first is not None else max(stall_s, START_S)):
                events["stalled_at_sample"] = d.now
                events["stall_s"] = limit
                events["started"] = first is not None
                events["silent_hosts"] = d.silent_hosts(limit)
                break
            if d.now < end:
                continue
            if seg + 1 >= len(schedule):
                break
            seg += 1
            if not _next_segment(d, cfg, schedule[seg], end, last=seg + 1 == len(schedule),
                                 events=events, stall_s=stall_s):
                break
            end += segment_samples(schedule[seg], cfg)
            last_progress = time.monotonic()  # the hold is not a stall
            if seg + 1 == len(schedule):
                bar.total = int(end / ms)
        if stop["flag"]:
            events["interrupted"] = True
        events["end_sample"] = d.now
        if loop == "rt":  # the supervisor's last word on its loop (diagnostics at 1 Hz;
            # a loaded machine may take a while: waited for, not assumed)
            d.spin_until(lambda: int(d.loop_figures.get("samples", -1)) >= d.now, 15.0)
            events["loop_stats"] = numbers(d.loop_figures)
        if first is not None:  # loop speed from the first to the last clock seen
            events["loop_wall_s"] = last_progress - first[0]
            events["loop_samples"] = d.now - first[1]
    finally:
        if link is not None:
            link.restore()  # leave the link as found
            events["link"] = {"name": link.name, "log": link.log}
        bar.close()
        d.node.destroy_node()
        rclpy.try_shutdown()
    return events
