"""Ctrl-C while the bench analyses its bag: no traceback, exit 130, and the bench.json of
what ran (the run is whole in the bag)."""

import json
import signal
import subprocess
import sys
import threading

import yaml

from vabh_core.records import bags

from .conftest import ROOT

MARK = "bench: analysing the bag"


def test_ctrl_c_during_the_analysis_exits_130_with_the_bench_json_of_what_ran(tmp_path):
    # the demo's run (10 s periods at 100 kHz): its analysis takes seconds, the loop less
    sched = tmp_path / "s.yaml"
    sched.write_text(yaml.safe_dump([
        {"name": "plant", "set": {"enabled": False}, "settle_s": 1.0, "periods": 1},
        {"name": "vabh", "set": {"enabled": True}, "settle_s": 1.0, "periods": 1}]))
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "vabh.cli", "bench", "--loop", "rt",
                          "--params", str(ROOT / "params" / "nominal.yaml"), "--schedule",
                          str(sched), "--out", str(out)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    err: list[str] = []
    analysing = threading.Event()

    def read() -> None:
        for ln in p.stderr:
            err.append(ln)
            if MARK in ln:
                analysing.set()
    t = threading.Thread(target=read, daemon=True)
    t.start()
    while not analysing.wait(timeout=0.5) and p.poll() is None:
        pass  # until the analysis starts (or the bench ends without saying so)
    assert analysing.is_set(), "".join(err)[-3000:]
    p.send_signal(signal.SIGINT)  # as Ctrl-C
    stdout = p.stdout.read()
    code = p.wait(timeout=120)
    t.join(timeout=10)
    text = "".join(err)
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text[-3000:]
    assert code == 130, (code, stdout, text[-3000:])
    s = json.loads((out / "bench.json").read_text())
    assert s["status"] == "interrupted" and "during the analysis" in s["reason"]
    assert "analysis" not in s
    n = len(bags.read_run(out / "bag").signals["acceleration"].data)
    assert s["samples"] == n == s["planned"]["samples"]  # the run itself was whole
    assert "bench interrupted" in stdout and "during the analysis" in stdout
