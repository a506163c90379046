"""The hard loop's realtime pace tells the truth in the bench's summary: the late share,
p99, max and drops, and whether this machine kept the pace; bench.json carries numbers
as numbers and one real-time factor per meaning."""

import json
import math

import yaml

from ..conftest import run_cli


def _bench(tmp_path, small_params, *extra):
    sched = tmp_path / "s.yaml"
    sched.write_text(yaml.safe_dump([{"name": "on", "set": {"enabled": True}, "settle_s": 0.0,
                                      "periods": 5}]))
    out = tmp_path / "run"
    r = run_cli("bench", "--loop", "rt", "--params", str(small_params), "--schedule",
                str(sched), "--out", str(out), "--no-analyze", *extra, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    return r.stdout, json.loads((out / "bench.json").read_text())


def test_realtime_pace_summary_states_lateness_and_drops_and_whether_the_pace_was_kept(
        small_params, tmp_path):
    text, s = _bench(tmp_path, small_params, "--pace", "realtime")
    st = s["loop_stats"]
    # numbers as numbers, as the loop counted them
    assert st["samples"] == s["samples"] == 50000 and isinstance(st["late"], int)
    # only the names are strings: the pace and the arithmetic (the default, float64)
    assert {k for k, v in st.items() if isinstance(v, str)} == {"pace", "arithmetic"}, st
    assert (st["pace"], st["arithmetic"]) == ("realtime", "float64")
    assert isinstance(st["ring_drops"], int) and isinstance(st["late_share"], float)
    assert st["late_share"] == st["late"] / st["samples"]
    kept = st["late"] == 0 and st["ring_drops"] == 0
    assert s["pace_kept"] is kept
    line = next(ln for ln in text.splitlines() if "more than one period late" in ln)
    print(line)
    assert ("realtime pace kept" in line) is kept, line
    assert ("did NOT keep the realtime pace" in line) is (not kept), line
    assert f"{100 * st['late_share']:.3g} % of samples more than one period late " \
           f"({st['late']} of {st['samples']})" in line
    assert f"ring drops {st['ring_drops']}" in line and "p99" in line and "max" in line


def test_one_real_time_factor_per_meaning(small_params, tmp_path):
    _, s = _bench(tmp_path, small_params)
    assert "real_time_factor" not in s and "real_time_factor" not in s["loop_stats"]
    assert set(s["real_time_factors"]) == {"wall_real_time_factor", "loop_real_time_factor",
                                           "loop_stats.c_loop_real_time_factor"}
    assert s["wall_real_time_factor"] == s["simulated_s"] / s["wall_s"]
    ev = s["events"]
    if s["loop_real_time_factor"] is not None:  # seen on /clock from first to last step
        assert math.isclose(s["loop_real_time_factor"],
                            ev["loop_samples"] / 1e5 / ev["loop_wall_s"])
    c = s["loop_stats"]["c_loop_real_time_factor"]
    assert isinstance(c, float) and c > 0
