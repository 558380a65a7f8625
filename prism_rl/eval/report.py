"""``prism-report <sweep dir>``: Table 2 with confidence intervals, paired differences, learning curves.

::

    prism-report outputs/eval/table2 [--out DIR] [--runs DIR ...] [--ci-method t] [--bootstrap 4000]

Input: a directory holding ``prism-eval`` job directories (found recursively by their
``records.csv``; each may have a ``summary.json`` beside it). Records are grouped by
``(setting, policy, seed)``: one group per evaluation job, ``policy`` being the method label
(``height``, ``prism``, ``oracle``, ``oracle_vis``, ``vis``, ``prism:<ablation>``, ``goal``, ``random``).

Output (default ``<sweep dir>/report``):

- ``table2.md``, ``table2.csv``, ``table2.tex``: per setting, one row per method (mean over its
  training seeds with a CI, :mod:`prism_rl.eval.stats`) and one per paired difference
  (:attr:`~prism_rl.eval.config.ReportConfig.differences`, e.g. PRISM - HEIGHT on the same episodes);
- ``per_seed.csv``: the plain metrics of every evaluation job (one training seed, one setting);
- ``learning_curves.png``: the training runs' logged rates (success and collision rate, read from
  each run's ``metrics.jsonl`` / ``eval.jsonl``, whatever its ``logger``) vs frames, mean over seeds
  with a band, per policy variant, from the training runs of the evaluated checkpoints (or the run
  directories passed with ``--runs``).
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import math
import re
import warnings
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prism_rl.eval.config import CIConfig, ReportConfig, check
from prism_rl.eval.episodes import TABLE2_METRICS, metric_terms, read_records_csv
from prism_rl.io import atomic_write_bytes, atomic_write_text
from prism_rl.eval.stats import Interval, interval

__all__ = ["METHOD_LABELS", "METRIC_LABELS", "EmptyJobWarning", "load_sweep", "check_record_rows", "table2_rows",
           "write_report",
           "learning_curves", "find_training_runs", "curve_source", "main"]

log = logging.getLogger(__name__)


class EmptyJobWarning(UserWarning):
    """An evaluation job whose ``records.csv`` holds no episode (left out of the report)."""

#: Display names of method labels, in table order.
METHOD_LABELS = {
    "height": "HEIGHT",
    "prism": "PRISM",
    "oracle": "Oracle mu (control)",
    "oracle_vis": "Oracle mu + who sees the robot (control)",
    "vis": "Who sees the robot (control)",
    "prism:alpha_removed": "PRISM, alpha removed",
    "prism:z_shuffled": "PRISM, z shuffled",
    "prism:z_zeroed": "PRISM, z zeroed",
    "goal": "Goal seeker (scripted)",
    "random": "Random",
}
#: Table 2 column headers (arrow: better direction).
METRIC_LABELS = {
    "success": "Success ↑", "collision": "Collision ↓", "collision_human": "w/ Humans ↓",
    "collision_obstacle": "w/ Obs ↓", "timeout": "Timeout ↓", "nav_time": "Nav Time (s) ↓",
    "path_length": "Path Len (m) ↓",
}
_LATEX_METRICS = {
    "success": r"Success$\uparrow$", "collision": r"Overall$\downarrow$", "collision_human": r"w/ Humans$\downarrow$",
    "collision_obstacle": r"w/ Obs$\downarrow$", "timeout": r"Timeout$\downarrow$",
    "nav_time": r"Nav Time (s)$\downarrow$", "path_length": r"Path Len (m)$\downarrow$",
}


def _settings_order() -> list[str]:
    from prism_rl.sim import SETTINGS

    return list(SETTINGS)


def _method_label(method: str) -> str:
    return METHOD_LABELS.get(method, method)


# ============================================================================== loading
def record_files(sweep_dir: Path) -> list[Path]:
    """Every job's ``records.csv`` under ``sweep_dir``, sorted, skipping report output folders."""
    return sorted(p for p in sweep_dir.rglob("records.csv") if "report" not in p.relative_to(sweep_dir).parts[:-1])


def load_sweep(sweep_dir: str | Path) -> tuple[dict[tuple[str, str, int], list[dict]], list[dict]]:
    """Records grouped by ``(setting, policy, seed)`` and the jobs' ``summary.json`` contents.

    A ``records.csv`` with a header and no rows (a job that recorded nothing) is left out with an
    :class:`EmptyJobWarning`. Every record is checked (:func:`check_record_rows`) before anything
    is computed or written.

    Raises:
        FileNotFoundError: no ``records.csv`` under ``sweep_dir``; a job without its ``summary.json``
            (written last by ``prism-eval``: an interrupted or partly copied job).
        ValueError: a malformed ``records.csv`` (the file, line and cell: see
            :func:`~prism_rl.eval.episodes.read_records_csv` and :func:`check_record_rows`) or
            ``summary.json``, two jobs holding the same ``(setting, policy, seed)``, or a file mixing groups.
    """
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"sweep directory {sweep_dir} does not exist")
    files = record_files(sweep_dir)
    if not files:
        raise FileNotFoundError(f"no records.csv under {sweep_dir}: run prism-eval with hydra.sweep.dir there first")
    groups: dict[tuple[str, str, int], list[dict]] = {}
    where: dict[tuple[str, str, int], Path] = {}
    summaries = []
    for path in files:
        records = read_records_csv(path)
        check_record_rows(path, records)
        if not records:
            warnings.warn(f"{path}: no episode records (header only); this job is left out of the report",
                          EmptyJobWarning, stacklevel=2)
            continue
        keys_ = {(r["setting"], r["policy"], int(r["seed"] if r["seed"] is not None else -1)) for r in records}
        check(len(keys_) == 1, f"{path} mixes (setting, policy, seed) groups {sorted(keys_)}")
        key = keys_.pop()
        check(key not in groups, f"(setting, policy, seed) = {key} is in both {where.get(key)} and {path}")
        groups[key] = sorted(records, key=lambda r: r["episode"])
        where[key] = path
        summary_path = path.with_name("summary.json")
        if not summary_path.is_file():
            raise FileNotFoundError(f"{path.parent}: records.csv without summary.json (prism-eval writes it last: the "
                                    "job was interrupted or partly copied); re-run that job, or move it out of the sweep")
        if summary_path.is_file():
            try:
                summary = json.loads(summary_path.read_text())
            except ValueError as err:
                raise ValueError(f"{summary_path}: not valid JSON ({err})") from None
            check(isinstance(summary, dict), f"{summary_path}: expected a JSON object, got {type(summary).__name__}")
            summary["_dir"] = str(path.parent)
            summaries.append(summary)
    check(bool(groups), f"{sweep_dir}: every records.csv under it is empty (header only): nothing to report")
    return groups, summaries


#: record cells that are durations or lengths (>= 0; ``min_human_distance`` is a gap between surfaces,
#: negative in a collision), and fractions (in [0, 1])
_NONNEGATIVE = ("nav_time", "path_length")
_FRACTIONS = ("intrusion_ratio",)


def check_record_rows(path: Path, records: Sequence[Mapping[str, Any]]) -> None:
    """Refuse what :func:`~prism_rl.eval.episodes.read_records_csv` reads but Table 2 cannot use,
    naming ``path``, the line and the cell: not exactly one outcome flag, a negative time or path
    length, a fraction outside [0, 1], an episode number twice.

    Raises:
        ValueError: ``<path>, line <n>: <cell>=<value> ...`` for the first bad record.
    """
    outcomes = ("success", "collision_human", "collision_obstacle", "timeout")
    seen: dict[int, int] = {}
    for k, rec in enumerate(records):
        where = f"{path}, line {k + 2}"  # line 1 is the header; the writer never breaks a cell across lines
        flags = {name: rec.get(name) for name in outcomes}
        if sum(int(v or 0) for v in flags.values()) != 1:
            shown = ", ".join(f"{n}={v}" for n, v in flags.items())
            raise ValueError(f"{where}: {shown}: exactly one of {', '.join(outcomes)} must be 1")
        for name in _NONNEGATIVE:
            value = rec.get(name)
            if isinstance(value, float) and value < 0:
                raise ValueError(f"{where}: {name}={value!r} must be >= 0")
        for name in _FRACTIONS:
            value = rec.get(name)
            if isinstance(value, float) and not (0.0 <= value <= 1.0) and value == value:
                raise ValueError(f"{where}: {name}={value!r} must be in [0, 1]")
        episode = rec.get("episode")
        if episode in seen:
            raise ValueError(f"{where}: episode={episode} is also at line {seen[episode]} (a duplicated episode)")
        seen[episode] = k + 2


# ================================================================================ table
def _seed_groups(groups, setting: str, method: str) -> dict[int, list[dict]]:
    return {seed: recs for (s, m, seed), recs in groups.items() if s == setting and m == method}


def _paired(setting: str, a: str, b: str, ra: Sequence[Mapping], rb: Sequence[Mapping], seed: int) -> None:
    ea = [(r["episode"], r["scenario_seed"]) for r in ra]
    eb = [(r["episode"], r["scenario_seed"]) for r in rb]
    if ea != eb:
        raise ValueError(
            f"{setting}: {a} and {b} (seed {seed}) were not evaluated on the same episodes "
            f"({len(ea)} vs {len(eb)} episodes, first difference at "
            f"{next((x, y) for x, y in zip(ea + [None], eb + [None]) if x != y)}); use the same eval_seed and episodes")


def table2_rows(groups, config: ReportConfig | None = None) -> list[dict[str, Any]]:
    """One dict per table row: ``setting``, ``kind`` (``method`` | ``difference``), ``method``
    (label or ``a - b``), ``label``, ``seeds``, ``episodes`` (per seed), and per metric an :class:`Interval`."""
    cfg = config or ReportConfig()
    ci = cfg.ci
    kwargs = {"level": ci.level, "method": ci.method, "n_boot": ci.bootstrap}
    known = _settings_order()
    settings = sorted({k[0] for k in groups}, key=lambda s: (known.index(s) if s in known else len(known), s))
    method_order = list(METHOD_LABELS)
    rows = []
    for si, setting in enumerate(settings):
        methods = sorted({k[1] for k in groups if k[0] == setting},
                         key=lambda m: (method_order.index(m) if m in method_order else len(method_order), m))
        for mi, method in enumerate(methods):
            seeds = _seed_groups(groups, setting, method)
            row = {"setting": setting, "kind": "method", "method": method, "label": _method_label(method),
                   "seeds": len(seeds), "episodes": _episodes(seeds.values())}
            for k, metric in enumerate(TABLE2_METRICS):
                terms = [[metric_terms(seeds[s], metric)] for s in sorted(seeds)]
                row[metric] = interval(terms, seed=ci.seed + 7919 * (si * 64 + mi) + k, **kwargs)
            rows.append(row)
        for di, (a, b) in enumerate(cfg.differences):
            sa, sb = _seed_groups(groups, setting, a), _seed_groups(groups, setting, b)
            common = sorted(set(sa) & set(sb))
            if not common:
                continue
            for s in common:
                _paired(setting, a, b, sa[s], sb[s], s)
            row = {"setting": setting, "kind": "difference", "method": f"{a} - {b}",
                   "label": f"Δ {_method_label(a)} − {_method_label(b)}", "seeds": len(common),
                   "episodes": _episodes(sa[s] for s in common)}
            for k, metric in enumerate(TABLE2_METRICS):
                terms = [[metric_terms(sa[s], metric), metric_terms(sb[s], metric)] for s in common]
                row[metric] = interval(terms, seed=ci.seed + 104729 * (si * 64 + di + 1) + k, **kwargs)
            rows.append(row)
    return rows


def _episodes(record_lists: Iterable[Sequence]) -> int:
    counts = {len(r) for r in record_lists}
    return counts.pop() if len(counts) == 1 else -1


def _fmt(v: float, decimals: int, signed: bool = False) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:+.{decimals}f}" if signed else f"{v:.{decimals}f}"


def _cell(iv: Interval, decimals: int, signed: bool) -> str:
    if not math.isfinite(iv.estimate):
        return "–"
    return f"{_fmt(iv.estimate, decimals, signed)} [{_fmt(iv.low, decimals, signed)}, {_fmt(iv.high, decimals, signed)}]"


def job_regime(summary: Mapping) -> str:
    """The regime a ``prism-eval`` job ran in (``summary.json``; jobs from before regimes: ``default``)."""
    return str(summary.get("regime") or (summary.get("config") or {}).get("env", {}).get("regime") or "default")


def one_regime(regimes: Sequence[str], expected: str | None, *, mixed: str, ran: str) -> str:
    """The single regime in ``regimes`` (none: ``default``); ``ValueError`` when there are several
    (``mixed.format(found=...)``) or it is not ``expected`` (``--regime <expected>: `` + ``ran.format(regime=...)``)."""
    found = sorted(set(regimes)) or ["default"]
    if len(found) > 1:
        raise ValueError(mixed.format(found=found))
    if expected is not None and found[0] != expected:
        raise ValueError(f"--regime {expected}: " + ran.format(regime=found[0]))
    return found[0]


def sweep_regime(summaries: Sequence[Mapping], expected: str | None = None) -> str:
    """The one regime of a sweep's jobs; ``ValueError`` when they mix regimes or differ from ``expected``."""
    return one_regime([job_regime(s) for s in summaries], expected,
                      mixed="the sweep mixes regimes {found}: one Table 2 per regime (evaluate each into its own sweep)",
                      ran="the sweep's jobs ran in regime {regime!r}")


def _caption(rows, summaries, cfg: ReportConfig, regime: str = "default") -> str:
    ci = cfg.ci
    how = ("two-stage bootstrap (training seeds, then episodes within each seed)" if ci.method == "hierarchical"
           else "Student-t across training seeds, on the logit scale for rates so they stay inside [0, 1], "
                "plain for differences and means over successes; a rate of one seed: Wilson's score interval, "
                "another metric of one seed: episode bootstrap")
    eval_seeds = sorted({s.get("eval_seed") for s in summaries if s.get("eval_seed") is not None})
    frames = defaultdict(set)
    for s in summaries:
        info = s.get("policy_info") or {}
        if info.get("frames"):
            frames[s.get("policy", "?").split(":")[0]].add(int(info["frames"]))
    budget = "; ".join(f"{m}: {', '.join(f'{f:,}' for f in sorted(v))} frames" for m, v in sorted(frames.items()))
    return (f"Regime: {regime} (prism_rl.sim.REGIMES). Mean over training seeds with {ci.level:.0%} CI ({how}, {ci.bootstrap} replicates, seed {ci.seed}). "
            f"Δ rows: paired differences on the same episodes. Nav time and path length: successful episodes only. "
            f"Evaluation scenario seed(s): {', '.join(map(str, eval_seeds)) or 'n/a'}. "
            f"Training budget: {budget or 'n/a (no checkpoint runs)'}.")


def _markdown(rows, caption: str, cfg: ReportConfig) -> str:
    header = ["Environment", "Method", *[METRIC_LABELS[m] for m in TABLE2_METRICS], "Seeds × episodes"]
    lines = [f"**Table 2.** {caption}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    last = None
    for r in rows:
        signed = r["kind"] == "difference"
        env = r["setting"] if r["setting"] != last else ""
        last = r["setting"]
        cells = [env, r["label"], *[_cell(r[m], cfg.decimals, signed) for m in TABLE2_METRICS],
                 f"{r['seeds']} × {r['episodes']}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _csv(rows) -> str:
    import csv

    buf = io.StringIO()
    fields = ["setting", "kind", "method", "label", "seeds", "episodes", "ci_method"]
    for m in TABLE2_METRICS:
        fields += [m, f"{m}_low", f"{m}_high"]
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        out = {k: r[k] for k in ("setting", "kind", "method", "label", "seeds", "episodes")}
        out["ci_method"] = r[TABLE2_METRICS[0]].method
        for m in TABLE2_METRICS:
            iv = r[m]
            out.update({m: iv.estimate, f"{m}_low": iv.low, f"{m}_high": iv.high})
        w.writerow(out)
    return buf.getvalue()


def _per_seed_csv(groups) -> str:
    """One row per evaluation job: ``setting, method, seed, episodes`` and the plain metrics."""
    import csv

    from prism_rl.eval.episodes import METRICS, summarize

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["setting", "method", "seed", "episodes", *METRICS], lineterminator="\n",
                       extrasaction="ignore")
    w.writeheader()
    known = _settings_order()
    for (setting, method, seed) in sorted(groups, key=lambda k: (known.index(k[0]) if k[0] in known else 99, k)):
        summary = summarize(groups[setting, method, seed])
        w.writerow({"setting": setting, "method": method, "seed": seed, **summary,
                    "episodes": int(summary["episodes"])})
    return buf.getvalue()


def _latex_escape(text: str) -> str:
    special = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
               "{": r"\{", "}": r"\}"}
    out = re.sub(r"[\\&%$#_{}]", lambda m: special[m.group(0)], text)
    out = out.replace("Δ", r"$\Delta$").replace("−", "$-$").replace("×", r"$\times$")
    out = re.sub(r"\balpha\b", lambda _: r"$\alpha$", out)
    return re.sub(r"\bmu\b", lambda _: r"$\mu$", out)


def _latex(rows, caption: str, cfg: ReportConfig) -> str:
    d = cfg.decimals
    cols = "l l " + "c " * len(TABLE2_METRICS) + "c"
    head = " & ".join(["Environment", "Method", *[_LATEX_METRICS[m] for m in TABLE2_METRICS], "Seeds"])
    lines = [r"% generated by prism-report; needs \usepackage{booktabs}", r"\begin{table}[t]", r"\centering",
             r"\caption{" + _latex_escape(caption) + "}", r"\label{tab:results_ci}", r"\resizebox{\textwidth}{!}{%",
             r"\begin{tabular}{" + cols.strip() + "}", r"\toprule", head + r" \\", r"\midrule"]
    last = None
    for r in rows:
        if last is not None and r["setting"] != last:
            lines.append(r"\midrule")
        env = _latex_escape(r["setting"]) if r["setting"] != last else ""
        last = r["setting"]
        signed = r["kind"] == "difference"
        cells = []
        for m in TABLE2_METRICS:
            iv = r[m]
            if not math.isfinite(iv.estimate):
                cells.append("--")
            else:
                cells.append(f"{_fmt(iv.estimate, d, signed)}\\,{{\\scriptsize[{_fmt(iv.low, d, signed)}, "
                             f"{_fmt(iv.high, d, signed)}]}}")
        lines.append(" & ".join([env, _latex_escape(r["label"]), *cells, f"{r['seeds']}$\\times${r['episodes']}"])
                     + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}}", r"\end{table}", ""]
    return "\n".join(lines)


# ======================================================================= learning curves
def find_training_runs(summaries: Sequence[Mapping], extra: Sequence[str | Path] = ()) -> list[Path]:
    """Training run directories: those of the evaluated checkpoints (``<run>/checkpoints/*.pt``) and
    ``extra`` (run directories, or parents searched for ``config.json`` + ``metrics.jsonl``)."""
    runs: list[Path] = []
    for s in summaries:
        ckpt = (s.get("policy_info") or {}).get("checkpoint")
        if ckpt:
            run = Path(ckpt).resolve().parent.parent
            if (run / "metrics.jsonl").is_file():
                runs.append(run)
    for e in extra:
        e = Path(e)
        if (e / "metrics.jsonl").is_file():
            runs.append(e.resolve())
        else:
            runs += [p.parent.resolve() for p in sorted(e.rglob("metrics.jsonl"))
                     if p.is_file() and (p.parent / "config.json").is_file()]
    unique = []
    for r in runs:
        if r not in unique:
            unique.append(r)
    return unique


def _run_meta(run: Path) -> tuple[str, int]:
    cfg_path = run / "config.json"
    if cfg_path.is_file():
        cfg = json.loads(cfg_path.read_text())
        variant = (cfg.get("policy") or {}).get("variant", run.name)
        return str(variant), int(cfg.get("seed", -1))
    return run.name, -1


def curve_source(tag: str) -> tuple[str, str]:
    """Where a curve tag is read: ``train/<key>`` is ``<key>`` of ``metrics.jsonl`` (one row per
    update), ``eval/<key>`` (or ``eval/<setting>/<key>``) is ``<key>`` of ``eval.jsonl`` (the periodic
    held-out evaluations); the names are those the trainer logs.

    Examples:
        >>> curve_source("train/episode/success_rate"), curve_source("eval/success_rate")
        (('metrics.jsonl', 'episode/success_rate'), ('eval.jsonl', 'success_rate'))
    """
    head, _, rest = tag.partition("/")
    if head == "train" and rest:
        return "metrics.jsonl", rest
    if head == "eval" and rest:
        return "eval.jsonl", rest.rsplit("/", 1)[-1]
    raise ValueError(f"curve tag {tag!r} unknown; allowed: train/<metrics.jsonl key>, eval/<eval.jsonl key>")


def _scalars(run: Path, tags: Sequence[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The ``(frames, values)`` of each tag in the run's ``metrics.jsonl`` / ``eval.jsonl`` (a torn
    last line is dropped with a warning)."""
    from prism_rl.io import read_jsonl

    out: dict[str, list[tuple[int, float]]] = defaultdict(list)
    rows: dict[str, list] = {}
    for tag in tags:
        name, key = curve_source(tag)
        if name not in rows:
            path = run / name
            rows[name] = [r for r in read_jsonl(path) if isinstance(r, dict)] if path.is_file() else []
        for r in rows[name]:
            value = r.get(key)
            if isinstance(value, (int, float)) and not isinstance(value, bool) and "frames" in r and math.isfinite(value):
                out[tag].append((int(r["frames"]), float(value)))
    result = {}
    for tag, pts in out.items():
        pts.sort()
        steps = np.asarray([p[0] for p in pts], dtype=np.float64)
        values = np.asarray([p[1] for p in pts], dtype=np.float64)
        keep = np.r_[np.diff(steps) > 0, True] if steps.size else np.zeros(0, bool)  # last value per step
        result[tag] = (steps[keep], values[keep])
    return result


def learning_curves(runs: Sequence[Path], path: str | Path, config: ReportConfig | None = None) -> dict[str, Any]:
    """Draw ``config.curve_tags`` vs frames (one panel per tag, one line + band per variant) to a PNG.

    Each variant's seeds are interpolated onto a common grid up to the shortest seed's last frame;
    the line is their mean, the band min-max (or +-1 sd). Returns what was drawn per tag and variant
    (``seeds``, ``frames`` of the grid end); raises ``ValueError`` when no run holds any tag.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    cfg = config or ReportConfig()
    data: dict[str, dict[str, list[tuple[np.ndarray, np.ndarray]]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        variant, _ = _run_meta(Path(run))
        for tag, (steps, values) in _scalars(Path(run), cfg.curve_tags).items():
            if steps.size:
                data[tag][variant].append((steps, values))
    if not data:
        raise ValueError(f"none of the runs {[str(r) for r in runs]} logged {cfg.curve_tags} "
                         "(metrics.jsonl / eval.jsonl)")
    tags = [t for t in cfg.curve_tags if t in data]
    fig = Figure(figsize=(cfg.figure_width * len(tags), cfg.figure_height), dpi=cfg.dpi)
    FigureCanvasAgg(fig)
    drawn: dict[str, Any] = {}
    order = list(METHOD_LABELS)
    for k, tag in enumerate(tags):
        ax = fig.add_subplot(1, len(tags), k + 1)
        drawn[tag] = {}
        for variant in sorted(data[tag], key=lambda v: (order.index(v) if v in order else len(order), v)):
            series = data[tag][variant]
            end = min(s[0][-1] for s in series)
            start = max(s[0][0] for s in series)
            grid = np.linspace(start, end, cfg.curve_points) if end > start else np.asarray([end])
            ys = np.stack([np.interp(grid, s, v) for s, v in series])
            mean = ys.mean(0)
            if cfg.curve_band == "minmax":
                lo, hi = ys.min(0), ys.max(0)
            else:
                sd = ys.std(0, ddof=1) if len(series) > 1 else np.zeros_like(mean)
                lo, hi = mean - sd, mean + sd
            (line,) = ax.plot(grid, mean, label=f"{_method_label(variant)} ({len(series)} seed{'' if len(series) == 1 else 's'})")
            ax.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
            drawn[tag][variant] = {"seeds": len(series), "frames": float(end), "final_mean": float(mean[-1])}
        ax.set_xlabel("frames")
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1e6:g}M" if x >= 1e6 else f"{x / 1e3:g}k")
        ax.set_ylabel(tag.split("/")[-1].replace("_", " "))
        ax.set_title(tag, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    band = "min-max over seeds" if cfg.curve_band == "minmax" else "mean ± 1 sd over seeds"
    fig.suptitle(f"Learning curves: mean, band = {band}", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    return drawn


# ================================================================================ report
def write_report(sweep_dir: str | Path, out_dir: str | Path | None = None, *, config: ReportConfig | None = None,
                 run_dirs: Sequence[str | Path] = (), curves: bool = True, regime: str | None = None) -> dict[str, Path]:
    """Write Table 2 (``table2.md``, ``table2.csv``, ``table2.tex``), ``per_seed.csv`` and, when training runs
    (their ``metrics.jsonl``) are found, ``learning_curves.png``. Returns the written paths by name.

    The caption names the sweep's regime; ``regime`` (``--regime``) requires the jobs to have run in it."""
    cfg = config or ReportConfig()
    sweep_dir = Path(sweep_dir)
    out = Path(out_dir) if out_dir is not None else sweep_dir / "report"
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out}: a file, not a folder (the report writes table2.md, table2.csv, "
                              "table2.tex, per_seed.csv and learning_curves.png into it); pass a folder")
    groups, summaries = load_sweep(sweep_dir)
    found = sweep_regime(summaries, regime)
    rows = table2_rows(groups, cfg)
    caption = _caption(rows, summaries, cfg, found)
    # every file's content first (each step may refuse the records), then the writes
    contents = {
        "markdown": ("table2.md", _markdown(rows, caption, cfg)),
        "csv": ("table2.csv", _csv(rows)),
        "latex": ("table2.tex", _latex(rows, caption, cfg)),
        "per_seed": ("per_seed.csv", _per_seed_csv(groups)),
    }
    written = {name: atomic_write_text(out / file, text) for name, (file, text) in contents.items()}
    if curves:
        runs = find_training_runs(summaries, run_dirs)
        if not runs:
            log.warning("[prism-report] learning curves skipped: no training run (config.json + metrics.jsonl) "
                        "found (pass --runs <run dirs>)")
        else:
            try:
                learning_curves(runs, out / "learning_curves.png", cfg)
                written["curves"] = out / "learning_curves.png"
            except ValueError as err:  # runs too short to have logged an episode rate
                log.warning("[prism-report] learning curves skipped: %s", err)
    return written


# ================================================================================= prism-report
def main(argv: list[str] | None = None) -> None:
    """``prism-report <sweep dir>``: Table 2 (Markdown, CSV, LaTeX) and learning curves (PNG)."""
    from prism_rl.invocation import invoked_as

    defaults, ci = ReportConfig(), CIConfig()
    prog = invoked_as("report", "prism-report")
    parser = argparse.ArgumentParser(prog=prog, description=main.__doc__)
    parser.add_argument("sweep_dir", help="directory holding prism-eval job directories (records.csv files)")
    parser.add_argument("--out", default=None, help="output directory (default: <sweep_dir>/report)")
    parser.add_argument("--runs", nargs="*", default=[],
                        help="training run directories (or their parents) for the learning curves; "
                             "by default the runs of the evaluated checkpoints")
    parser.add_argument("--ci-method", default=ci.method, help="hierarchical | t")
    parser.add_argument("--level", type=float, default=ci.level)
    parser.add_argument("--bootstrap", type=int, default=ci.bootstrap)
    parser.add_argument("--seed", type=int, default=ci.seed, help="bootstrap generator seed")
    parser.add_argument("--decimals", type=int, default=defaults.decimals)
    parser.add_argument("--no-curves", action="store_true", help="skip the learning curves")
    parser.add_argument("--regime", default=None, help="require the jobs' regime (default | paper; default: "
                                                       "whatever the jobs ran in, named in the caption)")
    args = parser.parse_args(argv)
    try:
        config = ReportConfig(ci=CIConfig(level=args.level, method=args.ci_method, bootstrap=args.bootstrap,
                                          seed=args.seed), decimals=args.decimals)
        if args.regime is not None:
            from prism_rl.sim import REGIMES

            if args.regime not in REGIMES:
                raise ValueError(f"--regime {args.regime!r} is unknown; allowed: {', '.join(REGIMES)}")
        out = write_report(args.sweep_dir, args.out, config=config, run_dirs=args.runs, curves=not args.no_curves,
                           regime=args.regime)
    except (ValueError, FileNotFoundError, FileExistsError) as err:  # bad option, malformed records: nothing written
        parser.exit(2, f"{prog}: error: {err}\n")
    for name, path in out.items():  # the command's output: what it wrote (stdout)
        print(f"{name}: {path}")


if __name__ == "__main__":  # python -m prism_rl.eval.report <sweep dir> (= prism-report)
    main()
