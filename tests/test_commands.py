"""One front door (:mod:`prism_rl.commands`): ``prism-rl <verb>`` for every command, ``--help`` at both
levels, the older names as aliases of the same commands, and a clear refusal of an unknown verb."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from prism_rl.commands import ALIASES, COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]

#: what the README documents as the verbs of ``prism-rl``
VERBS = ["rollout", "quickstart", "build-interactions", "train-encoder", "encoder-report", "encoder-stats", "train",
         "eval", "report", "publish", "headroom", "headroom-report", "bench"]


def test_every_command_is_a_verb_and_every_target_exists():
    assert list(COMMANDS) == VERBS
    for verb, command in COMMANDS.items():
        module, _, name = command.target.partition(":")
        assert callable(getattr(importlib.import_module(module), name)), verb
        if command.config is not None:
            assert (ROOT / "conf" / f"{command.config}.yaml").is_file(), verb


def test_help_lists_every_verb_and_alias(capsys):
    main(["--help"])
    out = capsys.readouterr().out
    for verb, command in COMMANDS.items():
        assert f"  {verb} " in out and command.summary in out
    for alias, verb in ALIASES.items():
        assert alias in out and f"= prism-rl {verb}" in out


@pytest.mark.parametrize("verb", VERBS)
def test_every_verb_has_its_own_help(verb, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        main([verb, "--help"])
        code = 0
    except SystemExit as exit_:  # argparse's and Hydra's --help exit 0
        code = exit_.code
    assert code == 0
    out = capsys.readouterr().out
    assert "usage" in out.lower() or "== Configuration groups ==" in out
    assert list(tmp_path.iterdir()) == []  # help writes nothing


@pytest.mark.parametrize("verb, groups", [("train", ["env:", "policy:", "ppo:", "regime:"]),
                                          ("eval", ["env:", "regime:"]),
                                          ("train-encoder", ["objective:", "model:"]),
                                          ("headroom", ["env:"])])
def test_a_hydra_verbs_help_lists_its_config_groups(verb, groups, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([verb, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert f"prism-{verb} is powered by Hydra" in out or f"prism-rl {verb} is powered by Hydra" in out
    section = out[out.index("== Configuration groups =="):out.index("== Config ==")]
    for group in groups:
        assert group in section, (group, section)
    assert "height" in section and "more_crowded" in section


def test_an_unknown_verb_is_refused_naming_the_close_ones(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["trian"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "prism-rl: error: unknown verb 'trian' (did you mean train" in err
    assert "allowed: rollout, quickstart" in err


def test_the_old_names_are_the_same_commands():
    import prism_rl.commands as commands

    scripts = {name: target.split(":")[1] for name, target in
               __import__("tomllib").loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"].items()}
    assert scripts.pop("prism-rl") == "prism_rl"
    for name, function in scripts.items():
        assert ALIASES[name] in COMMANDS and function == name.replace("-", "_")
        assert callable(getattr(commands, function))


def test_a_verb_runs_its_command(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["rollout", "--steps", "-1"])
    assert exit_.value.code == 2
    assert "-1 must be an integer >= 1" in capsys.readouterr().err
    main(["rollout", "--num-envs", "1", "--steps", "5"])
    assert "random policy, setting=train, 1 envs x 5 steps" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["-m", "prism_rl", "bench", "--help"], ["-m", "prism_rl.bench", "--help"],
                                  ["-m", "prism_rl.eval.publish", "--help"], ["-m", "prism_rl.eval.report", "--help"]])
def test_module_entry_points_still_run(argv, tmp_path):
    out = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "usage" in out.stdout
    assert list(tmp_path.iterdir()) == []


def test_an_unknown_benchmark_is_refused(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "nothing"])
    assert exit_.value.code == 2
    assert "prism-rl bench: error: unknown benchmark 'nothing'" in capsys.readouterr().err


def test_errors_name_the_command_as_it_was_typed(capsys, monkeypatch):
    """A refusal names the verb under the front door, the alias under the alias, and the alias's name
    again when the command's function is called directly (nothing is left behind between calls)."""
    from prism_rl import commands
    from prism_rl.train.ppo import main as train_main

    for argv, prefix in ((["train", "seed=-1"], "prism-rl train: error: seed=-1"),
                         (["bench", "robustness", "--configs", "nope"], "prism-rl bench robustness: error: --configs")):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        err = capsys.readouterr().err + str(exit_.value.code)
        assert prefix in err, err
    monkeypatch.setattr(sys, "argv", ["prism-train", "seed=-1"])
    with pytest.raises(SystemExit):
        commands.prism_train()
    assert "prism-train: error: seed=-1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train_main(["seed=-1"])
    assert "prism-train: error: seed=-1" in capsys.readouterr().err
    assert commands.invoked_as("train", "default") == "default"
