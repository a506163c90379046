"""vabh watch as a person uses it: in tmux, beside a hard loop started by hand at real
time, while `vabh param set` changes the VABH; what the screen shows is read back with
capture-pane and checked against `vabh analyze` of the run's bag."""

from __future__ import annotations

import collections
import contextlib
import json
import os
import re
import shlex
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from vabh_core import params

from ...conftest import doc_command, doc_folder
from ..conftest import Tmux, run_cli, started, watch_params

BIN = Path(sys.executable).parent
# A settling of half a period: the first estimate is whole 1.5 periods after a change,
# which leaves the view 1.5 periods (3 s) to show it within the three. (At 1 s
# periods a loaded machine's view once took 1.4 s beyond its 2 periods of signal.)
FS, PERIOD_S, SETTLE_S = 5000.0, 2.0, 1.0
N_PERIOD = int(FS * PERIOD_S)


def _history(screen: str) -> dict[int, tuple[str, int, list[float]]]:
    """The screen's history rows: config -> (on/off, periods, dB per resonance)."""
    out = {}
    for ln in screen.splitlines():
        m = re.match(r"\s*#(\d+)\s+(on|off)\s+(\d+)\s+(.*)$", ln)
        if m:
            out[int(m[1])] = (m[2], int(m[3]), [float(v) for v in m[4].split()])
    return out


def _current(screen: str) -> tuple[int, int] | None:
    """(config, periods) of the attenuation table on screen."""
    m = re.search(r"attenuation, config (\d+), (\d+) period", screen)
    return (int(m[1]), int(m[2])) if m else None


def _num(screen: str, pattern: str) -> int:
    m = re.search(pattern, screen)
    assert m, (pattern, screen)
    return int(m[1])


@contextlib.contextmanager
def _watching(tmp_path: Path, tmux: Tmux, watch: list[str], pf: Path, bag: Path, log: Path,
              *rt_overrides: str) -> Iterator[dict[str, str]]:
    """The recorder into ``bag``, the watch line ``watch`` in the tmux pane from
    ``tmp_path`` (its stderr in ``log``), then the reader's loop: vabh_rt of ``pf`` at real
    time, with ``-p`` of each of ``rt_overrides``. Once the block is left, the loop is
    stopped and the dict yielded holds the screen as it settles (``final``: the monitor
    estimates what is whole)."""
    after: dict[str, str] = {}
    with started([str(BIN / "bag_recorder"), "--ros-args", "--params-file", str(pf),
                  "-p", f"bag_path:={bag}"], tmp_path / "rec.log"):
        # the loop starts once the recorder and the watch's monitor listen
        tmux("new-session", "-d", "-s", "watch", "-x", "200", "-y", "60",
             # the pane's own size (a COLUMNS inherited from the caller would override it)
             f"cd {tmp_path} && env -u COLUMNS -u LINES {shlex.join(watch)} 2> {log}; "
             "sleep 600")
        try:
            rt_args = [a for o in rt_overrides for a in ("-p", o)]
            with started([str(BIN / "vabh_rt"), "--ros-args", "--params-file", str(pf),
                          "-p", "pace:=realtime", *rt_args, "-p", "wait_for_subscribers:=2"],
                         tmp_path / "rt.log") as rt:
                yield after
                rt.send_signal(signal.SIGINT)
                rt.wait(timeout=30)
            after["final"] = _settled(tmux)
        finally:
            tmux("kill-server")


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is missing (make setup "
                    "installs it as root)")
def test_watch_in_tmux_follows_param_sets_and_matches_the_analysis(tmp_path):
    """docs/guides/watch.md's `watch --params my.yaml` line as written, my.yaml a cheap
    loop of the reader's (watch_params), from a folder of its own."""
    pf = watch_params(tmp_path, PERIOD_S, FS).rename(tmp_path / "my.yaml")
    doc_folder(tmp_path)
    watch = doc_command("docs/guides/watch.md", "--params my.yaml", "--plot frf.png")
    assert watch[watch.index("--settle-s") + 1] == f"{SETTLE_S:g}"
    bag, log = tmp_path / "bag", tmp_path / "watch.log"
    tmux = Tmux(tmp_path / "tmux.sock")
    with _watching(tmp_path, tmux, watch, pf, bag, log, "samples_per_message:=250") as after:
        screens = _session(tmux, tmp_path)
    final = after["final"]
    (tmp_path / "screens.txt").write_text("\n\n=====\n\n".join([*screens, final]))
    hist = _history(final)
    skipped = _skipped(log)
    assert sorted(hist) == [0, 1, 2, 3], final
    r = run_cli("analyze", str(bag), "--params", str(pf), "--settle-s", str(SETTLE_S),
                "--json")
    assert r.returncode == 0, r.stderr
    ref = json.loads(r.stdout.strip().splitlines()[-1])
    compared = 0
    for seg in ref["segments"]:
        on, periods, values = hist[seg["config"]]
        assert on == ("on" if seg["enabled"] else "off")
        if seg["config"] == 0:
            assert all(v == 0.0 for v in values)
            continue
        # the watch's monitor subscribes best effort (it never holds the loop back): under
        # load it may lose samples, and then it must say so, skipping those periods
        lost = skipped.get(seg["config"], 0)
        assert seg["periods"] >= 2 and 1 <= periods <= seg["periods"] <= periods + lost, \
            (seg, hist, skipped)
        assert len(values) == len(seg["attenuation"])
        for v, a in zip(values, seg["attenuation"], strict=True):
            assert abs(v - a["attenuation_db"]) < 0.2, (seg["config"], v, a)
            compared += 1
    assert compared >= 12
    assert (tmp_path / "frf.png").stat().st_size > 10_000


@pytest.mark.guides
@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is missing (make setup "
                    "installs it as root)")
def test_the_nominal_watch_line_as_written_shows_the_attenuation_one_period_after_a_set(
        tmp_path):
    """The README's and docs/guides/watch.md's `vabh watch --params params/nominal.yaml` as
    written, beside the reader's hard loop of params/nominal.yaml at real time (the VABH
    off first, then `vabh param set vabh_rt enabled true`): the view shows the
    baseline's period, then the VABH's attenuation once one 10 s period after its
    settling is in, and these are `vabh analyze`'s figures of the recorded bag."""
    words = ("watch --params params/nominal.yaml",)
    watch = doc_command("README.md", *words)
    assert doc_command("docs/guides/watch.md", *words) == watch
    doc_folder(tmp_path)
    pf = tmp_path / "params" / "nominal.yaml"
    bag, log = tmp_path / "bag", tmp_path / "watch.log"
    tmux = Tmux(tmp_path / "tmux.sock")

    def wait_for(cond, what: str) -> str:
        return tmux.wait_for(cond, what, 120.0, lambda: f"\n{log.read_text()[-2000:]}")

    with _watching(tmp_path, tmux, watch, pf, bag, log, "samples_per_message:=1000",
                   "enabled:=false") as after:
        wait_for(lambda s: _history(s).get(0, ("", 0, []))[1] >= 1, "the baseline")
        r = run_cli("param", "set", "vabh_rt", "enabled", "true")
        assert r.returncode == 0, r.stdout + r.stderr
        on = wait_for(lambda s: (_current(s) or (-1,))[0] == 1, "the VABH's estimate")
    final = after["final"]
    (tmp_path / "screens.txt").write_text(f"{on}\n\n=====\n\n{final}")
    start = _num(on, r"config 1\s+VABH on\s+from sample (\d+)")
    cfg = params.load(pf)  # the settling is the watch's default, 1 s
    fs = int(cfg.sample_rate_hz)
    whole, rest = divmod(_num(on, r"estimated to sample (\d+)") - start - fs,
                         int(round(cfg.excitation.period_s * fs)))
    assert rest == 0 and whole >= 1, on  # its own period, after the 1 s settling
    hist = _history(final)
    r = run_cli("analyze", str(bag), "--params", str(pf), "--settle-s", "1", "--json")
    assert r.returncode == 0, r.stderr
    ref = json.loads(r.stdout.strip().splitlines()[-1])
    seg = next(x for x in ref["segments"] if x["config"] == 1)
    state, periods, values = hist[1]
    lost = _skipped(log).get(1, 0)
    assert state == "on" and 1 <= periods <= seg["periods"] <= periods + lost, (seg, hist)
    assert len(values) == len(seg["attenuation"]) >= 5
    for v, a in zip(values, seg["attenuation"], strict=True):
        assert abs(v - a["attenuation_db"]) < 0.2, (v, a)


def _settled(tmux: Tmux, quiet_s: float = 3.0, timeout_s: float = 60.0) -> str:
    """The screen once its history has stayed the same for ``quiet_s`` (a loaded machine's
    monitor may take longer to estimate its last periods); the last screen after
    ``timeout_s``."""
    end = time.monotonic() + timeout_s
    s = tmux.screen()
    hist, since = _history(s), time.monotonic()
    while time.monotonic() < end and time.monotonic() - since < quiet_s:
        time.sleep(0.2)
        s = tmux.screen()
        if _history(s) != hist:
            hist, since = _history(s), time.monotonic()
    return s


def _skipped(log: Path) -> dict[int, int]:
    """Periods the watch's monitor (node ``vabh_watch``) said it skipped, per configuration,
    from the watch's standard error and the run's ROS log files."""
    texts = [log.read_text()] if log.exists() else []
    ros_logs = Path(os.environ.get("ROS_LOG_DIR", "/nonexistent"))
    texts += [f.read_text(errors="replace") for f in ros_logs.glob("*.log")]
    mine = "\n".join(ln for t in texts for ln in t.splitlines() if "[vabh_watch]" in ln)
    seen = set(re.findall(r"config (\d+): period (\d+)\.\.\d+ skipped", mine))
    return dict(collections.Counter(int(c) for c, _ in seen))


def _session(tmux: Tmux, tmp_path: Path) -> list[str]:
    """Baseline, then three sets by `vabh param set`; after each, the screen must show
    the new configuration's attenuation, estimated over its own periods after settling,
    within three periods of the change. Returns the screens seen at each step."""
    screens = []

    def wait_for(cond, what: str) -> str:
        return tmux.wait_for(cond, what, 60.0,
                             lambda: f"\n{(tmp_path / 'watch.log').read_text()[-2000:]}")

    s = wait_for(lambda s: _history(s).get(0, ("", 0, []))[1] >= 2, "the baseline")
    screens.append(s)
    latency, set_s, behind = [], [], []
    for cid, (name, value) in enumerate((("enabled", "true"), ("gain", "0.5"),
                                         ("abh.length_m", "0.8")), start=1):
        t0 = time.monotonic()
        r = run_cli("param", "set", "vabh_rt", name, value)
        assert r.returncode == 0, r.stdout + r.stderr
        set_s.append(time.monotonic() - t0)
        s = wait_for(lambda s, c=cid: (_current(s) or (-1,))[0] == c,
                     f"config {cid}'s first estimate")
        latency.append(time.monotonic() - t0)
        screens.append(s)
        start = _num(s, rf"config {cid}\s+VABH on\s+from sample (\d+)")
        periods = _num(s, rf"attenuation, config {cid}, (\d+) period")
        # the estimate is of the configuration's own whole periods, right after its
        # settling, and on screen within three periods of the change, counted in the
        # samples the monitor had received (its last heartbeat's, at most 1 s old)
        # (a period the best-effort monitor lost in between is skipped, and said so)
        whole, rest = divmod(_num(s, r"estimated to sample (\d+)") - start - int(FS * SETTLE_S),
                             N_PERIOD)
        assert rest == 0 and whole >= periods, (start, periods, s)
        assert whole == periods or _skipped(tmp_path / "watch.log").get(cid, 0), s
        behind.append(_num(s, r"signal to sample (\d+)") - start)
        assert behind[-1] <= 3 * N_PERIOD, (behind, start, s)
        assert f"{name}={value}" in s.replace("True", "true") or name == "enabled"
        s = wait_for(lambda s, c=cid: _history(s).get(c, ("", 0, []))[1] >= 2,
                     f"config {cid}'s second period")
        screens.append(s)
    print(f"wall seconds of each `vabh param set`: {set_s}; from each set to its first "
          f"estimate on screen: {latency}; signal received by then, in periods after the "
          f"configuration's first sample: {[b / N_PERIOD for b in behind]}")
    return screens
