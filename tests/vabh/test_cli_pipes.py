"""A command's output piped to a reader that goes away (``vabh ... | head -1``) ends it
quietly with the exit code of SIGPIPE, for every command, text or JSON."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("args", [["export", "--format", "json"], ["export", "--format", "c"]])
def test_a_reader_that_has_gone_ends_the_command_quietly(args, tmp_path):
    args = [*args, "--out", str(tmp_path)]  # a quick command that prints (what it wrote)
    p = subprocess.Popen([sys.executable, "-m", "vabh.cli", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    p.stdout.close()  # the reader is gone before the first line: every write is refused
    err = p.stderr.read()
    code = p.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert code == 141, (code, err)


def test_head_minus_one_of_design_json_prints_one_line_without_a_traceback():
    r = subprocess.run(f"{sys.executable} -m vabh.cli design --json | head -1", shell=True,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("{") and len(r.stdout.splitlines()) == 1
    assert "Traceback" not in r.stderr, r.stderr
