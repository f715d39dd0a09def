"""The run report: PNGs that are real images of the lecture's curves, drawn from the run's traces."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.log.rerun_log import LiveSpec
from hil.log.trace import load_trace
from hil.run.report import FIGURE_DPI, PANEL_WIDTH_IN, draw, figure_specs, load_run, write_report
from hil.run.runner import RunRequest, run

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def windup_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("windup")
    req = RunRequest(
        ROOT / "scenarios" / "windup.toml",
        mode="offline",
        out_dir=out,
        rerun=LiveSpec("off"),
        duration=20.0,
        variants=["no anti-windup", "Tt=1"],
    )
    result = run(req, echo=lambda *_: None)
    assert result.report == out / "report.html"
    return out


def test_pngs_are_non_blank_images_of_the_expected_size(windup_run: Path) -> None:
    import matplotlib.image as mpimg

    for name in ("output.png", "variants.png"):
        img = mpimg.imread(windup_run / name)
        h, w = img.shape[:2]
        assert w == int(PANEL_WIDTH_IN * FIGURE_DPI)
        assert h > 300
        rgb = img[..., :3]
        # not blank: a white page has one colour; curves, axes and text give many, and plenty of ink
        assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50
        assert np.mean(rgb.min(axis=2) < 0.5) > 0.005


def test_html_holds_the_table_and_the_figures(windup_run: Path) -> None:
    text = (windup_run / "report.html").read_text()
    assert "<img src='output.png'" in text and "<img src='variants.png'" in text
    assert "no anti-windup" in text and "overshoot %" in text


def test_plotted_lines_are_the_trace_columns(windup_run: Path) -> None:
    summary, variants = load_run(windup_run)
    specs = {s.name: s for s in figure_specs("windup", "position", summary["units"])}
    fig = draw(specs["variants"], variants)
    axes = fig.axes
    # grid: row per variant, column 0 = y and r, column 1 = v and u
    for row, name in enumerate(["no anti-windup", "Tt=1"]):
        folder = name.replace(" ", "_")
        ctrl = load_trace(windup_run / folder / "controller.npz")
        y, r = axes[2 * row].lines[:2]
        v, u = axes[2 * row + 1].lines[:2]
        np.testing.assert_array_equal(y.get_xdata(), ctrl["t"])
        np.testing.assert_array_equal(y.get_ydata(), ctrl["position"])
        np.testing.assert_array_equal(r.get_ydata(), ctrl["reference"])
        np.testing.assert_array_equal(v.get_ydata(), ctrl["command"])
        np.testing.assert_array_equal(u.get_ydata(), ctrl["applied"])
        # the lecture's picture: without anti-windup v runs far past the limit u holds
        if name == "no anti-windup":
            assert np.max(ctrl["command"]) > 5 * np.max(np.abs(ctrl["applied"]))


def test_report_of_a_folder_without_a_run_names_it(tmp_path: Path) -> None:
    from hil.run.report import ReportError

    with pytest.raises(ReportError, match=r"no summary\.json"):
        write_report(tmp_path)


def test_view_uses_the_viewer_of_this_environment_without_path(tmp_path: Path, monkeypatch) -> None:
    import os
    import sys

    from hil.run.commands import view_command, view_hint

    monkeypatch.setenv("PATH", "")  # no activated venv, nothing on PATH
    cmd = view_command(tmp_path / "recording.rrd")
    assert os.access(cmd[0], os.X_OK)
    assert Path(cmd[0]).resolve().is_relative_to(Path(sys.prefix).resolve())
    hint = view_hint(tmp_path)
    assert hint.endswith(f"view {tmp_path}") and ("hil" in hint.split()[0] or "python" in hint)
