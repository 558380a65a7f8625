"""``evaluate`` end to end: trained checkpoints (tiny, from the real trainer), ablations, files, errors."""

from __future__ import annotations

import json
import math

import pytest
import torch

from prism_rl import keys
from prism_rl.eval.config import EvaluateConfig
from prism_rl.eval.episodes import read_records_csv
from prism_rl.eval.evaluate import build_bundle, evaluate

ENV = {"setting": "less_crowded", "time_limit": 1.0}  # 10-step episodes


def _train(root, variant: str, seed: int = 0):
    from prism_rl.train.ppo import train

    run = root / f"{variant}_train_seed{seed}"
    cfg = {"seed": seed, "total_frames": 16, "run_name": run.name, "progress": False, "logger": "none",
           "env": {"setting": "train"}, "policy": {"variant": variant},
           "ppo": {"num_envs": 2, "rollout_steps": 8, "minibatches": 1, "epochs": 1}, "eval": {"every": 0}}
    if variant == "prism":
        cfg["encoder"] = {"untrained": True, "config": {"d_model": 16, "heads": 2}}
    train(cfg, run)
    return run / "checkpoints" / "final.pt"


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("policy")
    return {v: _train(root, v) for v in ("height", "prism")}


def _cfg(**kw):
    base = {"episodes": 4, "num_envs": 2, "env": ENV, "tensorboard": False}
    base.update(kw)
    return EvaluateConfig.from_dict(base)


def test_checkpoint_evaluation_writes_records_and_summary(checkpoints, tmp_path):
    out = evaluate(_cfg(variant="height", checkpoint=str(checkpoints["height"]), tensorboard=True), tmp_path)
    records = read_records_csv(tmp_path / "records.csv")
    assert [r["episode"] for r in records] == [0, 1, 2, 3]
    assert {r["policy"] for r in records} == {"height"} and {r["setting"] for r in records} == {"less_crowded"}
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["metrics"]["success"] + summary["metrics"]["collision"] + summary["metrics"]["timeout"] == pytest.approx(1.0)
    assert summary["policy_info"]["frames"] == 16 and summary["policy_info"]["checkpoint"] == str(checkpoints["height"])
    assert out["metrics"] == pytest.approx(summary["metrics"], nan_ok=True)
    assert list((tmp_path / "tb").glob("events.out.tfevents*"))
    # the job's config as hyperparameters, with its summary as the HParams metrics, in the job's run
    from tests.train.test_policy_training import read_hparams

    hparams, metrics = read_hparams(tmp_path / "tb")
    assert hparams["method"] == "height" and hparams["setting"] == "less_crowded" and hparams["train_frames"] == 16
    m = summary["metrics"]
    assert metrics == pytest.approx({"hparams/success": m["success"], "hparams/collision": m["collision"],
                                     "hparams/timeout": m["timeout"]})


def test_csv_logger_gets_the_summary_under_the_trainers_names(checkpoints, tmp_path):
    evaluate(_cfg(variant="height", checkpoint=str(checkpoints["height"]), logger="csv"), tmp_path)
    scalars = tmp_path / "csv" / "scalars"
    summary = json.loads((tmp_path / "summary.json").read_text())["metrics"]
    row = (scalars / "eval" / "less_crowded" / "success.csv").read_text().split()
    assert row == [f"16,{float(summary['success'])}"]
    assert (scalars / "hparams" / "success.csv").is_file() and not (tmp_path / "tb").exists()
    with pytest.raises(ValueError, match="logger='wandb' unknown; allowed: null, tensorboard, csv, none"):
        _cfg(logger="wandb")


def test_prism_checkpoint_with_ablations_plays_the_same_episodes(checkpoints, tmp_path):
    seeds = {}
    for ablation in ("none", "z_zeroed"):
        evaluate(_cfg(variant="prism", checkpoint=str(checkpoints["prism"]), ablation=ablation), tmp_path / ablation)
        recs = read_records_csv(tmp_path / ablation / "records.csv")
        seeds[ablation] = [r["scenario_seed"] for r in recs]
        assert {r["policy"] for r in recs} == {"prism" if ablation == "none" else "prism:z_zeroed"}
    assert seeds["none"] == seeds["z_zeroed"]


def test_prism_env_carries_the_transforms_and_the_ablation(checkpoints):
    from prism_rl.eval.ablations import make_ablation
    from prism_rl.eval.episodes import make_eval_scenarios
    from prism_rl.sim import make_config

    bundle = build_bundle(_cfg(variant="prism", checkpoint=str(checkpoints["prism"])))
    env = bundle.make_env(2, make_eval_scenarios(make_config("less_crowded"), 2, 5))
    env.append_transform(make_ablation("alpha_removed"))
    try:
        td = env.reset()
        assert td[keys.PRISM_Z].shape[:2] == (2, 15)
        td = bundle.policy(td)
        out, _ = env.step_and_maybe_reset(td)
        assert torch.equal(out["next", keys.PRISM_ALPHA], torch.zeros(2, 15))
    finally:
        env.close()


def test_checkpoint_mismatches_are_refused(checkpoints):
    with pytest.raises(ValueError, match=r"variant=prism but checkpoint .* holds a 'height' policy"):
        build_bundle(_cfg(variant="prism", checkpoint=str(checkpoints["height"])))
    with pytest.raises(ValueError, match=r"seed=3 but checkpoint .* was trained with seed=0"):
        build_bundle(_cfg(variant="height", seed=3, checkpoint=str(checkpoints["height"])))
    with pytest.raises(ValueError, match=r"eval_seed=0 must differ from the checkpoint's training seeds"):
        build_bundle(_cfg(variant="height", eval_seed=0, checkpoint=str(checkpoints["height"])))


def test_tampered_checkpoint_is_refused(tmp_path):
    from prism_rl.train.checkpoint import CheckpointError

    bad = tmp_path / "bad.pt"
    torch.save({"format": "prism-rl/policy-checkpoint", "obj": object.__new__(EvaluateConfig)}, bad)
    with pytest.raises(CheckpointError, match="refusing to load"):
        build_bundle(_cfg(variant="height", checkpoint=str(bad)))


@pytest.mark.parametrize("values, message", [
    ({"variant": "ppo"}, "variant='ppo' unknown; allowed: height, prism, oracle, oracle_vis, vis, random, goal"),
    ({"variant": "height", "ablation": "z_zeroed", "checkpoint": __file__},
     "ablation='z_zeroed' needs variant=prism"),
    ({"variant": "prism", "ablation": "z_noise"}, "ablation='z_noise' unknown; allowed: none, alpha_removed"),
    ({"variant": "height"}, "variant=height needs checkpoint=<path of a prism-train checkpoint>"),
    ({"variant": "height", "checkpoint": "/no/such.pt"}, "checkpoint='/no/such.pt': no such file"),
    ({"variant": "goal", "checkpoint": __file__}, "variant=goal is a reference policy and takes no checkpoint"),
    ({"variant": "goal", "episodes": 0}, "episodes=0 must be an integer >= 1"),
    ({"variant": "goal", "render_options": {"every": 0}}, "render.every=0 must be an integer >= 1"),
    ({"variant": "goal", "colour": 1}, "evaluate: unknown field(s) ['colour']"),
    ({"variant": "goal", "env": {"num_humans": [0, 1]}}, "env={'num_humans': [0, 1]} must be a mapping with a 'setting' entry"),
])
def test_bad_config_fails_before_any_work(values, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                       .replace("]", r"\]")):
        EvaluateConfig.from_dict(values)


def test_reference_policy_and_unknown_env_option(tmp_path):
    out = evaluate(_cfg(variant="goal"), tmp_path)
    assert out["metrics"]["episodes"] == 4.0
    assert not math.isnan(out["metrics"]["success"])
    with pytest.raises(TypeError, match=r"unknown env option\(s\) \['lidar_beams'\]"):
        evaluate(_cfg(variant="goal", env={"setting": "train", "lidar_beams": 10}), tmp_path / "bad")


def test_another_checkpoint_never_overwrites_a_job(checkpoints, tmp_path):
    from prism_rl.io import file_sha256
    from prism_rl.train.checkpoint import load_policy_checkpoint as load_checkpoint, save_checkpoint, slim_payload

    h = checkpoints["height"]
    other = save_checkpoint(tmp_path / "other.pt", slim_payload(load_checkpoint(h)))  # same policy, another file
    job = tmp_path / "job"
    evaluate(_cfg(variant="height", checkpoint=str(h)), job)
    before = (job / "records.csv").read_bytes()
    evaluate(_cfg(variant="height", checkpoint=str(h)), job)  # the same job again replaces its own files
    assert (job / "records.csv").read_bytes() == before
    with pytest.raises(FileExistsError, match=rf"checkpoint_sha256 '{file_sha256(h)[:12]}' there, "
                                              rf"'{file_sha256(other)[:12]}' now\. Nothing was overwritten: "
                                              "pass overwrite=true"):
        evaluate(_cfg(variant="height", checkpoint=str(other)), job)
    with pytest.raises(FileExistsError, match="episodes 4 there, 3 now"):
        evaluate(_cfg(variant="height", checkpoint=str(h), episodes=3), job)
    assert (job / "records.csv").read_bytes() == before
    evaluate(_cfg(variant="height", checkpoint=str(other), overwrite=True), job)
    assert json.loads((job / "summary.json").read_text())["job"]["checkpoint_sha256"] == file_sha256(other)
    (job / "summary.json").unlink()  # records without a summary: of an unknown job
    with pytest.raises(FileExistsError, match="results of an unknown job"):
        evaluate(_cfg(variant="height", checkpoint=str(other)), job)


def test_progress_bars_show_episodes_and_video_steps(tmp_path, capfd):
    render = {"every": 5, "width": 48, "height": 48, "legend_height": 0, "dpi": 16, "tensorboard": False}
    evaluate(_cfg(variant="goal", render=True, render_options=render), tmp_path, progress=True)
    out, err = capfd.readouterr()
    assert "goal seed=0 less_crowded: 100%" in err and "4/4" in err and "episode" in err  # the episodes bar
    assert "goal seed=0 less_crowded video 0" in err and "step" in err  # the video's bar
    assert "[prism-eval] goal seed=0 less_crowded: 4 episodes" in out
    evaluate(_cfg(variant="goal"), tmp_path / "quiet")
    assert capfd.readouterr().err == ""
