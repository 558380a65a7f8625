"""``prism-eval`` as a Hydra multirun (joblib / submitit_local launchers) and ``prism-report`` on its output."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from prism_rl.eval.report import main as report_main
from prism_rl.eval.episodes import read_records_csv

REPO = Path(__file__).resolve().parents[2]
TINY = ["episodes=3", "num_envs=3", "+env.time_limit=1.0", "tensorboard=false", "num_threads=1"]


def _prism_eval(args, tmp_path, timeout=240):
    cmd = [sys.executable, "-m", "prism_rl.eval.cli", *args, f"outputs={tmp_path}", "sweep_name=sweep"]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout)


def _check_sweep(sweep: Path):
    jobs = sorted(p.parent.name for p in sweep.glob("*/records.csv"))
    assert jobs == ["goal_none_train_seed0", "random_none_train_seed0"]
    for job in jobs:
        recs = read_records_csv(sweep / job / "records.csv")
        assert [r["episode"] for r in recs] == [0, 1, 2]
        assert json.loads((sweep / job / "summary.json").read_text())["config"]["episodes"] == 3
    # both jobs played the same scenarios
    seeds = [[r["scenario_seed"] for r in read_records_csv(sweep / j / "records.csv")] for j in jobs]
    assert seeds[0] == seeds[1]


def test_joblib_multirun_then_report(tmp_path, capsys):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    res = _prism_eval(["-m", "variant=goal,random", *TINY, "hydra/launcher=prism_joblib", "hydra.launcher.n_jobs=2"], tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Joblib.Parallel" in res.stdout + res.stderr
    assert "ConfigStore schema with the same name" not in res.stdout + res.stderr  # no deprecation warning
    assert "goal seed=0 train: 100%" in res.stderr and "3/3" in res.stderr  # each job's episode bar
    sweep = tmp_path / "sweep"
    _check_sweep(sweep)
    report_main([str(sweep), "--bootstrap", "100"])
    printed = capsys.readouterr().out
    assert f"markdown: {sweep / 'report' / 'table2.md'}" in printed
    md = (sweep / "report" / "table2.md").read_text()
    assert "Goal seeker (scripted)" in md and "Random" in md


@pytest.mark.slow
def test_submitit_local_multirun(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    res = _prism_eval(["-m", "variant=goal,random", *TINY, "hydra/launcher=prism_submitit_local"], tmp_path, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    _check_sweep(tmp_path / "sweep")


def _compose(overrides):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from prism_rl.eval.cli import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return OmegaConf.to_container(compose("evaluate", overrides=overrides), resolve=True)


@pytest.mark.parametrize("launcher", ["prism_joblib", "prism_submitit_local", "prism_submitit_slurm"])
def test_launcher_configs_compose_without_a_deprecation_warning(launcher, recwarn):
    """The project's launcher files extend the plugins' configs by name, so Hydra has no same-name schema
    to match (deprecated since Hydra 1.1) and prints no warning."""
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    from hydra import compose, initialize_config_dir

    from prism_rl.eval.cli import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("evaluate", overrides=[f"hydra/launcher={launcher}"], return_hydra_config=True)
    assert not [w for w in recwarn if "ConfigStore schema with the same name" in str(w.message)]
    settings = {"prism_joblib": ("n_jobs", 2), "prism_submitit_local": ("timeout_min", 60),
                "prism_submitit_slurm": ("timeout_min", 4320)}[launcher]
    assert cfg.hydra.launcher[settings[0]] == settings[1]


def test_config_composes_to_a_valid_evaluate_config(tmp_path):
    from prism_rl.eval.config import EvaluateConfig

    ckpt = tmp_path / "policy" / "prism_train_seed2" / "checkpoints" / "final.pt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"")
    values = _compose(["variant=prism", "seed=2", f"train_dir={tmp_path / 'policy'}", "env=more_crowded",
                       "ablation=z_shuffled", "render=true"])
    cfg = EvaluateConfig.from_dict(values)
    assert cfg.checkpoint == str(ckpt)  # from checkpoint_template: prism-train's run name
    assert cfg.env["setting"] == "more_crowded" and cfg.env["num_humans"] == [10, 14]
    assert cfg.render and cfg.render_options.every == 2 and cfg.method == "prism:z_shuffled"
    assert values["job_name"] == "prism_z_shuffled_more_crowded_seed2"
    assert EvaluateConfig.from_dict(_compose(["variant=goal"])).checkpoint is None


def test_bad_override_fails_before_any_work():
    from prism_rl.eval.config import EvaluateConfig

    with pytest.raises(ValueError, match="variant='ppo' unknown; allowed: height, prism, oracle, oracle_vis, vis, random, goal"):
        EvaluateConfig.from_dict(_compose(["variant=ppo"]))
    with pytest.raises(ValueError, match=r"checkpoint='/nonexistent/height_train_seed0/checkpoints/final.pt': "
                                         "no such file"):
        EvaluateConfig.from_dict(_compose(["variant=height", "train_dir=/nonexistent"]))


def test_basic_launcher_runs_jobs_in_one_process_without_leaks(tmp_path, monkeypatch):
    """Hydra's default launcher runs the jobs one after another in this process: each job closes its
    env (PyBullet client) and TensorBoard writer, and writes only its own directory."""
    import pybullet

    from prism_rl.eval.cli import eval_main

    before = [c for c in range(16) if pybullet.isConnected(c)]
    argv = ["prism-eval", "-m", "variant=goal,random", "episodes=2", "num_envs=2", "+env.time_limit=0.5",
            f"outputs={tmp_path}", "sweep_name=basic", "hydra/job_logging=disabled", "hydra/hydra_logging=disabled"]
    monkeypatch.setattr(sys, "argv", argv)
    eval_main()
    assert [c for c in range(16) if pybullet.isConnected(c)] == before
    sweep = tmp_path / "basic"
    for job in ("goal_none_train_seed0", "random_none_train_seed0"):
        assert len(read_records_csv(sweep / job / "records.csv")) == 2
        events = list((sweep / job / "tb").glob("events.out.tfevents*"))
        assert len(events) == 1
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        acc = EventAccumulator(str(sweep / job / "tb"))
        acc.Reload()
        assert "eval/train/success" in acc.Tags()["scalars"]
