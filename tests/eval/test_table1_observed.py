"""Table 1 on histories built from ``("agents", "observed")``: the dataset option
(``data.valid_key``), what the runs record, and the report's separate row."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from prism_rl import keys
from prism_rl.data.interactions import DatasetError, check_dataset, config_from_dict, generate_frames, save_dataset
from prism_rl.eval.table1 import aggregate, collect_runs, write_report
from prism_rl.validation import ConfigError

OBSERVED = ["agents", "observed"]


def test_valid_key_is_checked_and_defaults_to_every_present_human():
    assert config_from_dict({}).valid_key == keys.AGENTS_VALID
    assert config_from_dict({"valid_key": OBSERVED}).valid_key == keys.AGENTS_OBSERVED
    with pytest.raises(ConfigError, match=r"data\.valid_key=\('agents', 'seen'\) must be one of "
                                          r"\[agents,valid\], \[agents,observed\]"):
        config_from_dict({"valid_key": ["agents", "seen"]})
    # a dataset recorded before the option held every present human: the same generating config
    assert config_from_dict({}).generation_differences({"num_samples": 100_000}) == []


def test_an_observed_dataset_records_its_histories_and_is_not_read_as_the_default_one(tmp_path):
    from prism_rl.data.interactions import _make_env

    cfg = config_from_dict({"num_samples": 60, "num_envs": 4, "valid_key": OBSERVED, "progress": False,
                            "path": str(tmp_path / "obs"), "split": [0.5, 0.25, 0.25]})
    env, _ = _make_env(cfg)
    try:
        assert env.transform.valid_key == keys.AGENTS_OBSERVED  # the deployed transform's option
    finally:
        env.close()
    frames = generate_frames(cfg)
    assert int(frames["target"].sum()) >= 60
    # a target has T frames of its slot observed (the robot saw it the whole window)
    assert bool(frames["history_mask"][frames["target"]].all())
    from prism_rl.data.interactions import split_by_episode

    path = save_dataset(split_by_episode(frames, cfg.split, cfg.seed), cfg, cfg.path)
    check_dataset(path, cfg)
    with pytest.raises(DatasetError, match=r"valid_key"):
        check_dataset(path, config_from_dict({**cfg.to_dict(), "valid_key": ["agents", "valid"]}))


def _fake_run(root: Path, name: str, seed: int, rho: float, valid_key=None, points: int = 40) -> None:
    d = root / name
    d.mkdir(parents=True)
    summary = {"row": "full", "label": "Full Model (PRISM)", "seed": seed,
               **({"valid_key": valid_key} if valid_key else {}),
               "test": {"stiffness_mae": 0.2, "probe_mae": 0.21, "manifold_rank": rho, "recon_ade": 0.02},
               "seconds": {"train": 60.0, "total": 120.0}}
    (d / "metrics.json").write_text(json.dumps(summary))
    g = torch.Generator().manual_seed(seed)
    mu = torch.rand(points, generator=g)
    # the observed dataset has other test targets: another subset
    torch.save({"z": torch.cat([mu[:, None], torch.randn(points, 3, generator=g)], 1), "mu": mu,
                "index": torch.arange(points) + (1000 if valid_key else 0)}, d / "test_embeddings.pt")


def test_observed_runs_are_a_row_of_their_own_beside_todays_without_a_panel(tmp_path):
    _fake_run(tmp_path / "runs", "full_s0", 0, 0.20)
    _fake_run(tmp_path / "runs", "full_s1", 1, 0.22, valid_key=["agents", "valid"])
    _fake_run(tmp_path / "runs", "obs_s0", 0, 0.10, valid_key=OBSERVED)
    _fake_run(tmp_path / "runs", "obs_s1", 1, 0.14, valid_key=OBSERVED)
    table = aggregate(collect_runs([tmp_path / "runs"]))
    assert [(e["row"], e["label"], e["seeds"]) for e in table] == [
        ("full", "Full Model (PRISM)", [0, 1]),
        ("full:observed", "Full Model (PRISM), observed histories", [0, 1])]
    assert table[0]["manifold_rank"][0] == pytest.approx(0.21) and table[1]["manifold_rank"][0] == pytest.approx(0.12)
    pytest.importorskip("sklearn")
    pytest.importorskip("matplotlib")
    write_report([tmp_path / "runs"], tmp_path / "out", perplexity=5)  # panels on one set of test points
    md = (tmp_path / "out" / "table1.md").read_text()
    assert "| Full Model (PRISM), observed histories | 2 | 0.200 ± 0.000 |" in md
    assert "| Full Model (PRISM) | 2 | " in md and "0.203 / 0.183 / 0.027" in md
    assert "full:observed" in (tmp_path / "out" / "table1.csv").read_text()
