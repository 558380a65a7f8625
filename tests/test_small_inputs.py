"""The last bad inputs: integer fields take numpy integers like Python ones, CUDA without CUDA, empty
dataset splits, negative rollout lengths, the quickstart's values and files."""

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


def test_rollout_called_from_python_refuses_bad_counts():
    from prism_rl.cli import rollout

    with pytest.raises(ConfigError, match=r"rollout: steps=-1 must be an integer >= 1; seed=-2 must be an integer >= 0"):
        rollout("train", 2, -1, -2)
    with pytest.raises(ConfigError, match=r"num_envs=2\.0 must be an integer >= 1"):
        rollout("train", 2.0, 5, 0)


@pytest.mark.parametrize("args, message", [
    (["shipped.episodes=-1"], "shipped.episodes=-1 must be an integer >= 1"),
    (["shipped.episodes=0"], "shipped.episodes=0 must be an integer >= 1"),
    (["demo.policy_frames=0"], "demo.policy_frames=0 must be an integer >= 1"),
    (["shipped.episodes=1.5"], "shipped.episodes=1.5 must be an integer"),
    (["shipped.seeds=3"], "shipped.seeds=3 must be a list of integers"),
    (["shipped.variants=[random]"], "shipped.variants=('random',) must be a non-empty list of height, prism"),
    (["--regime", "crowded"], "regime='crowded' unknown; allowed: default, paper"),
    (["demo.eval_settings=[crowded]"], "demo.eval_settings=('crowded',) must be a non-empty list of train, "),
    (["demo.render=maybe"], "demo.render='maybe' must be true or false"),
    (["workers=0"], "workers=0 must be an integer >= 1"),
    (["shipped.episodes=[1"], "override 'shipped.episodes=[1': its value is not valid YAML"),
    (["shipped.checkpoints=/nonexistent"], "shipped.checkpoints='/nonexistent': /nonexistent is not a folder"),
    (["shipped.encoder=/nonexistent.pt"], "shipped checkpoints missing: /nonexistent.pt"),
    (["shipped.reference=/nonexistent.csv"], "shipped.reference='/nonexistent.csv': /nonexistent.csv is not a file"),
    (["--out", "a_file"], "out='a_file': {cwd}/a_file is a file, not a folder"),
    (["--out", "a_file/sub"], "out='a_file/sub': {cwd}/a_file is a file, not a folder"),
    (["--out", "users"], "out='users': {cwd}/users exists, holds files and was not made by prism-rl quickstart"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_prism_rl_quickstart_refuses_bad_values_before_writing_anything(args, message, tmp_path, monkeypatch, capsys):
    from prism_rl.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("a user's file")
    (tmp_path / "users").mkdir()
    (tmp_path / "users" / "notes.txt").write_text("a user's notes")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    with pytest.raises(SystemExit) as exit_info:
        main(["quickstart", *args])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"prism-rl quickstart: error: {message.format(cwd=tmp_path)}" in err, err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # nothing written
    assert (tmp_path / "a_file").read_text() == "a user's file"
