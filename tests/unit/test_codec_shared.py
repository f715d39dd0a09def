"""The DBC codec is compiled once per process and DBC content (hil.wire.codec.shared_codec)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from hil.wire.codec import DbcError, shared_codec
from hil.wire.profiles.canhil import DBC


def test_the_same_dbc_gives_the_same_compiled_codec(tmp_path: Path) -> None:
    copy = tmp_path / "canhil.dbc"
    shutil.copy(DBC, copy)
    first = shared_codec(copy)
    assert shared_codec(copy) is first
    assert shared_codec(str(copy)) is first  # however the path is spelled


def test_an_edited_dbc_is_compiled_again(tmp_path: Path) -> None:
    copy = tmp_path / "canhil.dbc"
    shutil.copy(DBC, copy)
    first = shared_codec(copy)
    copy.write_text(copy.read_text() + "\n")  # other content, other hash
    assert shared_codec(copy) is not first


def test_a_missing_dbc_is_still_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(DbcError, match="does not exist"):
        shared_codec(tmp_path / "nope.dbc")
