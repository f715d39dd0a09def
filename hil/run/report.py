"""``OUT/report.html`` and PNG figures of a finished run, drawn from the traces the run wrote.

A run folder opened in a file browser or on a CI artifact page should show the result without a
viewer. The figures follow the lecture's for each experiment (Åström and Hägglund 1995, *PID
Controllers: Theory, Design and Tuning*, ch. 3.5 for windup; Canudas de Wit, Olsson, Åström and
Lischinsky 1995, *A new model for control of systems with friction*, for stick-slip and the
Stribeck curve; Olsson and Åström 1996 for hunting):

* windup: output and reference of every variant overlaid, then per variant y, r and the
  controller's output v next to the actuator's output u;
* hunting: per variant position and reference, control signal, friction force;
* stick-slip: per friction model velocity and spring force;
* Stribeck: friction force against velocity;
* anything else: the controlled signal and reference, command and applied torque, friction.

Everything is read back from ``summary.json`` and the per-variant ``controller.npz`` /
``plant.npz`` files, so ``hil report RUN`` rebuilds exactly what ``hil run`` wrote.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.log.trace import load_trace
from hil.metrics import METRICS, STEP_COLUMNS, format_figure
from hil.process.runtime import read_json, slug

FIGURE_DPI = 100
PANEL_WIDTH_IN = 10.0  # one column of panels; a grid column per panel in the per-variant figures


class ReportError(ValueError):
    """A folder that holds no run (no summary.json): the message names it."""


@dataclass(frozen=True)
class Series:
    """One curve: ``column`` of the variant's ``source`` trace ("controller" or "plant")."""

    source: str
    column: str
    label: str
    style: str = "-"


@dataclass(frozen=True)
class Panel:
    title: str
    ylabel: str
    series: tuple[Series, ...]
    x: Series | None = None  # None: time (the trace's own ``t``)
    xlabel: str = "time [s]"
    log_x: bool = False
    reference: bool = False  # overlay: draw the (common) reference once, black dashed


@dataclass(frozen=True)
class FigureSpec:
    """``overlay``: one row per panel, every variant drawn in it. ``grid``: one row per variant,
    one column per panel (the lecture's small multiples)."""

    name: str
    title: str
    panels: tuple[Panel, ...]
    kind: str = "overlay"


@dataclass
class VariantData:
    name: str
    ok: bool
    controller: dict[str, np.ndarray]
    plant: dict[str, np.ndarray]
    problems: list[str] = field(default_factory=list)

    def column(self, s: Series) -> np.ndarray | None:
        trace = self.controller if s.source == "controller" else self.plant
        return trace.get(s.column)


def figure_specs(scenario: str, signal: str, units: dict[str, str]) -> list[FigureSpec]:
    """The lecture's figures for this experiment (by scenario name); a default for the rest."""
    pos, vel, force = units.get("position", "m"), units.get("velocity", "m/s"), units.get("force", "N")
    y_unit = pos if signal == "position" else vel
    y_ref = Panel(
        "output y and reference r",
        f"{signal} [{y_unit}]",
        (Series("controller", signal, "y"), Series("controller", "reference", "r", "--")),
    )
    v_u = Panel(
        "controller output v and actuator output u",
        f"force [{force}]",
        (Series("controller", "command", "v"), Series("controller", "applied", "u", "--")),
    )
    friction = Panel("friction force", f"force [{force}]", (Series("plant", "friction", "F"),))
    if scenario == "windup":
        return [
            FigureSpec(
                "output",
                "output y of every variant (dashed: reference r)",
                (
                    Panel("output y", f"{signal} [{y_unit}]", (Series("controller", signal, "y"),), reference=True),
                    Panel("actuator output u", f"force [{force}]", (Series("controller", "applied", "u"),)),
                ),
            ),
            FigureSpec("variants", "per variant: y and r; v and u", (y_ref, v_u), kind="grid"),
        ]
    if scenario == "control_hunting":
        control = Panel("control signal u", f"force [{force}]", (Series("controller", "command", "u"),))
        return [
            FigureSpec(
                "output",
                "position of every variant (dashed: reference)",
                (Panel("position", f"position [{pos}]", (Series("plant", "x", "x"),), reference=True),),
            ),
            FigureSpec(
                "variants",
                "per variant: position and reference, control signal, friction force",
                (
                    Panel(
                        "position",
                        f"position [{pos}]",
                        (Series("plant", "x", "x"), Series("controller", "reference", "r", "--")),
                    ),
                    control,
                    friction,
                ),
                kind="grid",
            ),
        ]
    if scenario == "friction_stickslip":
        return [
            FigureSpec(
                "variants",
                "per friction model: velocity and spring force",
                (
                    Panel("velocity", f"velocity [{vel}]", (Series("plant", "v", "v"),)),
                    Panel(
                        "spring force and friction",
                        f"force [{force}]",
                        (Series("plant", "f_ext", "spring"), Series("plant", "friction", "friction", "--")),
                    ),
                ),
                kind="grid",
            )
        ]
    if scenario == "friction_stribeck":
        return [
            FigureSpec(
                "stribeck",
                "friction force against velocity (the Stribeck curve)",
                (
                    Panel(
                        "friction vs velocity",
                        f"friction [{force}]",
                        (Series("plant", "friction", "F"),),
                        x=Series("plant", "v", "v"),
                        xlabel=f"velocity [{vel}]",
                        log_x=True,
                    ),
                ),
            )
        ]
    return [
        FigureSpec(
            "output",
            "every variant overlaid (dashed: reference)",
            (
                Panel(
                    f"{signal} and reference",
                    f"{signal} [{y_unit}]",
                    (Series("controller", signal, "y"),),
                    reference=True,
                ),
                Panel(
                    "command and applied",
                    f"force [{force}]",
                    (Series("controller", "command", "v"), Series("controller", "applied", "u", "--")),
                ),
                friction,
            ),
        )
    ]


def load_run(run: Path) -> tuple[dict, list[VariantData]]:
    run = Path(run)
    summary_path = run / "summary.json" if run.is_dir() else run
    if not summary_path.exists():
        raise ReportError(f"{run}: no summary.json (not a run folder, or the run failed before it started)")
    summary = read_json(summary_path)
    variants = []
    for v in summary.get("variants", []):
        folder = summary_path.parent / slug(v["name"])
        traces = {}
        for role in ("controller", "plant"):
            path = folder / f"{role}.npz"
            traces[role] = load_trace(path) if path.exists() else {}
        variants.append(
            VariantData(
                v["name"], bool(v.get("ok", True)), traces["controller"], traces["plant"], list(v.get("problems", []))
            )
        )
    return summary, variants


def _time(v: VariantData, s: Series) -> np.ndarray | None:
    trace = v.controller if s.source == "controller" else v.plant
    return trace.get("t")


def _draw_panel(ax, panel: Panel, variants: list[VariantData], colors: list, overlay: bool) -> None:
    for v, color in zip(variants, colors, strict=True):
        for i, s in enumerate(panel.series):
            y = v.column(s)
            x = v.column(panel.x) if panel.x is not None else _time(v, s)
            if y is None or x is None or len(x) != len(y):
                continue
            if panel.log_x:  # the Stribeck curve: positive velocities, on a log axis
                keep = x > 0
                x, y = x[keep], y[keep]
            label = v.name if overlay else s.label
            if overlay and i:
                label = f"{v.name} {s.label}"
            scatter = panel.x is not None  # y against another signal: points, not a path through time
            ax.plot(
                x,
                y,
                color=color if overlay else f"C{i}",
                lw=1.0,
                label=label,
                marker="." if scatter else None,
                ms=2,
                ls="none" if scatter else s.style,
            )
    if overlay and panel.reference:
        first = next((v for v in variants if "reference" in v.controller), None)
        if first is not None:
            ax.plot(
                first.controller["t"], first.controller["reference"], "--", color="black", lw=0.8, label="reference"
            )
    if panel.log_x:
        ax.set_xscale("log")
    ax.set_title(panel.title, fontsize=9)
    ax.set_ylabel(panel.ylabel, fontsize=8)
    ax.set_xlabel(panel.xlabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, alpha=0.3)


def draw(spec: FigureSpec, variants: list[VariantData]):
    """The matplotlib Figure of one spec (Agg; not shown). Variants without traces are skipped."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [v for v in variants if v.controller or v.plant]
    if spec.kind == "grid":
        rows, cols = max(len(shown), 1), len(spec.panels)
        fig, axes = plt.subplots(
            rows, cols, figsize=(PANEL_WIDTH_IN, 1.9 * rows + 0.8), squeeze=False, sharex="col", dpi=FIGURE_DPI
        )
        for r, v in enumerate(shown):
            for c, panel in enumerate(spec.panels):
                ax = axes[r][c]
                _draw_panel(ax, panel, [v], ["C0"], overlay=False)
                ax.set_title(f"{v.name}: {panel.title}", fontsize=9)
                if r < rows - 1:
                    ax.set_xlabel("")
                ax.legend(fontsize=7, loc="best")
    else:
        rows = len(spec.panels)
        fig, axes = plt.subplots(
            rows,
            1,
            figsize=(PANEL_WIDTH_IN, 3.0 * rows + 0.8),
            squeeze=False,
            sharex=all(p.x is None for p in spec.panels),
            dpi=FIGURE_DPI,
        )
        colors = [f"C{i % 10}" for i in range(len(shown))]
        for r, panel in enumerate(spec.panels):
            ax = axes[r][0]
            _draw_panel(ax, panel, shown, colors, overlay=True)
            # outside the axes: a legend never covers the transient at the start of a plot
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle(spec.title, fontsize=11)
    fig.tight_layout()
    return fig


def table(summary: dict) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the run's comparison table (the same figures ``hil run`` prints)."""
    keys = summary.get("columns") or list(STEP_COLUMNS)
    header = ["variant"] + [METRICS[k][0] for k in keys if k in METRICS]
    rows = []
    for v in summary.get("variants", []):
        m = v.get("metrics", {})
        row = [v["name"] + ("" if v.get("ok", True) else " (!)")]
        for k in keys:
            if k in METRICS:
                x = m.get(k)
                row.append(format_figure(math.nan if x is None else x * METRICS[k][1]))
        rows.append(row)
    return header, rows


def _html(summary: dict, variants: list[VariantData], images: list[tuple[str, str]]) -> str:
    esc = html.escape
    header, rows = table(summary)
    where = summary.get("bus") or "no bus"
    out = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{esc(summary.get('scenario', 'run'))}</title>",
        "<style>body{font-family:sans-serif;margin:2em;max-width:1100px}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
        "td:first-child,th:first-child{text-align:left}.bad{color:#b00}img{max-width:100%}</style></head><body>",
        f"<h1>{esc(summary.get('scenario', ''))}</h1>",
        f"<p>mode <b>{esc(str(summary.get('mode')))}</b>, bus {esc(where)}"
        + (" — <span class='bad'>interrupted</span>" if summary.get("interrupted") else "")
        + (" — <span class='bad'>not ok</span>" if not summary.get("ok", True) else "")
        + "</p>",
        "<table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>",
    ]
    out += ["<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows]
    out.append("</table>")
    problems = [(v.name, p) for v in variants for p in v.problems]
    if problems:
        out.append(
            "<h2>problems</h2><ul>" + "".join(f"<li class='bad'>{esc(n)}: {esc(p)}</li>" for n, p in problems) + "</ul>"
        )
    for title, file in images:
        out.append(f"<h2>{esc(title)}</h2><img src='{esc(file)}' alt='{esc(title)}'>")
    if summary.get("recording"):
        out.append(
            f"<p>recording: <code>{esc(Path(summary['recording']).name)}</code> "
            "(<code>hil view</code> on this folder opens it)</p>"
        )
    out.append("</body></html>")
    return "\n".join(out)


def write_report(run: Path) -> Path:
    """Write ``report.html`` and one PNG per figure into the run folder; return the HTML's path."""
    import matplotlib.pyplot as plt

    summary, variants = load_run(run)
    folder = Path(run) if Path(run).is_dir() else Path(run).parent
    signal = summary.get("signal") or "position"
    images = []
    for spec in figure_specs(summary.get("scenario", ""), signal, summary.get("units") or {}):
        fig = draw(spec, variants)
        name = f"{spec.name}.png"
        fig.savefig(folder / name)
        plt.close(fig)
        images.append((spec.title, name))
    target = folder / "report.html"
    target.write_text(_html(summary, variants, images), encoding="utf-8")
    return target
