"""The lint step of ./dev test fails on a finding and says which check found what."""

from __future__ import annotations

from pathlib import Path

from hil.vcan import lint, testrun


def _repo(tmp_path: Path, source: str) -> Path:
    (tmp_path / "pyproject.toml").write_text("[tool.ruff]\nline-length = 120\n")
    (tmp_path / "mod.py").write_text(source)
    return tmp_path


def test_a_finding_fails_the_step_and_is_named(tmp_path: Path) -> None:
    ruff_check = [c for c in lint.checks() if c.name == "ruff check"]
    ok, line, _ = lint.run_lint(ruff_check, cwd=_repo(tmp_path, "import os\n"))
    assert not ok and line.startswith("ruff check: ") and "1 error" in line
    ok, line, _ = lint.run_lint(ruff_check, cwd=_repo(tmp_path, "import os\n\nprint(os.sep)\n"))
    assert ok and line == "ruff check: clean"


def test_unformatted_code_fails_the_format_check(tmp_path: Path) -> None:
    fmt = [c for c in lint.checks(format_check=True) if c.name == "ruff format"]
    ok, line, _ = lint.run_lint(fmt, cwd=_repo(tmp_path, "x = {  'a':1 }\n"))
    assert not ok and "would be reformatted" in line
    ok, _, _ = lint.run_lint(fmt, cwd=_repo(tmp_path, 'x = {"a": 1}\n'))
    assert ok
    assert [c.name for c in lint.checks(format_check=False)] == ["ruff check", "mypy"]


def test_a_missing_tool_is_a_failure_that_says_how_to_install(tmp_path: Path) -> None:
    result = lint.run_check(lint.Check("imaginary", "no_such_linter_module", ("x",)), cwd=tmp_path)
    assert not result.ok and "not installed" in result.detail and ".[test]" in result.detail


def test_the_runner_has_a_lint_tier_that_all_includes() -> None:
    assert "lint" in testrun.TIERS
    opts, _ = testrun.parse_args(["--tier=lint"])
    assert opts.tier == "lint"
    failed = testrun.TierResult("lint", "failed", "here", 1, 1.0, reason="mypy: Found 3 errors in 2 files")
    assert testrun.summary_line(failed) == (
        "lint: FAILED (fix the findings above) - mypy: Found 3 errors in 2 files in 1.0 s"
    )
