"""prism-rl as a package: the core imports no optional dependency, the configs ship as ``prism_rl.conf``,
the metadata is consistent (one version, the licence, ``py.typed``, every package listed), a bad
``--config-dir`` is refused before any work, and a missing extra is named in one line.

(CI, ``.ci/run``, also builds the wheel, installs it into fresh virtual environments and runs the
commands from an empty directory.)"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = (ROOT / "pyproject.toml").read_text()

#: optional dependencies (the sim / train extras) that the core must never import
NOT_CORE = ("pybullet", "pyrvo", "hydra", "omegaconf", "gymnasium", "tensorboard", "matplotlib", "sklearn")


def _pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    return tomllib.loads(PYPROJECT)


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_core_imports_no_optional_dependency():
    loaded = json.loads(_python(
        "import json, sys\n"
        "import prism_rl, prism_rl.keys, prism_rl.transforms, prism_rl.models\n"
        f"print(json.dumps(sorted(m for m in {NOT_CORE!r} if m in sys.modules)))\n"))
    assert loaded == []


def test_core_dependencies_are_the_core_imports():
    deps = {re.split(r"[<>=!~;\[ ]", d, maxsplit=1)[0] for d in _pyproject()["project"]["dependencies"]}
    assert deps == {"torch", "torchrl", "tensordict", "numpy", "numba"}


def test_gymnasium_id_is_registered_without_a_core_import_of_gymnasium():
    out = _python(
        "import gymnasium, prism_rl\n"
        "print('prism_rl/CrowdNav-v0' in gymnasium.registry)\n")
    assert out.strip() == "True"
    out = _python(  # prism_rl first: the module-qualified id imports the env module, which registers it
        "import prism_rl, gymnasium\n"
        "env = gymnasium.make('prism_rl.gym_env:prism_rl/CrowdNav-v0')\n"
        "print(type(env.unwrapped).__name__)\n")
    assert out.strip() == "CrowdNavGymEnv"


def test_configs_are_the_packaged_tree():
    import prism_rl

    conf = prism_rl.config_dir()
    assert (conf / "train.yaml").is_file() and (conf / "quickstart" / "smoke.yaml").is_file()
    assert conf.resolve() == (ROOT / "conf").resolve()  # a checkout (editable install) reads conf/ in place
    assert prism_rl.CONF_DIR == conf
    config = _pyproject()["tool"]["setuptools"]
    assert config["package-dir"] == {"prism_rl.conf": "conf"}
    assert set(config["package-data"]["prism_rl.conf"]) == {"*.yaml", "**/*.yaml"}
    # everything under conf/ is a YAML config (anything else would be left out of the wheel) or its __init__.py
    files = [p for p in (ROOT / "conf").rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    assert [p for p in files if p.suffix != ".yaml"] == [ROOT / "conf" / "__init__.py"]


def test_every_package_is_listed():
    found = sorted(".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "prism_rl").rglob("__init__.py"))
    assert sorted(_pyproject()["tool"]["setuptools"]["packages"]) == sorted([*found, "prism_rl.conf"])


def test_one_version_licence_and_typing_marker():
    import importlib.metadata

    import prism_rl

    project = _pyproject()["project"]
    assert "version" in project["dynamic"] and "version" not in project
    assert _pyproject()["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "prism_rl.__version__"}
    assert importlib.metadata.version("prism-rl") == prism_rl.__version__
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    licence = (ROOT / "LICENSE").read_text()
    assert licence.startswith("MIT License") and "the prism-rl authors" in licence
    assert (ROOT / "prism_rl" / "py.typed").is_file()
    assert "py.typed" in _pyproject()["tool"]["setuptools"]["package-data"]["prism_rl"]


def test_hydra_through_its_public_api_only():
    internal = [p for p in (ROOT / "prism_rl").rglob("*.py") if "hydra._internal" in p.read_text()]
    assert internal == []
    hydra = [d for d in _pyproject()["project"]["optional-dependencies"]["train"] if d.startswith("hydra-core")]
    assert hydra and "<1.4" in hydra[0], hydra


def test_test_extra_installs_every_extra_the_tests_use():
    extras = _pyproject()["project"]["optional-dependencies"]
    assert "prism-rl[train,launchers]" in extras["test"]
    assert "prism-rl[sim]" in extras["train"]


def test_readme_install_line_is_unchanged_and_has_cpu_and_cuda_lines():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Install"):readme.index("## Test")]
    assert re.search(r"## Install\n\n```bash\npip install torch==2.13.0 -e \"\.\[test\]\"\n```", section)
    assert "--index-url https://download.pytorch.org/whl/cpu" in section
    assert "CUDA" in section


# ------------------------------------------------------------------------------------- --config-dir
def test_config_dir_check_names_the_value_and_what_was_expected(tmp_path):
    from prism_rl.launch import check_config_dir

    with pytest.raises(FileNotFoundError, match=r"--config-dir='.*nowhere': .* is not a folder"):
        check_config_dir(tmp_path / "nowhere", "train")
    with pytest.raises(ValueError, match=r"holds neither train\.yaml nor any of the config groups "
                                         r"env/, regime/, policy/, ppo/, hydra/"):
        check_config_dir(tmp_path, "train")
    (tmp_path / "env").mkdir()
    assert check_config_dir(tmp_path, "train") == tmp_path  # one group of its own; the packaged ones fill in
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "evaluate.yaml").write_text("defaults:\n  - env: train\n")
    assert check_config_dir(mine, "evaluate") == mine


def test_bad_config_dir_is_refused_before_anything_is_written(tmp_path, capsys):
    from prism_rl.launch import hydra_app

    def never(*args):
        pytest.fail("the job ran")

    with pytest.raises(SystemExit) as exit_:
        hydra_app("prism-train", "train", lambda values, job_dir: values, never,
                  ["--config-dir", str(tmp_path), f"hydra.run.dir={tmp_path / 'run'}"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"prism-train: error: --config-dir='{tmp_path}' holds neither train.yaml" in err
    assert list(tmp_path.iterdir()) == []


def test_user_config_dir_adds_to_the_packaged_configs(tmp_path):
    """A --config-dir with one new group option: the packaged configs fill in the rest."""
    (tmp_path / "env").mkdir()
    (tmp_path / "env" / "mine.yaml").write_text("setting: more_crowded\n")
    out = subprocess.run([sys.executable, "-m", "prism_rl.train.ppo", "--config-dir", str(tmp_path), "env=mine",
                          "--cfg", "job"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "setting: more_crowded" in out.stdout and "policy:" in out.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["env"]  # --cfg job writes nothing


# --------------------------------------------------------------------------------- missing extras
def test_a_missing_extra_is_named_in_one_line(monkeypatch):
    import importlib

    from prism_rl import commands

    def no_hydra(name):
        raise ModuleNotFoundError("No module named 'hydra'", name="hydra")

    monkeypatch.setattr(importlib, "import_module", no_hydra)
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(SystemExit) as exit_:
        commands.run("prism-train", "prism_rl.train.ppo:main")
    assert str(exit_.value) == ("prism-train: needs hydra, which is not installed; it comes with prism-rl's 'train' "
                                "extra: pip install 'prism-rl[train]'")


def test_other_import_errors_propagate(monkeypatch):
    import importlib

    from prism_rl import commands

    def broken(name):
        raise ModuleNotFoundError("No module named 'prism_rl.nothing'", name="prism_rl.nothing")

    monkeypatch.setattr(importlib, "import_module", broken)
    with pytest.raises(ModuleNotFoundError, match="prism_rl.nothing"):
        commands.run("prism-train", "prism_rl.train.ppo:main")


def test_every_console_script_runs_through_commands():
    import prism_rl.commands as commands

    scripts = _pyproject()["project"]["scripts"]
    assert scripts and all(target.startswith("prism_rl.commands:") for target in scripts.values())
    assert all(callable(getattr(commands, target.split(":")[1])) for target in scripts.values())
