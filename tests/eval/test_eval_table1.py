"""``prism-encoder-report`` (prism_rl.eval.table1): Table 1 mean / std over seeds, Markdown / CSV /
LaTeX, the t-SNE figure, from fake phase-1 run directories."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from prism_rl.eval.table1 import aggregate, collect_runs, read_table_csv, write_report
from prism_rl.train.encoder_config import ObjectiveConfig


def _fake_run(root: Path, row: str, seed: int, mae: float, rho: float, ade: float, regime: str | None = None) -> None:
    d = root / f"{row}_seed{seed}"
    d.mkdir(parents=True)
    summary = {"row": row, "label": ObjectiveConfig(name=row).label if row == "full" else row, "seed": seed,
               **({"regime": regime} if regime else {}),
               "test": {"stiffness_mae": mae, "probe_mae": mae + 0.01, "manifold_rank": rho, "recon_ade": ade},
               "seconds": {"train": 60.0, "total": 120.0}}
    (d / "metrics.json").write_text(json.dumps(summary))
    g = torch.Generator().manual_seed(seed)
    mu = torch.rand(60, generator=g)
    torch.save({"z": torch.cat([mu[:, None], torch.randn(60, 3, generator=g)], 1), "mu": mu,
                "index": torch.arange(60)}, d / "test_embeddings.pt")


def test_report_tables_mean_std_and_figure(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    _fake_run(sweep, "full", 0, 0.20, 0.30, 0.020)
    _fake_run(sweep, "full", 1, 0.22, 0.50, 0.030)
    _fake_run(sweep, "rnc_only", 0, 0.25, 0.40, 0.800)
    table = aggregate(collect_runs([sweep]))
    assert [e["row"] for e in table] == ["rnc_only", "full"]  # paper order
    full = table[1]
    assert full["seeds"] == [0, 1]
    assert full["stiffness_mae"] == pytest.approx((0.21, math.sqrt(2) * 0.01))
    assert full["manifold_rank"] == pytest.approx((0.40, math.sqrt(0.02)))
    assert table[0]["recon_ade"] == (0.8, 0.0)

    pytest.importorskip("sklearn")
    pytest.importorskip("matplotlib")
    written = write_report([sweep], tmp_path / "docs", tensorboard_dir=tmp_path / "tb", perplexity=10)
    md = (tmp_path / "docs" / "table1.md").read_text()
    assert "| Full Model (PRISM) | 2 | 0.210 ± 0.014 |" in md
    assert "0.203 / 0.183 / 0.027" in md  # the paper's row beside ours
    csv = (tmp_path / "docs" / "table1.csv").read_text().splitlines()
    assert csv[0].startswith("row,label,seeds,stiffness_mae_mean,stiffness_mae_std")
    assert "\\pm" in (tmp_path / "docs" / "table1.tex").read_text()
    png = written["tsne.png"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))


def test_t4p_row_comes_first_and_previous_rows_are_kept(tmp_path: Path) -> None:
    """A T4P sweep added to an earlier table: its row first (Fig. 3 (a)), the earlier rows as written,
    the panels from --figure-runs, and panels on different test points refused."""
    old = tmp_path / "old"
    _fake_run(old, "full", 0, 0.20, 0.30, 0.020)
    _fake_run(old, "full", 1, 0.22, 0.50, 0.030)
    _fake_run(old, "recon_only", 0, 0.25, 0.01, 0.010)
    write_report([old], tmp_path / "docs", figure=False)
    before = {e["row"]: e for e in read_table_csv(tmp_path / "docs" / "table1.csv")}
    assert before["full"]["stiffness_mae"] == pytest.approx((0.21, math.sqrt(2) * 0.01), abs=1e-6)

    t4p, panels = tmp_path / "t4p", tmp_path / "panels"
    for seed in (0, 1, 2):
        _fake_run(t4p, "t4p", seed, 0.23, 0.02 + 0.01 * seed, 0.2)
        metrics = json.loads((t4p / f"t4p_seed{seed}" / "metrics.json").read_text())
        del metrics["test"]["stiffness_mae"]  # T4P has no regression head
        (t4p / f"t4p_seed{seed}" / "metrics.json").write_text(json.dumps(metrics))
    _fake_run(panels, "full", 0, 0.30, 0.10, 0.040)  # e.g. a shorter retrain, for its panel only
    _fake_run(panels, "recon_only", 0, 0.30, 0.10, 0.040)
    pytest.importorskip("sklearn")
    pytest.importorskip("matplotlib")
    write_report([t4p], tmp_path / "docs", previous=tmp_path / "docs" / "table1.csv", figure_paths=[panels, t4p],
                 perplexity=10)
    table = read_table_csv(tmp_path / "docs" / "table1.csv")
    assert [e["row"] for e in table] == ["t4p", "recon_only", "full"]
    assert table[0]["seeds"] == [0, 1, 2] and table[0]["manifold_rank"] == pytest.approx((0.03, 0.01))
    assert table[0]["probe_mae"] == pytest.approx((0.24, 0.0)) and math.isnan(table[0]["stiffness_mae"][0])
    for row in ("recon_only", "full"):  # kept from the earlier table, not the panel runs
        for key in ("stiffness_mae", "manifold_rank", "recon_ade"):
            assert table[[e["row"] for e in table].index(row)][key] == pytest.approx(before[row][key])
    md = (tmp_path / "docs" / "table1.md").read_text()
    assert md.splitlines()[4].startswith("| t4p | 3 | n/a |")  # below the regime line and the header

    # a panel on other test points is refused
    emb = torch.load(panels / "full_seed0" / "test_embeddings.pt", weights_only=True)
    emb["index"] = emb["index"] + 1
    torch.save(emb, panels / "full_seed0" / "test_embeddings.pt")
    with pytest.raises(ValueError, match="same test points"):
        write_report([t4p], tmp_path / "docs2", previous=tmp_path / "docs" / "table1.csv",
                     figure_paths=[panels, t4p])
    # a row with no run anywhere cannot have a panel
    with pytest.raises(FileNotFoundError, match="no run of row 'recon_only'"):
        write_report([t4p], tmp_path / "docs3", previous=tmp_path / "docs" / "table1.csv")


def test_table_names_its_regime_and_refuses_mixing_regimes(tmp_path: Path) -> None:
    old = tmp_path / "old"
    _fake_run(old, "full", 0, 0.20, 0.30, 0.020)  # runs from before regimes: default
    _fake_run(old, "recon_only", 0, 0.25, 0.01, 0.010)
    write_report([old], tmp_path / "docs", figure=False)
    assert (tmp_path / "docs" / "table1.md").read_text().startswith("Regime: default ")
    assert read_table_csv(tmp_path / "docs" / "table1.csv")[0]["regime"] == "default"

    paper = tmp_path / "paper"
    _fake_run(paper, "full", 0, 0.20, 0.30, 0.020, regime="paper")
    _fake_run(paper, "full", 1, 0.20, 0.30, 0.020, regime="paper")
    with pytest.raises(ValueError, match=r"--previous .*regime\(s\) \['default'\], the runs from 'paper'"):
        write_report([paper], tmp_path / "docs", figure=False, previous=tmp_path / "docs" / "table1.csv")
    with pytest.raises(ValueError, match="--regime default: the runs were trained in regime 'paper'"):
        write_report([paper], tmp_path / "docs_p", figure=False, regime="default")
    with pytest.raises(ValueError, match=r"the runs mix regimes \['default', 'paper'\]"):
        write_report([paper, old], tmp_path / "docs_p", figure=False)
    assert not (tmp_path / "docs_p").exists()
    write_report([paper], tmp_path / "docs_p", figure=False, regime="paper")
    assert (tmp_path / "docs_p" / "table1.md").read_text().startswith("Regime: paper ")
    assert read_table_csv(tmp_path / "docs_p" / "table1.csv")[0]["regime"] == "paper"
