"""Compile and run the hard loop's C with warnings as errors (the loop's tests share it)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from vabh_core.rt import hardloop

RT = Path(hardloop.__file__).parent
C_TESTS = Path(__file__).parent / "c"
CC = shutil.which("cc") or shutil.which("gcc")
FLAGS = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2",
         "-DVABH_MAX_SECTIONS=401", "-DVABH_WINDOW_CAPACITY=262144"]


def build_and_run(test: str, sources: list[str], out: Path, *args: str) -> str:
    """Build ``c/<test>.c`` with the loop's ``sources`` into ``out`` and run it: its stdout
    (a failed check is a nonzero exit naming the line)."""
    exe = out / test
    subprocess.run([CC, *FLAGS, f"-I{RT}", str(C_TESTS / f"{test}.c"),
                    *(str(RT / s) for s in sources), "-o", str(exe), "-lm", "-lpthread"],
                   check=True)
    run = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    return run.stdout
