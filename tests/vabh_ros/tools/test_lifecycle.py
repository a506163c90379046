"""The lifecycle node says what it waits for: an active vabh_rt that nobody listens to
logs it once, says WARN on /diagnostics with matched/needed, and `vabh lifecycle`
prints it; a deactivated node's diagnostics say inactive, not ok."""

import json
import subprocess
import sys
import time

from ...conftest import doc_folder
from ..conftest import ROOT, run_cli, started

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


GUIDE = "docs/guides/hard-loop-and-daq-backend.md"


def _guide_block() -> tuple[str, list[tuple[str, str]]]:
    """The guide's lifecycle block: its node line (run in the background there) and each
    ``vabh`` line with its comment."""
    text = (ROOT / GUIDE).read_text()
    after = text[text.index("shaped like `ros2 lifecycle`"):]
    body = after[after.index("```\n") + 4:]
    lines = body[:body.index("```")].strip().splitlines()
    node = lines[0].removesuffix("&").strip()
    return node, [(ln.partition("#")[0].strip(), ln.partition("#")[2].strip())
                  for ln in lines[1:]]


def _sh(line: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", line], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_the_guides_lifecycle_lines_as_written_say_what_the_node_waits_for(tmp_path):
    """The guide's block, line by line as written: each state line prints its comment;
    the active node that nobody listens to logs it once, says WARN on /diagnostics with
    matched/needed; deactivated, its diagnostics say inactive, not ok."""
    node, lines = _guide_block()
    assert node.startswith(".venv/bin/vabh_rt ") and "autostart:=false" in node
    assert [c.split()[2:4] for c, _ in lines] == [
        ["get", "vabh_rt"], ["set", "vabh_rt"], ["set", "vabh_rt"], ["get", "vabh_rt"],
        ["set", "vabh_rt"], ["set", "vabh_rt"]], lines
    doc_folder(tmp_path)
    log, heard = tmp_path / "rt.log", tmp_path / "diagnostics.jsonl"
    (tmp_path / "listen.py").write_text(LISTEN)
    with started([sys.executable, str(tmp_path / "listen.py"), str(heard)],
                 tmp_path / "listen.log"), \
            started(["bash", "-c", f"cd {tmp_path} && exec {node}"], log):
        (get, unconfigured), *rest = lines
        _wait(lambda: _sh(get, tmp_path).stdout.strip() == unconfigured)
        waits = "waiting for 1 subscriber (0 matched) on /acceleration"
        for line, said in rest[:3]:  # configure, activate, get: their comment is the output
            r = _sh(line, tmp_path)
            assert r.returncode == 0 and r.stdout.strip() == said, (line, r.stdout, r.stderr)
        assert waits in rest[1][1]
        st = _status(heard, "active")
        assert st["level"] == 1 and st["message"] == f"active, {waits}", st  # WARN
        assert st["values"]["matched_subscribers"] == "0"
        assert st["values"]["wait_for_subscribers"] == "1"
        (param, _), (deactivate, _) = rest[3:]
        r = _sh(param, tmp_path)  # "as with vabh_controller": held to the same checks
        assert r.returncode == 0 and r.stdout.strip() == "set", r.stdout + r.stderr
        r = run_cli("param", "get", "vabh_rt", "abh.length_m")
        assert r.stdout.split()[-1] == "2.0", r.stdout + r.stderr
        r = _sh(deactivate, tmp_path)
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
