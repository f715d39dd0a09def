"""Shared fixtures: a private bus per test."""

from __future__ import annotations

import uuid

import pytest


@pytest.fixture
def private_bus() -> str:
    """A unixcan channel of this test alone (tests may run while another rig uses the default)."""
    return f"unixcan:t{uuid.uuid4().hex[:12]}"
