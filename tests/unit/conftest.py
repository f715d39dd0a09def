"""Fixtures of the unixcan tests (test_unixcan, test_unixcan_tap): a private bus directory and the buses
a test opened in it, all shut down after the test."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator

import pytest

from hil.bus import unixcan
from hil.bus.unixcan import UnixCanBus


@pytest.fixture
def root(monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """A unixcan directory of this test alone."""
    # mkdtemp, not tmp_path: AF_UNIX paths must stay under 108 bytes
    path = tempfile.mkdtemp(prefix="cu")
    monkeypatch.setenv(unixcan.ENV_DIR, path)
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def buses(root: str) -> Iterator[list[UnixCanBus]]:
    """The buses a test opens in ``root`` (it appends them); each is shut down after the test."""
    opened: list[UnixCanBus] = []
    yield opened
    for bus in opened:
        bus.shutdown()
