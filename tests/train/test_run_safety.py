"""Runs that survive a second process, kills at any moment and torn logs: what a user sees (exit
status, message, files on disk)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from test_policy_training import fake_env_factory, tiny_config

from prism_rl.runlock import LOCK_NAME, RunDirLocked, RunLock, lock_holder
from prism_rl.train.checkpoint import load_policy_checkpoint
from prism_rl.train.ppo import PolicyTrainer, train

HERE = str(Path(__file__).resolve().parent)


def _refused(main, argv, tmp_path, capsys) -> str:
    """Run a command in-process; it must exit with status 2 in the pre-flight and write nothing."""
    from prism_rl import launch

    def never(*args, **kwargs):
        pytest.fail(f"{argv}: the pre-flight let it through; Hydra started the job")

    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.MonkeyPatch.context() as mp, pytest.raises(SystemExit) as exit_info:
        mp.setattr(launch, "run_job_task", never)
        main(argv)
    assert exit_info.value.code == 2
    after = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before, "a refused command wrote files"
    return capsys.readouterr().err


_HOLDER = """
import sys, time
sys.path.insert(0, {here!r})
from test_policy_training import fake_env_factory, tiny_config
from prism_rl.train.ppo import PolicyTrainer
trainer = PolicyTrainer(tiny_config("height", run_name="locked"), {run_dir!r}, fake_env_factory)
print("ready", flush=True)
time.sleep(600)
"""


@pytest.fixture
def holder(tmp_path):
    """A live ``PolicyTrainer`` in another process holding ``tmp_path / 'run'``; SIGKILLed at the end."""
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER.format(here=HERE, run_dir=str(run_dir))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "ready", proc.stderr.read()[-2000:]
        yield run_dir, proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


def test_a_second_prism_train_on_a_run_in_use_is_refused_and_a_killed_ones_lock_is_taken_over(holder, tmp_path,
                                                                                              capsys, caplog):
    from prism_rl.train.ppo import main

    run_dir, proc = holder
    assert (run_dir / LOCK_NAME).is_file()
    for resume in ("false", "auto"):
        err = _refused(main, [f"hydra.run.dir={run_dir}", f"resume={resume}"], tmp_path, capsys)
        assert f"prism-train: error: {run_dir} is in use by prism-train (pid {proc.pid} on " in err, err
        assert "choose another run_name" in err
    # in the same process as well (programmatic use), before anything is built
    with pytest.raises(RunDirLocked, match=f"in use by prism-train \\(pid {proc.pid}"):
        PolicyTrainer(tiny_config("height", run_name="locked"), run_dir, fake_env_factory)

    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (run_dir / LOCK_NAME).is_file()  # left behind, and free
    assert lock_holder(run_dir) is None
    metrics = train(tiny_config("height", run_name="locked"), run_dir, env_factory=fake_env_factory)
    assert metrics["frames"] == 64
    assert f"took over the lock left by process {proc.pid} (prism-train), which is no longer running" in caplog.text
    assert not (run_dir / LOCK_NAME).exists()  # a run that ends removes its lock file
    assert (run_dir / "checkpoints" / "final.pt").is_file()


def test_a_second_prism_eval_on_a_job_dir_in_use_is_refused(tmp_path, capsys):
    from prism_rl.eval.cli import eval_main

    job = tmp_path / "job"
    proc = subprocess.Popen([sys.executable, "-c", "import sys, time; from prism_rl.runlock import RunLock; "
                             f"RunLock({str(job)!r}, 'prism-eval').acquire(); print('ready', flush=True); "
                             "time.sleep(600)"], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        err = _refused(eval_main, ["variant=goal", "episodes=2", f"hydra.run.dir={job}"], tmp_path, capsys)
        assert f"prism-eval: error: {job} is in use by prism-eval (pid {proc.pid}" in err
        assert "write elsewhere" in err
    finally:
        proc.kill()
        proc.wait()
    assert lock_holder(job) is None  # the killed holder's lock is free


def test_run_lock_in_one_process():
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "a" / "b"
        with RunLock(folder, "prism-train") as lock:
            assert lock.held and (folder / LOCK_NAME).is_file()
            info = json.loads((folder / LOCK_NAME).read_text())
            assert info["pid"] == os.getpid() and info["command"] == "prism-train"
            with pytest.raises(RunDirLocked, match="already in use by this process"):
                RunLock(folder, "prism-eval").acquire()
            assert lock_holder(folder) is None  # this process's own checks pass
        assert not (folder / LOCK_NAME).exists()


_KILLED_EARLY = """
import os, signal, sys
sys.path.insert(0, {here!r})
from test_policy_training import fake_env_factory, tiny_config
from prism_rl.train.ppo import PolicyTrainer
cfg = tiny_config("height", total_frames=192, checkpoint_every=10, logger="tensorboard", run_name="early")
trainer = PolicyTrainer(cfg, {run_dir!r}, fake_env_factory)
def kill(t):
    if t.updates == 2:  # before the first checkpoint (checkpoint_every=10)
        os.kill(os.getpid(), signal.SIGKILL)
trainer.minibatch_hooks.append(kill)
trainer.train()
"""


def test_resume_auto_starts_a_run_killed_before_its_first_checkpoint_afresh(tmp_path, caplog):
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-c", _KILLED_EARLY.format(here=HERE, run_dir=str(run_dir))],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == -9, proc.stderr[-2000:]
    assert not (run_dir / "checkpoints" / "last.pt").exists()
    assert {"metrics.jsonl", "tb", LOCK_NAME} <= {p.name for p in run_dir.iterdir()}
    # what a kill during a checkpoint write leaves
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    (run_dir / "checkpoints" / ".last.pt.tmp-4242").write_bytes(b"half a checkpoint")
    (run_dir / ".config.json.tmp-4243").write_text("{")

    cfg = dict(total_frames=192, checkpoint_every=10, logger="tensorboard", run_name="early")
    with pytest.raises(FileExistsError, match="pass resume=auto to start it afresh"):
        PolicyTrainer(tiny_config("height", **cfg), run_dir, fake_env_factory)
    assert (run_dir / "metrics.jsonl").exists()  # the refusal removed nothing
    with caplog.at_level("INFO", logger="prism_rl.train.rundir"):
        metrics = train(tiny_config("height", resume="auto", **cfg), run_dir, env_factory=fake_env_factory)
    out = caplog.text  # the run's log (Hydra's job log in a prism-train job)
    assert "holds no checkpoint (the run stopped before its first one): starting it afresh" in out
    assert "removed 2 temporary file(s) of interrupted writes: .config.json.tmp-4243, .last.pt.tmp-4242" in out
    assert metrics["frames"] == 192
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["frames"] for r in rows] == [64, 128, 192]  # the killed run's lines are gone, not mixed in
    assert not list(run_dir.rglob("*.tmp-*"))
    assert load_policy_checkpoint(run_dir / "checkpoints" / "final.pt")["counters"]["updates"] == 3


def test_prism_train_resume_auto_of_a_run_without_checkpoint_passes_the_preflight(tmp_path):
    from prism_rl.train.ppo import check_run_dir

    run_dir = tmp_path / "run"
    (run_dir / "tb").mkdir(parents=True)
    (run_dir / "metrics.jsonl").write_text('{"frames": 64}\n')
    assert check_run_dir(tiny_config("height", resume="auto"), run_dir) is None
    with pytest.raises(FileExistsError, match="holds metrics.jsonl, tb of a run that stopped before its first"):
        check_run_dir(tiny_config("height"), run_dir)
    with pytest.raises(FileNotFoundError, match="resume=true but there is no checkpoint"):
        check_run_dir(tiny_config("height", resume=True), run_dir)


def test_a_torn_last_log_line_is_dropped_on_resume_with_a_warning(tmp_path, caplog):
    run_dir = tmp_path / "run"
    train(tiny_config("height", total_frames=128, eval={"every": 1}), run_dir, env_factory=fake_env_factory)
    for name in ("metrics.jsonl", "eval.jsonl"):  # what a kill during the append leaves
        with open(run_dir / name, "a") as f:
            f.write('{"frames": 192, "updates": 3, "lo')
    caplog.clear()
    metrics = train(tiny_config("height", total_frames=192, eval={"every": 1}, resume=True), run_dir,
                    env_factory=fake_env_factory)
    assert metrics["frames"] == 192
    for name in ("metrics.jsonl", "eval.jsonl"):  # logged (prism_rl.io), a warning
        assert f"warning: {run_dir / name}:3: dropped a torn last line" in caplog.text
        rows = [json.loads(line) for line in (run_dir / name).read_text().splitlines()]
        assert [r["frames"] for r in rows] == [64, 128, 192]


def test_every_log_reader_drops_a_torn_last_line_and_refuses_a_bad_middle_one(tmp_path, caplog):
    from prism_rl.io import read_jsonl
    from prism_rl.train.bench import training_seconds

    path = tmp_path / "metrics.jsonl"
    path.write_text('{"frames": 64, "fps": 64.0}\n{"frames": 128, "fps": 64.0}\n{"frames": 1')
    rows = read_jsonl(path)
    assert [r["frames"] for r in rows] == [64, 128]
    assert f"{path}:3: dropped a torn last line" in caplog.text
    assert training_seconds(rows) > 0
    path.write_text('{"frames": 64}\n{"fra\n{"frames": 192}\n')
    with pytest.raises(ValueError, match=f"{path}:2: not a JSON record"):
        read_jsonl(path)
