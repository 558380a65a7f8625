"""Regimes: one override (`regime=paper`) reaches the simulator through every entry point's config."""

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import MissingConfigException
from omegaconf import OmegaConf

import prism_rl.eval.config  # noqa: F401  (registers schema/evaluate)
import prism_rl.train.config  # noqa: F401  (registers schema/train)
from prism_rl import CONF_DIR
from prism_rl.data.interactions import config_from_dict, regime_argv
from prism_rl.envs import CrowdNavEnv
from prism_rl.eval.report import sweep_regime
from prism_rl.sim import REGIMES, SETTINGS, config_from_mapping, make_config
from prism_rl.validation import ConfigError


def composed(config_name: str, overrides: list[str]) -> dict:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(config_name=config_name, overrides=overrides)
    return OmegaConf.to_container(cfg, resolve=True)


def test_regime_values_apply_under_settings_and_overrides():
    paper = make_config("more_crowded", regime="paper")
    assert (paper.regime, paper.robot_visible_fraction, paper.goal_distance) == ("paper", 0.2, (7.0, 9.0))
    assert paper.num_humans == SETTINGS["more_crowded"]["num_humans"]  # the density setting is kept
    assert make_config("train", regime="paper", robot_visible_fraction=1.0).robot_visible_fraction == 1.0
    default = make_config("train")
    for name, value in REGIMES["default"].items():
        assert getattr(default, name) == value  # the default regime is SimConfig's defaults
    assert CrowdNavEnv(num_envs=1, setting="train", seed=0, regime="paper").config.goal_distance == (7.0, 9.0)


def test_unknown_regime_names_the_field_and_the_choices():
    with pytest.raises(ConfigError, match=r"regime='papr' unknown; allowed: default, paper"):
        make_config("train", regime="papr")
    with pytest.raises(MissingConfigException, match="regime"):
        composed("train", ["regime=papr"])


@pytest.mark.parametrize("config_name,env_path", [("train", "env"), ("evaluate", "env"), ("headroom", "env"),
                                                  ("train_encoder", "data.env")])
def test_one_override_reaches_every_entry_point(config_name, env_path):
    overrides = regime_argv(["regime=paper"]) if config_name == "train_encoder" else ["regime=paper"]
    cfg = composed(config_name, overrides + ["env=more_crowded"] * (env_path == "env"))
    env = OmegaConf.select(OmegaConf.create(cfg), env_path)
    sim = config_from_mapping({"setting": cfg.get("data", {}).get("setting", "train"), **env}
                              if env_path == "data.env" else env)
    assert (sim.regime, sim.robot_visible_fraction, sim.goal_distance) == ("paper", 0.2, (7.0, 9.0))
    # names of what the run writes carry the regime, so nothing from another regime is overwritten
    def checkpoint(c):  # the checkpoint prism-eval looks for: prism-train's run name carries the regime
        from prism_rl.eval.config import EvaluateConfig

        return EvaluateConfig(variant=c["variant"], seed=c["seed"], env=c["env"]).checkpoint_candidates()[0][0]

    names = {"train": lambda c: c["run_name"], "evaluate": lambda c: c["sweep_name"] + " " + checkpoint(c),
             "headroom": lambda c: c["cell"], "train_encoder": lambda c: c["data"]["path"]}
    assert "paper" in names[config_name](cfg)
    default = composed(config_name, [])
    assert "paper" not in names[config_name](default)
    if config_name == "train":
        assert default["run_name"] == "height_train_seed0"  # today's names are unchanged
        assert cfg["run_name"] == "height_more_crowded_paper_seed0"


def test_regime_argv_maps_only_the_regime_override():
    assert regime_argv(["regime=paper", "data.num_samples=10", "-m"]) == [
        "regime@data.env=paper", "data.num_samples=10", "-m"]


def test_default_regime_dataset_matches_a_dataset_built_before_regimes():
    before = config_from_dict({"env": {}}).generation_dict()
    assert config_from_dict({"env": {"regime": "default"}}).generation_dict() == before
    assert config_from_dict({"env": {"regime": "paper"}}).generation_dict() != before


def test_a_report_names_one_regime_and_refuses_a_mix():
    default_job = {"config": {"env": {"setting": "train"}}}
    paper_job = {"regime": "paper", "config": {"env": {"regime": "paper"}}}
    assert sweep_regime([default_job]) == "default"
    assert sweep_regime([paper_job, paper_job], "paper") == "paper"
    with pytest.raises(ValueError, match=r"mixes regimes \['default', 'paper'\]"):
        sweep_regime([default_job, paper_job])
    with pytest.raises(ValueError, match="--regime paper: the sweep's jobs ran in regime 'default'"):
        sweep_regime([default_job], "paper")
