"""``vabh replay BAG``: republish a bag's blocks in order over ROS 2, with /clock.

Blocks keep their recorded boundaries and ``first_sample``. ``rate`` paces them
to simulated time (1 = real time, 0 = as fast as possible). ``lockstep``
names a topic that answers every block (``control_force`` from a
``vabh_controller`` fed with ``acceleration``): the next block goes out only
when the answer to the previous one is in, so nothing is dropped however fast
it runs, and the answers are returned, compared with what the bag recorded on
that topic, and written to a bag with ``out``: the run as recorded over the
replayed samples (its signals, configurations and params, from the bag's own
metadata), the answers in place of the recorded topic, so that ``vabh analyze``
takes it with nothing else.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import rclpy
import rclpy.experimental
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from vabh_msgs.msg import SignalBlock

from vabh_core.errors import VabhError
from vabh_core.records.bags import SIGNAL_TOPICS, BagWriter, read_run

from ..blocks import block, block_data, set_time
from ..qos import BLOCK_QOS, BLOCK_SUB_QOS, CLOCK_QOS


class ReplayError(VabhError):
    """Nobody listens to the replay, or the lockstep answer does not come."""


def _blocks(sig, lo: int, hi: int):
    starts = list(sig.block_starts) + [sig.first_sample + len(sig.data)]
    for s, e in zip(starts[:-1], starts[1:], strict=True):
        if s >= lo and e <= hi:
            yield s, sig.data[s - sig.first_sample: e - sig.first_sample]


def replay(bag: Path, *, topics: list[str] | None = None, rate: float = 1.0,
           lockstep: str | None = None, from_sample: int = 0, to_sample: int | None = None,
           out: Path | None = None, timeout_s: float = 30.0, say=None) -> dict:
    """Replay; ``say`` (a print-like callable) is told what the replay waits for."""
    run = read_run(bag, require=tuple(topics or ()))
    topics = topics or [t for t in SIGNAL_TOPICS if t in run.signals]
    hi = to_sample if to_sample is not None else 2**62
    queue = sorted(((s, t, d) for t in topics for s, d in _blocks(run.signals[t], from_sample, hi)),
                   key=lambda x: (x[0], x[1]))
    fs = next(iter(run.signals.values())).sample_rate
    rclpy.init()
    node = Node("vabh_replay")
    ex = rclpy.experimental.EventsExecutor()
    ex.add_node(node)
    pubs = {t: node.create_publisher(SignalBlock, t, BLOCK_QOS) for t in topics}
    clock = node.create_publisher(Clock, "/clock", CLOCK_QOS)
    answers: dict[int, np.ndarray] = {}
    if lockstep:
        node.create_subscription(SignalBlock, lockstep,
                                 lambda m: answers.__setitem__(int(m.first_sample),  # type: ignore[attr-defined]
                                                               block_data(m)), BLOCK_SUB_QOS)

    def spin_until(cond) -> bool:
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                return False
            ex.spin_once(timeout_sec=0.01)
        return True

    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    want = f"a subscriber on {', '.join(topics)}" + (f" and a publisher of {lockstep}"
                                                      if lockstep else "")
    if say is not None:
        say(f"replay: waiting up to {timeout_s:g} s for {want} (ROS_DOMAIN_ID={domain}; "
            "the nodes must run in this network namespace)")
    try:
        if not spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
                          and (not lockstep or node.count_publishers(lockstep) > 0)):
            deaf = [t for t, p in pubs.items() if p.get_subscription_count() == 0]
            silent = [lockstep] if lockstep and node.count_publishers(lockstep) == 0 else []
            raise ReplayError(
                f"nobody listened in {timeout_s:g} s: no subscriber on {', '.join(deaf) or '-'}"
                + (f", no publisher of {', '.join(silent)}" if silent else "")
                + f" in ROS domain {domain} of this network namespace (start vabh_controller "
                "there, e.g. inside the same tools/in_netns.sh shell)")
        t0 = time.monotonic()
        sent = 0
        for s, t, d in queue:
            if rate > 0:
                lag = t0 + (s - from_sample) / fs / rate - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
            pubs[t].publish(block(s, fs, d))
            c = Clock()
            set_time(c.clock, s / fs)
            clock.publish(c)
            sent += 1
            if lockstep and t == topics[0] and not spin_until(lambda s=s: s in answers):
                raise ReplayError(f"no answer on {lockstep} to the block at sample {s} "
                                  f"within {timeout_s:g} s")
            ex.spin_once(timeout_sec=0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if out is not None and answers and lockstep:
        write_echo(out, run, lockstep, answers, from_sample, hi)
    return {"blocks": sent, "answers": answers, "wall_s": time.monotonic() - t0,
            "compared": compare(run, lockstep, answers) if lockstep else None}


def compare(run, topic: str, answers: dict[int, np.ndarray]) -> dict | None:
    """The answers against the bag's own record of ``topic`` on the same samples: largest
    difference and the record's RMS there (None when the bag has no such record)."""
    rec = run.signals.get(topic)
    if rec is None or not answers:
        return None
    got = np.concatenate([answers[s] for s in sorted(answers)])
    lo = min(answers) - rec.first_sample
    want = rec.data[lo:lo + len(got)]
    if len(want) < len(got):
        return None
    return {"samples": len(got), "max_abs_difference": float(np.max(np.abs(got - want))),
            "recorded_rms": float(np.sqrt(np.mean(want**2)))}


def write_echo(out: Path, run, topic: str, answers: dict[int, np.ndarray], lo: int,
               hi: int) -> None:
    """The run as recorded over samples ``[lo, hi)``, with ``answers`` as ``topic``."""
    fs = next(iter(run.signals.values())).sample_rate
    with BagWriter(out) as w:
        if run.params is not None:
            w.set_params(run.params)
        if run.schedule is not None:
            w.set_schedule(run.schedule)
        if run.loop_delay_samples:
            w.set_loop_delay(run.loop_delay_samples)
        for st in run.states:
            w.write_state(st, fs)
        for t, sig in run.signals.items():
            if t != topic:
                for s, d in _blocks(sig, lo, hi):
                    w.write_block(t, s, fs, d)
        for s in sorted(answers):
            w.write_block(topic, s, fs, answers[s])
