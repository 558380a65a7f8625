"""What a resumed ``collector=sync`` run restores and what it does not (README, "resume").

A run killed and resumed several times at random updates is compared with an uninterrupted run of
the same config:

- every checkpoint restores exactly: right after each resume the trainer's whole state (weights,
  optimiser, LR schedule, counters, return scaler, recent-episode window, torch / numpy / python
  RNGs) equals the killed process's at its last checkpoint; so up to the first kill the run is the
  uninterrupted one, bit for bit (state and every ``metrics.jsonl`` row);
- the episodes in flight are not restored: the first batch after a resume starts a fresh episode in
  every env (the envs are rebuilt from ``SeedSequence([seed, updates])``), so that batch, and the
  weights from there on, differ;
- counters, the LR schedule and the logs continue exactly: one row per update, the same frames and
  learning rate at every update as the uninterrupted run.
"""

from __future__ import annotations

import functools
import json
import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from test_policy_training import fake_env_factory, tiny_config

from prism_rl.train.checkpoint import load_policy_checkpoint
from prism_rl.train.ppo import PolicyTrainer

UPDATES = 8
#: what does not depend on the frames trained on (the clock's fields differ between any two runs)
CLOCK = ("fps", "fps_collect")


class Killed(Exception):
    """Stands for SIGKILL in the middle of an update (after its checkpoint's predecessor was written)."""


def _config(**over):
    # 4 envs x 16 steps per update, episodes of up to 24 steps: most updates end with episodes in flight;
    # reward scaling on, so its running statistics are part of what a resume must restore
    return tiny_config("height", total_frames=UPDATES * 64, checkpoint_every=1,
                       ppo={"reward_scaling": True}, **over)


ENV = functools.partial(fake_env_factory, max_steps=24)


def _state(trainer) -> dict:
    """Everything a checkpoint holds that the next update reads, as plain tensors / values."""
    import copy

    payload = trainer._payload()  # state_dict tensors share the live parameters' storage: copied
    return copy.deepcopy({name: payload[name] for name in
                          ("model", "optimizer", "scheduler", "counters", "episode_window", "rng", "reward_scaler")})


def _equal(a, b) -> bool:
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.shape == b.shape
                and a.dtype == b.dtype and bool(torch.equal(a, b)))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    return a == b


def _watch(trainer, states: dict, first_steps: dict) -> None:
    """Record the trainer's state after each update (at each checkpoint) and which envs start an
    episode at the first step of each batch (``is_init``)."""
    save, add = trainer.save, trainer.window.add

    def saving(final=False):
        states[trainer.updates] = _state(trainer)
        return save(final)

    def adding(data):
        first_steps[trainer.updates + 1] = data.get("is_init")[:, 0].reshape(-1).clone()
        return add(data)

    trainer.save, trainer.window.add = saving, adding


def _rows(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _weights(run_dir: Path) -> dict:
    return load_policy_checkpoint(run_dir / "checkpoints" / "final.pt")["model"]


def _uninterrupted(run_dir: Path, env=ENV) -> dict:
    states, first_steps = {}, {}
    with PolicyTrainer(_config(), run_dir, env) as trainer:
        _watch(trainer, states, first_steps)
        trainer.train()
    return {"dir": run_dir, "states": states, "first": first_steps, "rows": _rows(run_dir)}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    return _uninterrupted(tmp_path_factory.mktemp("uninterrupted"))


def _killed_and_resumed(run_dir: Path, kills: list[int], env=ENV) -> dict:
    """Train to UPDATES updates, killed during update ``k + 1`` (its checkpoint: update ``k``) for each
    ``k`` of ``kills`` and resumed each time; the trainer's state at each checkpoint (``saved``) and
    right after each resume (``resumed``)."""
    resumed, saved, first_steps = {}, {}, {}
    for i, k in enumerate([*kills, None]):
        with PolicyTrainer(_config(resume=i > 0), run_dir, env) as trainer:
            if i > 0:
                resumed[trainer.updates] = _state(trainer)
            _watch(trainer, saved, first_steps)
            if k is not None:
                def kill(t, k=k):
                    if t.updates == k:  # mid-update k + 1: after a backward, before the optimiser step
                        raise Killed
                trainer.minibatch_hooks.append(kill)
                with pytest.raises(Killed):
                    trainer.train()
            else:
                trainer.train()
    return {"resumed": resumed, "saved": saved, "first": first_steps, "rows": _rows(run_dir)}


@pytest.mark.parametrize("draw", [0, 1])
def test_kills_at_random_updates_restore_every_checkpoint_exactly_but_not_the_episodes_in_flight(
        uninterrupted, tmp_path, draw):
    kills = sorted(random.Random(draw).sample(range(1, UPDATES - 1), 3))  # three kill / resume cycles
    _check_kills(_killed_and_resumed(tmp_path / "run", kills), uninterrupted, kills, tmp_path / "run")


@pytest.mark.slow  # the PyBullet / ORCA simulator: ~4x the fake env's time
def test_kills_of_a_crowd_nav_env_run_restore_every_checkpoint_exactly_but_not_the_episodes_in_flight(tmp_path):
    ref = _uninterrupted(tmp_path / "ref", env=None)  # None: the trainer's own CrowdNavEnv
    kills = sorted(random.Random(2).sample(range(1, UPDATES - 1), 3))
    _check_kills(_killed_and_resumed(tmp_path / "run", kills, env=None), ref, kills, tmp_path / "run")


def _check_kills(run: dict, ref: dict, kills: list[int], run_dir: Path) -> None:

    # every checkpoint restores exactly: the whole trainer state right after a resume is the killed one's
    assert sorted(run["resumed"]) == kills
    for k in kills:
        differ = [name for name, value in run["resumed"][k].items() if not _equal(value, run["saved"][k][name])]
        assert not differ, f"resumed at update {k}: {differ} differ from the killed process's checkpoint"
    # up to the first kill it is the uninterrupted run
    first = kills[0]
    differ = [name for name, value in run["resumed"][first].items() if not _equal(value, ref["states"][first][name])]
    assert not differ, f"resumed at update {first}: {differ} differ from the uninterrupted run"
    # after it, the frames differ (below), and so does the state at the next checkpoint
    assert not _equal(run["saved"][kills[1]]["model"], ref["states"][kills[1]]["model"])

    # counters, LR schedule and logs continue exactly: one row per update, the same frames and rates
    rows, ref_rows = run["rows"], ref["rows"]
    assert [(r["updates"], r["frames"]) for r in rows] == [(u, 64 * u) for u in range(1, UPDATES + 1)]
    assert [r["lr"] for r in rows] == [r["lr"] for r in ref_rows]
    # up to the first kill, the same frames: every logged number is the same
    strip = [{k: v for k, v in r.items() if k not in CLOCK} for r in rows]
    ref_strip = [{k: v for k, v in r.items() if k not in CLOCK} for r in ref_rows]
    assert strip[:kills[0]] == ref_strip[:kills[0]]

    # not restored: the episodes in flight. After each resume every env starts a fresh episode ...
    for k in kills:
        assert bool(run["first"][k + 1].all()), f"update {k + 1}: not every env starts an episode after the resume"
    # ... where the uninterrupted run continues the ones in flight (some env is mid-episode there)
    assert all(not bool(ref["first"][k + 1].all()) for k in kills)
    # so the first update after a resume trains on other frames, and the weights drift from there
    assert strip[kills[0]] != ref_strip[kills[0]]
    final, ref_final = _weights(run_dir), _weights(ref["dir"])
    assert not all(torch.equal(final[name], ref_final[name]) for name in ref_final)


def test_a_resume_is_itself_reproducible(tmp_path):
    """Two runs killed at the same updates end bit-identical: what a resume changes is fixed by the
    checkpoint (the envs' seed is derived from the seed and the update count), not by chance."""
    a = _killed_and_resumed(tmp_path / "a", [4])
    b = _killed_and_resumed(tmp_path / "b", [4])
    strip = lambda rows: [{k: v for k, v in r.items() if k not in CLOCK} for r in rows]  # noqa: E731
    assert strip(a["rows"]) == strip(b["rows"])
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert all(torch.equal(wa[name], wb[name]) for name in wa)


_CHILD = """
import os, signal, sys
sys.path.insert(0, {here!r})
import functools
from test_resume_exact import _config, ENV
from prism_rl.train.ppo import PolicyTrainer
trainer = PolicyTrainer(_config(), {run_dir!r}, ENV)
def kill(t):
    if t.updates == {k}:  # mid-update {k} + 1, after last.pt of update {k}
        os.kill(os.getpid(), signal.SIGKILL)
trainer.minibatch_hooks.append(kill)
trainer.train()
"""


@pytest.mark.slow  # a subprocess (~20 s on a busy 2-core machine); the in-process kills above are the fast variant
def test_a_real_sigkill_leaves_the_checkpoint_of_the_uninterrupted_run(uninterrupted, tmp_path):
    """SIGKILL of a ``prism-train`` process mid-update: its ``last.pt`` holds exactly the uninterrupted
    run's state after the previous update, and the resumed run ends with one row per update."""
    k = 3
    run_dir = tmp_path / "run"
    here = str(Path(__file__).resolve().parent)
    proc = subprocess.run([sys.executable, "-c", _CHILD.format(here=here, run_dir=str(run_dir), k=k)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    saved = load_policy_checkpoint(run_dir / "checkpoints" / "last.pt")
    ref = uninterrupted["states"][k]
    differ = [name for name in ref if not _equal(saved.get(name), ref[name])]
    assert not differ, differ
    with PolicyTrainer(_config(resume=True), run_dir, ENV) as trainer:
        trainer.train()
    rows = _rows(run_dir)
    assert [r["updates"] for r in rows] == list(range(1, UPDATES + 1))
    assert [r["lr"] for r in rows] == [r["lr"] for r in uninterrupted["rows"]]
    assert not (set(os.listdir(run_dir / "checkpoints")) - {"last.pt", "final.pt"})  # no stale temporary file
