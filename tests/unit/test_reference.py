"""Reference signals built from scenario tables: formulas, holds, and errors naming the dotted key."""

from __future__ import annotations

import math

import pytest

from controller.reference import build_reference
from hil.config import ConfigError, Section


def ref(**table):
    return build_reference(Section(table, "reference"))


def test_constant_and_step():
    assert ref(kind="constant")(3.0) == 0.0
    r = ref(kind="step", amplitude=2.0, t0=1.0, initial=0.5)
    assert [r(0.0), r(0.999), r(1.0), r(50.0)] == [0.5, 0.5, 2.5, 2.5]
    assert ref(kind="step")(0.0) == 1.0  # unit step at t = 0 by default


def test_ramp_starts_at_t0_and_holds_after_t1():
    r = ref(kind="ramp", slope=0.1425, t0=2.0, t1=12.0, initial=0.0)
    assert r(1.0) == 0.0
    assert r(7.0) == pytest.approx(0.1425 * 5.0)
    assert r(12.0) == pytest.approx(1.425) and r(30.0) == pytest.approx(1.425)


def test_sine_by_frequency_or_omega():
    r = ref(kind="sine", amplitude=2.0, frequency=0.5, offset=1.0)
    assert r(0.5) == pytest.approx(1.0 + 2.0 * math.sin(math.pi * 0.5))
    w = ref(kind="sine", omega=1.0)  # the v_ref = sin(t) of docs/theory.md §exp-velocity
    assert all(w(t) == pytest.approx(math.sin(t)) for t in (0.0, 0.3, 4.0))


def test_square_levels_duty_and_period():
    r = ref(kind="square", amplitude=1.0, frequency=0.25, offset=0.5, duty=0.25, t0=1.0)
    assert r(0.5) == 0.5  # before t0: the offset
    assert [r(1.0), r(1.9), r(2.1), r(4.9), r(5.0)] == [1.5, 1.5, -0.5, -0.5, 1.5]


@pytest.mark.parametrize("kind", ["piecewise", "trapezoid"])
def test_piecewise_linear_interpolates_and_holds(kind):
    r = ref(kind=kind, times=[0.0, 10.0, 15.0, 35.0], values=[0.0, 1.425, 1.425, -1.425])
    assert r(-1.0) == 0.0 and r(40.0) == -1.425
    assert r(5.0) == pytest.approx(0.7125)
    assert r(12.0) == 1.425
    assert r(25.0) == pytest.approx(0.0, abs=1e-12)
    assert r(15.0) == 1.425 and r(10.0) == 1.425


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        (dict(kind="stepp"), "reference.kind"),
        (dict(kind="step", amplitud=1.0), "reference.amplitud"),
        (dict(kind="ramp"), "reference.slope"),
        (dict(kind="ramp", slope=1.0, t0=2.0, t1=1.0), "reference.t1"),
        (dict(kind="sine", frequency=1.0, omega=2.0), "reference.frequency"),
        (dict(kind="sine", frequency=-1.0), "reference.frequency"),
        (dict(kind="square", duty=1.0), "reference.duty"),
        (dict(kind="piecewise", times=[0.0, 1.0], values=[1.0]), "reference.values"),
        (dict(kind="piecewise", times=[0.0, 0.0], values=[1.0, 2.0]), "reference.times"),
        (dict(kind="constant", value="x"), "reference.value"),
    ],
)
def test_bad_reference_tables_name_the_key(table, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        ref(**table)
