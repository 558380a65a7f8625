"""The learner's options: how a timeout enters the value targets (``ppo.time_limit``), reward scaling
(``ppo.reward_scaling``), input scaling and the time input (``policy.input_scaling``,
``policy.time_input``) and the visibility variants (``policy=vis``, ``policy=oracle_vis``)."""

from __future__ import annotations


import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from prism_rl import keys
from prism_rl.models.height import HeightConfig, HeightEmbedding, variant_in_keys
from prism_rl.train.ppo import PolicyTrainer, ReturnScaler
from prism_rl.validation import ConfigError

from tests.train.test_policy_training import fake_env_factory, reads_key, tiny_config, train_and_check

GAMMA = 0.9
V_NEXT = 10.0  # the critic's value of the state after the timeout


def _toy_trajectory() -> TensorDict:
    """One env, 3 steps, rewards 1, 2, 3, V(s_t) = 0.5; the episode ends at the third step by a
    timeout (done, truncated, not terminated)."""
    done = torch.tensor([[[False], [False], [True]]])
    return TensorDict({
        "state_value": torch.full((1, 3, 1), 0.5),
        "next": {keys.REWARD: torch.tensor([[[1.0], [2.0], [3.0]]]), keys.DONE: done,
                 keys.TERMINATED: torch.zeros_like(done), keys.TRUNCATED: done.clone(),
                 "obs": torch.zeros(1, 3, 1)},
    }, batch_size=[1, 3])


def _trainer_with_constant_critic(tmp_path, **ppo) -> PolicyTrainer:
    cfg = tiny_config(ppo={"gamma": GAMMA, "lmbda": 1.0, "normalize_advantage": False, **ppo})
    trainer = PolicyTrainer(cfg, tmp_path, fake_env_factory)
    critic = TensorDictModule(lambda obs: torch.full((*obs.shape[:-1], 1), V_NEXT), in_keys=["obs"],
                              out_keys=["state_value"])
    trainer.net.__dict__["critic"] = critic  # the bootstrap value of a truncated end
    return trainer


@pytest.mark.parametrize("time_limit, targets", [
    # a cut: the timeout's step is bootstrapped, 3 + 0.9 * 10 = 12, then 2 + 0.9 * 12, 1 + 0.9 * 12.8
    ("bootstrap", [12.52, 12.8, 12.0]),
    # an end: the timeout's step has no future, 3, then 2 + 0.9 * 3, 1 + 0.9 * 4.7
    ("terminal", [5.23, 4.7, 3.0]),
])
def test_time_limit_gives_the_documented_targets(tmp_path, time_limit, targets):
    trainer = _trainer_with_constant_critic(tmp_path, time_limit=time_limit)
    data = _toy_trajectory()
    trainer.compute_advantage(data)
    trainer.close()
    torch.testing.assert_close(data["value_target"].flatten(), torch.tensor(targets))
    torch.testing.assert_close(data["advantage"].flatten(), torch.tensor(targets) - 0.5)


def test_bad_time_limit_names_the_field():
    with pytest.raises(ConfigError, match=r"ppo.time_limit=.*'cut'.*bootstrap, terminal"):
        tiny_config(ppo={"time_limit": "cut"})


def test_return_scaler_divides_by_the_std_of_the_discounted_return():
    scaler = ReturnScaler(num_envs=2, gamma=0.5)
    reward = torch.tensor([[1.0, 1.0, 1.0], [2.0, 0.0, 4.0]])
    done = torch.tensor([[False, True, False], [False, False, False]])
    out = scaler(reward, done)
    # running returns: env 0: 1, 1.5 (done: reset), 1; env 1: 2, 1, 4.5
    returns = np.array([1.0, 1.5, 1.0, 2.0, 1.0, 4.5])
    torch.testing.assert_close(out, reward / float(np.std(returns)))
    assert scaler.ret.tolist() == [1.0, 4.5]
    # a second batch joins the same moments
    out2 = scaler(torch.ones(2, 1), torch.zeros(2, 1, dtype=torch.bool))
    returns = np.concatenate([returns, [1.5, 3.25]])
    torch.testing.assert_close(out2, torch.ones(2, 1) / float(np.std(returns)))
    other = ReturnScaler(num_envs=2, gamma=0.5)
    other.load_state_dict(scaler.state_dict())
    a, b = other.state_dict(), scaler.state_dict()
    assert torch.equal(a.pop("ret"), b.pop("ret")) and a == b
    with pytest.raises(ValueError, match="holds 3 env rows, this run has 2"):
        ReturnScaler(num_envs=2, gamma=0.5).load_state_dict({**scaler.state_dict(), "ret": torch.zeros(3)})


def test_reward_scaling_scales_the_targets_and_resumes(tmp_path):
    trainer = _trainer_with_constant_critic(tmp_path / "toy", reward_scaling=True, time_limit="terminal")
    assert trainer.reward_scaler.ret.shape == (4,)
    trainer.reward_scaler = ReturnScaler(num_envs=1, gamma=GAMMA)  # the toy trajectory's one env row
    data = _toy_trajectory()
    trainer.compute_advantage(data)
    trainer.close()
    std = float(np.std([1.0, 2.0 + GAMMA, 3.0 + GAMMA * (2.0 + GAMMA)]))
    torch.testing.assert_close(data["next", keys.REWARD].flatten(), torch.tensor([1.0, 2.0, 3.0]) / std)
    torch.testing.assert_close(data["value_target"].flatten(), torch.tensor([5.23, 4.7, 3.0]) / std)
    # the statistics are part of the checkpoint: a resumed run continues them
    cfg = tiny_config(total_frames=64, ppo={"reward_scaling": True})
    train_and_check(cfg, tmp_path / "run", updates=1)
    cfg2 = tiny_config(total_frames=128, resume=True, ppo={"reward_scaling": True})
    saved = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)["reward_scaler"]
    resumed = PolicyTrainer(cfg2, tmp_path / "run", fake_env_factory)
    assert resumed.reward_scaler.count == saved["count"] == 64
    assert resumed.reward_scaler.mean == pytest.approx(saved["mean"])
    resumed.close()


# ------------------------------------------------------------------------------ input rows
def _rows(variant: str, **cfg) -> tuple[torch.Tensor, torch.Tensor]:
    """Human rows of a 1-env batch with 3 humans in slots 1..3 (rows hold slots 2, 3, 1)."""
    c = HeightConfig(variant=variant, **cfg)
    emb = HeightEmbedding(c)
    humans = torch.tensor([[[3.0, -1.5, 0.5, 0.0], [6.0, 0.0, 0.0, -0.25], [1.5, 1.5, 0.25, 0.25]]])
    valid = torch.ones(1, 3, dtype=torch.bool)
    slot = torch.tensor([[2, 3, 1]])
    mu = torch.tensor([[float("nan"), 0.1, 0.9, 0.5]])
    sees = torch.tensor([[False, True, False, True]])
    extra = {"oracle": (slot, mu), "oracle_vis": (slot, mu, sees), "vis": (slot, sees), "height": ()}[variant]
    return emb.human_rows(humans, valid, extra), humans


def test_oracle_vis_row_carries_the_flag_of_its_human():
    rows, humans = _rows("oracle_vis")
    assert rows.shape == (1, 3, 6)
    torch.testing.assert_close(rows[..., :4], humans)
    # row 0 holds slot 2 (mu 0.9, blind), row 1 slot 3 (mu 0.5, sees), row 2 slot 1 (mu 0.1, sees)
    assert rows[0, :, 4].tolist() == pytest.approx([0.9, 0.5, 0.1])
    assert rows[0, :, 5].tolist() == [0.0, 1.0, 1.0]
    vis, _ = _rows("vis")
    assert vis.shape == (1, 3, 5) and vis[0, :, 4].tolist() == [0.0, 1.0, 1.0]


def test_standard_scaling_puts_the_columns_on_one_scale():
    rows, humans = _rows("oracle_vis", input_scaling="standard", position_scale=3.0, velocity_scale=0.5,
                         stiffness_mean=0.5, stiffness_std=0.25)
    torch.testing.assert_close(rows[0, :, :2], humans[0, :, :2] / 3.0)
    torch.testing.assert_close(rows[0, :, 2:4], humans[0, :, 2:4] / 0.5)
    assert rows[0, :, 4].tolist() == pytest.approx([1.6, 0.0, -1.6])
    assert rows[0, :, 5].tolist() == [-1.0, 1.0, 1.0]


def test_style_standardisation_uses_the_given_statistics():
    c = HeightConfig(variant="prism", style_dim=2, input_scaling="standard")
    emb = HeightEmbedding(c)
    emb.set_style_statistics(torch.tensor([1.0, -1.0]), torch.tensor([0.5, 2.0]))
    with torch.no_grad():
        emb.style_proj.weight.copy_(torch.eye(8, 2))
        emb.style_proj.bias.zero_()
    z = torch.tensor([[[0.0, 0.0], [2.0, 3.0], [0.0, 0.0]]])  # robot, human 1 (estimate), human 2 (none yet)
    alpha = torch.tensor([[0.0, 0.7, 0.0]])
    rows = emb.human_rows(torch.zeros(1, 2, 4), torch.ones(1, 2, dtype=torch.bool),
                          (torch.tensor([[1, 2]]), z, alpha))
    assert rows[0, 0, 4:6].tolist() == pytest.approx([2.0, 2.0])  # (2 - 1) / 0.5, (3 + 1) / 2
    assert rows[0, 1, 4:6].tolist() == [0.0, 0.0]  # no estimate: the mean style
    assert rows[0, :, -1].tolist() == pytest.approx([0.7, 0.0])
    with pytest.raises(ValueError, match=r"shape \[2\]"):
        emb.set_style_statistics(torch.zeros(3), torch.ones(3))
    with pytest.raises(ValueError, match="std > 0"):
        emb.set_style_statistics(torch.zeros(2), torch.tensor([1.0, 0.0]))


def test_time_input_joins_the_robot_node():
    assert variant_in_keys("vis", time_input=True)[5] == keys.OBS_TIME_LEFT
    c = HeightConfig(variant="height", time_input=True)
    assert c.robot_feature_dim == 6
    emb = HeightEmbedding(c)
    args = (torch.zeros(2, 5), torch.zeros(2, 2), torch.zeros(2, 3, 4), torch.zeros(2, 3, dtype=torch.bool),
            torch.full((2, 180), 5.0))
    a = emb(*args, torch.tensor([[1.0], [1.0]]))
    b = emb(*args, torch.tensor([[1.0], [0.0]]))
    assert torch.equal(a[0], b[0]) and not torch.equal(a[1], b[1])
    with pytest.raises(TypeError, match="expects 1 extra"):
        emb(*args)


@pytest.mark.parametrize("variant", ["vis", "oracle_vis"])
def test_visibility_variants_train(tmp_path, variant):
    cfg = tiny_config(variant, total_frames=64, policy={"variant": variant, "input_scaling": "standard",
                                                        "time_input": True},
                      ppo={"time_limit": "terminal", "reward_scaling": True, "clip_value": False})
    train_and_check(cfg, tmp_path, updates=1)


def test_only_visibility_variants_read_sees_robot(tmp_path):
    """Training on an env whose flag is flipped changes the weights only for vis and oracle_vis."""

    def flip(td):
        td[keys.AGENTS_SEES_ROBOT] = ~td[keys.AGENTS_SEES_ROBOT] & td[keys.AGENTS_VALID]
        td[keys.AGENTS_SEES_ROBOT][:, 0] = False
        return td

    for variant in ("oracle", "vis", "oracle_vis"):
        assert reads_key(variant, flip, tmp_path) == (variant != "oracle"), variant


@pytest.mark.parametrize("variant", ["height", "oracle", "oracle_vis", "vis"])
def test_only_the_ground_truth_variants_get_a_privileged_env(variant):
    """The real env of a run outputs the true mu / visibility flag only for the variants that read them."""
    from prism_rl.models import HeightActorCritic
    from prism_rl.train.rollout import build_env

    cfg = tiny_config(variant)
    cfg.policy.lidar_rays = 180
    env = build_env(cfg, 2, 0, HeightActorCritic(cfg.policy), None)
    try:
        td = env.rollout(2, break_when_any_done=False)
        present = {key for key in keys.PRIVILEGED_KEYS if ("next", *key) in td.keys(True)}
        wanted = {key for key in keys.PRIVILEGED_KEYS if key in variant_in_keys(variant)}
        assert present == (set(keys.PRIVILEGED_KEYS) if variant != "height" else set())
        assert wanted <= present
    finally:
        env.close()


def test_shuffled_input_control_moves_every_extra_column_with_one_permutation():
    """policy.input_control=shuffled: the real env's mu and flag stay those of the same crowd, attached to
    other humans of the same env by one permutation per episode; the robot and absent slots keep theirs."""
    from prism_rl.models import HeightActorCritic
    from prism_rl.train.rollout import build_env

    def rollout(control):
        cfg = tiny_config("oracle_vis", policy={"variant": "oracle_vis", "input_control": control})
        cfg.policy.lidar_rays = 180
        env = build_env(cfg, 3, 0, HeightActorCritic(cfg.policy), None)
        try:
            return env.rollout(3, break_when_any_done=False)
        finally:
            env.close()

    plain, shuffled = rollout("none"), rollout("shuffled")
    valid = plain[keys.AGENTS_VALID]
    assert torch.equal(valid, shuffled[keys.AGENTS_VALID]) and torch.equal(plain[keys.AGENTS_ID], shuffled[keys.AGENTS_ID])
    mu, mu_s = plain[keys.AGENTS_STIFFNESS], shuffled[keys.AGENTS_STIFFNESS]
    sees, sees_s = plain[keys.AGENTS_SEES_ROBOT], shuffled[keys.AGENTS_SEES_ROBOT]
    same = lambda a, b: torch.allclose(a, b, equal_nan=True)  # noqa: E731  (the robot's and padding's mu: NaN)
    assert same(mu_s[..., 0], mu[..., 0]) and same(mu_s[~valid], mu[~valid])
    moved = False
    for e in range(3):
        humans = valid[e, 0].clone()
        humans[0] = False
        assert sorted(mu_s[e, 0, humans].tolist()) == sorted(mu[e, 0, humans].tolist())
        # one permutation for both columns: (mu, flag) pairs travel together, and stay fixed in the episode
        pairs = sorted(zip(mu[e, 0, humans].tolist(), sees[e, 0, humans].tolist()))
        assert sorted(zip(mu_s[e, 0, humans].tolist(), sees_s[e, 0, humans].tolist())) == pairs
        assert torch.equal(mu_s[e, 1, humans], mu_s[e, 0, humans])
        moved |= not torch.equal(mu_s[e, 0, humans], mu[e, 0, humans])
    assert moved
    with pytest.raises(ConfigError, match=r"input_control='swap'.*none, shuffled"):
        HeightConfig(input_control="swap")


def test_the_privileged_env_is_the_same_env_with_two_more_keys():
    """The oracle's env differs from HEIGHT's only by the ground-truth keys: under the same actions every
    other entry (observations, rewards, dones, episode statistics) is the same."""
    from prism_rl.models import HeightActorCritic
    from prism_rl.train.rollout import build_env

    def rollout(variant):
        cfg = tiny_config(variant)
        cfg.policy.lidar_rays = 180
        env = build_env(cfg, 2, 7, HeightActorCritic(cfg.policy), None)
        g = torch.Generator().manual_seed(0)
        try:
            return env.rollout(40, policy=lambda td: td.set("action", torch.randint(0, 9, (2,), generator=g)),
                               break_when_any_done=False)
        finally:
            env.close()

    plain, privileged = rollout("height"), rollout("oracle")
    shared = set(plain.keys(True, True))
    assert set(privileged.keys(True, True)) - shared == {("next", *k) for k in keys.PRIVILEGED_KEYS} | set(keys.PRIVILEGED_KEYS)
    for key in shared:
        a, b = plain[key], privileged[key]
        same = torch.allclose(a, b, equal_nan=True) if a.dtype.is_floating_point else torch.equal(a, b)
        assert same, key
