"""``prism-encoder-report RUNS... [--out docs/table1]``: Table 1 and the t-SNE figure (paper phase 1).

Input: ``prism-train-encoder`` run directories, or sweep directories holding them (found by their
``metrics.json``; the figure reads each run's ``test_embeddings.pt``). Output (``--out``):
``table1.md``, ``table1.csv``, ``table1.tex`` (per row, mean ± sample std over seeds of the test
metrics, beside the paper's numbers) and ``tsne.png`` (also into TensorBoard): one panel per row, in
the paper's Fig. 3 order ((a) T4P, then the seven objective rows), on the same test points. See
``docs/table1/README.md``. Table 2's report is :mod:`prism_rl.eval.report`.

Two options let a table grow without rerunning what it already holds: ``--previous TABLE.csv``
keeps the rows of an earlier ``table1.csv`` that no run under RUNS has (their numbers as they were
written), and ``--figure-runs DIRS`` names the runs the panels come from (rows without a run there
fall back to RUNS).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import torch

from prism_rl.io import atomic_write_bytes
from prism_rl.train.checkpoint import load_tensors
from prism_rl.train.encoder_config import OBJECTIVE_ROWS

__all__ = ["PAPER_TABLE1", "REPORT_COLUMNS", "ROW_ORDER", "OBSERVED_SUFFIX", "collect_runs", "run_row", "aggregate",
           "read_table_csv", "table_markdown", "table_csv", "table_latex", "tsne_figure", "write_report", "main"]

#: rows in the paper's order: Fig. 3's (a) T4P baseline (``model=t4p``), then Table 1's seven rows
ROW_ORDER = ("t4p",) + OBJECTIVE_ROWS

#: The paper's Table 1 (stiffness MAE, manifold rank rho, reconstruction ADE in m), for comparison.
PAPER_TABLE1 = {
    "recon_only": (0.248, 0.019, 0.006),
    "reg_only": (0.214, 0.038, 0.738),
    "rnc_only": (0.247, 0.162, 0.858),
    "recon_reg": (0.207, 0.043, 0.011),
    "rnc_reg": (0.219, 0.189, 0.771),
    "recon_rnc": (0.247, 0.166, 0.028),
    "full": (0.203, 0.183, 0.027),
}
#: (metric key in metrics.json, column title, better direction)
REPORT_COLUMNS = (
    ("stiffness_mae", "Stiffness MAE (head)", "lower"),
    ("probe_mae", "Stiffness MAE (linear probe)", "lower"),
    ("manifold_rank", "Manifold rank rho", "higher"),
    ("recon_ade", "Recon. ADE (m)", "lower"),
)


def collect_runs(paths: list[str | Path]) -> list[dict[str, Any]]:
    """Every ``metrics.json`` under ``paths`` (run or sweep directories), with ``run_dir`` added."""
    runs = []
    for root in paths:
        root = Path(root)
        files = [root / "metrics.json"] if (root / "metrics.json").exists() else sorted(root.rglob("metrics.json"))
        for f in files:
            summary = json.loads(f.read_text())
            summary["run_dir"] = str(f.parent)
            runs.append(summary)
    if not runs:
        raise FileNotFoundError(f"no metrics.json under {', '.join(map(str, paths))}")
    return runs


def runs_regime(runs: list[dict[str, Any]], expected: str | None = None) -> str:
    """The one simulator regime the runs' datasets came from (``metrics.json`` ``regime``; runs from
    before regimes: ``default``); ``ValueError`` when they mix regimes or differ from ``expected``."""
    from prism_rl.eval.report import one_regime

    return one_regime([str(r.get("regime") or "default") for r in runs], expected,
                      mixed="the runs mix regimes {found}: one Table 1 per regime (report each regime's runs apart)",
                      ran="the runs were trained in regime {regime!r}")


#: suffix of a row whose dataset's histories held only the observed humans (``data.valid_key``)
OBSERVED_SUFFIX = ":observed"


def run_row(run: dict[str, Any]) -> tuple[str, str]:
    """``(row, label)`` of a run's ``metrics.json``: a run on histories built from
    ``("agents", "observed")`` (``valid_key``; runs without it held every present human) is a row of
    its own, ``<row>:observed`` labelled ``<label>, observed histories``, beside the row it varies."""
    row, label = run["row"], run.get("label", run["row"])
    if list(run.get("valid_key") or ["agents", "valid"])[-1] == "observed":
        return row + OBSERVED_SUFFIX, f"{label}, observed histories"
    return row, label


def _base_row(row: str) -> str:
    return row[: -len(OBSERVED_SUFFIX)] if row.endswith(OBSERVED_SUFFIX) else row


def aggregate(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per Table 1 row (:data:`ROW_ORDER`, then any other row names; :func:`run_row`): seeds and mean /
    sample std (``ddof=1``; 0 with one seed) of every :data:`REPORT_COLUMNS` metric on the test split."""
    by_row: dict[str, list[dict[str, Any]]] = {}
    labels: dict[str, str] = {}
    for r in runs:
        row, label = run_row(r)
        by_row.setdefault(row, []).append(r)
        labels.setdefault(row, label)
    table = []
    for row in by_row:
        rs = sorted(by_row[row], key=lambda r: r["seed"])
        entry: dict[str, Any] = {"row": row, "label": labels[row], "seeds": [r["seed"] for r in rs]}
        for key, _, _ in REPORT_COLUMNS:
            values = torch.tensor([r["test"][key] for r in rs if key in r["test"]], dtype=torch.float64)
            if values.numel() == 0:
                entry[key] = (math.nan, math.nan)
            else:
                std = float(values.std(unbiased=True)) if values.numel() > 1 else 0.0
                entry[key] = (float(values.mean()), std)
        trained = [r["seconds"]["total"] for r in rs if "retested_from" not in r]  # a re-test trained nothing
        entry["train_minutes"] = sum(trained) / len(trained) / 60.0 if trained else math.nan
        table.append(entry)
    return _ordered(table)


def _ordered(table: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rank = {row: i for i, row in enumerate(ROW_ORDER)}
    return sorted(table, key=lambda e: (rank.get(_base_row(e["row"]), len(rank)), e["row"]))


def read_table_csv(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``table1.csv`` written by :func:`table_csv`, as :func:`aggregate` entries."""
    entries = []
    with open(path, newline="") as f:
        for rec in csv.DictReader(f):
            missing = [c for c in ("row", "label", "seeds", "train_minutes") if c not in rec]
            if missing:
                raise ValueError(f"{path}: not a table1.csv (no column(s) {missing})")
            entry: dict[str, Any] = {"row": rec["row"], "label": rec["label"],
                                     "seeds": [int(s) for s in rec["seeds"].split(";") if s],
                                     "train_minutes": float(rec["train_minutes"]),
                                     "regime": rec.get("regime") or "default"}  # tables from before regimes
            for key, _, _ in REPORT_COLUMNS:
                entry[key] = (float(rec[f"{key}_mean"]), float(rec[f"{key}_std"]))
            entries.append(entry)
    return entries


def _fmt(mean_std: tuple[float, float], digits: int = 3) -> str:
    m, s = mean_std
    return "n/a" if math.isnan(m) else f"{m:.{digits}f} ± {s:.{digits}f}"


def table_markdown(table: list[dict[str, Any]], regime: str | None = None) -> str:
    """The Markdown table; headed by a line naming the data's ``regime`` when given."""
    head = "| Configuration | seeds | " + " | ".join(t for _, t, _ in REPORT_COLUMNS) + " | paper MAE / rho / ADE |"
    sep = "|---|---|" + "---|" * len(REPORT_COLUMNS) + "---|"
    lines = [head, sep]
    for e in table:
        paper = PAPER_TABLE1.get(e["row"])
        paper_s = " / ".join(f"{v:.3f}" for v in paper) if paper else "-"
        cells = " | ".join(_fmt(e[k]) for k, _, _ in REPORT_COLUMNS)
        lines.append(f"| {e['label']} | {len(e['seeds'])} | {cells} | {paper_s} |")
    if regime is not None:
        lines = [f"Regime: {regime} (prism_rl.sim.REGIMES; the phase-1 dataset's simulator). "
                 "Mean ± std over seeds, test split.", ""] + lines
    return "\n".join(lines) + "\n"


def table_csv(table: list[dict[str, Any]]) -> str:
    cols = ["row", "label", "seeds"] + [f"{k}_{s}" for k, _, _ in REPORT_COLUMNS for s in ("mean", "std")]
    cols += ["paper_mae", "paper_rho", "paper_ade", "train_minutes", "regime"]
    lines = [",".join(cols)]
    for e in table:
        vals = [e["row"], f'"{e["label"]}"', ";".join(map(str, e["seeds"]))]
        for k, _, _ in REPORT_COLUMNS:
            vals += [f"{e[k][0]:.6f}", f"{e[k][1]:.6f}"]
        vals += [f"{v:.3f}" for v in PAPER_TABLE1.get(e["row"], (math.nan,) * 3)]
        vals += [f"{e['train_minutes']:.2f}", str(e.get("regime", "default"))]
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"


def table_latex(table: list[dict[str, Any]]) -> str:
    cols = "l" + "c" * len(REPORT_COLUMNS)
    lines = [
        "\\begin{tabular}{" + cols + "}",
        "\\toprule",
        "Configuration & " + " & ".join(t.replace("rho", "$\\rho$") for _, t, _ in REPORT_COLUMNS) + " \\\\",
        "\\midrule",
    ]
    for e in table:
        cells = " & ".join(_fmt(e[k]).replace("±", "$\\pm$") for k, _, _ in REPORT_COLUMNS)
        lines.append(f"{e['label']} & {cells} \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


def tsne_figure(panels: list[tuple[str, torch.Tensor, torch.Tensor]], perplexity: float = 30.0, seed: int = 0):
    """One t-SNE panel per ``(title, z [N, D], mu [N])``, coloured by mu on one 0-1 scale
    (blue: aggressive, red: cautious). Needs scikit-learn and matplotlib. Returns the figure."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from sklearn.manifold import TSNE
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(f"the t-SNE figure needs matplotlib and scikit-learn ({err}); pip install matplotlib scikit-learn") from err
    cols = min(4, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    scatter = None
    for i, (ax, (title, z, mu)) in enumerate(zip(axes.flat, panels)):
        title = f"({chr(ord('a') + i)}) {title}"  # the paper's panel letters
        z = z.detach().double().numpy()
        perp = min(perplexity, max((z.shape[0] - 1) / 3.0, 1.0))
        xy = TSNE(n_components=2, perplexity=perp, init="pca", random_state=seed).fit_transform(z)
        scatter = ax.scatter(xy[:, 0], xy[:, 1], c=mu.numpy(), cmap="coolwarm", vmin=0.0, vmax=1.0, s=3, linewidths=0)
        ax.set_title(title, fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    if scatter is not None:
        fig.colorbar(scatter, ax=axes.ravel().tolist(), shrink=0.8, label="stiffness mu (0 aggressive, 1 cautious)")
    return fig


def _panels(table: list[dict[str, Any]], runs: list[dict[str, Any]], figure_runs: list[dict[str, Any]],
            tsne_seed: int, tsne_samples: int) -> list[tuple[str, torch.Tensor, torch.Tensor]]:
    """One ``(label, z, mu)`` per table row from its ``tsne_seed`` run (else its lowest seed),
    looked up in ``figure_runs`` first; every panel must show the same test points, so rows on
    observed histories (another dataset, other test targets) have no panel."""
    panels, first = [], None
    for e in table:
        if e["row"].endswith(OBSERVED_SUFFIX):
            continue
        rs = ([r for r in figure_runs if run_row(r)[0] == e["row"]]
              or [r for r in runs if run_row(r)[0] == e["row"]])
        if not rs:
            raise FileNotFoundError(f"no run of row {e['row']!r} for its t-SNE panel (pass its runs in --figure-runs)")
        run = next((r for r in rs if r["seed"] == tsne_seed), min(rs, key=lambda r: r["seed"]))
        emb = load_tensors(Path(run["run_dir"]) / "test_embeddings.pt")
        index = emb["index"][:tsne_samples]
        if first is None:
            first = (run["run_dir"], index)
        elif not torch.equal(index, first[1]):
            raise ValueError(f"t-SNE panels must show the same test points: {run['run_dir']} and {first[0]} "
                             "hold different test subsets (another dataset or eval.rank_subset / subset_seed)")
        panels.append((e["label"], emb["z"][:tsne_samples], emb["mu"][:tsne_samples]))
    return panels


def write_report(
    run_paths: list[str | Path], out_dir: str | Path, tsne_seed: int = 0, perplexity: float = 30.0,
    tsne_samples: int = 2000, tensorboard_dir: str | Path | None = None, figure: bool = True,
    previous: str | Path | None = None, figure_paths: list[str | Path] | None = None, regime: str | None = None,
) -> dict[str, Path]:
    """Table 1 (Markdown, CSV, LaTeX; mean ± std over seeds) and the t-SNE figure (PNG, and into
    TensorBoard at ``tensorboard_dir``) from the runs under ``run_paths``; rows of the ``previous``
    ``table1.csv`` that no run has are kept as they are; the panels come from the runs under
    ``figure_paths`` where those hold the row. The Markdown names the runs' regime; ``regime``
    requires it (:func:`runs_regime`). Returns the written files."""
    import io

    runs = collect_runs(run_paths)
    regime = runs_regime(runs, regime)
    table = [dict(e, regime=regime) for e in aggregate(runs)]
    if previous is not None:
        have = {e["row"] for e in table}
        kept = [e for e in read_table_csv(previous) if e["row"] not in have]
        other = sorted({e["regime"] for e in kept} - {regime})
        if other:
            raise ValueError(f"--previous {previous}: its rows are from regime(s) {other}, the runs from {regime!r}: "
                             "one Table 1 per regime")
        table = _ordered(table + kept)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, text in (("table1.md", table_markdown(table, regime)), ("table1.csv", table_csv(table)), ("table1.tex", table_latex(table))):
        atomic_write_bytes(out / name, text.encode())
        written[name] = out / name
    fig = None
    if figure:
        figure_runs = collect_runs(figure_paths) if figure_paths else []
        fig = tsne_figure(_panels(table, runs, figure_runs, tsne_seed, tsne_samples), perplexity=perplexity,
                          seed=tsne_seed)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=150, bbox_inches="tight")
        atomic_write_bytes(out / "tsne.png", buf.getvalue())
        written["tsne.png"] = out / "tsne.png"
    if tensorboard_dir is not None:
        from torch.utils.tensorboard import SummaryWriter

        with SummaryWriter(log_dir=str(tensorboard_dir)) as writer:
            writer.add_text("table1", table_markdown(table, regime))
            if fig is not None:
                writer.add_figure("table1/tsne", fig)
    if fig is not None:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return written


def main(argv: list[str] | None = None) -> None:
    """``prism-encoder-report RUNS... [--out docs/table1]``: Table 1 and the t-SNE figure."""
    import argparse

    from prism_rl.invocation import invoked_as

    parser = argparse.ArgumentParser(prog=invoked_as("encoder-report", "prism-encoder-report"), description=main.__doc__)
    parser.add_argument("runs", nargs="+", help="run or sweep directories holding metrics.json files")
    parser.add_argument("--out", default="docs/table1", help="output directory (default: docs/table1)")
    parser.add_argument("--tsne-seed", type=int, default=0, help="seed whose runs the figure shows, and t-SNE's seed")
    parser.add_argument("--perplexity", type=float, default=30.0)
    parser.add_argument("--tsne-samples", type=int, default=2000, help="test points per panel")
    parser.add_argument("--tensorboard", default=None, help="TensorBoard log dir for the figure (default: RUNS[0]/report_tb)")
    parser.add_argument("--no-figure", action="store_true", help="tables only")
    parser.add_argument("--previous", default=None,
                        help="an earlier table1.csv whose rows no run in RUNS has are kept as written")
    parser.add_argument("--figure-runs", nargs="+", default=None,
                        help="run or sweep directories the t-SNE panels come from (rows not there: RUNS)")
    parser.add_argument("--regime", default=None, help="require the runs' regime (default | paper; default: "
                                                       "whichever single regime they share)")
    args = parser.parse_args(argv)
    tb_dir = args.tensorboard if args.tensorboard is not None else str(Path(args.runs[0]) / "report_tb")
    written = write_report(args.runs, args.out, tsne_seed=args.tsne_seed, perplexity=args.perplexity,
                           tsne_samples=args.tsne_samples, tensorboard_dir=tb_dir, figure=not args.no_figure,
                           previous=args.previous, figure_paths=args.figure_runs, regime=args.regime)
    print((Path(args.out) / "table1.md").read_text())
    print("wrote " + ", ".join(str(p) for p in written.values()) + f"; TensorBoard: {tb_dir}")


if __name__ == "__main__":  # python -m prism_rl.eval.table1 RUNS... (= prism-encoder-report)
    main()
