"""A node that exits early is reported at once with its own reason: the bench stops and
names the node, its exit code, its own last error line and its log."""

import subprocess
import sys

import yaml

from vabh_ros import rig

from ..conftest import ROOT

BIN = __import__("pathlib").Path(sys.executable).parent


def _one_segment(tmp_path, setting: dict):
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump([{"name": "first", "set": setting, "settle_s": 0.0,
                                  "periods": 2}]))
    return p


def test_a_controller_refusing_its_first_set_is_named_with_its_own_reason(small_params,
                                                                          tmp_path):
    # 21 TPa with the nominal wedge at 200 µs of delay: unstable, refused at start-up
    sched = _one_segment(tmp_path, {"enabled": True, "abh.youngs_modulus_pa": 2.1e13})
    s = rig.run(small_params, schedule_file=sched, out=tmp_path / "run", progress=False)
    assert s["status"] == "failed", s
    log = tmp_path / "run" / "ros_logs" / "vabh_controller.log"
    assert "node vabh_controller exited with code 2" in s["reason"], s["reason"]
    assert "initial configuration refused: closed loop unstable" in s["reason"]
    assert f"log {log}" in s["reason"]
    assert "parameter services" not in s["reason"]
    assert s["events"]["died"] == {"vabh_controller": 2}  # only the one that exited


def test_a_backend_that_does_not_open_stops_the_rt_bench_with_its_reason(small_params,
                                                                         tmp_path):
    doc = yaml.safe_load(small_params.read_text())
    doc["vabh_rt"] = {"ros__parameters": {"backend": "/nonexistent/libdaq.so"}}
    pf = tmp_path / "p.yaml"
    pf.write_text(yaml.safe_dump(doc, sort_keys=False))
    s = rig.run(pf, schedule_file=_one_segment(tmp_path, {"enabled": True}),
                  out=tmp_path / "run", progress=False, loop="rt")
    assert s["status"] == "failed", s
    assert "node vabh_rt exited with code 2" in s["reason"], s["reason"]
    assert "/nonexistent/libdaq.so: cannot load it" in s["reason"]
    assert str(tmp_path / "run" / "ros_logs" / "vabh_rt.log") in s["reason"]


def test_a_recorder_that_cannot_open_its_bag_exits_2_with_the_reason(tmp_path):
    taken = tmp_path / "bag"
    taken.mkdir()
    r = subprocess.run([str(BIN / "bag_recorder"), "--ros-args", "--params-file",
                        str(ROOT / "params" / "nominal.yaml"), "-p", f"bag_path:={taken}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert f"bag_recorder: cannot open the bag {taken}: " in r.stderr
    assert rig.last_error_line(_log(tmp_path, r.stderr)).startswith("error: bag_recorder")


def _log(tmp_path, text: str):
    p = tmp_path / "rec.log"
    p.write_text(text)
    return p
