"""The lifecycle node says what it waits for: an active vabh_rt that nobody listens to
logs it once, says WARN on /diagnostics with matched/needed, and `vabh lifecycle`
prints it; a deactivated node's diagnostics say inactive, not ok."""

import json
import sys
import time

from ..conftest import run_cli, started

BIN = __import__("pathlib").Path(sys.executable).parent

# every vabh_rt status on /diagnostics, one JSON line each, into argv[1], until SIGINT
LISTEN = """
import json, sys
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node("diag_listener")
out = open(sys.argv[1], "w")
def got(m):
    for s in m.status:
        if s.name == "vabh_rt":
            out.write(json.dumps({"level": int.from_bytes(s.level, "little"),
                                  "message": s.message,
                                  "values": {kv.key: kv.value for kv in s.values}}) + "\\n")
            out.flush()
node.create_subscription(DiagnosticArray, "/diagnostics", got, 10)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""


def _status(path, prefix: str) -> dict:
    """The first status heard whose message starts with ``prefix``."""
    found: list[dict] = []

    def seen() -> bool:
        lines = path.read_text().splitlines() if path.exists() else []
        found.extend(st for st in map(json.loads, lines) if st["message"].startswith(prefix))
        return bool(found)
    _wait(seen)
    return found[0]


def _wait(cond, timeout_s=60.0):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end
        time.sleep(0.2)


def test_an_active_node_without_subscribers_says_it_waits_and_an_inactive_one_says_so(
        small_params, tmp_path):
    log, heard = tmp_path / "rt.log", tmp_path / "diagnostics.jsonl"
    (tmp_path / "listen.py").write_text(LISTEN)
    with started([sys.executable, str(tmp_path / "listen.py"), str(heard)],
                 tmp_path / "listen.log"), \
         started([str(BIN / "vabh_rt"), "--ros-args", "--params-file", str(small_params),
                  "-p", "autostart:=false", "-p", "wait_for_subscribers:=1",
                  "-p", "pace:=realtime"], log):
        _wait(lambda: run_cli("lifecycle", "get", "vabh_rt").stdout.startswith("unconfigured"))
        r = run_cli("lifecycle", "set", "vabh_rt", "configure")
        assert r.returncode == 0 and "now inactive" in r.stdout, r.stdout + r.stderr
        r = run_cli("lifecycle", "set", "vabh_rt", "activate")
        waits = "waiting for 1 subscriber (0 matched) on /acceleration"
        assert r.returncode == 0 and r.stdout.strip() == f"activate: now active, {waits}", \
            r.stdout + r.stderr
        r = run_cli("lifecycle", "get", "vabh_rt")
        assert r.stdout.strip() == f"active [3], {waits}", r.stdout + r.stderr
        st = _status(heard, "active")
        assert st["level"] == 1 and st["message"] == f"active, {waits}", st  # WARN
        assert st["values"]["matched_subscribers"] == "0"
        assert st["values"]["wait_for_subscribers"] == "1"
        r = run_cli("lifecycle", "set", "vabh_rt", "deactivate")
        assert r.returncode == 0 and r.stdout.startswith("deactivate: now inactive, "), r.stdout
        st = _status(heard, "inactive")
        assert st["level"] == 1 and st["message"].startswith("inactive: "), st
    text = log.read_text()
    assert text.count(waits) == 1, text  # logged once, not at each check


def test_a_refused_configure_prints_the_nodes_own_reason(small_params, tmp_path):
    with started([str(BIN / "vabh_rt"), "--ros-args", "--params-file", str(small_params),
                  "-p", "autostart:=false", "-p", "backend:=/nonexistent/libdaq.so"],
                 tmp_path / "rt.log"):
        _wait(lambda: run_cli("lifecycle", "get", "vabh_rt").stdout.startswith("unconfigured"))
        r = run_cli("lifecycle", "set", "vabh_rt", "configure")
        assert r.returncode == 1, r.stdout + r.stderr
        assert r.stdout.startswith("refused: configure from unconfigured (configure failed: ")
        assert "/nonexistent/libdaq.so: cannot load it" in r.stdout, r.stdout
