"""What ``hil identify`` leaves behind: identified.toml, summary.json, the parameter table and figures.

Figures use matplotlib with the Agg backend (files only, no display needed).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np

from hil.process.runtime import write_json
from hil.run.identify_fit import FRICTION_KEYS, PARAMETERS, Identified

LABELS = {
    "m": "m",
    "Fc": "Fc",
    "Fs": "Fs",
    "vs": "vs",
    "delta": "delta",
    "sigma2": "sigma2",
    "sigma0": "sigma0",
    "sigma1": "sigma1",
}


def with_plant(raw: dict[str, Any], plant: dict[str, Any]) -> dict[str, Any]:
    """The scenario ``raw`` with [plant]'s inertia and friction replaced (initial state, spring and load
    stay: they belong to the experiment, not to the axis)."""
    out = copy.deepcopy(raw)
    base = dict(out.get("plant", {}))
    base["inertia"] = plant["inertia"]
    base["friction"] = dict(plant["friction"])
    out["plant"] = base
    return out


def format_parameters(ident: Identified, truth: dict[str, float] | None = None) -> str:
    header = ["parameter", "identified", "95 % interval", "unit"] + (["true", "error %"] if truth else [])
    rows = []
    for name in PARAMETERS:
        if name in ident.unidentified:
            gap = ident.unidentified[name]
            row = [LABELS[name], "not identifiable", f"({gap.quantum_name} quantum {gap.quantum:.3g} {gap.unit})", ""]
            if truth:
                row += [f"{truth.get(name, math.nan):.6g}", "-"]
            rows.append(row)
            continue
        e = ident.params[name]
        lo, hi = e.interval
        row = [LABELS[name], f"{e.value:.6g}", f"[{lo:.6g}, {hi:.6g}]" if math.isfinite(e.ci95) else "-", e.unit]
        if truth:
            t = truth.get(name, math.nan)
            row += [f"{t:.6g}", f"{100 * (e.value - t) / t:+.2f}" if t else "-"]
        rows.append(row)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    if ident.breakaway:
        lines.append("")
        lines.append("break-away force vs rate (check of the dynamic model)")
        lines.append("rate          measured     predicted    error %")
        for b in ident.breakaway:
            lines.append(f"{b['rate']:<+12.4g}  {b['measured']:<11.5g}  {b['predicted']:<11.5g}  {b['error_pct']:+.2f}")
    for check_name in ("sigma2_relay", "Fc_relay"):
        c = ident.checks[check_name]
        lines.append(f"check: {check_name} = {c.value:.5g} ± {c.ci95:.2g} {c.unit} ({c.source})")
    lines += [f"note: {n}" for n in ident.notes]
    for reason in dict.fromkeys(g.reason for g in ident.unidentified.values()):
        names = ", ".join(k for k, g in ident.unidentified.items() if g.reason == reason)
        lines.append(f"not identifiable: {names}: {reason}")
    return "\n".join(lines)


def summary_dict(outcome, req, scn) -> dict:
    ident: Identified = outcome.identified
    params = {}
    for name in PARAMETERS:
        if name in ident.unidentified:
            d = ident.unidentified[name].as_dict()
            if name in ident.assumed:
                d["kept_input_value"] = ident.assumed[name]
            if outcome.truth:
                d["true"] = outcome.truth[name]
            params[name] = d
            continue
        d = ident.params[name].as_dict()
        if outcome.truth:
            t = outcome.truth[name]
            d["true"] = t
            d["error_pct"] = 100 * (d["value"] - t) / t
        params[name] = d
    static = ident.fits["static"]
    return {
        "scenario": str(req.scenario),
        "mode": req.mode,
        "from_log": str(req.from_log) if req.from_log else None,
        "units": scn.units,
        "parameters": params,
        "checks": {k: e.as_dict() for k, e in ident.checks.items()},
        "breakaway": ident.breakaway,
        "staircase": {
            "velocity": static.extra["v"].tolist(),
            "force": static.extra["F"].tolist(),
            "rms_residual": static.rms,
        },
        "quanta": outcome.quanta,
        "presliding": {
            "rms_residual": ident.fits["presliding"].rms,
            "span_counts": ident.fits["presliding"].extra.get("span_counts"),
        },
        "inertia": {"windows": ident.fits["inertia"].extra.get("windows"), "rms_residual": ident.fits["inertia"].rms},
        "plant": ident.plant_table(),
        "notes": ident.notes,
        "programme": [{"name": e.name, "stage": e.stage, "duration": e.duration} for e in outcome.experiments],
    }


def write_outputs(outcome, raw: dict[str, Any], req, scn) -> None:
    from hil.run.toml_out import dumps

    out: Path = outcome.out_dir
    ident: Identified = outcome.identified
    text = dumps(
        with_plant(raw, ident.plant_table()),
        f"{raw.get('scenario', {}).get('name', 'scenario')} with the plant identified by hil identify\n"
        f"from {req.scenario} ({'bus log ' + str(req.from_log) if req.from_log else req.mode}).",
    )
    (out / "identified.toml").write_text(annotate_unidentified(text, ident))
    write_json(out / "summary.json", summary_dict(outcome, req, scn))
    try:
        write_figures(outcome, scn.units)
    except ImportError as exc:  # matplotlib missing: the numbers are written, the pictures are not
        print(f"hil identify: no figures ({exc})")


def annotate_unidentified(text: str, ident: Identified) -> str:
    """Mark each [plant.friction] key that is not identifiable: it keeps the input scenario's value."""
    keys = {FRICTION_KEYS[name]: gap for name, gap in ident.unidentified.items() if name in FRICTION_KEYS}
    out, section = [], ""
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            section = stripped
        key = stripped.split("=", 1)[0].strip() if "=" in stripped else ""
        if section == "[plant.friction]" and key in keys and "#" not in line:
            gap = keys[key]
            line += (
                f"  # not identified (input scenario's value): {gap.quantum_name} quantum "
                f"{gap.quantum:.3g} {gap.unit} too coarse"
            )
        out.append(line)
    return "\n".join(out) + ("\n" if text.endswith("\n") else "")


def write_figures(outcome, units: dict[str, str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from controller.identification.fit_static import stribeck

    ident: Identified = outcome.identified
    out: Path = outcome.out_dir
    p = ident.values()
    v_u, f_u, x_u = units["velocity"], units["force"], units["position"]
    # Stribeck curve
    static = ident.fits["static"]
    v, F = static.extra["v"], static.extra["F"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    grid = np.logspace(np.log10(np.abs(v).min() / 2), np.log10(np.abs(v).max() * 2), 300)
    for sign, marker, label in ((1, "o", "v > 0"), (-1, "s", "v < 0 (|F|)")):
        sel = np.sign(v) == sign
        ax.plot(np.abs(v[sel]), np.abs(F[sel]), marker, mfc="none", label=f"measured, {label}")
    ax.plot(grid, stribeck(grid, p["Fc"], p["Fs"], p["vs"], p["delta"], p["sigma2"]), "-", label="fit")
    ax.set_xscale("log")
    ax.set_xlabel(f"|v| [{v_u}]")
    ax.set_ylabel(f"steady-state friction |F| [{f_u}]")
    ax.set_title(
        f"Stribeck curve: Fc={p['Fc']:.4g}, Fs={p['Fs']:.4g}, vs={p['vs']:.3g}, "
        f"delta={p['delta']:.3g}, sigma2={p['sigma2']:.3g}",
        fontsize=9,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "stribeck.png", dpi=110)
    plt.close(fig)
    # pre-sliding
    pre = ident.fits["presliding"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    if pre.extra.get("resolved"):
        t = pre.extra["t"]
        a1.plot(t, pre.extra["x"], ".", ms=2, label="measured")
        a1.plot(t, pre.extra["x_fit"], "-", lw=1, label=f"fit: sigma0={p['sigma0']:.4g}, sigma1={p['sigma1']:.4g}")
        a2.step(t[:-1], pre.extra["u"], where="post")
    else:
        a1.text(0.5, 0.5, "displacement below the encoder resolution", ha="center", transform=a1.transAxes)
    a1.set_ylabel(f"x - x0 [{x_u}]")
    if pre.extra.get("resolved"):
        a1.legend(fontsize=8)
    a2.set_ylabel(f"u [{f_u}]")
    a2.set_xlabel("t [s]")
    a1.set_title("pre-sliding response", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "presliding.png", dpi=110)
    plt.close(fig)
    # break-away
    fig, ax = plt.subplots(figsize=(7, 4.5))
    rates = np.array([b["rate"] for b in ident.breakaway])
    meas = np.array([b["measured"] for b in ident.breakaway])
    pred = np.array([b["predicted"] for b in ident.breakaway])
    ax.plot(np.abs(rates), np.abs(meas), "o", mfc="none", label="measured")
    ax.plot(np.abs(rates), np.abs(pred), "x", label="fitted LuGre model")
    ax.set_xscale("log")
    ax.set_xlabel(f"torque rate [{f_u}/s]")
    ax.set_ylabel(f"break-away force [{f_u}]")
    ax.set_title("break-away force vs rate", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "breakaway.png", dpi=110)
    plt.close(fig)
