"""The shared ``key=value`` reading of --faults and --rerun: the split, and a number within bounds that
fails with the caller's error class and the caller's one-line message (naming field and value)."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from hil.keyvalue import key_value, number


class OptionError(ValueError):
    """Stands for a caller's own error class (FaultSpecError, RerunModeError)."""


def _port(text: str) -> int:
    return number(
        text,
        int,
        OptionError,
        f"port={text}: not an integer",
        low=1,
        high=65535,
        out_of_range=f"port={text}: out of 1..65535",
    )


def _error(call: Callable[[], object]) -> OptionError:
    with pytest.raises(OptionError) as info:
        call()
    return info.value


def test_the_split_is_at_the_first_equals_sign_and_tells_no_value_from_an_empty_one() -> None:
    assert key_value("connect=rerun+http://h:1/p?a=b") == ("connect", "rerun+http://h:1/p?a=b")
    assert key_value("serve") == ("serve", None)
    assert key_value("serve=") == ("serve", "")
    assert key_value(" drop = 0.1 ") == (" drop ", " 0.1 ")  # the caller decides what to strip


@pytest.mark.parametrize("text", ["1", "80", "65535"])
def test_a_number_within_its_bounds_is_its_value_bounds_included(text: str) -> None:
    assert _port(text) == int(text) and type(_port(text)) is int


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("abc", "port=abc: not an integer"),  # does not convert: the message
        ("1.5", "port=1.5: not an integer"),
        ("0", "port=0: out of 1..65535"),  # converts, outside the bounds: out_of_range
        ("65536", "port=65536: out of 1..65535"),
    ],
)
def test_a_bad_number_raises_the_callers_error_with_the_callers_message(text: str, expected: str) -> None:
    err = _error(lambda: _port(text))
    assert str(err) == expected
    assert err.__cause__ is None and (err.__context__ is None or err.__suppress_context__)  # no chained traceback


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "1.0000001", "-1e-300"])
def test_nan_and_values_past_a_bound_get_the_message_when_there_is_no_out_of_range(text: str) -> None:
    message = f"drop={text}: expected a probability between 0 and 1"
    assert str(_error(lambda: number(text, float, OptionError, message, low=0.0, high=1.0))) == message


def test_one_bound_alone_and_a_converter_of_the_callers() -> None:
    def integer(text: str) -> int:
        return int(text, 0)

    assert number("0x1F", integer, OptionError, "seed") == 31
    assert number("5", int, OptionError, "len", low=1) == 5
    assert str(_error(lambda: number("0", int, OptionError, "len=0: must be >= 1", low=1))) == "len=0: must be >= 1"
    assert number("-3", int, OptionError, "max", high=0) == -3
