"""The pre-flight of every Hydra command (:mod:`prism_rl.launch`): a Hydra callback that refuses a bad
job before Hydra writes anything, for any sweeper and launcher, while what depends on the machine
(CUDA, CPU cores) is checked in the job, on the machine that runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: a launcher that records the jobs it is given instead of running them (as a cluster's would submit
#: them), and a sweeper that picks its jobs while it runs (as Optuna does): Hydra finds plugins in the
#: ``hydra_plugins`` namespace package
PLUGINS = '''
import json, os
from pathlib import Path

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.plugins import Plugins
from hydra.core.utils import JobReturn, JobStatus
from hydra.plugins.launcher import Launcher
from hydra.plugins.sweeper import Sweeper


class RecordingLauncher(Launcher):
    def setup(self, *, hydra_context, task_function, config):
        self.config = config

    def launch(self, job_overrides, initial_job_idx):
        returns = []
        with open(os.environ["PRISM_TEST_SUBMITTED"], "a") as out:
            for job in job_overrides:
                out.write(json.dumps(list(job)) + "\\n")
                ret = JobReturn()
                ret.status, ret._return_value = JobStatus.COMPLETED, None
                returns.append(ret)
        return returns


class FirstValueSweeper(Sweeper):
    """Runs one job: the first value of each sweep (the jobs are not known before it runs)."""

    def __init__(self, **kwargs):
        pass

    def setup(self, *, hydra_context, task_function, config):
        self.config = config
        self.launcher = Plugins.instance().instantiate_launcher(
            hydra_context=hydra_context, task_function=task_function, config=config)

    def sweep(self, arguments):
        Path(str(self.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
        job = []
        for o in OverridesParser.create().parse_overrides(arguments):
            value = next(iter(o.sweep_string_iterator())) if o.is_sweep_override() else o.get_value_element_as_str()
            job.append(f"{o.get_key_element()}={value}")
        return [self.launcher.launch([job], initial_job_idx=0)]
'''

#: a command run as on a machine without CUDA
NO_CUDA = '''
import sys, torch
torch.cuda.is_available = lambda: False
from prism_rl.commands import main
main(sys.argv[1:])
'''


def _plugins(tmp_path: Path) -> Path:
    folder = tmp_path / "plugins"
    (folder / "hydra_plugins" / "prism_test_plugins").mkdir(parents=True, exist_ok=True)
    (folder / "hydra_plugins" / "prism_test_plugins" / "__init__.py").write_text(PLUGINS)
    return folder


def _run_without_cuda(tmp_path: Path, argv: list[str]) -> subprocess.CompletedProcess:
    work = tmp_path / "work"
    work.mkdir(exist_ok=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(_plugins(tmp_path)), str(ROOT)]),
           "PRISM_TEST_SUBMITTED": str(tmp_path / "submitted.jsonl")}
    return subprocess.run([sys.executable, "-c", NO_CUDA, *argv], capture_output=True, text=True, timeout=300,
                          cwd=work, env=env)


LAUNCHER = "hydra.launcher._target_=hydra_plugins.prism_test_plugins.RecordingLauncher"
SWEEPER = "hydra.sweeper._target_=hydra_plugins.prism_test_plugins.FirstValueSweeper"


def _files(path: Path) -> list[Path]:
    return sorted(path.rglob("*"))


def test_a_sweep_with_one_bad_value_is_refused_before_anything_is_written(tmp_path, capsys):
    from prism_rl.eval.cli import eval_main

    with pytest.raises(SystemExit) as exit_:
        eval_main(["-m", "variant=goal", "seed=0,1", "episodes=2,-1", f"outputs={tmp_path / 'out'}"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "prism-eval: error: episodes=-1 must be an integer >= 1 (job variant=goal seed=0 episodes=-1" in err
    assert "(nothing was written)" in err and "Traceback" not in err
    assert _files(tmp_path) == []


def test_the_sweepers_own_params_are_checked_too(tmp_path, capsys):
    """``hydra.sweeper.params`` in a config of the user's (``--config-dir``) sweeps like the command line."""
    from prism_rl.eval.cli import eval_main

    configs = tmp_path / "configs"
    (configs / "hydra" / "sweeper").mkdir(parents=True)
    (configs / "hydra" / "sweeper" / "swept.yaml").write_text("defaults:\n  - basic\nparams:\n  episodes: 2,0\n")
    before = _files(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        eval_main(["-m", "--config-dir", str(configs), "variant=goal", "hydra/sweeper=swept",
                   f"outputs={tmp_path / 'out'}"])
    assert exit_.value.code == 2
    assert "prism-eval: error: episodes=0 must be an integer >= 1 (job episodes=0" in capsys.readouterr().err
    assert _files(tmp_path) == before


def test_an_override_that_interpolates_a_swept_key_is_checked_with_each_jobs_value(tmp_path):
    """``episodes=${seed}`` over ``seed=1,2``: the pre-flight checks each job with its own seed (1 and
    2), not the sweep's default (0, which ``episodes`` refuses), and the jobs run with those values."""
    from prism_rl.eval.cli import eval_main

    eval_main(["-m", "variant=goal", "seed=1,2", "episodes=${seed}", f"outputs={tmp_path / 'out'}"])
    for seed in (1, 2):
        summary = json.loads((tmp_path / "out" / "table2" / f"goal_none_train_seed{seed}" / "summary.json").read_text())
        assert summary["episodes"] == seed


def test_a_bad_override_hydra_cannot_compose_is_exit_2_and_writes_nothing(tmp_path, capsys):
    from prism_rl.eval.cli import eval_main

    with pytest.raises(SystemExit) as exit_:
        eval_main(["-m", "variant=goal", "env=train,nowhere", f"outputs={tmp_path / 'out'}"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "Could not find 'env/nowhere'" in err and "prism-eval: error:" in err
    assert _files(tmp_path) == []


@pytest.mark.parametrize("command", ["eval", "train"])
@pytest.mark.parametrize("multirun", [False, True])
def test_the_cuda_check_runs_only_inside_the_job(command, multirun, tmp_path, capsys, monkeypatch):
    """On a machine without CUDA, ``device=cuda`` passes the pre-flight and fails in the job, on the
    machine that runs it: one line, exit 2, what Hydra wrote removed again."""
    import torch
    from hydra.core.hydra_config import HydraConfig

    checked = []

    def is_available() -> bool:  # records where it is asked: inside a job (Hydra's job dir exists) or not
        checked.append(HydraConfig.initialized() and Path(HydraConfig.get().runtime.output_dir).is_dir())
        return False

    monkeypatch.setattr(torch.cuda, "is_available", is_available)
    if command == "eval":
        from prism_rl.eval.cli import eval_main as main

        argv = ["variant=goal", "episodes=2", "device=cuda", f"outputs={tmp_path / 'out'}"]
    else:
        from prism_rl.train.ppo import main

        argv = ["device=cuda", f"hydra.run.dir={tmp_path / 'run'}", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    with pytest.raises(SystemExit) as exit_:
        main(["-m", *argv] if multirun else argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"prism-{command}: error: device='cuda' but this machine has no CUDA device" in err
    assert "Traceback" not in err
    assert checked and all(checked), checked  # asked in the job only
    assert _files(tmp_path) == []


def test_a_cuda_job_is_submitted_from_a_machine_without_cuda(tmp_path):
    """The README's cluster recipe from a CPU-only login node: composed, checked, handed to the launcher."""
    out = _run_without_cuda(tmp_path, ["train", "-m", "seed=0,1", "device=cuda", LAUNCHER,
                                       f"hydra.sweep.dir={tmp_path / 'sweep'}"])
    assert out.returncode == 0, out.stderr
    submitted = [json.loads(line) for line in (tmp_path / "submitted.jsonl").read_text().splitlines()]
    assert [job[:2] for job in submitted] == [["seed=0", "device=cuda"], ["seed=1", "device=cuda"]]
    assert "error" not in out.stderr


def test_a_bad_value_is_refused_before_submission(tmp_path):
    out = _run_without_cuda(tmp_path, ["train", "-m", "seed=0,-1", "device=cuda", LAUNCHER,
                                       f"hydra.sweep.dir={tmp_path / 'sweep'}"])
    assert out.returncode == 2
    assert "prism-rl train: error: seed=-1 must be an integer >= 0 (job seed=-1 device=cuda" in out.stderr
    assert not (tmp_path / "submitted.jsonl").exists() and not (tmp_path / "sweep").exists()
    assert _files(tmp_path / "work") == []


def test_a_file_missing_here_is_left_to_a_launcher_that_runs_elsewhere(tmp_path):
    """A file the job reads that may exist only where the jobs run (here: the checkpoint ``resume=true``
    continues): a warning here, the job checks it there; with a launcher that runs the jobs here it is
    refused before anything is written."""
    argv = ["train", "-m", "resume=true", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    out = _run_without_cuda(tmp_path, [*argv, LAUNCHER])
    assert out.returncode == 0, out.stderr
    logged = out.stdout + out.stderr  # Hydra's console handler
    assert "resume=true but there is no checkpoint to continue" in logged
    assert "the job checks it on the machine that runs it" in logged
    assert len((tmp_path / "submitted.jsonl").read_text().splitlines()) == 1
    (tmp_path / "submitted.jsonl").unlink()
    local = _run_without_cuda(tmp_path, argv)
    assert local.returncode == 2
    assert "prism-rl train: error: resume=true but there is no checkpoint to continue" in local.stderr
    assert not (tmp_path / "submitted.jsonl").exists()
    assert "(nothing was written)" in local.stderr


@pytest.mark.parametrize("argv,message", [
    (["train", "-m", "policy=prism", "encoder.checkpoint=/cluster/enc.pt"],
     "encoder.checkpoint='/cluster/enc.pt': no such file"),
    (["eval", "-m", "variant=height", "checkpoint=/cluster/final.pt"], "checkpoint='/cluster/final.pt': no such file"),
])
def test_config_values_naming_files_missing_here_are_left_to_a_launcher_that_runs_elsewhere(tmp_path, argv, message):
    """A config value that names a file only the compute node has (the encoder of policy=prism, the
    checkpoint prism-eval reads): submitted with a warning; refused before anything is written with a
    launcher that runs the jobs here; refused when anything else is wrong too."""
    out = _run_without_cuda(tmp_path, [*argv, f"hydra.sweep.dir={tmp_path / 'sweep'}", LAUNCHER])
    assert out.returncode == 0, out.stderr
    assert message in out.stdout + out.stderr and "the job checks it on the machine that runs it" in out.stdout + out.stderr
    assert len((tmp_path / "submitted.jsonl").read_text().splitlines()) == 1
    (tmp_path / "submitted.jsonl").unlink()
    local = _run_without_cuda(tmp_path, [*argv, f"hydra.sweep.dir={tmp_path / 'sweep'}"])
    assert local.returncode == 2 and message in local.stderr
    also_bad = _run_without_cuda(tmp_path, [*argv, "seed=-1", f"hydra.sweep.dir={tmp_path / 'sweep2'}", LAUNCHER])
    assert also_bad.returncode == 2 and "seed=-1" in also_bad.stderr
    assert not (tmp_path / "submitted.jsonl").exists() and not (tmp_path / "sweep2").exists()


def test_a_sweeper_that_picks_its_jobs_while_it_runs_is_checked_value_by_value(tmp_path):
    """Another sweeper than Hydra's basic one: each value of each discrete sweep is checked before it
    starts, so a bad one is refused with nothing written."""
    argv = ["eval", "-m", SWEEPER, LAUNCHER, "variant=goal", "seed=0,1", f"outputs={tmp_path / 'out'}"]
    out = _run_without_cuda(tmp_path, [*argv, "episodes=2,-1"])
    assert out.returncode == 2
    assert "prism-rl eval: error: episodes=-1 must be an integer >= 1" in out.stderr
    assert _files(tmp_path / "work") == [] and not (tmp_path / "out").exists()
    out = _run_without_cuda(tmp_path, [*argv, "episodes=2,3"])
    assert out.returncode == 0, out.stderr
    assert [json.loads(line) for line in (tmp_path / "submitted.jsonl").read_text().splitlines()] == [
        ["variant=goal", "seed=0", f"outputs={tmp_path / 'out'}", "episodes=2"]]


def test_commands_that_only_print_start_no_preflight(tmp_path):
    out = _run_without_cuda(tmp_path, ["eval", "device=cuda", "--cfg", "job"])
    assert out.returncode == 0, out.stderr
    assert "device: cuda" in out.stdout
    assert _files(tmp_path / "work") == []
