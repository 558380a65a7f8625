"""``prism-eval`` finds what ``prism-train`` wrote (a single run or a multirun), and a checkpoint's
``evaluation`` record rebuilds the policy's env without a training config (older checkpoints: the
training config, as before)."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from prism_rl.eval.config import TRAIN_DIRS, EvaluateConfig
from prism_rl.validation import ConfigError


def _compose(overrides):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from prism_rl import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return OmegaConf.to_container(compose("evaluate", overrides=overrides), resolve=True)


def _put(path, data: bytes):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


RUN = "checkpoints/final.pt"


def test_evaluate_yaml_composes_to_the_dataclass_defaults_plus_its_documented_differences():
    composed = _compose(["variant=goal"])
    expected = {**dataclasses.asdict(EvaluateConfig()), "variant": "goal", "sweep_name": "table2",
                "job_name": "goal_none_train_seed0",
                "env": {"setting": "train", "num_humans": [5, 9], "num_boxes": [8, 12], "regime": "default"}}
    assert composed == json.loads(json.dumps(expected))
    assert _compose(["variant=goal", "regime=paper"])["sweep_name"] == "table2_paper"


@pytest.mark.parametrize("where", ["single", "multirun"])
def test_the_default_lookup_finds_a_single_run_or_a_multirun(tmp_path, monkeypatch, where):
    monkeypatch.chdir(tmp_path)
    folder = TRAIN_DIRS[0] if where == "single" else TRAIN_DIRS[1]
    _put(tmp_path / folder / "height_train_seed0" / RUN, b"a checkpoint")
    cfg = EvaluateConfig.from_dict(_compose(["variant=height", "seed=0"]))
    assert cfg.checkpoint == f"{folder}/height_train_seed0/{RUN}"
    # the regime is part of prism-train's run name outside the default one
    _put(tmp_path / folder / "prism_train_paper_seed1" / RUN, b"another")
    cfg = EvaluateConfig.from_dict(_compose(["variant=prism", "seed=1", "regime=paper"]))
    assert cfg.checkpoint == f"{folder}/prism_train_paper_seed1/{RUN}"


def test_both_places_holding_a_run_the_same_checkpoint_single_run_first_different_ones_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    single = _put(tmp_path / TRAIN_DIRS[0] / "height_train_seed0" / RUN, b"same")
    _put(tmp_path / TRAIN_DIRS[1] / "height_train_seed0" / RUN, b"same")
    assert EvaluateConfig.from_dict(_compose(["variant=height"])).checkpoint == f"{TRAIN_DIRS[0]}/height_train_seed0/{RUN}"
    single.write_bytes(b"retrained")
    with pytest.raises(ConfigError) as err:
        EvaluateConfig.from_dict(_compose(["variant=height"]))
    assert str(err.value) == (
        f"checkpoint=None is ambiguous: both {TRAIN_DIRS[0]}/height_train_seed0/{RUN} (a single run) and "
        f"{TRAIN_DIRS[1]}/height_train_seed0/{RUN} (a multirun) hold a checkpoint of this run, and they differ; "
        "pass checkpoint=<one of them>")
    # an explicit choice is taken as given
    chosen = f"{TRAIN_DIRS[1]}/height_train_seed0/{RUN}"
    assert EvaluateConfig.from_dict(_compose(["variant=height", f"checkpoint={chosen}"])).checkpoint == chosen


def test_no_run_anywhere_names_both_places(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as err:
        EvaluateConfig.from_dict(_compose(["variant=oracle", "seed=2"]))
    text = str(err.value)
    assert text.startswith("checkpoint=None but variant=oracle needs checkpoint=<path of a prism-train checkpoint>")
    assert f"{TRAIN_DIRS[0]}/oracle_train_seed2/{RUN} (a single run)" in text
    assert f"{TRAIN_DIRS[1]}/oracle_train_seed2/{RUN} (a multirun)" in text
    # train_dir names one folder: only that one is looked at
    with pytest.raises(ConfigError, match=r"checkpoint='elsewhere/oracle_train_seed2/checkpoints/final.pt': "
                                          "no such file"):
        EvaluateConfig.from_dict(_compose(["variant=oracle", "seed=2", "train_dir=elsewhere"]))


def test_validation_leaves_the_config_as_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _put(tmp_path / TRAIN_DIRS[0] / "height_train_seed0" / RUN, b"x")
    cfg = EvaluateConfig(variant="height")
    cfg.validate()
    assert cfg.checkpoint is None and cfg.checkpoint_path() == f"{TRAIN_DIRS[0]}/height_train_seed0/{RUN}"


# ==================================================================== the evaluation record
def _train(run, variant, **policy):
    from prism_rl.train.ppo import train

    cfg = {"seed": 3, "total_frames": 16, "run_name": run.name, "progress": False, "logger": "none",
           "env": {"setting": "train"}, "policy": {"variant": variant, **policy}, "prism": {"every": 2, "gate_radius": 10.0},
           "ppo": {"num_envs": 2, "rollout_steps": 8, "minibatches": 1, "epochs": 1}, "eval": {"every": 0, "seed": 77}}
    if variant == "prism":
        cfg["encoder"] = {"untrained": True, "config": {"d_model": 16, "heads": 2, "D": 8, "T": 4}}
    train(cfg, run)
    return run / "checkpoints" / "final.pt"


def _actions(bundle, scenarios, steps=12):
    env = bundle.make_env(2, scenarios)
    try:
        env.set_seed(0)
        td = env.rollout(steps, bundle.policy, break_when_any_done=False)
    finally:
        env.close()
    return td


@pytest.mark.parametrize("variant", ["prism", "oracle"])
def test_the_record_rebuilds_the_env_and_old_checkpoints_fall_back_to_the_training_config(tmp_path, variant):
    from prism_rl.eval.episodes import make_eval_scenarios
    from prism_rl.eval.policies import load_checkpoint_policy
    from prism_rl.sim import make_config
    from prism_rl.train.checkpoint import load_policy_checkpoint, save_checkpoint

    path = _train(tmp_path / f"{variant}_run", variant)
    payload = load_policy_checkpoint(path)
    record = payload["evaluation"]
    assert (record["variant"], record["seed"], record["eval_seed"], record["prism"]) == (
        variant, 3, 77, {"every": 2, "gate_radius": 10.0})
    assert record["env"] == {"setting": "train"} and record["input_scaling"] == "none"
    assert record["input_control"] == "none"
    if variant == "prism":
        assert record["encoder"]["signature"] == payload["signature"]["encoder"]
        assert record["encoder"]["checkpoint"] is None and "state_dict" in record["encoder"]
    else:
        assert record["encoder"] is None
    legacy = tmp_path / "legacy.pt"  # what a checkpoint without the record (docs/results*) holds
    save_checkpoint(legacy, {k: v for k, v in payload.items() if k != "evaluation"})

    env = {"setting": "train", "time_limit": 2.0}
    scenarios = make_eval_scenarios(make_config("train", time_limit=2.0), 2, 11)
    new = load_checkpoint_policy(str(path), env, eval_seed=11)
    old = load_checkpoint_policy(str(legacy), env, eval_seed=11)
    assert (new.variant, new.train_seed, new.info["train_eval_seed"]) == (old.variant, old.train_seed, 77)
    a, b = _actions(new, scenarios), _actions(old, scenarios)
    assert torch.equal(a["action"], b["action"])
    if variant == "prism":  # the same encoder, from the record's weights and from the seed
        assert torch.equal(a["next", "prism", "z"], b["next", "prism", "z"])
        assert a["next", "prism", "alpha"].abs().sum() > 0
    else:
        assert ("agents", "stiffness") in a["next"].keys(True)  # the privileged key the oracle reads


def test_a_shuffled_control_is_evaluated_with_its_shuffle(tmp_path):
    """A policy trained with policy.input_control=shuffled plays its evaluation episodes with the mu of
    each env's humans permuted, as in training; the plain oracle's evaluation env keeps mu in place."""
    from prism_rl.eval.episodes import make_eval_scenarios
    from prism_rl.eval.policies import load_checkpoint_policy
    from prism_rl.sim import make_config
    from prism_rl.train.checkpoint import load_policy_checkpoint
    from prism_rl.transforms.edits import ShuffleAgentRows

    env = {"setting": "train", "time_limit": 2.0}
    scenarios = make_eval_scenarios(make_config("train", time_limit=2.0), 2, 11)
    mus = {}
    for control in ("none", "shuffled"):
        path = _train(tmp_path / f"oracle_{control}", "oracle", input_control=control)
        assert load_policy_checkpoint(path)["evaluation"]["input_control"] == control
        bundle = load_checkpoint_policy(str(path), env, eval_seed=11)
        built = bundle.make_env(2, scenarios)
        try:
            shuffles = [t for t in built.transform if isinstance(t, ShuffleAgentRows)]
        finally:
            built.close()
        assert [k for t in shuffles for k in t.entries] == ([] if control == "none" else [("agents", "stiffness")])
        mus[control] = _actions(bundle, scenarios, steps=1)["next", "agents", "stiffness"]
    valid = ~torch.isnan(mus["none"])
    assert not torch.equal(mus["none"][valid], mus["shuffled"][valid])
    assert sorted(mus["none"][valid].tolist()) == sorted(mus["shuffled"][valid].tolist())
