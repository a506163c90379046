import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core.control.controller import synthesize
from vabh_core.control.loop import discretize_plant, simulate
from vabh_core.model.structures import experimental_plant
from vabh_core.records import bags
from vabh_ros import rig

ROOT = Path(__file__).resolve().parents[2]
# The loop's pace where a user's depth-10 monitor must get every block: 25 blocks/s
# lets a Python monitor stall 0.4 s (test_interop.monitored_run).
MONITOR_RTF = 0.005


@contextmanager
def started(cmd: list[str], log: Path, env: dict | None = None):
    """A node process, stopped with SIGINT (as Ctrl-C) at the end; yields the Popen."""
    with open(log, "w") as fh:
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
    try:
        yield p
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def pytest_collection_modifyitems(config, items):
    if rig.in_loopback_netns():
        return
    skip = pytest.mark.skip(reason="DDS tests run only inside the loopback-only namespace "
                            "(make test, tools/in_netns.sh)")
    for item in items:
        if "vabh_ros" in str(item.fspath):
            item.add_marker(skip)


@pytest.fixture(scope="session")
def small_params(tmp_path_factory) -> Path:
    """The nominal setup with a 0.1 s multisine (10 Hz lines) for short runs."""
    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=10.0, period_s=0.1)
    p = tmp_path_factory.mktemp("params") / "small.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


SCHEDULE = [
    {"name": "plant", "set": {"enabled": False}, "settle_s": 0.1, "periods": 2},
    {"name": "vabh", "set": {"enabled": True}, "settle_s": 0.1, "periods": 2},
    # 21 TPa is unstable with the nominal wedge and 200 µs of delay: refused
    {"name": "too stiff", "set": {"abh.youngs_modulus_pa": 2.1e13}, "settle_s": 0.0,
     "periods": 1},
    # 0.8 m: 10.1 dB / 612 µs of margin at one block (2 m keeps 0.23 dB: refused)
    {"name": "shorter", "set": {"abh.length_m": 0.8}, "settle_s": 0.1, "periods": 2},
    {"name": "more modes", "set": {"n_cb": 30}, "settle_s": 0.1, "periods": 2},
]


@pytest.fixture(scope="session")
def schedule_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("schedule") / "schedule.yaml"
    p.write_text(yaml.safe_dump(SCHEDULE, sort_keys=False))
    return p


def _bench(tmp_path_factory, small_params, schedule_file, composed):
    out = tmp_path_factory.mktemp("composed" if composed else "separate")
    s = rig.run(small_params, schedule_file=schedule_file, out=out, composed=composed,
                  progress=False, analyze=False)
    assert "error" not in s, f"{s['error']} (logs: {out / 'ros_logs'})"
    return s


@pytest.fixture(scope="session")
def separate_run(tmp_path_factory, small_params, schedule_file):
    return _bench(tmp_path_factory, small_params, schedule_file, False)


@pytest.fixture(scope="session")
def composed_run(tmp_path_factory, small_params, schedule_file):
    return _bench(tmp_path_factory, small_params, schedule_file, True)


def offline(cfg, run: bags.Run):
    """vabh_core's discrete loop driven by the bag's excitation and configurations."""
    acc = run.signals["acceleration"]
    n = len(acc.data)
    exc = run.signals["excitation"].data[:n]
    sched = [(s.effective_from_sample,
              synthesize(cfg.with_controller(**s.parameters)) if s.enabled else None)
             for s in run.states]
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    return simulate(plant_d, sched, exc, block_size=cfg.block_size)


def configurations(run: bags.Run) -> list[tuple[int, int, dict]]:
    """(config_id, first sample, parameters) of each configuration once: a node may
    publish a configuration's state again (a status change, e.g. the watchdog during a
    long hold on a loaded machine)."""
    seen: dict[int, tuple[int, int, dict]] = {}
    for s in run.states:
        seen.setdefault(s.config_id, (s.config_id, s.effective_from_sample, s.parameters))
    return list(seen.values())


def rel_err(x, ref):
    """Largest difference relative to the reference's RMS.

    Bounds used with it: 1e-9 where the nodes and vabh_core run the same filters on
    the same machine (equal to the last bit in practice; the margin covers another
    summation order inside BLAS, 1e-13 at most after 1e6 samples of these stable
    filters), 1e-12 for one block through one controller (no accumulation).
    """
    return float(np.max(np.abs(x - ref)) / np.sqrt(np.mean(ref**2)))


def run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "vabh.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=dict(os.environ))


def watch_params(tmp_path: Path, period_s: float, sample_rate_hz: float = 5000.0) -> Path:
    """A cheap loop for vabh watch: a multisine of ``period_s`` up to 500 Hz, the VABH off
    (the baseline first), 300 wedge elements (a quicker synthesis on each set)."""
    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    sp = doc["/**"]["ros__parameters"]
    sp["loop"].update(sample_rate_hz=sample_rate_hz, block_size=20)
    sp["plant"]["f_max_hz"] = 2000.0
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=1 / period_s,
                                                          f_max_hz=500.0, period_s=period_s)
    ctrl = doc["vabh_controller"]["ros__parameters"]
    ctrl["enabled"] = False
    ctrl["abh"]["n_elements"] = 300
    p = tmp_path / "watch.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


class Tmux:
    """A private tmux server (its own socket, no user config) holding the pane ``watch``."""

    def __init__(self, sock: Path) -> None:
        self.base = ["tmux", "-S", str(sock), "-f", "/dev/null"]

    def __call__(self, *args: str) -> str:
        return subprocess.run([*self.base, *args], capture_output=True, text=True,
                              timeout=20).stdout

    def screen(self) -> str:
        return self("capture-pane", "-p", "-t", "watch")

    def wait_for(self, cond: str | Callable[[str], bool], what: str, timeout_s: float = 90.0,
                 note: Callable[[], str] = lambda: "") -> str:
        """The first screen that matches ``cond`` (a regular expression or a predicate),
        polled every 0.2 s; AssertionError with the last screen (and ``note()``) after
        ``timeout_s``."""
        ok = cond if callable(cond) else (lambda s: re.search(cond, s) is not None)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            s = self.screen()
            if ok(s):
                return s
            time.sleep(0.2)
        raise AssertionError(f"{what}: not on screen within {timeout_s} s:\n{self.screen()}"
                             f"{note()}")
