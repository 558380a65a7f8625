"""``prism-encoder-report`` (prism_rl.eval.table1): Table 1 mean / std over seeds, Markdown / CSV /
LaTeX, the t-SNE figure, from fake phase-1 run directories."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from prism_rl.eval.table1 import aggregate, collect_runs, write_report
from prism_rl.train.encoder_config import ObjectiveConfig


def _fake_run(root: Path, row: str, seed: int, mae: float, rho: float, ade: float) -> None:
    d = root / f"{row}_seed{seed}"
    d.mkdir(parents=True)
    summary = {"row": row, "label": ObjectiveConfig(name=row).label if row == "full" else row, "seed": seed,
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
