"""`make demo`'s two tables agree: the design at the hard loop's delay, the delay said on
both, every design mode either measured or said why not, and the demo ending with where
its report and figures are. Run as the Makefile runs it, on a 2 s multisine."""

import re
import subprocess
from pathlib import Path

import yaml

from .conftest import ROOT

ROW = re.compile(r"^\s+(\d+)\s+([\d.]+)\s+([-\d.]+)\s*$")          # design: mode f dB
MEASURED = re.compile(r"^\s+(\d+)\s+([\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s*$")  # + predicted


def test_make_demo_designs_at_the_loops_delay_and_says_what_it_did_not_measure(tmp_path):
    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=0.5, period_s=2.0)
    pf = tmp_path / "p.yaml"
    pf.write_text(yaml.safe_dump(doc, sort_keys=False))
    # -o setup: the venv as it is (the suite runs in it)
    r = subprocess.run(["make", "--no-print-directory", "-o", "setup", "demo",
                        f"OUT={tmp_path / 'out'}", f"DEMO_PARAMS={pf}"], cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    design, bench = r.stdout.split("== 2. ")
    # the same delay on both tables
    delay = re.search(r"loop\s+fs = .* delay (1 sample \(10 µs\)),", design)
    assert delay, design
    assert f"measured against predicted at the loop's delay, {delay[1]}" in bench, bench
    table = design.split(f"predicted attenuation of the plant resonances at a loop delay of "
                         f"{delay[1]}:")[1].split("plant damping")[0]
    designed = {int(m[1]): (float(m[2]), float(m[3])) for m in
                map(ROW.match, table.splitlines()) if m}
    measured = {float(m[2]): float(m[4]) for m in map(MEASURED.match, bench.splitlines()) if m}
    unmeasured = dict(re.findall(r"mode (\d+) \([\d.]+ Hz\) not measured: (.+)", bench))
    assert designed and measured, (design, bench)
    for mode, (f, db) in designed.items():
        near = [p for fm, p in measured.items() if abs(fm - f) < 1.0]
        assert near or str(mode) in unmeasured, (mode, f, bench)  # in the table, or why not
        if near and abs(round(f / 0.5) * 0.5 - f) < 0.05:  # a line on the design's peak
            assert abs(near[0] - db) < 0.2, (mode, near, db)
    assert "7" in unmeasured and "7.41 % damping" in unmeasured["7"], unmeasured
    last = r.stdout.strip().splitlines()[-1]
    m = re.search(r"the run's report: (\S+/report\.md)", last)
    assert last.startswith("demo: done.") and m, last
    report = Path(m[1])
    assert report.exists() and list(report.parent.glob("*.png"))
    assert (tmp_path / "out" / "design" / "design.json").exists()
