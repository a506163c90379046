import json
import os
import re
import shlex
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from scipy.linalg import LinAlgWarning

from vabh_core import params


def _one_domain_per_worker() -> None:
    """Under pytest-xdist (``make test`` runs one worker more than cores) each worker speaks
    DDS on its own ROS domain: the nodes one test starts never meet another test's."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker.startswith("gw") and "ROS_DOMAIN_ID" in os.environ:
        base = int(os.environ["ROS_DOMAIN_ID"])
        os.environ["ROS_DOMAIN_ID"] = str((base - 1 + 37 * int(worker[2:])) % 100 + 1)


_one_domain_per_worker()


def _one_blas_thread() -> None:
    """Each worker, and every process a test starts, computes on one BLAS thread unless
    the caller chose otherwise: two workers of two OpenBLAS threads each, beside the
    nodes they start, put more threads than cores on the numerical tests, which then ran
    twice as long (105 s against 51 s for tests/vabh_core/{control,model}, the optimizer,
    the studies and the CLI on two cores). The second kernel's run (Makefile) too."""
    if "OPENBLAS_NUM_THREADS" in os.environ:
        return
    os.environ["OPENBLAS_NUM_THREADS"] = "1"  # the processes a test starts
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)  # this one: numpy is loaded already


_one_blas_thread()

# Session fixtures that cost a run each: the tests that share one stay on one worker
# (long_run sets the optimum at runtime: with it).
SHARED_RUNS = {"separate_run": "bench_runs", "composed_run": "bench_runs",
               "optimum": "optimum", "long_run": "optimum",
               "monitored_run": "monitored_run", "nominal_bench": "nominal_bench"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        groups = {g for f, g in SHARED_RUNS.items() if f in getattr(item, "fixturenames", ())}
        if item.fspath.basename == "test_hosts.py":  # they check the namespace's interfaces
            groups = {"two_hosts"}
        if groups:
            item.add_marker(pytest.mark.xdist_group(sorted(groups)[0]))


@pytest.fixture(scope="session")
def cfg():
    return params.load("params/nominal.yaml")


@pytest.fixture(scope="session")
def coarse(cfg):
    """The paper's structures on a coarse mesh (10 + 20 elements), Section 3 damping."""
    c = replace(cfg, beam=replace(cfg.beam, n_elements=10))
    abh = replace(cfg.controller.abh, n_elements=20, damping_ratio=cfg.beam.damping_ratio)
    return c, abh


@pytest.fixture(autouse=True)
def _quiet_linalg():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        yield


@pytest.fixture(scope="session")
def optimum(tmp_path_factory):
    """A small `vabh optimize` run from the CLI on the 0.1 s multisine setup."""
    d = tmp_path_factory.mktemp("optimize")
    doc = yaml.safe_load(Path("params/nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=10.0, period_s=0.1)
    pf = d / "small.yaml"
    pf.write_text(yaml.safe_dump(doc, sort_keys=False))
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "optimize", "--params", str(pf),
                        "--free", "gain=0.2:1.5", "--budget", "30", "--workers", "2",
                        "--out", str(d / "out"),
                        "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return d / "out", json.loads(r.stdout)


ROOT = Path(__file__).resolve().parents[1]


def doc_line(page: str, *words: str) -> str:
    """The one ``.venv/bin/vabh`` command of the docs page ``page`` (a repository path)
    that holds every one of ``words``, its continuation lines joined."""
    text = re.sub(r"\\\n\s*", " ", (ROOT / page).read_text())
    lines = [ln.strip() for ln in text.splitlines()
             if ln.strip().startswith(".venv/bin/vabh ") and all(w in ln for w in words)]
    assert len(lines) == 1, f"{page}: {len(lines)} lines hold {words}: {lines}"
    return lines[0]


def doc_command(page: str, *words: str) -> list[str]:
    """:func:`doc_line`'s words, as the shell splits them (its comment dropped)."""
    return shlex.split(doc_line(page, *words), comments=True)


def doc_folder(cwd: Path) -> Path:
    """``cwd`` as a folder a docs line runs in: the repository's params, bags and .venv
    linked in, so that the line's ``out/`` is the test's."""
    for name in ("params", "bags", ".venv"):
        if not (cwd / name).exists():
            (cwd / name).symlink_to(ROOT / name)
    return cwd


def run_doc_line(page: str, *words: str, cwd: Path,
                 timeout: float = 600) -> subprocess.CompletedProcess:
    """That line of ``page`` run as written (by bash, its comment too) from ``cwd``, a
    folder of its own with the repository's params, bags and .venv linked in, so that its
    ``out/`` is the test's."""
    doc_folder(cwd)
    return subprocess.run(["bash", "-c", doc_line(page, *words)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)
