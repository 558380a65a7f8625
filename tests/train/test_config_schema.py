"""The configs' one source of defaults: the dataclasses, registered as Hydra schemas.

``conf/train.yaml`` composes to :class:`TrainConfig`'s defaults plus the differences the YAML files
document; every field is in the composed config (overridable without ``+``, shown by ``--cfg job``);
presets are overlays; validation changes nothing (the derived sizes are :func:`resolve`'s); the
published runs compose from their documented command to their saved ``config.json``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import pytest
import yaml

from prism_rl.hparams import flatten_hparams
from prism_rl.models.height import HeightConfig
from prism_rl.train.config import (
    EncoderRef,
    PeriodicEvalConfig,
    PPOConfig,
    ResolvedTrainConfig,
    TrainConfig,
    compose_config,
    resolve,
)
from prism_rl.validation import ConfigError, schema

REPO = Path(__file__).resolve().parents[2]
#: what conf/train.yaml (with its default group options) sets differently from TrainConfig()
TRAIN_YAML_DIFFERENCES = {
    "run_name": "height_train_seed0",
    "env": {"setting": "train", "num_humans": [5, 9], "num_boxes": [8, 12], "regime": "default"},
}


def _composed(overrides=()) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from prism_rl import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return OmegaConf.to_container(compose(config_name="train", overrides=list(overrides)), resolve=True)


def _plain(d):
    return json.loads(json.dumps(d))


def test_train_yaml_composes_to_the_dataclass_defaults_plus_its_documented_differences():
    composed = _composed()
    expected = _plain({**TrainConfig().to_dict(), **TRAIN_YAML_DIFFERENCES})
    assert _plain(composed) == expected
    assert TrainConfig.from_dict(composed).to_dict() == TrainConfig(**{
        **{f.name: getattr(TrainConfig(), f.name) for f in dataclasses.fields(TrainConfig)},
        **TRAIN_YAML_DIFFERENCES}).to_dict()


def test_presets_are_overlays_of_the_default():
    default = _composed()["ppo"]
    assert default == _plain(dataclasses.asdict(PPOConfig()))
    epochs4 = _composed(["ppo=epochs4"])["ppo"]
    assert {k: v for k, v in epochs4.items() if default[k] != v} == {"epochs": 4, "minibatches": 4}
    vnorm = _composed(["ppo=vnorm"])["ppo"]
    assert {k: v for k, v in vnorm.items() if default[k] != v} == {"reward_scaling": True, "clip_value": False}
    # the preset is the protocol's `vnorm` learner (conf/bench/robustness.yaml), composed either way
    from prism_rl.eval.protocol import load_protocol

    assert _composed(load_protocol().configs["vnorm"])["ppo"] == vnorm
    paper = _composed(["ppo=height_paper"])["ppo"]
    assert {k: v for k, v in paper.items() if default[k] != v} == {
        "num_envs": 28, "rollout_steps": 30, "epochs": 5, "minibatches": 2, "lr": 5e-5, "lr_final_fraction": 0.0}
    for variant in ("prism", "oracle", "oracle_vis", "vis"):  # the policy files differ in `variant` only
        policy = _composed([f"policy={variant}"])["policy"]
        assert policy == {**_plain(dataclasses.asdict(HeightConfig())), "variant": variant}


def _leaves(cls, prefix=""):
    """Dotted names of every field of a config dataclass, nested configs expanded."""
    out = []
    for f in dataclasses.fields(cls):
        value = getattr(cls(), f.name)
        if dataclasses.is_dataclass(value):
            out += _leaves(type(value), f"{prefix}{f.name}.")
        else:
            out.append(prefix + f.name)
    return out


def test_every_field_is_in_the_composed_config_and_overridable_without_plus():
    flat = flatten_hparams(_composed())
    missing = [name for name in _leaves(TrainConfig) if name not in flat and not any(
        k.startswith(name + ".") for k in flat) and name not in ("env", "prism", "encoder.config")]
    assert missing == []
    cfg = compose_config(["ppo.time_limit=terminal", "policy.time_input=true", "eval.video_every=3",
                          "ray_connect_timeout=5", "encoder.untrained=true", "learner_threads=2",
                          "policy.actor_cells=[64,64]", "total_frames=2e5"])
    assert (cfg.ppo.time_limit, cfg.policy.time_input, cfg.eval.video_every, cfg.ray_connect_timeout) == (
        "terminal", True, 3, 5.0)
    assert cfg.encoder.untrained and cfg.learner_threads == 2 and cfg.policy.actor_cells == (64, 64)
    assert cfg.total_frames == 200_000 and isinstance(cfg.total_frames, int)  # 2e5 converted, once


def test_prism_train_cfg_job_prints_every_field(capsys):
    from prism_rl.train.ppo import main

    main(["--cfg", "job", "ppo=epochs4"])
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["ppo"]["epochs"] == 4 and printed["ppo"]["time_limit"] == "bootstrap"
    assert set(printed) == {f.name for f in dataclasses.fields(TrainConfig)}
    assert set(printed["policy"]) == {f.name for f in dataclasses.fields(HeightConfig)}
    assert set(printed["eval"]) == {f.name for f in dataclasses.fields(PeriodicEvalConfig)}
    assert set(printed["encoder"]) == {f.name for f in dataclasses.fields(EncoderRef)}


def test_unknown_keys_are_refused_by_the_schema_naming_them():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="ppo.learning_rate"):
        compose_config(["ppo.learning_rate=1e-4"])
    # `+` adds a key Hydra's way; the config's own check still refuses it, with the close matches
    with pytest.raises(ConfigError, match=r"train: unknown field\(s\) \['colour'\] \(did you mean collector\?\)"):
        compose_config(["+colour=red"])


def test_the_schema_takes_its_defaults_from_the_dataclass():
    node = schema(PPOConfig)()
    assert dataclasses.asdict(node) == dataclasses.asdict(PPOConfig())
    assert schema(PPOConfig) is schema(PPOConfig)  # one class per config (nested schemas merge)
    nested = schema(TrainConfig)()
    assert nested.policy.lidar_kernels == list(HeightConfig().lidar_kernels) and nested.env == {"setting": "train"}


def test_validation_changes_nothing_and_returns_every_problem():
    cfg = compose_config(["+env.lidar_rays=90", "total_frames=4e6"])
    before = copy.deepcopy(cfg)
    cfg.validate()
    resolved = resolve(cfg)
    assert cfg == before  # validation and resolution leave the user's config as it was given
    assert cfg.policy.lidar_rays == HeightConfig().lidar_rays and resolved.policy.lidar_rays == 90
    assert resolved.lidar_rays == 90 and resolved.sim.lidar_rays == 90
    assert resolve(cfg, style_dim=16).style_dim == 16 and cfg.policy.style_dim == HeightConfig().style_dim
    assert resolved.to_dict()["policy"]["lidar_rays"] == 90 and cfg.to_dict()["policy"]["lidar_rays"] == 180
    with pytest.raises(dataclasses.FrozenInstanceError):
        resolved.policy = None  # type: ignore[misc]
    assert isinstance(resolved, ResolvedTrainConfig)
    # every problem in one ConfigError, the same on a second call (nothing was coerced in between)
    bad = TrainConfig(seed=0, total_frames=0, logger="wandb")
    for _ in range(2):
        with pytest.raises(ConfigError) as err:
            bad.validate()
        assert err.value.problems == ["total_frames=0 must be an integer >= 1",
                                      "logger='wandb' unknown; allowed: tensorboard, csv, none"]
    # a value of the wrong type is refused by validate and left as given (not converted in place)
    odd = TrainConfig()
    odd.total_frames = 2e5
    odd.validate()
    assert odd.total_frames == 2e5 and isinstance(odd.total_frames, float)


def test_the_trainer_reads_the_resolved_sizes_and_leaves_the_config_alone(tmp_path):
    from test_policy_training import fake_env_factory, tiny_config

    from prism_rl.train.ppo import PolicyTrainer

    cfg = tiny_config("prism", encoder={"untrained": True, "config": {"d_model": 16, "heads": 2, "D": 12}})
    before = copy.deepcopy(cfg)
    with PolicyTrainer(cfg, tmp_path / "run", fake_env_factory) as trainer:
        assert trainer.resolved.style_dim == 12 and trainer.net.config.style_dim == 12
        assert trainer.cfg == before and cfg.policy.style_dim == HeightConfig().style_dim
        saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["policy"]["style_dim"] == 12  # the run records the network it built


# ============================================================== published runs reproduce
#: the documented command of docs/results_paper (README "Commands", phase 2), per run
PAPER_COMMAND = ["regime=paper", "ppo=epochs4", "total_frames=4000000", "eval.every=50",
                 "encoder.checkpoint=docs/results_paper/checkpoints/encoder.pt", "resume=auto", "progress=false"]
#: docs/results_paper/v2's command: the same with the chosen learner
PAPER_V2_COMMAND = ["ppo=vnorm" if o == "ppo=epochs4" else o for o in PAPER_COMMAND]
#: published folder -> (its command, what its saved configs must say of the learner)
PUBLISHED = {"results_paper": (PAPER_COMMAND, {"epochs": 4}),
             "results_paper/v2": (PAPER_V2_COMMAND, {"reward_scaling": True, "clip_value": False})}
V2_RUNS = sorted(p.name for p in (REPO / "docs" / "results_paper" / "v2" / "runs").glob("*_seed*"))


@pytest.mark.parametrize("folder, run", [*(("results_paper", r) for r in ("height_seed0", "oracle_seed1", "prism_seed0")),
                                         *(("results_paper/v2", r) for r in V2_RUNS)])
def test_a_published_run_composes_from_its_command_to_its_saved_config(folder, run, monkeypatch):
    monkeypatch.chdir(REPO)  # the command is run from the checkout (the encoder path is relative)
    command, learner = PUBLISHED[folder]
    saved = json.loads((REPO / "docs" / folder / "runs" / run / "config.json").read_text())
    variant, seed = run.rsplit("_seed", 1)
    cfg = compose_config([*command, f"policy={variant}", f"seed={seed}", f"run_name={run}"])
    effective = flatten_hparams(resolve(cfg, style_dim=128 if variant == "prism" else None).to_dict())
    old = flatten_hparams(saved)
    assert {k: effective.get(k, "<missing>") for k in old} == old
    # what the run predates is at the value it trained with: off / the then only behaviour
    newer = {k: effective[k] for k in set(effective) - set(old)}
    assert newer == {k: v for k, v in flatten_hparams(TrainConfig().to_dict()).items() if k in newer}
    # and the saved config itself validates as a TrainConfig (the evaluation of older checkpoints reads it)
    ppo = TrainConfig.from_dict(saved).ppo
    assert {k: getattr(ppo, k) for k in learner} == learner


# ================================================================== prism-train-encoder
def _composed_encoder(overrides=(), config_name="train_encoder") -> dict:
    """``conf/<config_name>.yaml`` composed with ``overrides`` and resolved."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import prism_rl.train.encoder_config  # noqa: F401  (registers schema/train_encoder)
    from prism_rl import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return OmegaConf.to_container(compose(config_name=config_name, overrides=list(overrides)), resolve=True)


def test_train_encoder_yaml_composes_to_the_dataclass_defaults_plus_its_documented_differences():
    from prism_rl.train.encoder_config import EncoderTrainConfig, config_from_dict

    composed = _composed_encoder()
    cfg = config_from_dict({**composed, "out_dir": "run"})
    default = EncoderTrainConfig()
    expected = dataclasses.replace(
        default, out_dir="run",
        objective=dataclasses.replace(default.objective, recon_weight=5.0),  # train_encoder.yaml's one weight
        data=dataclasses.replace(default.data, env={"regime": "default"}),
        encoder={"d_model": 64, "heads": 2, "layers": 1, "D": 128, "dropout": 0.0, "ffn_dim": 128,
                 "head_hidden": 128, "decoder_hidden": 128, "regressor_hidden": 64},
        model={"name": "prism", "row": "full", "label": "Full Model (PRISM)"})
    assert cfg == expected
    # every field is in the composed config: data holds the dataset's fields and the trainer's two switches
    assert set(composed) == {f.name for f in dataclasses.fields(EncoderTrainConfig)} - {"build_if_missing",
                                                                                       "overwrite_data"}
    from prism_rl.data import InteractionDataConfig

    assert set(composed["data"]) == {f.name for f in dataclasses.fields(InteractionDataConfig)} | {
        "build_if_missing", "overwrite"}
    overridden = config_from_dict({**_composed_encoder(["data.stride=5", "eval.rank_subset=100", "log.every_steps=7",
                                                        "data.build_if_missing=true"]), "out_dir": "run"})
    assert (overridden.data.stride, overridden.eval.rank_subset, overridden.log.every_steps) == (5, 100, 7)
    assert overridden.build_if_missing


def test_prism_build_interactions_composes_the_file_without_the_trainers_schema():
    """The dataset builder (a lower layer than the trainer) reads the data: section; the trainer's schema
    is named `optional`, so the file composes without it, to the same dataset config, and the data:
    section is still schema/interaction_data: every field (nested behaviour included) overrides without
    `+`, and an unknown one is refused."""
    import subprocess
    import sys

    code = ("import sys, json\nfrom hydra import compose, initialize_config_dir\nfrom omegaconf import OmegaConf\n"
            "from prism_rl import CONF_DIR\nfrom prism_rl.data.interactions import _build_config\n"
            "with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):\n"
            "    v = OmegaConf.to_container(compose('train_encoder', overrides=['data.path=/nonexistent/ds']), resolve=True)\n"
            "    t = compose('train_encoder', overrides=['data.behaviour.epsilon=0.25', 'data.max_env_steps=7'])\n"
            "    print(t.data.behaviour.epsilon, t.data.max_env_steps, t.data.overwrite)\n"
            "    try:\n"
            "        compose('train_encoder', overrides=['data.bogus=1'])\n"
            "    except Exception as err:\n"
            "        print('refused', 'bogus' in str(err))\n"
            "assert 'prism_rl.train.encoder_config' not in sys.modules\n"
            "print(json.dumps(_build_config(v)[0].generation_dict(), default=str))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    assert lines[-3].split() == ["0.25", "7", "False"] and lines[-2].split() == ["refused", "True"]
    from prism_rl.data.interactions import _build_config

    with_schema = _build_config(_composed_encoder(["data.path=/nonexistent/ds"]))[0].generation_dict()
    assert json.loads(out.stdout.strip().splitlines()[-1]) == json.loads(json.dumps(with_schema, default=str))


# ================================================================== prism-rl headroom
def _composed_headroom(overrides=()) -> dict:
    import prism_rl.headroom.probe  # noqa: F401  (registers schema/headroom)
    from prism_rl import register_resolvers

    register_resolvers()
    return _composed_encoder(overrides, config_name="headroom")


def test_headroom_yaml_composes_to_the_dataclass_defaults_plus_the_env_group():
    from prism_rl.headroom.planner import PlannerConfig
    from prism_rl.headroom.probe import HeadroomConfig

    composed = _composed_headroom()
    assert (composed["sweep_name"], composed["cell"]) == ("default", "true_train")
    cfg = HeadroomConfig.from_dict({k: v for k, v in composed.items() if k not in ("sweep_name", "cell")})
    default = HeadroomConfig()
    assert cfg == dataclasses.replace(default, env={**composed["env"], "setting": "train", "regime": "default"})
    assert cfg.planner == PlannerConfig()
    overridden = _composed_headroom(["planner.visibility=unknown", "planner.horizon=10", "episodes=5"])
    assert (overridden["planner"]["visibility"], overridden["planner"]["horizon"], overridden["episodes"]) == (
        "unknown", 10, 5)
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="bogus"):
        _composed_headroom(["planner.bogus=1"])
