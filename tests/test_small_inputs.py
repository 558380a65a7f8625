"""The last bad inputs: integer fields take numpy integers like Python ones, CUDA without CUDA, empty
dataset splits, negative rollout lengths."""

from __future__ import annotations


import numpy as np
import pytest

from prism_rl.validation import ConfigError, MachineError


@pytest.mark.parametrize("value", [90, 90.0, np.int64(90), np.int32(90), np.float64(90.0)],
                         ids=["int", "float", "int64", "int32", "float64"])
def test_an_integer_field_takes_any_integral_number(value):
    from prism_rl.sim import make_config

    assert make_config("train", lidar_rays=value).lidar_rays == 90


@pytest.mark.parametrize("value, message", [(90.5, "lidar_rays=90.5 must be an integer"),
                                            (np.float64(90.5), "must be an integer"),
                                            (np.bool_(True), "must be an integer"),
                                            (True, "lidar_rays=True must be an integer")])
def test_an_integer_field_refuses_the_rest(value, message):
    from prism_rl.sim import make_config

    with pytest.raises(ConfigError, match=message):
        make_config("train", lidar_rays=value)


def test_crowd_nav_env_on_cuda_without_cuda_is_one_clear_error(monkeypatch):
    import torch

    from prism_rl.envs import CrowdNavEnv

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(MachineError, match=r"device='cuda' but this machine has no CUDA device"):
        CrowdNavEnv(num_envs=1, device="cuda")


@pytest.mark.parametrize("split", [(1.0, 0.0, 0.0), (0.9, 0.1, 0.0)])
def test_a_dataset_split_of_zero_is_refused(split):
    from prism_rl.data.interactions import InteractionDataConfig

    with pytest.raises(ConfigError, match=r"split=\(.*\) must be three fractions \(train, val, test\) > 0"):
        InteractionDataConfig(split=split).validate()


@pytest.mark.parametrize("args, message", [
    (["--steps", "-1"], "argument --steps: -1 must be an integer >= 1"),
    (["--steps", "0"], "argument --steps: 0 must be an integer >= 1"),
    (["--num-envs", "0"], "argument --num-envs: 0 must be an integer >= 1"),
    (["--seed", "-3"], "argument --seed: -3 must be an integer >= 0"),
    (["--setting", "crowded"], "argument --setting: invalid choice: 'crowded'"),
])
def test_prism_rl_rollout_refuses_bad_values(args, message, capsys):
    from prism_rl.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["rollout", *args])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
