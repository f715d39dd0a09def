"""The lint step of the test runner: ``ruff format --check``, ``ruff check`` and ``mypy`` over the repository.

Each check runs in this interpreter's environment (``python -m ...``), prints its own findings, and
counts as failed on any finding or when the tool is missing (then the message says how to install it).
The configuration of all three lives in pyproject.toml.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: ``ruff format --check`` is part of the lint step. The repository is formatted with ``ruff format``
#: as a whole (line length 120, pyproject.toml), so a file that is not is a finding like any other.
FORMAT_CHECK = True


@dataclass(frozen=True)
class Check:
    name: str
    module: str  #: the tool's importable module (to tell "not installed" from "found problems")
    args: tuple[str, ...]


def checks(format_check: bool = FORMAT_CHECK) -> list[Check]:
    fmt = [Check("ruff format", "ruff", ("ruff", "format", "--check", "."))] if format_check else []
    return [
        *fmt,
        Check("ruff check", "ruff", ("ruff", "check", ".")),
        Check("mypy", "mypy", ("mypy",)),  # the packages and options: [tool.mypy] in pyproject.toml
    ]


@dataclass(frozen=True)
class CheckResult:
    name: str
    ok: bool
    detail: str  #: one line: "clean", "3 errors", "not installed: ..."


def _count_line(text: str) -> str:
    """The tool's own count: its last "Found ..." line (ruff check, mypy), else its last line (ruff format)."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    found = [ln for ln in lines if ln.startswith("Found ")]
    return (found or lines or [""])[-1]


def run_check(check: Check, cwd: Path = ROOT) -> CheckResult:
    if importlib.util.find_spec(check.module) is None:
        return CheckResult(
            check.name, False, f"{check.module} is not installed in {sys.prefix}: pip install -e '.[test]'"
        )
    proc = subprocess.run([sys.executable, "-m", *check.args], cwd=cwd, capture_output=True, text=True)
    output = (proc.stdout + proc.stderr).strip()
    if output:
        print(output, flush=True)
    if proc.returncode == 0:
        return CheckResult(check.name, True, "clean")
    # each tool ends with its own count ("Found 3 errors in 2 files", "4 files would be reformatted")
    return CheckResult(check.name, False, _count_line(output) or f"exit {proc.returncode}")


def run_lint(selected: Sequence[Check] | None = None, cwd: Path = ROOT) -> tuple[bool, str, float]:
    """(all clean?, one summary line of every check, seconds)."""
    t0 = time.monotonic()
    results = [run_check(c, cwd) for c in (checks() if selected is None else selected)]
    line = "; ".join(f"{r.name}: {r.detail}" for r in results)
    return all(r.ok for r in results), line, time.monotonic() - t0
