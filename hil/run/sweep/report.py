"""What a sweep shows: the best point, quantiles of every figure, and plots of figures against the
swept keys (a curve per figure for one grid axis, a heat map for two, histograms for random draws)."""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hil.metrics import METRICS

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def _finite(rows: Sequence[dict[str, Any]], key: str) -> np.ndarray:
    vals = [r.get(key) for r in rows if r.get("ok")]
    arr = np.array([v for v in vals if isinstance(v, int | float) and not isinstance(v, bool)], dtype=float)
    return arr[np.isfinite(arr)]


def summarize_sweep(
    rows: Sequence[dict[str, Any]], keys: Sequence[str], figures: Sequence[str], minimize: str | None
) -> dict[str, Any]:
    ok = [r for r in rows if r.get("ok")]
    out: dict[str, Any] = {
        "points": len(rows),
        "ok": len(ok),
        "failed": len(rows) - len(ok),
        "batched": sum(1 for r in rows if r.get("batched")),
        "keys": list(keys),
        "figures": list(figures),
    }
    errors: dict[str, int] = {}
    for r in rows:
        if not r.get("ok"):
            errors[str(r.get("error"))[:200]] = errors.get(str(r.get("error"))[:200], 0) + 1
    out["errors"] = errors
    if minimize:
        scored = [r for r in ok if isinstance(r.get(minimize), int | float) and math.isfinite(r[minimize])]
        if scored:
            best = min(scored, key=lambda r: r[minimize])
            out["best"] = {
                "by": minimize,
                "point": best["point"],
                **{k: best[k] for k in keys},
                **{f: best.get(f) for f in figures},
            }
    out["quantiles"] = {}
    for f in figures:
        v = _finite(rows, f)
        if v.size:
            out["quantiles"][f] = {
                "mean": float(v.mean()),
                **{f"p{round(q * 100)}": float(np.quantile(v, q)) for q in QUANTILES},
            }
    return out


def format_summary(summary: dict[str, Any]) -> str:
    lines = [
        f"{summary['points']} points: {summary['ok']} ok ({summary['batched']} batched), {summary['failed']} failed"
    ]
    for err, count in list(summary.get("errors", {}).items())[:5]:
        lines.append(f"  {count} x {err}")
    best = summary.get("best")
    if best:
        keys = ", ".join(
            f"{k} = {best[k]:.6g}" if isinstance(best[k], float) else f"{k} = {best[k]}" for k in summary["keys"]
        )
        figs = ", ".join(
            f"{_label(f)} {best[f] * _scale(f):.4g}" for f in summary["figures"] if isinstance(best.get(f), int | float)
        )
        lines.append(f"best by {best['by']}: point {best['point']}: {keys} -> {figs}")
    q = summary.get("quantiles", {})
    if q:
        head = f"{'figure':<16}" + "".join(f"{name:>12}" for name in ("mean", "p5", "p25", "p50", "p75", "p95"))
        lines += [head, "-" * len(head)]
        for f, stats in q.items():
            lines.append(
                f"{_label(f):<16}"
                + "".join(f"{stats[k] * _scale(f):>12.4g}" for k in ("mean", "p5", "p25", "p50", "p75", "p95"))
            )
    return "\n".join(lines)


def _label(figure: str) -> str:
    return METRICS[figure][0] if figure in METRICS else figure


def _scale(figure: str) -> float:
    """Display scale of a figure (fractions are shown in %), as the comparison table shows them."""
    return METRICS[figure][1] if figure in METRICS else 1.0


def plot_sweep(
    rows: Sequence[dict[str, Any]],
    grid_keys: Sequence[str],
    random_keys: Sequence[str],
    figures: Sequence[str],
    out: Path,
) -> list[Path]:
    """PNG figures of the sweep in ``out``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("ok")]
    paths: list[Path] = []
    numeric = [k for k in grid_keys if all(isinstance(r.get(k), int | float) for r in ok)]
    if len(grid_keys) == 1 and not random_keys and numeric:
        key = grid_keys[0]
        fig, axes = plt.subplots(len(figures), 1, figsize=(7, 2.2 * len(figures)), sharex=True, squeeze=False)
        xs = np.array([r[key] for r in ok], dtype=float)
        order = np.argsort(xs)
        for ax, f in zip(axes[:, 0], figures, strict=True):
            ys = np.array([r.get(f, math.nan) for r in ok], dtype=float)[order] * _scale(f)
            ax.plot(xs[order], ys, "o-", ms=3)
            ax.set_ylabel(_label(f))
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel(key)
        if np.all(xs > 0) and xs.max() / xs.min() > 20:
            axes[-1, 0].set_xscale("log")
        fig.tight_layout()
        paths.append(_save(fig, out / "sweep_curves.png", plt))
    elif len(grid_keys) == 2 and not random_keys and len(numeric) == 2:
        kx, ky = grid_keys
        xv = sorted({r[kx] for r in ok})
        yv = sorted({r[ky] for r in ok})
        for f in figures:
            z = np.full((len(yv), len(xv)), np.nan)
            for r in ok:
                z[yv.index(r[ky]), xv.index(r[kx])] = r.get(f, math.nan) * _scale(f)
            fig, ax = plt.subplots(figsize=(6.5, 5))
            mesh = ax.pcolormesh(np.arange(len(xv) + 1), np.arange(len(yv) + 1), z, shading="flat")
            ax.set_xticks(np.arange(len(xv)) + 0.5, [f"{v:.3g}" for v in xv], rotation=90, fontsize=7)
            ax.set_yticks(np.arange(len(yv)) + 0.5, [f"{v:.3g}" for v in yv], fontsize=7)
            ax.set_xlabel(kx)
            ax.set_ylabel(ky)
            fig.colorbar(mesh, ax=ax, label=_label(f))
            fig.tight_layout()
            paths.append(_save(fig, out / f"sweep_heatmap_{f}.png", plt))
    if random_keys:
        fig, axes = plt.subplots(len(figures), 1, figsize=(7, 2.2 * len(figures)), squeeze=False)
        for ax, f in zip(axes[:, 0], figures, strict=True):
            v = _finite(rows, f) * _scale(f)
            if v.size:
                ax.hist(v, bins=min(50, max(5, v.size // 20)))
            ax.set_xlabel(_label(f))
            ax.set_ylabel("points")
        fig.tight_layout()
        paths.append(_save(fig, out / "sweep_histograms.png", plt))
    return paths


def _save(fig: Any, path: Path, plt: Any) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_html(summary: dict[str, Any], text: str, images: Sequence[Path], path: Path) -> Path:
    body = [f"<h1>Sweep: {html.escape(str(summary.get('scenario', '')))}</h1>", f"<pre>{html.escape(text)}</pre>"]
    body += [f'<p><img src="{html.escape(p.name)}" alt="{html.escape(p.stem)}"></p>' for p in images]
    path.write_text(
        "<!doctype html><meta charset='utf-8'><title>canhil sweep</title>"
        "<body style='font-family:sans-serif'>" + "\n".join(body) + "</body>"
    )
    return path
