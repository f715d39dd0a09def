"""Scenario errors name the right place: the base tables, a variant, or a misspelled variant key."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from hil.config import ConfigError
from hil.scenario import scenarios_from_dict

WINDUP = tomllib.loads((Path(__file__).resolve().parents[2] / "scenarios" / "windup.toml").read_text())


def _error(raw: dict) -> str:
    with pytest.raises(ConfigError) as exc:
        scenarios_from_dict(raw, source=Path("windup.toml"))
    return str(exc.value)


def test_a_typo_in_the_base_is_reported_in_the_base_not_in_the_first_variant() -> None:
    raw = copy.deepcopy(WINDUP)
    raw["plant"]["inertai"] = 1.0
    msg = _error(raw)
    assert "base tables" in msg and "plant.inertai" in msg
    assert "[variant" not in msg


def test_a_typo_in_a_variant_is_reported_in_that_variant() -> None:
    raw = copy.deepcopy(WINDUP)
    raw["variant"][3]["controller"]["Kx"] = 1.0
    msg = _error(raw)
    assert f"[variant {raw['variant'][3]['name']!r}]" in msg and "controller.Kx" in msg


def test_a_misspelled_name_key_is_an_unknown_key_not_a_missing_name() -> None:
    raw = copy.deepcopy(WINDUP)
    raw["variant"][0]["nmae"] = raw["variant"][0].pop("name")
    msg = _error(raw)
    assert "unknown key(s) in variant[0]: nmae" in msg
    assert "got None" not in msg
