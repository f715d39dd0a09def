"""`hil sweep` end to end: the lecture's Tt choice as a sweep, resume, the Dask engine, bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from hil.metrics import summarize
from hil.run.offline import run_offline
from hil.scenario import load_scenarios, scenarios_from_dict

ROOT = Path(__file__).resolve().parents[2]
WINDUP = ROOT / "scenarios" / "windup.toml"


def _sweep(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hil.cli", "sweep", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )


def _rows(out: Path) -> list[dict]:
    return pq.read_table(out / "sweep.parquet").to_pylist()


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    """Row lists equal value for value, NaN equal to NaN (a figure that does not apply)."""

    def norm(rows: list[dict]) -> list[dict]:
        return [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]

    return norm(a) == norm(b)


def _single_run_overshoot(tt: float) -> float:
    """The figure a single `hil run` of the Tt=1 variant with this Tt reports (offline)."""
    import tomllib

    raw = tomllib.loads(WINDUP.read_text())
    for v in raw["variant"]:
        if v["name"] == "Tt=1":
            v["controller"]["Tt"] = tt
    scn = scenarios_from_dict(raw, ["Tt=1"], source=WINDUP)[0]
    res = run_offline(scn)
    m = scn.metrics
    return summarize(
        res.controller.trace.as_dict(),
        res.plant.trace.as_dict(),
        signal=m.signal,
        settle_band=m.settle_band,
        steady_window=m.steady_window,
        stuck_velocity=m.rest_velocity,
        torque_limit=scn.drive.torque_limit,
        resolution=1.0 / scn.drive.encoder_counts_per_unit,
    )["overshoot_pct"]


def test_tt_sweep_reproduces_the_lecture_choice(tmp_path: Path) -> None:
    """Overshoot vs Tt over 0.05...5 on the windup process: small Tt is best for this process (the
    lecture's conclusion), overshoot grows with Tt past Tt = 1, and the sweep's figures at Tt = 0.1,
    1, 2, 3 are the single runs' figures."""
    out = tmp_path / "tt"
    grid = "controller.Tt=0.05,0.1,0.2,0.5,1,2,3,5"
    proc = _sweep(
        str(WINDUP),
        "--variant",
        "Tt=1",
        "--grid",
        grid,
        "--minimize",
        "overshoot_pct",
        "--out",
        str(out),
        "--workers",
        "1",
        "--batch",
        "4",
    )
    assert proc.returncode == 0, proc.stderr
    rows = sorted(_rows(out), key=lambda r: r["controller.Tt"])
    assert all(r["ok"] and r["batched"] for r in rows)
    tt = np.array([r["controller.Tt"] for r in rows])
    os = np.array([r["overshoot_pct"] for r in rows])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["best"]["controller.Tt"] <= 0.2
    assert os[tt <= 0.2].max() < 1.0 < os[tt >= 2].min()
    assert np.all(np.diff(os[tt >= 1]) > 0)
    for value in (0.1, 1.0, 2.0, 3.0):
        (row,) = [r for r in rows if r["controller.Tt"] == value]
        assert row["overshoot_pct"] == pytest.approx(_single_run_overshoot(value), rel=1e-12)
    assert (out / "sweep_curves.png").stat().st_size > 10_000
    assert "overshoot" in (out / "report.html").read_text()


def test_an_interrupted_sweep_resumes_from_its_parts(tmp_path: Path) -> None:
    args = [
        str(WINDUP),
        "--variant",
        "Tt=1",
        "--grid",
        "controller.Tt=0.1:3:6",
        "--grid",
        "drive.torque_limit=0.1,0.2",
        "--grid",
        "scenario.duration=20",
        "--workers",
        "1",
        "--batch",
        "3",
    ]
    full, part = tmp_path / "full", tmp_path / "part"
    assert _sweep(*args, "--out", str(full)).returncode == 0
    assert _sweep(*args, "--out", str(part)).returncode == 0
    parts = sorted((part / "parts").glob("part-*.parquet"))
    assert len(parts) == 4
    for p in parts[1::2]:  # as if the sweep had stopped before these batches finished
        p.unlink()
    (part / "sweep.parquet").unlink()
    resumed = _sweep(*args, "--out", str(part))
    assert resumed.returncode == 0, resumed.stderr
    assert "2 batch(es) to run, 2 already done" in resumed.stdout
    assert _same_rows(_rows(part), _rows(full))
    # a different sweep into the same folder is refused rather than mixed in
    other = _sweep(str(WINDUP), "--variant", "Tt=1", "--grid", "controller.Tt=1,2", "--out", str(part))
    assert other.returncode == 2 and "holds a different sweep" in other.stderr


def test_dask_cluster_gives_the_local_results(tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    args = [
        str(ROOT / "scenarios" / "control_velocity.toml"),
        "--variant",
        "P + coulomb ff",
        "--random",
        "plant.friction.Fc=U(0.5,1.5)",
        "--samples",
        "12",
        "--seed",
        "3",
        "--batch",
        "3",
    ]
    local = tmp_path / "local"
    assert _sweep(*args, "--workers", "1", "--out", str(local)).returncode == 0
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        proc = _sweep(*args, "--engine", "dask", "--address", cluster.scheduler_address, "--out", str(tmp_path / "d"))
    assert proc.returncode == 0, proc.stderr
    assert _same_rows(_rows(tmp_path / "d"), _rows(local))
    summary = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert summary["ok"] == 12 and set(summary["quantiles"]) >= {"rms_error"}
    assert (tmp_path / "d" / "sweep_histograms.png").exists()


def test_unbatchable_points_run_one_by_one(tmp_path: Path) -> None:
    out = tmp_path / "obs"
    proc = _sweep(
        str(ROOT / "scenarios" / "control_hunting.toml"),
        "--variant",
        "lugre observer",
        "--grid",
        "controller.compensation.lugre_observer.k=0,10",
        "--grid",
        "scenario.duration=2",
        "--out",
        str(out),
        "--workers",
        "1",
    )
    assert proc.returncode == 0, proc.stderr
    rows = _rows(out)
    assert [r["batched"] for r in rows] == [False, False] and all(r["ok"] for r in rows)
    scn = load_scenarios(ROOT / "scenarios" / "control_hunting.toml", ["lugre observer"])[0]
    assert not math.isnan(rows[0]["iae"]) and scn.variant == "lugre observer"


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--grid", "controller.Tt=1:2"], "a:b:n"),
        (["--grid", "controller.Ttt=1,2"], "controller.Ttt"),
        (["--grid", "controller.Tt=-1,1"], "Tt"),
        (["--variant", "nope", "--grid", "controller.Tt=1"], "no variant named 'nope'"),
        (["--random", "controller.Tt=U(1,2)"], "--samples"),
        (["--minimize", "speed", "--grid", "controller.Tt=1"], "unknown figure 'speed'"),
    ],
)
def test_bad_input_is_one_line_naming_it(tmp_path: Path, args: list[str], needle: str) -> None:
    proc = _sweep(str(WINDUP), *args, "--out", str(tmp_path / "x"))
    assert proc.returncode == 2
    assert needle in proc.stderr and "Traceback" not in proc.stderr
