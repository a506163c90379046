"""vabh watch's screen in a 200x60 tmux pane: its own monitor's log lines go to a file,
not into the view (one header, no [INFO]/[WARN] lines), and a node whose diagnostics
stopped (killed) is shown gone."""

from __future__ import annotations

import re
import shutil
import signal
import sys
from pathlib import Path

import pytest

from ...conftest import doc_folder, doc_line
from ..conftest import Tmux, started, watch_params

BIN = Path(sys.executable).parent
HEADER = "vabh watch · monitor /vabh_watch"


def _clean(screen: str) -> None:
    """One view: one header, no log line drawn into it."""
    assert screen.count(HEADER) == 1, screen
    for level in ("[INFO]", "[WARN]", "[ERROR]"):
        assert level not in screen, screen


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is missing (make setup "
                    "installs it as root)")
def test_watch_keeps_logs_out_of_the_view_and_shows_a_killed_node_gone(tmp_path):
    pf, logs = watch_params(tmp_path, 1.0), tmp_path / "logs"
    tmux = Tmux(tmp_path / "tmux.sock")
    watch = [sys.executable, "-m", "vabh.cli", "watch", "--params", str(pf)]
    # no stderr redirection: the watch's own terminal, as a person runs it
    tmux("new-session", "-d", "-s", "watch", "-x", "200", "-y", "60",
         f"env -u COLUMNS -u LINES ROS_LOG_DIR={logs} {' '.join(watch)}; sleep 600")
    try:
        with started([str(BIN / "vabh_rt"), "--ros-args", "--params-file", str(pf),
                      "-p", "pace:=realtime", "-p", "samples_per_message:=250",
                      "-p", "wait_for_subscribers:=1"], tmp_path / "rt.log") as rt:
            s = tmux.wait_for(r"vabh_rt\s+ok", "vabh_rt's diagnostics")
            _clean(s)
            s = tmux.wait_for(r"attenuation, config 0, \d+ period", "an estimate")
            _clean(s)
            rt.send_signal(signal.SIGKILL)
            rt.wait(timeout=30)
            s = tmux.wait_for(r"vabh_rt\s+GONE\s+no diagnostics for \d+ s", "vabh_rt gone")
            _clean(s)
        tmux("send-keys", "-t", "watch", "C-c", "")
        s = tmux.wait_for(r"the nodes' log lines are in", "where the logs are")
    finally:
        tmux("kill-server")
    log = next(logs.glob("vabh_watch_*.log"))
    assert str(log) in s.replace("\n", "")
    assert "[vabh_watch]" in log.read_text()  # the monitor's own lines, kept


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is missing (make setup "
                    "installs it as root)")
def test_the_guides_attach_line_shows_a_monitor_node_of_its_own(tmp_path):
    """``vabh watch --attach vabh_monitor`` as the watch guide writes it: the view of a
    vabh_monitor node running beside the loop, its estimates as they come."""
    line = doc_line("docs/guides/watch.md", "watch --attach vabh_monitor").split("#")[0]
    pf = watch_params(tmp_path, 1.0)
    doc_folder(tmp_path)
    tmux = Tmux(tmp_path / "tmux.sock")
    tmux("new-session", "-d", "-s", "watch", "-x", "200", "-y", "60", "-c", str(tmp_path),
         f"env -u COLUMNS -u LINES ROS_LOG_DIR={tmp_path / 'logs'} {line}; sleep 600")
    try:
        with started([str(BIN / "vabh_monitor"), "--ros-args", "--params-file", str(pf)],
                      tmp_path / "monitor.log"), \
                started([str(BIN / "vabh_rt"), "--ros-args", "--params-file", str(pf),
                         "-p", "pace:=realtime", "-p", "samples_per_message:=250",
                         "-p", "wait_for_subscribers:=1"], tmp_path / "rt.log"):
            s = tmux.wait_for(r"attenuation, config 0, \d+ period", "the monitor's estimate")
            assert s.count("vabh watch · monitor /vabh_monitor") == 1, s
            assert re.search(r"vabh_rt\s+ok", s), s
    finally:
        tmux("kill-server")
