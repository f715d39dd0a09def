"""Offline runs of N scenario points at once: the batched twin of hil/run/offline.py.

The points must share their structure (law, anti-windup kind, friction model, rate, substeps,
duration); their numbers may all differ. Each period follows the offline (and lockstep) sequence:
advance one period, sample, let the controller answer; the final SYNC closes the last period. Every
value crosses the wire exactly as the canhil frames quantise it (encoder counts, torque and applied
torque in the DBC's scaling), so each point equals the scalar offline run of the same parameters.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from controller.laws.batch import BatchMeasurement, NotBatchable, batch_law
from controller.laws.registry import build_law
from controller.reference import build_reference
from hil.batch_metrics import summarize_batch
from hil.config import Section
from hil.scenario import Scenario
from hil.wire.profiles.canhil import CanhilCodec
from plant_emulator.batch import BatchPlant, PlantNotBatchable
from plant_emulator.friction.registry import build_friction

T = TypeVar("T")


class Unbatchable(ValueError):
    """These points cannot be stepped together; the message says which structure differs."""


@dataclass(frozen=True)
class _Quantiser:
    """encode then decode of one DBC signal, as the generated codec computes it."""

    scale: float
    offset: float

    def __call__(self, value: np.ndarray) -> np.ndarray:
        raw = np.rint((value - self.offset) / self.scale)
        return raw * self.scale + self.offset


@dataclass
class BatchResult:
    """Time-major traces: every column is (cycles, N) (one contiguous row per period), ``t`` is (cycles,)."""

    scenarios: Sequence[Scenario]
    controller: dict[str, np.ndarray]
    plant: dict[str, np.ndarray]
    failures: dict[int, str] = field(default_factory=dict)  # point -> why its run is invalid

    def traces(self, i: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Point i's controller and plant traces, shaped as the scalar run writes them."""

        def pick(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
            return {k: np.array(v if v.ndim == 1 else v[:, i], dtype=float) for k, v in cols.items()}

        return pick(self.controller), pick(self.plant)

    def metrics(self) -> list[dict[str, float]]:
        """The figures of every point (hil.metrics.summarize's, computed for all points at once);
        a failed point gets NaN figures."""
        first = self.scenarios[0]
        m = first.metrics
        groups = {
            (s.metrics.signal, s.metrics.settle_band, s.metrics.steady_window, s.metrics.rest_velocity)
            for s in self.scenarios
        }
        if len(groups) != 1:
            raise Unbatchable("[metrics] differs between points")
        figures = summarize_batch(
            self.controller,
            self.plant,
            signal=m.signal,
            settle_band=m.settle_band,
            steady_window=m.steady_window,
            stuck_velocity=m.rest_velocity,
            torque_limit=np.array([s.drive.torque_limit for s in self.scenarios]),
            resolution=np.array([1.0 / s.drive.encoder_counts_per_unit for s in self.scenarios]),
        )
        rows = [{k: float(v[i]) for k, v in figures.items()} for i in range(len(self.scenarios))]
        for i in self.failures:
            rows[i] = dict.fromkeys(rows[i], math.nan)
        return rows


def _shared(what: str, values: Sequence[T]) -> T:
    first = values[0]
    if any(v != first for v in values[1:]):
        raise Unbatchable(f"{what} differs between points")
    return first


#: the law signals the metrics read (hil.metrics: integrator peak, windup area, adaptive estimate)
METRIC_LAW_SIGNALS = ("I", "outer.I", "q", "v", "u", "adaptive_coulomb.a_hat")
#: the controller columns the metrics read (besides the law's signals)
METRIC_CONTROLLER_COLUMNS = ("reference", "position", "velocity")


def run_batch(
    scenarios: Sequence[Scenario], protocol: CanhilCodec | None = None, *, full_traces: bool = False
) -> BatchResult:
    """Run every point offline, stepped together. Raises Unbatchable when they cannot be.

    By default the traces keep what the metrics read (bounded memory for big batches);
    ``full_traces`` keeps every column the scalar run records."""
    if not scenarios:
        raise ValueError("scenarios: need at least one point")
    n = len(scenarios)
    dt = _shared("scenario.rate_hz", [s.dt for s in scenarios])
    cycles = _shared("scenario.duration", [s.cycles for s in scenarios])
    substeps = _shared("scenario.substeps", [s.substeps for s in scenarios])
    proto = protocol or CanhilCodec()
    inputs = [s.label for s in scenarios if s.noise or s.disturbance]
    if inputs:  # plant_emulator.inputs has no batch form yet
        raise Unbatchable(f"[plant.noise] / [plant.disturbance] have no batch form ({inputs[0]})")
    try:
        law = batch_law([build_law(Section(s.controller, "controller"), dt) for s in scenarios])
        frictions = [build_friction(Section(s.friction, "plant.friction")) for s in scenarios]
        lo, hi = proto.fb.limits["Position_Cnt"]
        vlo, vhi = proto.fb.limits["Velocity_Cnt"]
        plant = BatchPlant(
            [s.mechanics for s in scenarios],
            [s.drive for s in scenarios],
            frictions,
            dt,
            substeps,
            (int(lo), int(hi)),
            (int(vlo), int(vhi)),
        )
    except (NotBatchable, PlantNotBatchable) as exc:
        raise Unbatchable(str(exc)) from exc

    cmd_sig = proto.cmd.codec.message.get_signal_by_name("Torque_Cmd")
    status_sig = proto.status.codec.message.get_signal_by_name("Applied_Torque")
    quantise_cmd = _Quantiser(float(cmd_sig.scale), float(cmd_sig.offset))
    quantise_applied = _Quantiser(float(status_sig.scale), float(status_sig.offset))
    torque_lo, torque_hi = proto.torque_range
    refs = _references(scenarios, dt, cycles)
    cpu = plant.cpu
    keep_ctrl = None if full_traces else METRIC_CONTROLLER_COLUMNS
    keep_law = None if full_traces else METRIC_LAW_SIGNALS

    ctrl = _Columns(cycles, n, keep_ctrl)
    ctrl.cols["t"] = np.arange(cycles) * dt  # meas.t = cycle * dt, as the scalar controller computes it
    plant_cols = _Columns(cycles, n, None)
    plant_cols.cols["t"] = np.empty(cycles)
    failures: dict[int, str] = {}
    ok = np.ones(n, dtype=bool)
    no_torque, not_saturated = np.zeros(n), np.zeros(n, dtype=bool)
    for k in range(cycles):
        if k:
            plant_cols.put_plant(k - 1, plant.advance_period())
        counts, vel = plant.sample()
        t = k * dt
        # DriveStatus reports what was applied over the period that just ended (nothing before the first)
        applied = quantise_applied(plant.applied) if k else no_torque
        meas = BatchMeasurement(t, counts / cpu, vel / cpu, applied, plant.saturated if k else not_saturated)
        ref = refs[k]
        u = law.update(ref, meas)
        bad = ~np.isfinite(u) & ok
        if bad.any():
            for i in np.nonzero(bad)[0].tolist():
                failures[i] = f"controller.law returned {u[i]!r} at cycle {k} (t = {t:g} s); not sent to the drive"
            ok &= ~bad
            u = np.where(ok, u, 0.0)
        # the wire cannot carry more than the DBC range: clamped, as the scalar controller does
        u = np.clip(u, torque_lo, torque_hi)
        ctrl.put(k, "reference", ref)
        ctrl.put(k, "position", meas.position)
        ctrl.put(k, "velocity", meas.velocity)
        ctrl.put(k, "command", u)
        ctrl.put(k, "applied", applied)
        ctrl.put(k, "saturated", meas.saturated)
        for name, value in law.signals().items():
            if keep_law is None or name in keep_law:
                ctrl.put(k, f"law_{name}", value, fill=math.nan)
        plant.set_command(quantise_cmd(u))
    plant_cols.put_plant(cycles - 1, plant.advance_period())
    return BatchResult(scenarios, ctrl.cols, plant_cols.cols, failures)


class _Columns:
    """Time-major trace columns of one batch run: row k of every column is written once, contiguously."""

    def __init__(self, cycles: int, n: int, keep: Sequence[str] | None) -> None:
        self.cycles, self.n, self.keep = cycles, n, keep
        self.cols: dict[str, np.ndarray] = {}

    def put(self, k: int, name: str, value: np.ndarray, fill: float | None = None) -> None:
        if self.keep is not None and not name.startswith("law_") and name not in self.keep:
            return
        col = self.cols.get(name)
        if col is None:
            shape = (self.cycles, self.n)
            col = self.cols[name] = np.empty(shape) if fill is None else np.full(shape, fill)
        col[k] = value

    def put_plant(self, k: int, row: Mapping[str, object]) -> None:
        for name, value in row.items():
            if name == "t":
                self.cols["t"][k] = value
            else:
                self.put(k, name, value)  # type: ignore[arg-type]


def _references(scenarios: Sequence[Scenario], dt: float, cycles: int) -> np.ndarray:
    """r(k dt) for every cycle and point, each distinct reference table evaluated once."""
    out = np.empty((cycles, len(scenarios)))
    cache: dict[str, np.ndarray] = {}
    for i, scn in enumerate(scenarios):
        key = json.dumps(scn.reference, sort_keys=True, default=str)
        if key not in cache:
            ref = build_reference(Section(scn.reference, "reference"))
            cache[key] = np.array([ref(k * dt) for k in range(cycles)], dtype=float)
        out[:, i] = cache[key]
    return out


__all__ = ["BatchResult", "Unbatchable", "run_batch"]
