"""The headroom table and figure from probe cells (``summary.json`` + ``records.csv`` per cell).

Cells are grouped by their env configuration (every :class:`~prism_rl.sim.SimConfig` field; the
label names the fields that differ between groups). Within a group every crowd model must have
played the same scenarios (same ``eval_seed``, episode indices and scenario seeds): the table then
gives each model's metrics with a 95 % episode-bootstrap interval, and the paired differences
``true - nominal``, ``estimated - nominal`` and ``nominal - constant_velocity`` on the same episodes
(one bootstrap draw of episode indices applied to both models, :func:`prism_rl.eval.stats.paired_interval`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prism_rl.headroom.planner import CROWD_MODELS

__all__ = ["HEADROOM_METRICS", "DIFFERENCES", "load_cells", "group_cells", "headroom_rows", "write_report"]

#: columns of the headroom table (definitions: :func:`prism_rl.eval.episodes.metric_terms`)
HEADROOM_METRICS = ("success", "collision_human", "collision_obstacle", "timeout", "nav_time",
                    "min_human_distance", "intrusion_ratio")
#: paired differences reported per group: (A, B) for A - B
DIFFERENCES = (("true", "nominal"), ("estimated", "nominal"), ("nominal", "constant_velocity"))


def load_cells(dirs: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Every cell under ``dirs``: ``{"dir", "summary", "records"}`` (``records`` typed, in episode order)."""
    from prism_rl.eval.episodes import read_records_csv

    cells = []
    for root in dirs:
        root = Path(root)
        if not root.exists():
            raise FileNotFoundError(f"headroom report: {root} does not exist")
        for summary_path in sorted(root.rglob("summary.json")):
            records_path = summary_path.parent / "records.csv"
            summary = json.loads(summary_path.read_text())
            if "crowd_model" not in summary or not records_path.exists():
                continue
            records = sorted(read_records_csv(records_path), key=lambda r: r["episode"])
            cells.append({"dir": summary_path.parent, "summary": summary, "records": records})
    if not cells:
        raise ValueError(f"headroom report: no cell (summary.json with crowd_model + records.csv) under {list(dirs)}")
    return cells


def _env_key(summary: dict) -> str:
    sim = dict(summary["sim_config"])
    return json.dumps(sim, sort_keys=True, default=str)


def group_cells(cells: Sequence[dict]) -> list[dict[str, Any]]:
    """Cells grouped by env configuration: ``[{"label", "sim", "cells": {model: cell}}]``, sorted by label.

    Raises:
        ValueError: two cells of one model in one group, or models of a group that did not play
            the same episodes.
    """
    groups: dict[str, dict] = {}
    for cell in cells:
        key = _env_key(cell["summary"])
        g = groups.setdefault(key, {"sim": cell["summary"]["sim_config"], "cells": {}})
        model = cell["summary"]["crowd_model"]
        if model in g["cells"]:
            raise ValueError(f"headroom report: two cells of crowd_model={model} with one env config: "
                             f"{g['cells'][model]['dir']} and {cell['dir']}")
        g["cells"][model] = cell
    sims = [g["sim"] for g in groups.values()]
    varying = sorted(k for k in sims[0] if len({json.dumps(s.get(k), default=str) for s in sims}) > 1)
    if "setting" in varying:  # a setting's own counts go by its name
        varying = [k for k in varying if k not in ("num_humans", "num_boxes")]
    shown = [k for k in ("setting", "robot_visible_fraction", "goal_distance") if k not in varying] if len(sims) == 1 else []
    out = []
    for g in groups.values():
        names = varying or shown or ["setting"]
        g["label"] = ", ".join(f"{_short(k)}={_fmt(g['sim'][k])}" for k in names)
        _check_paired(g)
        out.append(g)
    return sorted(out, key=lambda g: g["label"])


def _short(name: str) -> str:
    return {"robot_visible_fraction": "visible", "goal_distance": "goal_m"}.get(name, name)


def _fmt(v) -> str:
    if isinstance(v, (list, tuple)):
        return "-".join(_fmt(x) for x in v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _check_paired(group: dict) -> None:
    ref = None
    for model, cell in group["cells"].items():
        sig = [(r["episode"], r["scenario_seed"]) for r in cell["records"]]
        if ref is None:
            ref = (model, sig)
        elif sig != ref[1]:
            raise ValueError(f"headroom report: crowd_model={model} ({cell['dir']}) and {ref[0]} did not play the "
                             "same episodes (episode / scenario_seed differ): use one eval_seed and episode count")


def _ci(records, metric: str, n_boot: int):
    from prism_rl.eval.episodes import metric_terms
    from prism_rl.eval.stats import interval

    return interval([[metric_terms(records, metric)]], n_boot=n_boot, seed=0)


def _paired(a, b, metric: str, n_boot: int):
    from prism_rl.eval.episodes import metric_terms
    from prism_rl.eval.stats import paired_interval

    xa, wa = metric_terms(a, metric)
    xb, wb = metric_terms(b, metric)
    if metric in ("nav_time", "min_human_distance"):  # compare on episodes where both are defined
        both = (wa > 0) & (wb > 0)
        xa, wa, xb, wb = xa * both, wa * both, xb * both, wb * both
    return paired_interval([(xa, wa)], [(xb, wb)], n_boot=n_boot, seed=0)


def headroom_rows(groups: Sequence[dict], n_boot: int = 4000) -> list[dict[str, Any]]:
    """One row per (group, model) and per (group, difference): estimates and 95 % bounds of every metric."""
    rows = []
    for g in groups:
        cells = g["cells"]
        for model in CROWD_MODELS:
            if model in cells:
                recs = cells[model]["records"]
                row = {"group": g["label"], "row": model, "episodes": len(recs),
                       "seconds": cells[model]["summary"].get("seconds"),
                       "estimated_mu_mae": cells[model]["summary"].get("estimated_mu_mae")}
                for metric in HEADROOM_METRICS:
                    ci = _ci(recs, metric, n_boot)
                    row[metric], row[metric + "_low"], row[metric + "_high"] = ci.estimate, ci.low, ci.high
                rows.append(row)
        for a, b in DIFFERENCES:
            if a in cells and b in cells:
                row = {"group": g["label"], "row": f"{a} - {b}", "episodes": len(cells[a]["records"])}
                for metric in HEADROOM_METRICS:
                    ci = _paired(cells[a]["records"], cells[b]["records"], metric, n_boot)
                    row[metric], row[metric + "_low"], row[metric + "_high"] = ci.estimate, ci.low, ci.high
                rows.append(row)
    return rows


def _cell(row: dict, metric: str, signed: bool) -> str:
    v, lo, hi = row.get(metric), row.get(metric + "_low"), row.get(metric + "_high")
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    fmt = "{:+.3f}" if signed else "{:.3f}"
    if lo is None or (isinstance(lo, float) and math.isnan(lo)):
        return fmt.format(v)
    return f"{fmt.format(v)} [{fmt.format(lo)}, {fmt.format(hi)}]"


def markdown(rows: Sequence[dict]) -> str:
    head = "| group | row | episodes | " + " | ".join(HEADROOM_METRICS) + " |\n"
    head += "|---|---|---|" + "---|" * len(HEADROOM_METRICS) + "\n"
    lines = []
    for r in rows:
        signed = " - " in r["row"]
        lines.append(f"| {r['group']} | {r['row']} | {r['episodes']} | "
                     + " | ".join(_cell(r, m, signed) for m in HEADROOM_METRICS) + " |")
    return head + "\n".join(lines) + "\n"


def write_report(dirs: Iterable[str | Path], out: str | Path, n_boot: int = 4000) -> dict[str, Path]:
    """``headroom.md``, ``headroom.csv`` and ``headroom.png`` in ``out``; returns their paths."""
    import csv
    import io

    from prism_rl.io import atomic_write_text

    groups = group_cells(load_cells(list(dirs)))
    rows = headroom_rows(groups, n_boot)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"markdown": atomic_write_text(out / "headroom.md", markdown(rows))}
    fields = ["group", "row", "episodes", "seconds", "estimated_mu_mae"] + [
        m + s for m in HEADROOM_METRICS for s in ("", "_low", "_high")]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in fields})
    paths["csv"] = atomic_write_text(out / "headroom.csv", buf.getvalue())
    paths["figure"] = _figure(rows, groups, out / "headroom.png")
    return paths


def _figure(rows: Sequence[dict], groups: Sequence[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [g["label"] for g in groups]
    metrics = ("success", "collision_human", "timeout")
    fig, axes = plt.subplots(1, len(metrics) + 1, figsize=(5 * (len(metrics) + 1), 0.6 * len(labels) + 2.4),
                             sharey=True)
    colours = {"true": "tab:red", "nominal": "tab:blue", "constant_velocity": "tab:gray", "estimated": "tab:green"}
    y = np.arange(len(labels))
    width = 0.8 / len(CROWD_MODELS)
    for ax, metric in zip(axes, metrics):
        for k, model in enumerate(CROWD_MODELS):
            sel = {r["group"]: r for r in rows if r["row"] == model}
            vals = np.array([sel[l][metric] if l in sel else np.nan for l in labels])
            lo = np.array([sel[l][metric + "_low"] if l in sel else np.nan for l in labels])
            hi = np.array([sel[l][metric + "_high"] if l in sel else np.nan for l in labels])
            ax.barh(y + (k - 1.5) * width, vals, width, xerr=np.stack([vals - lo, hi - vals]), label=model,
                    color=colours[model], capsize=2)
        ax.set_title(metric)
        ax.set_xlim(0, 1)
    ax = axes[-1]
    for k, (a, b) in enumerate(DIFFERENCES[:2]):
        name = f"{a} - {b}"
        sel = {r["group"]: r for r in rows if r["row"] == name}
        vals = np.array([sel[l]["success"] if l in sel else np.nan for l in labels])
        lo = np.array([sel[l]["success_low"] if l in sel else np.nan for l in labels])
        hi = np.array([sel[l]["success_high"] if l in sel else np.nan for l in labels])
        ax.barh(y + (k - 0.5) * 0.4, vals, 0.4, xerr=np.stack([vals - lo, hi - vals]), capsize=2, label=name,
                color=colours[a])
    ax.axvline(0, color="k", lw=0.8)
    ax.set_title("paired success difference")
    axes[0].set_yticks(y, labels)
    axes[0].legend(fontsize=8, loc="lower right")
    ax.legend(fontsize=8)
    fig.suptitle("Headroom: MPC planner, same episodes per row group (95 % bootstrap intervals)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
