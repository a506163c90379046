"""vabh robust: the VABH over plant samples, seeded, and the same wherever it runs.

The Dask tests start a real ``dask scheduler`` and two ``dask worker`` processes on
the loopback interface (inside the tests' network namespace when the suite runs in
one), and compare their results with the in-process run's, exactly.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from vabh.cli import main as vabh_main
from vabh_core import params
from vabh_core.control.design import design
from vabh_core.errors import ParamsError
from vabh_core.model.structures import experimental_plant
from vabh_core.workflows import robust
from vabh_core.workflows.cluster import Dask, Local, SchedulerError

from ...conftest import run_doc_line

ROOT = Path(__file__).resolve().parents[3]
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def nominal():
    return params.load(ROOT / "params" / "nominal.yaml")


def test_draws_are_seeded_bounded_and_the_nominal_sample_is_vabh_designs(nominal):
    plant = experimental_plant(nominal)
    sp = robust.Spread(0.02, 0.3, 0.05)
    a = robust.draw(plant, sp, 200, seed=4, block=20)
    b = robust.draw(plant, sp, 200, seed=4, block=20)
    assert np.array_equal(a.f_scale, b.f_scale) and np.array_equal(a.delay, b.delay)
    assert np.all(np.abs(a.f_scale - 1) <= 0.02) and np.all(np.abs(a.xi_scale - 1) <= 0.3)
    assert a.delay.min() >= 15 and a.delay.max() <= 25 and len(set(a.delay)) > 5
    r = robust.run(nominal, n=1, seed=0, executor=Local(1), progress=False)
    d = design(nominal, delay_search=False)
    nom = r.nominal
    assert nom["stable"] and abs(nom["gain_margin_db"] - d.margins.gain_margin_db) < 1e-6
    assert abs(nom["delay_margin_s"] / d.margins.delay_margin_s - 1) < 1e-6
    # attenuation on robust's grid (0.035 Hz at 79 Hz) against design's: within 0.05 dB
    for x, y in zip(nom["attenuation_db"], d.attenuation, strict=True):
        assert abs(x - y.attenuation_db) < 0.05


@pytest.mark.parametrize(("spread", "match"), [
    (robust.Spread(damping=1.0), "damping spread"),
    (robust.Spread(modal_constant=1.2), "constant spread"),
    (robust.Spread(frequency=-0.1), "frequency spread"),
])
def test_a_spread_out_of_the_physical_range_is_refused(nominal, spread, match):
    with pytest.raises(ParamsError, match=match):
        robust.run(nominal, n=2, spread=spread, executor=Local(1), progress=False)


def test_a_frequency_spread_past_nyquist_is_refused(nominal):
    f = experimental_plant(nominal).frequency_hz
    fs = float(2 * f[10] * 1.01)  # mode 11 just below Nyquist: 2 % moves it past
    cfg = params.parse((ROOT / "params" / "nominal.yaml").read_text().replace(
        "sample_rate_hz: 100000.0", f"sample_rate_hz: {fs!r}"))
    with pytest.raises(ParamsError, match="past Nyquist"):
        robust.run(cfg, n=2, executor=Local(1), progress=False)


def test_the_worst_sample_is_a_params_file_that_vabh_design_reproduces(nominal, tmp_path):
    """An aggressive VABH (gain 2.3: the nominal loop's gain margin is 7.4 dB) at the edge:
    some samples go unstable; the worst one's params file is unstable in vabh design too."""
    text = (ROOT / "params" / "nominal.yaml").read_text().replace("gain: 1.0", "gain: 2.3")
    pf = tmp_path / "edge.yaml"
    pf.write_text(text)
    out = tmp_path / "rob"
    assert vabh_main(["robust", "--params", str(pf), "--samples", "60", "--workers", "2",
                      "--out", str(out), "--json"]) == 0
    s = json.loads((out / "robust.json").read_text())
    assert 0 < s["unstable"] < 60 and s["why_worst"] == "largest closed-loop pole"
    lo, hi = s["probability_unstable_ci95"]
    assert lo < s["probability_unstable"] < hi
    with pytest.raises(Exception, match="unstable"):
        design(params.load(out / "worst.yaml"))
    # a stable sample's file shows its figures
    row = next(r for r in s["rows"] if r["stable"])
    res = robust.RobustResult(60, 0, robust.Spread(), (15, 25), s["rows"])
    cfg = params.load(pf)
    (tmp_path / "one.yaml").write_text(robust.worst_params(text, res, row, cfg))
    d = design(params.load(tmp_path / "one.yaml"), delay_search=False)
    assert abs(d.margins.gain_margin_db - row["gain_margin_db"]) < 1e-6
    for f in ("robust.md", "margins.png", "attenuation.png"):
        assert (out / f).stat().st_size > 0


@pytest.mark.guides
def test_the_guides_nominal_run_and_its_worst_sample_as_written(tmp_path):
    """docs/guides/robust-and-optimize.md's two lines as written: 1000 plants around the
    nominal one, then `vabh design` of the worst sample's params file, which shows that
    sample's figures and verdict (exit 1 where the controllers' bounds refuse it)."""
    page = "docs/guides/robust-and-optimize.md"
    r = run_doc_line(page, "robust --params params/nominal.yaml", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "out" / "robust" / "robust.json").read_text())
    assert s["samples"] == len(s["rows"]) == 1000 and s["unstable"] == 0
    worst = s["worst"]
    assert s["why_worst"] == "smallest gain margin"
    assert worst["gain_margin_db"] == min(x["gain_margin_db"] for x in s["rows"])
    d = run_doc_line(page, "design --params out/robust/worst.yaml", cwd=tmp_path)
    assert d.returncode == (0 if worst["accepted"] else 1), d.stderr[-2000:]
    assert f"gain {worst['gain_margin_db']:.3g} dB" in d.stdout, d.stdout
    assert f"delay {worst['delay_samples']} samples" in d.stdout
    verdict = "accepted" if worst["accepted"] else "refused by the controllers' bounds"
    assert f"verdict      {verdict}" in d.stdout
    # every resonance's attenuation as robust evaluated it (design's finer peak search)
    table = d.stdout.split("mode  f (Hz)   attenuation (dB)")[1].splitlines()[1:]
    shown = [float(line.split()[2]) for line in table if line.strip()]
    assert np.allclose(shown, worst["attenuation_db"], atol=0.05), (shown, worst)


def test_any_number_of_workers_gives_the_same_numbers(nominal):
    a = robust.run(nominal, n=12, seed=3, executor=Local(1), chunk=5, progress=False)
    b = robust.run(nominal, n=12, seed=3, executor=Local(2), chunk=3, progress=False)
    assert a.rows == b.rows


# ----------------------------------------------------------------------------- Dask
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def cluster(tmp_path: Path, n_workers: int = 2):
    """A real scheduler and ``n_workers`` single-threaded workers on the loopback."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    logs = []
    procs = []

    def start(args: list[str], name: str) -> subprocess.Popen:
        log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 - closed below
        logs.append(log)
        p = subprocess.Popen([str(BIN / "dask"), *args], stdout=log, stderr=subprocess.STDOUT,
                             env=env, cwd=tmp_path)
        procs.append(p)
        return p

    start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
          "scheduler")
    workers = [start(["worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-nanny",
                      "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}"], f"w{i}")
               for i in range(n_workers)]
    try:
        ex = None
        t0 = time.monotonic()
        while True:
            try:
                ex = Dask(addr)
                if len(ex.client.scheduler_info()["workers"]) == n_workers:
                    break
                ex.close()
            except SchedulerError:
                pass
            if time.monotonic() - t0 > 60:
                raise RuntimeError("the Dask cluster did not come up: "
                                   + (tmp_path / "scheduler.log").read_text()[-2000:])
            time.sleep(0.5)
        yield ex, workers
    finally:
        if ex is not None:
            ex.close()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in logs:
            log.close()


def test_a_dask_cluster_gives_the_in_process_numbers_even_when_a_worker_dies(nominal,
                                                                           tmp_path):
    import threading

    n = 24
    ref = robust.run(nominal, n=n, seed=9, executor=Local(1), chunk=2, progress=False)
    with cluster(tmp_path) as (ex, workers):
        on = robust.run(nominal, n=n, seed=9, executor=ex, chunk=2, progress=False)
        assert on.rows == ref.rows
        assert "2 worker(s)" in ex.describe()
        # again, with a worker killed once the run is under way: its tasks are rerun
        alive_at_kill = []

        def kill_soon() -> None:
            time.sleep(1.0)  # 12 tasks of about 0.5 s each over two workers
            alive_at_kill.append(workers[0].poll() is None)
            workers[0].send_signal(signal.SIGKILL)

        th = threading.Thread(target=kill_soon)
        th.start()
        t0 = time.monotonic()
        again = robust.run(nominal, n=n, seed=9, executor=ex, chunk=2, progress=False)
        took = time.monotonic() - t0
        th.join()
        assert alive_at_kill == [True] and workers[0].wait(timeout=10) == -signal.SIGKILL
        assert took > 1.0, "the run ended before the kill: nothing was tested"
        assert again.rows == ref.rows
        assert "1 worker(s)" in ex.describe()


def test_an_unreachable_scheduler_is_a_clear_error_within_seconds():
    port = _free_port()  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(SchedulerError, match="not reachable within"):
        Dask(f"tcp://127.0.0.1:{port}", timeout_s=2.0)
    assert time.monotonic() - t0 < 60.0  # seconds, not a hang: not a timing claim
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "robust", "--samples", "2",
                        "--scheduler", f"tcp://127.0.0.1:{port}"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and "not reachable within" in r.stderr


def test_the_robust_optimum_holds_on_fresh_samples_the_nominal_one_is_reported_beside(
        tmp_path):
    """Gain and wedge damping free, a gain margin of 2 dB asked; wide spreads (frequency
    ±5 %, delay 15-25 samples). The nominal optimum sits on the margin of the nominal
    plant; the robust one holds it at every one of 20 common samples. On 30 fresh samples
    (another seed) the robust optimum has no unstable sample and misses the 2 dB on at most
    10 % of them (held at all of N samples, a fresh one misses with probability about
    1 / (N + 1)), fewer than the nominal optimum; both are reported."""
    import yaml

    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=10.0, period_s=0.1)
    pf = tmp_path / "small.yaml"
    pf.write_text(yaml.safe_dump(doc, sort_keys=False))
    common = ["--params", str(pf), "--free", "gain=0.5:4:log", "--free",
              "abh.damping_ratio=0.02:0.2:log", "--min-gain-margin-db", "2",
              "--min-delay-margin-s", "1e-4", "--budget", "20", "--workers", "2",
              "--frequency-spread", "0.05", "--json"]
    assert vabh_main(["optimize", *common, "--out", str(tmp_path / "nom")]) == 0
    assert vabh_main(["optimize", *common, "--robust-samples", "20",
                      "--out", str(tmp_path / "rob")]) == 0
    j = json.loads((tmp_path / "rob" / "optimize.json").read_text())
    assert j["problem"]["robust"]["samples"] == 20
    assert j["optimum"]["robust"]["unstable"] == 0
    assert j["optimum"]["robust"]["gain_margin_db"] >= 2.0
    fresh = robust.Spread(frequency=0.05)
    runs = {name: robust.run(params.load(tmp_path / name / "optimum.yaml"), n=30, seed=1234,
                             spread=fresh, executor=Local(2), chunk=5, progress=False)
            for name in ("nom", "rob")}
    probs = {name: robust.to_json(r)["probability_unstable"] for name, r in runs.items()}
    assert probs["rob"] == 0.0 and probs["nom"] >= probs["rob"]
    miss = {name: np.mean([not r["stable"] or r["gain_margin_db"] < 2.0 for r in run.rows])
            for name, run in runs.items()}
    assert miss["rob"] <= 0.10 and miss["rob"] < miss["nom"], miss


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vabh.cli", *args], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)


def test_every_command_s_text_mode_on_a_real_cluster_equals_its_in_process_run(tmp_path):
    """`robust`, `study` and `optimize` in their text mode (the summary a person reads),
    with --scheduler: exit 0, no traceback, the summary names the cluster, and the files
    hold the in-process run's numbers."""
    import yaml

    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=10.0, period_s=0.1)
    pf = tmp_path / "small.yaml"
    pf.write_text(yaml.safe_dump(doc, sort_keys=False))
    runs = {"robust": ["robust", "--params", str(pf), "--samples", "6", "--seed", "2"],
            "study": ["study", "--params", str(pf), "--param", "gain", "--values", "0.5,1"],
            "optimize": ["optimize", "--params", str(pf), "--free", "gain=0.3:1.5",
                         "--budget", "12", "--seed", "1"]}
    with cluster(tmp_path) as (ex, _):
        addr = ex.address
        on = {k: _cli(*a, "--scheduler", addr, "--out", str(tmp_path / f"{k}_dask"))
              for k, a in runs.items()}
    # the in-process runs in this process: their shell is not the point, the files are
    here = {k: vabh_main([*a, "--workers", "1", "--out", str(tmp_path / f"{k}_local")])
            for k, a in runs.items()}
    for k, r in on.items():
        assert r.returncode == 0 and "Traceback" not in r.stderr, (k, r.stdout, r.stderr)
        assert here[k] == 0, k
        assert r.stdout.strip(), k
    assert "Dask" in on["robust"].stdout, on["robust"].stdout
    rj = {w: json.loads((tmp_path / f"robust_{w}" / "robust.json").read_text())
          for w in ("dask", "local")}
    assert rj["dask"]["samples"] == rj["local"]["samples"]
    sj = {w: json.loads((tmp_path / f"study_{w}" / "study.json").read_text())
          for w in ("dask", "local")}
    assert sj["dask"].pop("figure") != sj["local"].pop("figure")  # each in its own --out
    assert sj["dask"] == sj["local"]
    oj = {w: json.loads((tmp_path / f"optimize_{w}" / "optimize.json").read_text())
          for w in ("dask", "local")}
    assert oj["dask"]["optimum"] == oj["local"]["optimum"]
