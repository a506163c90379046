"""The ``vabh`` command as a user meets it: help for everything, clear refusals."""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from vabh.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    act = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(act.choices)


def test_every_option_has_a_help_line():
    p = build_parser()
    missing = []
    for name, sp in {"vabh": p, **_subparsers(p)}.items():
        for a in sp._actions:
            if isinstance(a, argparse._SubParsersAction | argparse._HelpAction):
                continue
            if not a.help or a.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}")
    assert not missing, missing


def test_every_option_with_a_default_shows_it_in_the_help():
    """The help line `vabh CMD --help` prints for each option with a default says it
    (e.g. optimize's --budget, 600 designs), and its value."""
    silent = []
    for name, sp in _subparsers(build_parser()).items():
        for a in sp._actions:
            if (not a.option_strings or isinstance(a, argparse._HelpAction)
                    or a.default in (None, False, argparse.SUPPRESS)):
                continue
            line = sp._get_formatter()._expand_help(a)  # the text --help prints for it
            if "default" not in line:
                silent.append(f"{name} {a.option_strings[-1]} (default {a.default!r})")
    assert not silent, silent
    assert "(default 600)" in _subparsers(build_parser())["optimize"].format_help()


def test_top_level_help_is_plain_text_and_version_answers():
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "--help"], capture_output=True,
                       text=True)
    assert r.returncode == 0 and "``" not in r.stdout
    v = subprocess.run([sys.executable, "-m", "vabh.cli", "--version"], capture_output=True,
                       text=True)
    assert v.returncode == 0 and v.stdout.startswith("vabh ")


SHIPPED = ROOT / "bags" / "nominal_off_on"


def _vabh(tmp_path, *args, timeout=300):
    return subprocess.run([sys.executable, "-m", "vabh.cli", *map(str, args)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=timeout)


def _bad_schedule(tmp_path):
    p = tmp_path / "bad_schedule.yaml"
    p.write_text("- {name: plant, set: {enabled: false}, settle_s: -1, periods: 0}\n")
    return p


def _cut_bag(tmp_path):
    d = tmp_path / "cut_bag"
    d.mkdir()
    (d / "bag.mcap").write_bytes((SHIPPED / "bag.mcap").read_bytes()[:100])
    return d


# (arguments, what the one-line reason must name); "{tmp}" is the test's folder
BAD_INPUT = [
    (["design", "--params", "/nonexistent.yaml"], "/nonexistent.yaml: no such file"),
    (["design", "--delay-s", "nan"], "--delay-s"),
    (["design", "--delay-s", "-1"], "--delay-s"),
    (["design", "--delay-s", "1e9"], "--delay-s"),
    (["study", "--params", "nope.yaml"], "nope.yaml: no such file"),
    (["study", "--param", "n_cb", "--values", "1,abc"], "'abc' is not a number"),
    (["study", "--param", "n_cb", "--values", "2.5"], "n_cb: expected an integer, got 2.5"),
    (["study", "--param", "bogus", "--values", "1"], "--param 'bogus'"),
    (["study", "--param", "gain", "--values", "-1,1"], "gain: -1.0 is below the minimum"),
    (["study", "--param", "abh.length_m", "--values", "nan"], "abh.length_m: must be finite"),
    (["export", "--params", "nope.yaml", "--out", "{tmp}/export"], "nope.yaml: no such file"),
    (["export", "--format", "xml", "--out", "{tmp}/export"], "invalid choice: 'xml'"),
    (["analyze", "nope"], "nope: no such bag"),
    (["analyze", SHIPPED, "--params", "nope.yaml"], "nope.yaml: no such file"),
    (["analyze", SHIPPED, "--settle-s", "-1"], "--settle-s: -1 is not >= 0"),
    (["analyze", SHIPPED, "--nperseg", "0", "--method", "h1"], "--nperseg: 0 is not >= 16"),
    (["analyze", "{cut}"], "cut short before its first whole message"),
    (["simulate", "--params", "nope.yaml", "--out", "{tmp}/sim"], "nope.yaml: no such file"),
    (["simulate", "--schedule", "{schedule}", "--out", "{tmp}/sim"], "settle_s: -1"),
    (["simulate", "--schedule", "nope.yaml", "--out", "{tmp}/sim"], "nope.yaml"),
    (["optimize", "--params", "nope.yaml", "--out", "{tmp}/opt"], "nope.yaml: no such file"),
    (["optimize", "--budget", "-1", "--out", "{tmp}/opt"], "--budget: -1 is not >= 1"),
    (["optimize", "--min-gain-margin-db", "nan", "--out", "{tmp}/opt"], "'nan' is not finite"),
    (["optimize", "--free", "bogus", "--out", "{tmp}/opt"], "--free bogus"),
    (["optimize", "--band", "5", "--out", "{tmp}/opt"], "--band 5"),
    (["optimize", "--workers", "0", "--out", "{tmp}/opt"], "--workers: 0 is not >= 1"),
    (["paper", "--params", "nope.yaml", "--out", "{tmp}/paper"], "nope.yaml: no such file"),
    (["replay", "nope"], "nope: no such bag"),
    (["replay", SHIPPED, "--rate", "-2"], "--rate: -2 is not >= 0"),
    (["bench", "--params", "nope.yaml", "--out", "{tmp}/bench"], "nope.yaml"),
    (["bench", "--link-loss", "150", "--out", "{tmp}/bench"], "--link-loss: 150 is above 100"),
]


def _in_process(tmp_path, monkeypatch, capsys, args):
    """``vabh ARGS`` in this process (no interpreter start-up per case): exit code, stdout,
    stderr; an uncaught exception (a user's traceback) fails the test by itself."""
    from vabh.cli import main

    monkeypatch.chdir(tmp_path)
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:  # argparse's refusals
        code = exc.code
    got = capsys.readouterr()
    return code, got.out, got.err


@pytest.mark.parametrize("args, reason", BAD_INPUT, ids=[" ".join(map(str, a[:3]))
                                                        for a, _ in BAD_INPUT])
def test_bad_input_is_refused_in_one_line(tmp_path, monkeypatch, capsys, args, reason):
    """Non-zero exit, the reason on stderr's last line naming the input, no traceback,
    nothing written where the command would have written."""
    subs = {"{tmp}": str(tmp_path), "{schedule}": str(_bad_schedule(tmp_path)),
            "{cut}": str(_cut_bag(tmp_path))}
    args = [subs.get(a, a) if isinstance(a, str) else a for a in args]
    args = [a.replace("{tmp}", str(tmp_path)) if isinstance(a, str) else a for a in args]
    before = set(tmp_path.iterdir())
    code, out, err = _in_process(tmp_path, monkeypatch, capsys, args)
    assert code not in (0, None), out
    last = err.strip().splitlines()[-1]
    assert "error" in last and reason in last, err
    assert set(tmp_path.iterdir()) == before  # no --out, no out/ made on the way


@pytest.mark.parametrize("args, reason", [
    (["design", "--params", "/nonexistent.yaml"], "/nonexistent.yaml: no such file"),
    (["study", "--param", "n_cb", "--values", "1,abc"], "'abc' is not a number"),
    (["analyze", "nope"], "nope: no such bag")])
def test_bad_input_as_a_user_types_it(tmp_path, args, reason):
    """The same from a shell: the process's own exit code and stderr, no traceback."""
    r = _vabh(tmp_path, *args)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert reason in r.stderr.strip().splitlines()[-1]
    assert list(tmp_path.iterdir()) == []


def test_existing_bag_is_never_overwritten(tmp_path):
    out = tmp_path / "sim"
    (out / "bag").mkdir(parents=True)
    r = _vabh(tmp_path, "simulate", "--out", out)
    assert r.returncode == 2 and "exists: choose a new --out" in r.stderr
    assert list((out / "bag").iterdir()) == []


def test_simulate_prints_refused_sets_and_keeps_names_as_written(tmp_path):
    sched = tmp_path / "s.yaml"
    sched.write_text("- {name: off, set: {enabled: false}, settle_s: 0.1, periods: 1}\n"
                     "- {name: on, set: {enabled: true}, settle_s: 0.1, periods: 1}\n"
                     "- {name: stiff, set: {abh.youngs_modulus_pa: 2.1e+13}, settle_s: 0.0,"
                     " periods: 1}\n")
    pf = _short_params(tmp_path)
    r = _vabh(tmp_path, "simulate", "--params", pf, "--schedule", sched, "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    assert "(on): accepted" in r.stdout and "(True)" not in r.stdout
    assert "(stiff): refused: closed loop unstable" in r.stdout
    assert "asked: abh.youngs_modulus_pa=2.1e+13; with abh.length_m=1" in r.stdout
    assert "settle" not in r.stderr


def _short_params(tmp_path):
    import yaml

    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=10.0, period_s=0.1)
    pf = tmp_path / "short.yaml"
    pf.write_text(yaml.safe_dump(doc))
    return pf


def test_analyze_takes_the_settling_the_run_recorded(tmp_path):
    """The simulate bag records its schedule; analyze then drops each segment's own
    settling (0.25 s here: two whole periods left), as simulate's own analysis does."""
    pf = _short_params(tmp_path)
    sched = tmp_path / "s.yaml"
    sched.write_text("- {name: off, set: {enabled: false}, settle_s: 0.25, periods: 2}\n"
                     "- {name: on, set: {enabled: true}, settle_s: 0.25, periods: 2}\n")
    r = _vabh(tmp_path, "simulate", "--params", pf, "--schedule", sched,
              "--out", tmp_path / "sim", "--json")
    assert r.returncode == 0, r.stderr
    own = json.loads(r.stdout)["analysis"]
    a = _vabh(tmp_path, "analyze", tmp_path / "sim" / "bag", "--params", pf, "--json")
    later = json.loads(a.stdout)
    assert later["settle_from"] == "recorded with the run" and later["settle_s"] == [0.25]
    assert [s["periods"] for s in later["segments"]] == [2, 2]  # the default 1 s: none
    assert later["segments"] == own["segments"]
    t = _vabh(tmp_path, "analyze", tmp_path / "sim" / "bag", "--params", pf)
    assert "settling dropped per configuration: 0.25 s (recorded with the run)" in t.stdout


def test_study_says_where_it_wrote(tmp_path):
    r = _vabh(tmp_path, "study", "--param", "gain", "--values", "1")
    assert r.returncode == 0, r.stderr
    assert "wrote out/study/study_gain_200us.png" in r.stdout
    assert (tmp_path / "out" / "study" / "study_gain_200us.png").exists()


def test_yaml_exponent_without_sign_is_explained(tmp_path):
    text = (ROOT / "params" / "nominal.yaml").read_text()
    assert "youngs_modulus_pa: 210.0e+9" in text
    p = tmp_path / "p.yaml"
    p.write_text(text.replace("youngs_modulus_pa: 210.0e+9", "youngs_modulus_pa: 2.1e11", 1))
    r = _vabh(tmp_path, "design", "--params", p)
    assert r.returncode == 2 and "write 2.1e+11" in r.stderr, r.stderr


def test_the_readme_runs_vabh_from_where_make_setup_puts_it():
    """`make setup` installs the command in .venv/bin, not on PATH: a README line that
    starts with a bare `vabh` fails for a new user as written."""
    blocks = (ROOT / "README.md").read_text().split("```")[1::2]
    bare = [ln for b in blocks for ln in b.splitlines() if ln.lstrip().startswith("vabh ")]
    assert not bare, bare
