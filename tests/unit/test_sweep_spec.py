"""--grid / --random specs: what they expand to, and one-line errors that name the argument."""

from __future__ import annotations

import numpy as np
import pytest

from hil.run.sweep.spec import SweepSpec, SweepSpecError, parse_grid, parse_random


def test_linear_and_log_ranges_include_both_ends() -> None:
    key, values = parse_grid("controller.Tt=0.1:3:30")
    assert key == "controller.Tt" and len(values) == 30
    assert values[0] == pytest.approx(0.1) and values[-1] == pytest.approx(3.0)
    assert np.allclose(np.diff(values), np.diff(values)[0])
    _, logv = parse_grid("controller.Tt=0.05:5:5:log")
    ratios = np.array(logv[1:]) / np.array(logv[:-1])
    assert np.allclose(ratios, ratios[0]) and logv[-1] == pytest.approx(5.0)


def test_lists_keep_numbers_and_words() -> None:
    assert parse_grid("controller.K=0.5,0.75,1") == ("controller.K", (0.5, 0.75, 1))
    assert parse_grid("controller.antiwindup=none,tracking,clamping")[1] == ("none", "tracking", "clamping")


@pytest.mark.parametrize(
    "arg, needle",
    [
        ("Tt=1:2:3", "dotted scenario key"),
        ("bogus.Tt=1:2:3", "dotted scenario key"),
        ("controller.Tt", "expected KEY=SPEC"),
        ("controller.Tt=1:2", "a:b:n"),
        ("controller.Tt=1:2:x", "not an integer"),
        ("controller.Tt=0:2:3:log", "log spacing needs"),
        ("controller.Tt=a:2:3", "'a' is not a number"),
        ("controller.Tt=1,,2", "empty value"),
    ],
)
def test_bad_grid_names_the_argument(arg: str, needle: str) -> None:
    with pytest.raises(SweepSpecError, match=needle):
        parse_grid(arg)


@pytest.mark.parametrize(
    "arg, needle",
    [
        ("plant.friction.Fc=U(2,1)", "a < b"),
        ("plant.friction.Fc=LogU(0,1)", "a > 0"),
        ("plant.friction.Fc=N(1,0)", "sigma"),
        ("plant.friction.Fc=Q(1,2)", "expected U"),
        ("plant.friction.Fc=U(1,nan)", "finite"),
    ],
)
def test_bad_random_names_the_argument(arg: str, needle: str) -> None:
    with pytest.raises(SweepSpecError, match=needle):
        parse_random(arg)


def test_points_cross_the_grid_and_draw_per_grid_point_reproducibly() -> None:
    spec = SweepSpec(
        grid=(parse_grid("controller.K=1,2"), parse_grid("controller.Tt=0.1,1,3")),
        random=(parse_random("plant.friction.Fc=U(0.7,1.3)"),),
        samples=4,
        seed=7,
    )
    points = spec.points()
    assert len(points) == 2 * 3 * 4
    assert [p["controller.K"] for p in points[:12]] == [1] * 12  # row-major: the first axis changes slowest
    fc = np.array([p["plant.friction.Fc"] for p in points])
    assert np.all((fc >= 0.7) & (fc <= 1.3)) and len(set(fc)) == len(fc)
    assert points == spec.points()  # the same seed, the same draws
    other = SweepSpec(grid=spec.grid, random=spec.random, samples=4, seed=8).points()
    assert [p["plant.friction.Fc"] for p in other] != list(fc)


def test_log_uniform_draws_are_uniform_in_log() -> None:
    spec = SweepSpec(random=(parse_random("controller.Tt=LogU(0.01,100)"),), samples=20000, seed=1)
    logs = np.log10([p["controller.Tt"] for p in spec.points()])
    assert abs(np.median(logs)) < 0.05 and np.mean(logs < -1) == pytest.approx(0.25, abs=0.02)


def test_spec_errors() -> None:
    with pytest.raises(SweepSpecError, match="nothing to sweep"):
        SweepSpec()
    with pytest.raises(SweepSpecError, match="--samples"):
        SweepSpec(random=(parse_random("plant.inertia=U(1,2)"),))
    with pytest.raises(SweepSpecError, match="swept twice"):
        SweepSpec(grid=(parse_grid("controller.K=1,2"), parse_grid("controller.K=3")))
