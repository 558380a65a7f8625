"""``prism-train`` (prism_rl.train.ppo, .config, .rollout, .checkpoint): PPO updates, frozen encoder, oracle-only stiffness,
determinism, checkpoints (atomic, refused when tampered or mismatched), resume after SIGKILL,
TensorBoard scalars, config validation and the Hydra configs.

The trainer runs on ``FakeCrowdEnv``, a tiny torch-only stand-in for ``CrowdNavEnv`` with the same
key contract, so these tests take seconds. The robot is a unicycle driven by HEIGHT's 9 (dv, dw) increments toward a goal ~1.5 m away; humans
walk straight. Episodes end on success (goal within 0.3 m), a "human collision" (a human within
0.35 m) or a timeout after ``max_steps``; so a short rollout holds several finished episodes.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from prism_rl import keys

K = 14
A = K + 1
R = 180
DV = (0.05, 0.0, -0.05)
DW = (0.1, 0.0, -0.1)


class FakeCrowdEnv(EnvBase):
    batch_locked = True

    def __init__(self, num_envs: int = 4, seed: int = 0, device="cpu", max_steps: int = 12, humans: int = 5,
                 lidar_rays: int = R):
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.n, self.max_steps, self.h, self.r = num_envs, max_steps, humans, lidar_rays
        n, dev, f32 = num_envs, self.device, torch.float32
        obs = Composite(
            robot=Unbounded(shape=(n, 5), dtype=f32, device=dev),
            robot_velocity=Unbounded(shape=(n, 2), dtype=f32, device=dev),
            humans=Unbounded(shape=(n, K, 4), dtype=f32, device=dev),
            human_mask=Binary(n=K, shape=(n, K), dtype=torch.bool, device=dev),
            human_slot=Bounded(low=-1, high=K, shape=(n, K), dtype=torch.int64, device=dev),
            lidar=Unbounded(shape=(n, lidar_rays), dtype=f32, device=dev),
            time_left=Bounded(low=0.0, high=1.0, shape=(n, 1), dtype=f32, device=dev),
            shape=(n,), device=dev)
        agents = Composite(
            position=Unbounded(shape=(n, A, 2), dtype=f32, device=dev),
            velocity=Unbounded(shape=(n, A, 2), dtype=f32, device=dev),
            valid=Binary(n=A, shape=(n, A), dtype=torch.bool, device=dev),
            id=Unbounded(shape=(n, A), dtype=torch.int64, device=dev),
            stiffness=Unbounded(shape=(n, A), dtype=f32, device=dev),
            sees_robot=Binary(n=A, shape=(n, A), dtype=torch.bool, device=dev),
            shape=(n,), device=dev)
        episode = Composite(
            {name: Binary(n=1, shape=(n, 1), dtype=torch.bool, device=dev) for name in keys.EPISODE_OUTCOMES}
            | {name: Unbounded(shape=(n, 1), dtype=f32, device=dev) for name in keys.EPISODE_METRICS},
            shape=(n,), device=dev)
        self.observation_spec = Composite({keys.OBSERVATION: obs, keys.AGENTS: agents, keys.EPISODE: episode},
                                          shape=(n,), device=dev)
        self.action_spec = Categorical(n=9, shape=(n,), dtype=torch.int64, device=dev)
        self.reward_spec = Unbounded(shape=(n, 1), dtype=f32, device=dev)
        self.done_spec = Composite({name: Categorical(n=2, shape=(n, 1), dtype=torch.bool, device=dev)
                                    for name in (keys.DONE, keys.TERMINATED, keys.TRUNCATED)}, shape=(n,), device=dev)
        self._next_id = 0
        self._set_seed(seed)
        self._alloc()

    def _alloc(self):
        n = self.n
        self.pos = torch.zeros(n, 2)
        self.goal = torch.zeros(n, 2)
        self.theta = torch.zeros(n)
        self.vel = torch.zeros(n, 2)
        self.t = torch.zeros(n, dtype=torch.long)
        self.hpos = torch.zeros(n, K, 2)
        self.hvel = torch.zeros(n, K, 2)
        self.mu = torch.zeros(n, A)
        self.sees = torch.zeros(n, A, dtype=torch.bool)
        self.ids = torch.full((n, A), -1, dtype=torch.long)
        self.path = torch.zeros(n)
        self.min_d = torch.zeros(n)
        self.outcome = torch.zeros(n, 4, dtype=torch.bool)

    def _set_seed(self, seed):
        self.gen = torch.Generator().manual_seed(int(seed if seed is not None else 0))

    def _rand(self, *shape):
        return torch.rand(*shape, generator=self.gen)

    def _reset_envs(self, idx):
        m = len(idx)
        self.pos[idx] = self._rand(m, 2) * 2 - 1
        ang = self._rand(m) * 6.283
        self.goal[idx] = self.pos[idx] + 1.5 * torch.stack([ang.cos(), ang.sin()], -1)
        self.theta[idx] = self._rand(m) * 6.283 - 3.14
        self.vel[idx] = 0.0
        self.t[idx] = 0
        self.hpos[idx] = self._rand(m, K, 2) * 8 - 4
        self.hvel[idx] = (self._rand(m, K, 2) - 0.5) * 0.6
        self.mu[idx] = self._rand(m, A)
        self.mu[idx, 0] = float("nan")
        self.sees[idx] = self._rand(m, A) < 0.5
        self.sees[idx, 0] = False
        self.ids[idx] = -1
        self.ids[idx, : self.h + 1] = torch.arange(self.h + 1) + self._next_id
        self._next_id += self.h + 1
        self.path[idx] = 0.0
        self.min_d[idx] = 10.0
        self.outcome[idx] = False

    def _observe(self, extra):
        n, h = self.n, self.h
        cos, sin = self.theta.cos(), self.theta.sin()
        rel = self.hpos - self.pos[:, None]
        rx = cos[:, None] * rel[..., 0] + sin[:, None] * rel[..., 1]
        ry = -sin[:, None] * rel[..., 0] + cos[:, None] * rel[..., 1]
        humans = torch.stack([rx, ry, self.hvel[..., 0], self.hvel[..., 1]], -1)
        dist = rel.norm(dim=-1)
        present = torch.zeros(n, K, dtype=torch.bool)
        present[:, :h] = True
        visible = present & (dist < 4.0)
        order = torch.where(visible, dist, torch.inf).argsort(-1)
        humans = humans.gather(1, order[..., None].expand(n, K, 4))
        mask = visible.gather(1, order)
        slot = torch.where(mask, order + 1, -1)
        humans = torch.where(mask[..., None], humans, 0.0)
        valid = torch.zeros(n, A, dtype=torch.bool)
        valid[:, : h + 1] = True
        position = torch.cat([self.pos[:, None], self.hpos], 1)
        velocity = torch.cat([self.vel[:, :1].expand(n, 2)[:, None] * 0, self.hvel], 1)
        stiff = torch.where(valid, self.mu, torch.nan)
        stiff[:, 0] = torch.nan
        ep = {name: self.outcome[:, i: i + 1].clone() for i, name in enumerate(keys.EPISODE_OUTCOMES)}
        ep["nav_time"] = (self.t.float() * 0.1)[:, None]
        ep["path_length"] = self.path[:, None].clone()
        ep["min_human_distance"] = self.min_d[:, None].clone()
        ep["intrusion_ratio"] = torch.zeros(n, 1)
        src = {
            keys.OBSERVATION: {
                "robot": torch.cat([self.pos, self.goal, self.theta[:, None]], -1),
                "robot_velocity": self.vel.clone(),
                "humans": humans, "human_mask": mask, "human_slot": slot,
                "lidar": torch.full((n, self.r), 5.0) - dist.min(-1).values.clamp(max=4.0)[:, None] * 0.1,
                "time_left": (1.0 - self.t.float() / self.max_steps)[:, None]},
            keys.AGENTS: {"position": position, "velocity": velocity, "valid": valid, "id": self.ids.clone(),
                          "stiffness": stiff, "sees_robot": self.sees & valid},
            keys.EPISODE: ep,
            **extra,
        }
        return TensorDict(src, batch_size=[n], device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs):
        reset = None if tensordict is None else tensordict.get("_reset", None)
        idx = torch.arange(self.n) if reset is None else reset.reshape(self.n).nonzero().squeeze(-1)
        self._reset_envs(idx)
        f = torch.zeros(self.n, 1, dtype=torch.bool)
        return self._observe({keys.DONE: f, keys.TERMINATED: f.clone(), keys.TRUNCATED: f.clone()})

    def _step(self, tensordict):
        a = tensordict[keys.ACTION].cpu()
        dv = torch.tensor(DV)[a // 3]
        dw = torch.tensor(DW)[a % 3]
        self.vel[:, 0] = (self.vel[:, 0] + dv * 4).clamp(-0.5, 0.5)
        self.vel[:, 1] = (self.vel[:, 1] + dw * 4).clamp(-1.0, 1.0)
        d_prev = (self.goal - self.pos).norm(dim=-1)
        self.theta = self.theta + self.vel[:, 1] * 0.2
        step = self.vel[:, 0:1] * 0.2 * torch.stack([self.theta.cos(), self.theta.sin()], -1)
        self.pos = self.pos + step
        self.path += step.norm(dim=-1)
        self.hpos = self.hpos + self.hvel * 0.2
        self.t += 1
        d_cur = (self.goal - self.pos).norm(dim=-1)
        dh = (self.hpos[:, : self.h] - self.pos[:, None]).norm(dim=-1).min(-1).values
        self.min_d = torch.minimum(self.min_d, dh)
        success = d_cur < 0.3
        collision = (dh < 0.35) & ~success
        timeout = (self.t >= self.max_steps) & ~success & ~collision
        self.outcome[:, 0] = success
        self.outcome[:, 1] = collision
        self.outcome[:, 3] = timeout
        reward = 2 * (d_prev - d_cur) + 5.0 * success.float() - 5.0 * collision.float() - 0.01
        term = (success | collision)[:, None]
        trunc = timeout[:, None]
        return self._observe({keys.REWARD: reward[:, None], keys.TERMINATED: term, keys.TRUNCATED: trunc,
                              keys.DONE: term | trunc})


def fake_env_factory(num_envs, seed, device, env_cfg, **extra):
    """``PolicyTrainer`` env factory (``env_cfg``, a validated ``SimConfig`` mapping, is not read);
    ``extra``: ``FakeCrowdEnv`` options (bind them with ``functools.partial``)."""
    return FakeCrowdEnv(num_envs=num_envs, seed=seed, device=device, **extra)


# ======================================================================================== tests
import functools
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from prism_rl import CONF_DIR
from prism_rl.train.checkpoint import CheckpointError, load_policy, load_policy_checkpoint, save_checkpoint
from prism_rl.train.config import PPOConfig, TrainConfig
from prism_rl.train.ppo import PolicyTrainer, train

TINY_ENCODER = {"d_model": 16, "heads": 2, "D": 8, "ffn_dim": 16, "head_hidden": 16,
                "decoder_hidden": 16, "regressor_hidden": 8}


def tiny_config(variant="height", **over):
    """One update = 4 envs x 16 steps; 1 epoch of 2 minibatches; no eval, no logger."""
    values = {
        "seed": 0, "total_frames": 64, "logger": "none", "progress": False, "checkpoint_every": 1,
        "env": {"setting": "train"}, "policy": {"variant": variant},
        "ppo": {"num_envs": 4, "rollout_steps": 16, "epochs": 1, "minibatches": 2},
        "eval": {"every": 0, "episodes": 2},
        "encoder": {"untrained": True, "config": TINY_ENCODER},
    }
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(values.get(k), dict):
            values[k] = {**values[k], **v}
        else:
            values[k] = v
    return TrainConfig.from_dict(values)


def weights(net):
    return {k: v.detach().clone() for k, v in net.state_dict().items()}


@pytest.mark.parametrize("variant", ["height", "prism", "oracle"])
def test_one_update_changes_weights(tmp_path, variant):
    # 40-step episodes and rollouts: the PRISM history reaches its 30 frames, so z is not all zero
    cfg = tiny_config(variant, total_frames=160, ppo={"rollout_steps": 40}, prism={"every": 5, "gate_radius": 10.0})
    trainer = PolicyTrainer(cfg, tmp_path, functools.partial(fake_env_factory, max_steps=40))
    if variant == "prism":
        seen = []
        original = trainer.loss.forward
        trainer.loss.forward = lambda td: (seen.append(td[keys.PRISM_Z].abs().sum().item()), original(td))[1]
    before = weights(trainer.net)
    enc_before = None if trainer.encoder is None else weights(trainer.encoder)
    metrics = trainer.train()
    trainer.close()
    after = weights(trainer.net)
    assert metrics["frames"] == 160 and metrics["updates"] == 1
    changed = [k for k in before if not torch.equal(before[k], after[k])]
    assert len(changed) > 0.9 * len(before), f"only {len(changed)}/{len(before)} tensors moved"
    assert all(torch.isfinite(v).all() for v in after.values())
    for name in ("loss_objective", "loss_critic", "loss_entropy", "entropy", "kl_approx", "clip_fraction",
                 "grad_norm", "lr", "fps"):
        assert math.isfinite(metrics[name]), name
    assert metrics["lr"] == pytest.approx(3e-4)
    if variant == "prism":
        # the frozen encoder: no gradient, weights untouched, but the projection of z trained
        assert all(p.grad is None and not p.requires_grad for p in trainer.encoder.parameters())
        assert all(torch.equal(enc_before[k], v) for k, v in weights(trainer.encoder).items())
        assert max(seen) > 0
        assert any(k.endswith("style_proj.weight") for k in changed)
        assert trainer.net.config.style_dim == TINY_ENCODER["D"]


def test_collected_values_match_recurrent_gae(tmp_path):
    """The cheap value path gives GAE.for_recurrent's advantages (oracle: NaN robot stiffness too)."""
    from torchrl.collectors import Collector

    for variant in ("height", "oracle"):
        a = PolicyTrainer(tiny_config(variant, ppo={"value_estimate": "collected"}), tmp_path / f"{variant}a",
                          fake_env_factory)
        b = PolicyTrainer(tiny_config(variant, ppo={"value_estimate": "recompute"}), tmp_path / f"{variant}b",
                          fake_env_factory)
        b.net.load_state_dict(a.net.state_dict())
        collector = Collector(a.env, a.net.operator, frames_per_batch=64, total_frames=64,
                              auto_register_policy_transforms=False)
        data = next(iter(collector))
        collector.shutdown(close_env=False)
        assert data["next", "done"].any() and not data["next", "done"].all()
        other = data.clone()
        a.compute_advantage(data)
        b.compute_advantage(other)
        torch.testing.assert_close(data["advantage"], other["advantage"], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(data["state_value"], other["state_value"], rtol=1e-4, atol=1e-5)
        a.close()
        b.close()


def reads_key(variant: str, edit, run_dir: Path) -> bool:
    """Whether one update of ``variant`` on the fake env ends with other weights when every observation
    is passed through ``edit(td)`` first (the variant reads what ``edit`` changes)."""

    def edited(num_envs, seed, device, env_cfg):
        env = fake_env_factory(num_envs, seed, device, env_cfg)
        original = env._observe
        env._observe = lambda extra: edit(original(extra))
        return env

    runs = []
    for i, factory in enumerate((fake_env_factory, edited)):
        trainer = PolicyTrainer(tiny_config(variant), run_dir / f"{variant}{i}", factory)
        trainer.train()
        trainer.close()
        runs.append(weights(trainer.net))
    return not all(torch.equal(runs[0][k], runs[1][k]) for k in runs[0])


def test_only_oracle_reads_stiffness(tmp_path):
    """Training on an env whose stiffness is replaced changes the weights only for the oracle."""

    def flip(td):
        td[keys.AGENTS_STIFFNESS] = 1.0 - td[keys.AGENTS_STIFFNESS]
        return td

    for variant in ("height", "prism", "oracle"):
        assert reads_key(variant, flip, tmp_path) == (variant == "oracle"), variant


def test_deterministic_given_seed(tmp_path):
    runs = []
    for i, seed in enumerate((3, 3, 4)):
        cfg = tiny_config("height", seed=seed, total_frames=128, eval={"seed": 99})
        metrics = train(cfg, tmp_path / str(i), env_factory=fake_env_factory)
        payload = load_policy_checkpoint(tmp_path / str(i) / "checkpoints" / "final.pt")
        runs.append((payload["model"], metrics["loss_total"]))
    assert all(torch.equal(runs[0][0][k], runs[1][0][k]) for k in runs[0][0])
    assert runs[0][1] == runs[1][1]
    assert not all(torch.equal(runs[0][0][k], runs[2][0][k]) for k in runs[0][0])


def test_learner_threads_apply_to_the_update_only_and_stay_deterministic(tmp_path):
    seen = []
    runs = []
    for i in range(2):
        cfg = tiny_config("height", seed=3, total_frames=128, eval={"seed": 99}, torch_threads=1, learner_threads=2)
        trainer = PolicyTrainer(cfg, tmp_path / str(i), fake_env_factory)
        trainer.minibatch_hooks.append(lambda t: seen.append(torch.get_num_threads()))
        trainer.train()
        trainer.close()
        runs.append(weights(trainer.net))
        assert torch.get_num_threads() == 1  # collection and everything after the update: torch_threads
    assert seen and set(seen) == {2}
    assert all(torch.equal(runs[0][k], runs[1][k]) for k in runs[0])


def test_checkpoint_contents_and_load_policy(tmp_path):
    train(tiny_config("oracle", total_frames=128), tmp_path, env_factory=fake_env_factory)
    payload = load_policy_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert payload["counters"]["frames"] == 128 and payload["counters"]["updates"] == 2
    assert set(payload) >= {"model", "optimizer", "scheduler", "rng", "config", "signature", "episode_window"}
    assert payload["config"]["policy"]["variant"] == "oracle"
    net, _ = load_policy(tmp_path / "checkpoints" / "final.pt")
    assert net.config.variant == "oracle"
    assert all(torch.equal(net.state_dict()[k], v) for k, v in payload["model"].items())
    assert not list((tmp_path / "checkpoints").glob(".*tmp*"))  # no temp file left behind


def test_atomic_save_keeps_old_checkpoint_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "ck.pt"
    save_checkpoint(path, {"a": torch.ones(2)})

    def broken(obj, f, *a, **k):
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, {"a": torch.zeros(2)})
    monkeypatch.undo()
    assert torch.equal(torch.load(path, weights_only=True)["a"], torch.ones(2))
    assert [p.name for p in tmp_path.iterdir()] == ["ck.pt"]


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned > /dev/null",))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_tampered_checkpoint_refused(tmp_path):
    train(tiny_config("height"), tmp_path, env_factory=fake_env_factory)
    last = tmp_path / "checkpoints" / "last.pt"
    payload = torch.load(last, weights_only=True)
    # an arbitrary pickle inside the checkpoint
    payload["counters"]["frames"] = _Evil()
    with open(last, "wb") as f:
        torch.save(payload, f)
    with pytest.raises(CheckpointError, match="not a plain-tensor checkpoint"):
        load_policy_checkpoint(last)
    with pytest.raises(CheckpointError, match="not a plain-tensor checkpoint"):
        PolicyTrainer(tiny_config("height", resume=True, total_frames=128), tmp_path, fake_env_factory)
    # a plain pickle that is not a torch checkpoint at all
    last.write_bytes(pickle.dumps({"model": _Evil()}))
    with pytest.raises(CheckpointError):
        load_policy_checkpoint(last)
    # another file format
    torch.save({"weights": torch.ones(1)}, last)
    with pytest.raises(CheckpointError, match="not a prism-rl policy checkpoint"):
        load_policy_checkpoint(last)


def test_checkpoint_of_other_variant_or_encoder_refused(tmp_path):
    train(tiny_config("height"), tmp_path / "h", env_factory=fake_env_factory)
    os.makedirs(tmp_path / "p")
    (tmp_path / "p" / "checkpoints").mkdir()
    (tmp_path / "p" / "checkpoints" / "last.pt").write_bytes((tmp_path / "h" / "checkpoints" / "last.pt").read_bytes())
    with pytest.raises(CheckpointError, match="policy variant 'height', this run uses 'prism'"):
        PolicyTrainer(tiny_config("prism", resume=True, total_frames=128), tmp_path / "p", fake_env_factory)
    # same variant, another encoder size
    train(tiny_config("prism"), tmp_path / "q", env_factory=fake_env_factory)
    bigger = {**TINY_ENCODER, "D": 12}
    with pytest.raises(CheckpointError, match="encoder style size D 8, this run uses 12"):
        PolicyTrainer(tiny_config("prism", resume=True, total_frames=128, encoder={"config": bigger}),
                      tmp_path / "q", fake_env_factory)
    # same sizes, other encoder weights
    other_seed = {**TINY_ENCODER, "dropout": 0.0}
    with pytest.raises(CheckpointError, match="encoder"):
        PolicyTrainer(tiny_config("prism", resume=True, total_frames=128, encoder={"config": other_seed}),
                      tmp_path / "q", fake_env_factory)


def test_existing_run_needs_resume(tmp_path):
    train(tiny_config("height"), tmp_path, env_factory=fake_env_factory)
    with pytest.raises(FileExistsError, match="pass resume=true"):
        PolicyTrainer(tiny_config("height"), tmp_path, fake_env_factory)


_CHILD = """
import os, signal, sys
sys.path.insert(0, {here!r})
from test_policy_training import fake_env_factory, tiny_config
from prism_rl.train.ppo import PolicyTrainer
cfg = tiny_config("height", total_frames=384, checkpoint_every=2, logger="tensorboard", run_name="kill")
trainer = PolicyTrainer(cfg, {run_dir!r}, fake_env_factory)
def kill(t):
    if t.updates == 3:  # mid-update 4: after backward, before the optimiser step
        os.kill(os.getpid(), signal.SIGKILL)
trainer.minibatch_hooks.append(kill)
trainer.train()
"""


def test_resume_after_sigkill_continues_counters(tmp_path):
    run_dir = tmp_path / "run"
    here = str(Path(__file__).resolve().parent)
    proc = subprocess.run([sys.executable, "-c", _CHILD.format(here=here, run_dir=str(run_dir))],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == -9, proc.stderr[-2000:]
    counters = load_policy_checkpoint(run_dir / "checkpoints" / "last.pt")["counters"]
    assert (counters["frames"], counters["updates"]) == (128, 2)  # written after update 2
    cfg = tiny_config("height", total_frames=384, checkpoint_every=2, logger="tensorboard", run_name="kill",
                      resume=True)
    trainer = PolicyTrainer(cfg, run_dir, fake_env_factory)
    assert (trainer.frames, trainer.updates) == (128, 2)
    metrics = trainer.train()
    trainer.close()
    assert (metrics["frames"], metrics["updates"]) == (384, 6)
    frames = [json.loads(line)["frames"] for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert frames == [64, 128, 192, 256, 320, 384]  # update 3 (lost with the kill) is not counted twice
    assert load_policy_checkpoint(run_dir / "checkpoints" / "final.pt")["counters"]["frames"] == 384
    runs = [p for p in (run_dir / "tb").iterdir() if p.is_dir()]
    assert [p.name for p in runs] == ["kill"]  # the same TensorBoard run
    assert len(list((run_dir / "tb" / "kill").glob("events.out.tfevents.*"))) == 2


def test_tensorboard_metrics(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = tiny_config("height", total_frames=128, logger="tensorboard", run_name="tb", eval={"every": 2})
    train(cfg, tmp_path, env_factory=fake_env_factory)
    acc = EventAccumulator(str(tmp_path / "tb" / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    expected = {
        "train/episode/return", "train/episode/success_rate", "train/episode/collision_human_rate",
        "train/episode/collision_obstacle_rate", "train/episode/timeout_rate", "train/episode/collision_rate",
        "train/loss_objective", "train/loss_critic", "train/loss_entropy", "train/entropy", "train/kl_approx",
        "train/clip_fraction", "train/grad_norm", "train/lr", "train/fps",
        "eval/train/success", "eval/train/collision", "eval/train/timeout", "eval/train/return",
        "hparams/success", "hparams/collision", "hparams/timeout",
    }
    assert expected <= tags, sorted(expected - tags)
    assert [e.step for e in acc.Scalars("train/lr")] == [64, 128]
    lrs = [e.value for e in acc.Scalars("train/lr")]
    assert lrs[0] == pytest.approx(3e-4) and lrs[1] == pytest.approx(3e-5)  # linear decay to 10 %


def read_hparams(run_dir):
    """The HParams plugin's view of one TensorBoard run folder: (hyperparameters, metric tags)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    acc = EventAccumulator(str(run_dir))
    acc.Reload()
    content = {tag: plugin_data_pb2.HParamsPluginData.FromString(data)
               for tag, data in acc.PluginTagToContent("hparams").items()}
    start = next(c.session_start_info for c in content.values() if c.HasField("session_start_info"))
    experiment = next(c.experiment for c in content.values() if c.HasField("experiment"))
    hparams = {k: getattr(v, v.WhichOneof("kind")) for k, v in start.hparams.items()}
    metrics = {m.name.tag: acc.Scalars(m.name.tag)[-1].value for m in experiment.metric_infos}
    return hparams, metrics


def test_hparams_with_the_final_held_out_metrics_in_the_same_run(tmp_path):
    """The HParams tab lists the run itself (no timestamped sub-run) with its final held-out rates."""
    cfg = tiny_config("height", total_frames=128, logger="tensorboard", run_name="hp", eval={"every": 2})
    train(cfg, tmp_path, env_factory=fake_env_factory)
    assert [p.name for p in (tmp_path / "tb").iterdir()] == ["hp"]
    assert not [p for p in (tmp_path / "tb" / "hp").iterdir() if p.is_dir()]
    hparams, metrics = read_hparams(tmp_path / "tb" / "hp")
    assert hparams["policy.variant"] == "height" and hparams["ppo.lr"] == pytest.approx(3e-4)
    final = json.loads((tmp_path / "eval.jsonl").read_text().splitlines()[-1])
    assert metrics == pytest.approx({"hparams/success": final["success_rate"],
                                     "hparams/collision": final["collision_rate"],
                                     "hparams/timeout": final["timeout_rate"]})


def test_csv_logged_run_and_its_resume(tmp_path):
    """logger=csv: TorchRL's CSV logger under csv/<run_name>; a resume replaces the rows after its checkpoint."""
    def cfg(frames, resume=False):
        return tiny_config("height", total_frames=frames, logger="csv", run_name="c", eval={"every": 2},
                           checkpoint_every=2, resume=resume)

    train(cfg(128), tmp_path, env_factory=fake_env_factory)
    scalars = tmp_path / "csv" / "c" / "scalars"
    assert not (tmp_path / "tb").exists()

    def steps(tag):
        return [int(line.split(",")[0]) for line in (scalars / f"{tag}.csv").read_text().splitlines()]

    assert steps("train/lr") == [64, 128] and steps("eval/train/success") == [128]
    assert steps("hparams/success") == [128]
    assert "policy.variant: height" in (tmp_path / "csv" / "c" / "texts" / "hparams0.txt").read_text()
    # a row logged after the checkpoint (as by a run killed before its next one) is replaced on resume
    with open(scalars / "train" / "lr.csv", "a") as f:
        f.write("192,9.0\n")
    train(cfg(256, resume=True), tmp_path, env_factory=fake_env_factory)
    assert steps("train/lr") == [64, 128, 192, 256]
    assert "9.0" not in (scalars / "train" / "lr.csv").read_text()
    with pytest.raises(ValueError, match="logger='wandb' unknown; allowed: tensorboard, csv, none"):
        tiny_config(logger="wandb")


def test_bad_config_fails_before_work(tmp_path):
    with pytest.raises(ValueError, match=r"ppo.lr=-0.001 must be > 0"):
        tiny_config(ppo={"lr": -1e-3})
    with pytest.raises(ValueError, match="policy.variant='bogus' unknown; allowed: height, prism, oracle"):
        tiny_config("bogus")
    with pytest.raises(ValueError, match="ppo.minibatches=3 must divide ppo.num_envs=4"):
        tiny_config(ppo={"minibatches": 3})
    with pytest.raises(ValueError, match="ppo: unknown field"):
        tiny_config(ppo={"learning_rate": 1.0})
    with pytest.raises(ValueError, match="policy=prism needs encoder.checkpoint"):
        tiny_config("prism", encoder={"untrained": False})
    with pytest.raises(ValueError, match="eval.seed=0 must differ from seed=0"):
        tiny_config(eval={"seed": 0})
    assert not any(tmp_path.iterdir())


def _compose(overrides):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return OmegaConf.to_container(compose(config_name="train", overrides=overrides), resolve=True)


@pytest.mark.parametrize("policy", ["height", "prism", "oracle"])
@pytest.mark.parametrize("ppo", ["default", "height_paper"])
def test_hydra_configs_compose_and_validate(policy, ppo):
    values = _compose([f"policy={policy}", f"ppo={ppo}", "encoder.untrained=true"])
    cfg = TrainConfig.from_dict(values)
    assert cfg.policy.variant == policy
    assert cfg.run_name == f"{policy}_train_seed0"
    if ppo == "default":
        assert cfg.ppo == PPOConfig()  # the dataclass defaults mirror conf/ppo/default.yaml
    else:
        assert (cfg.ppo.num_envs, cfg.ppo.rollout_steps, cfg.ppo.epochs, cfg.ppo.minibatches) == (28, 30, 5, 2)
        assert (cfg.ppo.lr, cfg.ppo.clip_epsilon, cfg.ppo.entropy_coeff, cfg.ppo.gamma, cfg.ppo.lmbda) == (
            5e-5, 0.2, 0.01, 0.99, 0.95)
    defaults = TrainConfig(policy=cfg.policy, ppo=cfg.ppo, env=cfg.env, encoder=cfg.encoder, run_name=cfg.run_name)
    assert cfg.to_dict() == defaults.to_dict()  # conf/train.yaml mirrors TrainConfig


def test_epochs4_preset_is_the_ppo_of_the_published_runs():
    """``ppo=epochs4`` reproduces (and may continue) the runs of docs/results_paper, made before the
    default became 2 epochs x 8 minibatches."""
    runs = sorted((Path(__file__).resolve().parents[2] / "docs" / "results_paper" / "runs").glob("*/config.json"))
    assert len(runs) >= 6
    preset = TrainConfig.from_dict(_compose(["ppo=epochs4"])).to_dict()["ppo"]
    defaults = {name: f.default for name, f in PPOConfig.__dataclass_fields__.items()}
    for path in runs:
        saved = json.loads(path.read_text())["ppo"]
        assert {k: preset[k] for k in saved} == saved, path.parent.name
        # fields the runs predate: the preset holds the value those runs trained with (the default)
        assert all(preset[k] == defaults[k] for k in set(preset) - set(saved)), path.parent.name
    assert preset != TrainConfig().to_dict()["ppo"] and (preset["epochs"], preset["minibatches"]) == (4, 4)


def test_hydra_rejects_unknown_policy_and_negative_lr():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="policy"):
        _compose(["policy=bogus"])
    with pytest.raises(ValueError, match="ppo.lr"):
        TrainConfig.from_dict(_compose(["ppo.lr=-1"]))


def train_and_check(cfg, run_dir, updates, env_factory=fake_env_factory) -> list[dict]:
    """Train ``cfg``; check the frame and update counts and that the weights moved; the metrics rows."""
    trainer = PolicyTrainer(cfg, run_dir, env_factory)
    before = weights(trainer.net)
    metrics = trainer.train()
    trainer.close()
    assert (metrics["frames"], metrics["updates"]) == (cfg.total_frames, updates)
    assert not all(torch.equal(before[k], v) for k, v in weights(trainer.net).items())
    return [json.loads(line) for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_async_collector_trains_with_one_update_lag(tmp_path):
    """collector=async: a worker process collects while the trainer optimises (spawns a process)."""
    rows = train_and_check(tiny_config("prism", total_frames=256, collector="async"), tmp_path, 4)
    lags = [row["policy_lag"] for row in rows]
    assert all(0.0 <= lag <= 1.0 for lag in lags), lags


def test_final_evaluation_pools_chunks(tmp_path):
    from prism_rl.train.bench import final_evaluation

    trainer = PolicyTrainer(tiny_config("height"), tmp_path, fake_env_factory)
    out = final_evaluation(trainer, episodes=5, chunk=2)
    trainer.close()
    assert out["episodes"] == 5.0
    rates = sum(out[f"{name}_rate"] for name in keys.EPISODE_OUTCOMES)
    assert rates == pytest.approx(1.0)  # exactly one outcome per episode


def test_prism_trains_from_encoder_checkpoint(tmp_path):
    """encoder.checkpoint: a phase-1 checkpoint (prism_rl.train.encoder format) is loaded frozen."""
    from prism_rl.models import PrismEncoder, PrismEncoderConfig, StandardizedEncoder
    from prism_rl.train.checkpoint import ENCODER_FORMAT, plain_config

    cfg_enc = PrismEncoderConfig(**TINY_ENCODER)
    wrapped = StandardizedEncoder(PrismEncoder(cfg_enc), torch.zeros(4), torch.full((4,), 2.0))
    path = tmp_path / "encoder.pt"
    torch.save({"format": ENCODER_FORMAT, "encoder_config": plain_config(cfg_enc),
                "state_dict": wrapped.state_dict(), "train_config": {}, "epoch": 1, "val_metrics": {}}, path)
    cfg = tiny_config("prism", encoder={"checkpoint": str(path), "untrained": False})
    trainer = PolicyTrainer(cfg, tmp_path / "run", fake_env_factory)
    assert torch.equal(trainer.encoder.std, torch.full((4,), 2.0))
    assert trainer.net.config.style_dim == TINY_ENCODER["D"]
    metrics = trainer.train()
    trainer.close()
    assert metrics["frames"] == 64
    assert all(not p.requires_grad for p in trainer.encoder.parameters())


def test_training_seconds_sums_updates_across_resumes():
    from prism_rl.train.bench import training_seconds

    # two updates of 2048 frames at 1024 and 512 frames/s, then a resumed session's update at 2048
    rows = [{"frames": 2048, "fps": 1024.0}, {"frames": 4096, "fps": 512.0}, {"frames": 6144, "fps": 2048.0}]
    assert training_seconds(rows) == pytest.approx(2.0 + 4.0 + 1.0)
    assert training_seconds([]) == 0.0


def test_publish_copies_records_slims_checkpoints_and_reports(tmp_path):
    from prism_rl.eval.publish import publish
    from prism_rl.train.checkpoint import slim_payload

    run = tmp_path / "runs" / "height_seed0"
    train(tiny_config("height", total_frames=128), run, env_factory=fake_env_factory)
    slim = save_checkpoint(tmp_path / "slim.pt", slim_payload(load_policy_checkpoint(run / "checkpoints" / "final.pt")))
    payload = load_policy_checkpoint(slim)
    assert "optimizer" not in payload and "rng" not in payload
    net, _ = load_policy(slim)
    full = load_policy_checkpoint(run / "checkpoints" / "final.pt")
    assert all(torch.equal(net.state_dict()[k], v) for k, v in full["model"].items())
    assert slim.stat().st_size < (run / "checkpoints" / "final.pt").stat().st_size

    # a hand-made evaluation job: two policies, two episodes each
    from prism_rl.eval.episodes import RECORD_FIELDS, write_records_csv

    sweep = tmp_path / "sweep"
    for policy in ("height", "prism"):
        job = sweep / f"{policy}_none_train_seed0"
        rows = []
        for ep, outcome in enumerate(("success", "collision_human")):
            row = {name: 0 for name in RECORD_FIELDS}
            row.update(setting="train", policy=policy, seed=0, eval_seed=7, episode=ep, scenario_seed=ep,
                       num_humans=5, num_boxes=8, outcome=outcome, nav_time=10.0, path_length=5.0,
                       min_human_distance=0.5, intrusion_ratio=0.1)
            row[outcome] = 1
            rows.append(row)
        write_records_csv(job / "records.csv", rows)
        (job / "summary.json").write_text(json.dumps({"policy": policy, "seed": 0, "eval_seed": 7,
                                                      "setting": "train"}))
        (job / "tb").mkdir()  # not published
    out = tmp_path / "published"
    written = publish(sweep, out, runs=[run])
    assert (out / "eval" / "height_none_train_seed0" / "records.csv").is_file()
    assert not (out / "eval" / "height_none_train_seed0" / "tb").exists()
    assert (out / "checkpoints" / "height_seed0.pt").is_file() and "markdown" in written
    assert (out / "checkpoints" / "SHA256SUMS").read_text().endswith("  height_seed0.pt\n")
    assert "| train |" in (out / "table2.md").read_text()
    with pytest.raises(FileNotFoundError, match="no records.csv"):
        publish(tmp_path / "runs", out)
    with pytest.raises(FileNotFoundError, match="has no checkpoints/final.pt"):
        publish(sweep, out, runs=[tmp_path])


# ============================================================================ collectors
def test_collector_config_is_checked_before_work(tmp_path):
    from prism_rl.train.collectors import check_collector, local_processes

    with pytest.raises(ValueError, match=r"collector_workers=0 must be an integer >= 1"):
        tiny_config(collector="multi", collector_workers=0)
    with pytest.raises(ValueError, match=r"collector_workers=2 needs collector=async, multi or ray"):
        tiny_config(collector_workers=2)
    with pytest.raises(ValueError, match=r"ppo.num_envs=4 must be divisible by collector_workers=3 "
                                         r"\(collector=multi splits the envs over the workers\)"):
        tiny_config(collector="multi", collector_workers=3)
    with pytest.raises(ValueError, match=r"collector='cluster' unknown; allowed: sync, async, multi, ray"):
        tiny_config(collector="cluster")
    with pytest.raises(ValueError, match=r"ray_worker_cpus=0 must be an integer >= 1"):
        tiny_config(collector="ray", ray_worker_cpus=0)
    with pytest.raises(ValueError, match=r"ray_address='' unknown; allowed: null \(a local Ray instance\), auto, "
                                         r"<host>:<port>, ray://<host>:<port>"):
        tiny_config(collector="ray", ray_address="")
    cores = os.cpu_count()
    many = tiny_config(collector="multi", collector_workers=cores * 2, ppo={"num_envs": cores * 4})
    with pytest.raises(ValueError, match=rf"collector=multi with collector_workers={2 * cores} and learner_threads=0 "
                                         rf"runs {2 * cores} busy processes or threads on this machine's {cores} CPU "
                                         r"cores \(os.cpu_count\(\)\); lower collector_workers or learner_threads, or "
                                         r"set collector_oversubscribe=true"):
        check_collector(many)
    with pytest.raises(ValueError, match=r"collector=async with collector_workers=\d+ and learner_threads=0 runs \d+ busy"):
        check_collector(tiny_config(collector="async", collector_workers=cores))  # + the learner
    # the update's threads count too: alone with sync, beside the workers with async
    check_collector(tiny_config(learner_threads=cores))
    with pytest.raises(ValueError, match=rf"collector=sync with collector_workers=1 and learner_threads={cores + 1} runs"):
        check_collector(tiny_config(learner_threads=cores + 1))
    assert local_processes(tiny_config(collector="async", collector_workers=1, learner_threads=2)) == 3
    assert local_processes(tiny_config(collector="multi", collector_workers=2, learner_threads=2, ppo={"num_envs": 4})) == 2
    check_collector(tiny_config(collector="multi", collector_workers=cores * 2, collector_oversubscribe=True,
                                ppo={"num_envs": cores * 4}))
    # a cluster's workers run elsewhere; a local Ray instance's run here
    assert local_processes(tiny_config(collector="ray", collector_workers=4, ray_address="auto")) == 1
    assert local_processes(tiny_config(collector="ray", collector_workers=4)) == 4
    assert not any(tmp_path.iterdir())


def test_bad_collector_fails_before_any_env_is_built(tmp_path, monkeypatch):
    import importlib.util

    built = []

    def factory(*args):
        built.append(args)
        return fake_env_factory(*args)

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real_find_spec(name, *a))
    with pytest.raises(ValueError, match=r"collector=ray needs the ray package, which is not installed: "
                                         r"pip install -e \"\.\[distributed\]\""):
        PolicyTrainer(tiny_config(collector="ray", collector_workers=2), tmp_path / "ray", factory)
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    with pytest.raises(ValueError, match=r"on this machine's 1 CPU cores"):
        PolicyTrainer(tiny_config(collector="multi", collector_workers=2), tmp_path / "multi", factory)
    assert built == [] and not (tmp_path / "ray").exists() and not (tmp_path / "multi").exists()


@pytest.mark.parametrize("address", ["localhost", "ray://head", "127.0.0.1:99999", "http://head:6379", "head:port"])
def test_malformed_ray_addresses_are_refused(address):
    with pytest.raises(ValueError, match=rf"ray_address='{address}' unknown; allowed: null \(a local Ray instance\), "
                                         r"auto, <host>:<port>, ray://<host>:<port>"):
        tiny_config(collector="ray", ray_address=address)
    for good in ("auto", "10.0.0.2:6379", "ray://head-node.cluster:10001", "[::1]:6379"):
        assert tiny_config(collector="ray", ray_address=good).ray_address == good


def _closed_port() -> int:
    import socket

    with socket.socket() as s:  # bound, never listening: a connection is refused at once
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_each_bad_ray_setting_is_refused_before_anything_is_built(tmp_path, monkeypatch):
    """Ray settings that would hang or retry for minutes are refused in the pre-flight, nothing built or written."""
    import importlib.util

    from prism_rl.train import collectors

    built = []

    def factory(*args):
        built.append(args)
        return fake_env_factory(*args)

    real_find_spec = importlib.util.find_spec  # as if ray were installed: the checks after the import one run
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: object() if name == "ray" else real_find_spec(name, *a))
    cores = os.cpu_count() or 1
    # a local instance whose actors reserve more CPUs than the machine has would wait forever
    with pytest.raises(ValueError, match=rf"ray_worker_cpus={cores + 1}: collector=ray with collector_workers=1 "
                                         rf"reserves {cores + 1} CPUs of the local Ray instance on this machine's {cores}"):
        PolicyTrainer(tiny_config(collector="ray", ray_worker_cpus=cores + 1), tmp_path / "cpus", factory)
    # an address where nothing answers: refused within ray_connect_timeout, not after minutes of retries
    port = _closed_port()
    with pytest.raises(ValueError, match=rf"ray_address=127.0.0.1:{port}: nothing answers at 127.0.0.1:{port} within "
                                         r"ray_connect_timeout=2 s"):
        PolicyTrainer(tiny_config(collector="ray", ray_address=f"127.0.0.1:{port}", ray_connect_timeout=2.0),
                      tmp_path / "addr", factory)
    with pytest.raises(ValueError, match=rf"ray_address=ray://127.0.0.1:{port}: nothing answers"):
        collectors.check_ray_address(f"ray://127.0.0.1:{port}", 2.0)
    # auto on a node that joined no cluster: a clear refusal instead of Ray's ConnectionError
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setattr(collectors, "RAY_CURRENT_CLUSTER", tmp_path / "no_cluster")
    with pytest.raises(ValueError, match=r"ray_address=auto: this node belongs to no Ray cluster"):
        PolicyTrainer(tiny_config(collector="ray", ray_address="auto"), tmp_path / "auto", factory)
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    with pytest.raises(ValueError, match=rf"ray_address=auto \(127.0.0.1:{port}\): nothing answers"):
        collectors.check_ray_address("auto", 2.0)
    assert built == [] and not any(tmp_path.iterdir())


def test_a_collector_that_fails_to_start_leaves_nothing_behind(tmp_path, monkeypatch):
    """The next run of that name starts clean: config.json and the logger's folder are removed."""
    from prism_rl.train import ppo

    def broken(*args, **kwargs):
        raise RuntimeError("the collector's workers did not start")

    monkeypatch.setattr(ppo, "make_collector", broken)
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="did not start"):
        train(tiny_config("height", logger="tensorboard", run_name="r"), run, env_factory=fake_env_factory)
    assert not run.exists()
    monkeypatch.undo()
    train(tiny_config("height", logger="none", run_name="r"), run, env_factory=fake_env_factory)  # not refused
    assert (run / "checkpoints" / "final.pt").is_file()


def test_worker_seeds_keep_one_worker_and_differ_across_workers():
    from prism_rl.train.collectors import worker_seeds

    assert worker_seeds(7, 1) == [7]
    seeds = worker_seeds(7, 4)
    assert len(set(seeds)) == 4 and seeds == worker_seeds(7, 4) and seeds != worker_seeds(8, 4)


@pytest.mark.slow
def test_multi_collector_trains_on_every_workers_rollout(tmp_path):
    """collector=multi: 2 worker processes with 2 envs each; every update holds both ([4, T])."""
    train_and_check(tiny_config("prism", total_frames=192, collector="multi", collector_workers=2), tmp_path, 3)


@pytest.mark.slow
def test_async_collector_with_two_workers(tmp_path):
    cfg = tiny_config("height", total_frames=256, collector="async", collector_workers=2,
                      collector_oversubscribe=True)
    lags = [row["policy_lag"] for row in train_and_check(cfg, tmp_path, 4)]
    assert all(0.0 <= lag <= 2.0 for lag in lags), lags


@pytest.mark.slow
def test_ray_collector_trains_on_a_local_ray_instance(tmp_path):
    """collector=ray: a local Ray instance bound to 127.0.0.1 with 2 worker actors, real envs
    (skipped without ray: ``pip install -e ".[distributed]"``)."""
    ray = pytest.importorskip("ray")
    cfg = TrainConfig.from_dict({
        "seed": 0, "total_frames": 64, "logger": "none", "progress": False, "collector": "ray",
        "collector_workers": 2, "env": {"setting": "train"}, "policy": {"variant": "height"},
        "ppo": {"num_envs": 4, "rollout_steps": 8, "epochs": 1, "minibatches": 2}, "eval": {"every": 0}})
    try:
        train_and_check(cfg, tmp_path, 2, env_factory=None)
    finally:
        ray.shutdown()


@pytest.mark.parametrize("logger", ["csv", "tensorboard"])
def test_training_records_a_video_every_kth_evaluation(tmp_path, logger):
    """eval.video_every=2: the 2nd and 4th held-out evaluations each record one episode into the logger."""
    cfg = tiny_config("height", total_frames=256, logger=logger, run_name="v", env={"setting": "train", "time_limit": 1.0},
                      eval={"every": 1, "episodes": 2, "max_steps": 20, "video_every": 2, "video_size": 32})
    train(cfg, tmp_path)  # the real CrowdNavEnv: it renders
    if logger == "csv":
        videos = sorted(p.name for p in (tmp_path / "csv" / "v" / "videos").rglob("*.pt"))
        assert videos == ["eval_128.pt", "eval_256.pt"], videos
        video = torch.load(next((tmp_path / "csv" / "v" / "videos").rglob("eval_128.pt")), weights_only=True)
        assert video.dtype == torch.uint8 and video.shape[0] == 1 and video.shape[2:] == (3, 32, 32)
        assert 2 <= video.shape[1] <= 12  # one frame per step of a 1 s episode, and the final state
    else:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        acc = EventAccumulator(str(tmp_path / "tb" / "v"), size_guidance={"images": 0})
        acc.Reload()
        images = acc.Images("video/eval")
        assert [e.step for e in images] == [128, 256]
        assert images[0].encoded_image_string[:6] == b"GIF89a" and images[0].width == 32
    with pytest.raises(ValueError, match="eval.video_every=-1 must be an integer >= 0"):
        tiny_config(eval={"video_every": -1})
