"""The README's example tables are what the code prints (regenerate: python -m hil.run.readme)."""

from __future__ import annotations

import pytest

from hil.run import readme
from tests.rigutil import ROOT


@pytest.mark.slow
def test_readme_tables_match_the_code(capsys: pytest.CaptureFixture[str]) -> None:
    rc = readme.main([str(ROOT / "README.md"), "--check"])
    out = capsys.readouterr()
    assert rc == 0, f"README tables are out of date:\n{out.out}"
    assert "2 table(s) up to date" in out.out


def test_a_stale_table_is_found(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "windup.toml").write_text((ROOT / "scenarios" / "windup.toml").read_text())
    doc = tmp_path / "README.md"
    doc.write_text("x\n<!-- table: hil run scenarios/windup.toml --variant Tt=1 -->\n```text\nold table\n```\ny\n")
    assert readme.main([str(doc), "--check"]) == 1
    assert "old table" in capsys.readouterr().out
    assert readme.main([str(doc)]) == 0
    text = doc.read_text()
    assert "old table" not in text and text.startswith("x\n") and text.endswith("```\ny\n")
    assert "Tt=1" in text and "overshoot %" in text
    assert readme.main([str(doc), "--check"]) == 0
