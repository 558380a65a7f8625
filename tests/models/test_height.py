"""HEIGHT actor-critic: shapes, masking, variant inputs, gradient isolation, recurrent state."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from prism_rl import keys
from prism_rl.models.height import (
    FEATURES_KEY,
    RECURRENT_STATE_KEY,
    VARIANTS,
    HeightActorCritic,
    HeightConfig,
    variant_in_keys,
)

K = 14
A = K + 1
D = 16  # small style size keeps the tests fast
R = 180


def make_td(n: int = 4, visible=(3, 0, 14, 7), seed: int = 0, batch=None) -> TensorDict:
    """A hand-made observation: env i sees ``visible[i]`` humans (rows 0..v-1), rest padding."""
    g = torch.Generator().manual_seed(seed)
    batch = list(batch) if batch is not None else [n]
    robot = torch.rand(*batch, 5, generator=g) * 8 - 4
    vel = torch.rand(*batch, 2, generator=g) - 0.5
    humans = torch.randn(*batch, K, 4, generator=g) * 2
    mask = torch.zeros(*batch, K, dtype=torch.bool)
    slot = torch.full((*batch, K), -1, dtype=torch.long)
    for i, v in enumerate(visible):
        mask[..., i, :v] = True
        perm = torch.randperm(K, generator=g)[:v] + 1
        slot[..., i, :v] = perm
    humans = torch.where(mask.unsqueeze(-1), humans, 0.0)
    stiffness = torch.rand(*batch, A, generator=g)
    stiffness[..., 0] = float("nan")
    sees = torch.rand(*batch, A, generator=g) < 0.5
    sees[..., 0] = False
    td = TensorDict(
        {
            keys.OBS_ROBOT: robot,
            keys.OBS_ROBOT_VELOCITY: vel,
            keys.OBS_HUMANS: humans,
            keys.OBS_HUMAN_MASK: mask,
            keys.OBS_HUMAN_SLOT: slot,
            keys.OBS_LIDAR: torch.rand(*batch, R, generator=g) * 6,
            keys.AGENTS_STIFFNESS: stiffness,
            keys.AGENTS_SEES_ROBOT: sees,
            keys.PRISM_Z: torch.randn(*batch, A, D, generator=g),
            keys.PRISM_ALPHA: torch.rand(*batch, A, generator=g),
            "is_init": torch.ones(*batch, 1, dtype=torch.bool),
        },
        batch_size=batch,
    )
    return td


def build(variant: str, seed: int = 0, **kw) -> HeightActorCritic:
    torch.manual_seed(seed)
    return HeightActorCritic(HeightConfig(variant=variant, style_dim=D, **kw))


def logits_and_value(net: HeightActorCritic, td: TensorDict):
    out = net.operator(td.clone())
    return out["logits"], out["state_value"]


@pytest.mark.parametrize("variant", VARIANTS)
def test_shapes_discrete(variant):
    net = build(variant)
    td = make_td()
    out = net.actor(td.clone())
    assert out["action"].shape == (4,) and out["action"].dtype == torch.int64
    assert ((out["action"] >= 0) & (out["action"] < 9)).all()
    assert out["action_log_prob"].shape == (4,)
    assert out["logits"].shape == (4, 9)
    assert out[FEATURES_KEY].shape == (4, 128)
    assert out[("next", RECURRENT_STATE_KEY)].shape == (4, 1, 128)
    assert net.critic(td.clone())["state_value"].shape == (4, 1)
    # near-uniform initial policy (actor output gain 0.01)
    assert torch.allclose(out["action_log_prob"], torch.full((4,), -math.log(9)), atol=0.05)


def test_shapes_continuous_within_bounds():
    net = build("height", action_head="continuous", continuous_low=(-0.5, -1.0), continuous_high=(0.5, 1.0))
    out = net.actor(make_td())
    assert out["action"].shape == (4, 2)
    assert (out["action"][:, 0].abs() <= 0.5).all() and (out["action"][:, 1].abs() <= 1.0).all()
    assert out["action_log_prob"].shape == (4,)
    assert torch.isfinite(out["action_log_prob"]).all()


def test_deterministic_mode_is_argmax():
    net = build("height")
    td = make_td()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = net.actor(td.clone())
    assert torch.equal(out["action"], out["logits"].argmax(-1))


@pytest.mark.parametrize("variant", VARIANTS)
def test_padded_rows_do_not_change_outputs(variant):
    net = build(variant)
    td = make_td()
    ref_logits, ref_value = logits_and_value(net, td)
    pad = ~td[keys.OBS_HUMAN_MASK]
    noisy = td.clone()
    noisy[keys.OBS_HUMANS] = torch.where(pad.unsqueeze(-1), torch.randn(4, K, 4) * 100, td[keys.OBS_HUMANS])
    env, row = pad.nonzero()[0].tolist()
    noisy[keys.OBS_HUMANS][env, row] = float("nan")  # even NaN in one padded row
    # the style / stiffness of agents that are not visible must not matter either
    seen = torch.zeros(4, A, dtype=torch.bool)
    slot = td[keys.OBS_HUMAN_SLOT]
    seen.scatter_(1, slot.clamp(min=0), slot >= 0)
    unseen = ~seen
    noisy[keys.PRISM_Z] = torch.where(unseen.unsqueeze(-1), torch.randn(4, A, D) * 50, td[keys.PRISM_Z])
    noisy[keys.PRISM_ALPHA] = torch.where(unseen, torch.rand(4, A), td[keys.PRISM_ALPHA])
    noisy[keys.AGENTS_STIFFNESS] = torch.where(unseen, torch.rand(4, A), td[keys.AGENTS_STIFFNESS])
    noisy[keys.AGENTS_SEES_ROBOT] = torch.where(unseen, torch.rand(4, A) < 0.5, td[keys.AGENTS_SEES_ROBOT])
    logits, value = logits_and_value(net, noisy)
    torch.testing.assert_close(logits, ref_logits, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(value, ref_value, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("variant", VARIANTS)
def test_no_visible_human_is_finite_and_ignores_rows(variant):
    net = build(variant)
    td = make_td(visible=(0, 0, 0, 0))
    logits, value = logits_and_value(net, td)
    assert torch.isfinite(logits).all() and torch.isfinite(value).all()
    td2 = td.clone()
    td2[keys.OBS_HUMANS] = torch.randn(4, K, 4)
    logits2, _ = logits_and_value(net, td2)
    torch.testing.assert_close(logits2, logits)
    # and an empty env does not disturb its neighbours in the batch
    mixed = make_td()
    l_mixed, _ = logits_and_value(net, mixed)
    assert torch.isfinite(l_mixed).all()


def test_visible_humans_change_outputs():
    net = build("height")
    td = make_td()
    logits, _ = logits_and_value(net, td)
    td2 = td.clone()
    td2[keys.OBS_HUMANS][0, 0] += 1.0  # a visible row of env 0
    logits2, _ = logits_and_value(net, td2)
    assert not torch.allclose(logits2[0], logits[0])
    torch.testing.assert_close(logits2[1:], logits[1:])


def test_only_oracle_reads_stiffness():
    for variant in VARIANTS:
        reads = keys.AGENTS_STIFFNESS in build(variant).in_keys
        assert reads == (variant in ("oracle", "oracle_vis")), variant
        assert (keys.AGENTS_SEES_ROBOT in build(variant).in_keys) == (variant in ("vis", "oracle_vis")), variant
        assert (keys.PRISM_Z in variant_in_keys(variant)) == (variant == "prism")
    # height and prism run without the privileged key
    for variant in ("height", "prism"):
        td = make_td().exclude(keys.AGENTS_STIFFNESS)
        build(variant).operator(td)
    # changing stiffness of visible humans changes only the oracle
    td = make_td()
    td2 = td.clone()
    td2[keys.AGENTS_STIFFNESS] = 1.0 - td[keys.AGENTS_STIFFNESS]
    for variant in VARIANTS:
        net = build(variant)
        a, _ = logits_and_value(net, td)
        b, _ = logits_and_value(net, td2)
        assert torch.allclose(a, b) == (variant not in ("oracle", "oracle_vis")), variant


def test_prism_style_inputs_change_outputs():
    net = build("prism")
    td = make_td()
    a, _ = logits_and_value(net, td)
    td2 = td.clone()
    td2[keys.PRISM_ALPHA] = 1.0 - td[keys.PRISM_ALPHA]
    b, _ = logits_and_value(net, td2)
    assert not torch.allclose(a[[0, 2, 3]], b[[0, 2, 3]])
    torch.testing.assert_close(a[1], b[1])  # env 1 sees nobody


def test_gradient_reaches_projection_not_encoder():
    net = build("prism")
    upstream = torch.nn.Linear(D, D)  # stands in for the frozen encoder's last layer
    td = make_td()
    td[keys.PRISM_Z] = upstream(td[keys.PRISM_Z])
    z = td[keys.PRISM_Z]
    z.retain_grad()
    out = net.operator(td)
    (out["logits"].logsumexp(-1).sum() + out["state_value"].sum() + out["logits"][:, 0].sum()).backward()
    proj = net.embedding.style_proj
    assert proj.weight.grad is not None and proj.weight.grad.abs().sum() > 0
    assert z.grad is None
    assert upstream.weight.grad is None


def test_gru_state_resets_on_is_init():
    net = build("height")
    td = make_td()
    td[RECURRENT_STATE_KEY] = torch.randn(4, 1, 128)
    zero = td.clone()
    zero[RECURRENT_STATE_KEY] = torch.zeros(4, 1, 128)
    a, _ = logits_and_value(net, td)
    b, _ = logits_and_value(net, zero)
    torch.testing.assert_close(a, b)  # is_init=True: the stored state is ignored
    td["is_init"] = torch.zeros(4, 1, dtype=torch.bool)
    zero["is_init"] = torch.zeros(4, 1, dtype=torch.bool)
    a, _ = logits_and_value(net, td)
    b, _ = logits_and_value(net, zero)
    assert not torch.allclose(a, b)


def test_recurrent_mode_matches_step_by_step():
    """A [N, T] pass in recurrent mode equals T single steps, with a reset in the middle."""
    net = build("prism")
    n, t = 4, 6
    seq = make_td(batch=(n, t), seed=3)
    seq["is_init"] = torch.zeros(n, t, 1, dtype=torch.bool)
    seq["is_init"][:, 0] = True
    seq["is_init"][1, 3] = True  # env 1 starts a new episode at step 3
    hidden = torch.zeros(n, 1, 128)
    step_logits, stored = [], []
    for i in range(t):
        step = seq[:, i].clone()
        # as the env's TensorDictPrimer does, the stored state is zero where an episode starts
        hidden = torch.where(step["is_init"].unsqueeze(-1), 0.0, hidden)
        step[RECURRENT_STATE_KEY] = hidden
        stored.append(hidden)
        out = net.operator(step)
        step_logits.append(out["logits"])
        hidden = out[("next", RECURRENT_STATE_KEY)]
    seq[RECURRENT_STATE_KEY] = torch.stack(stored, 1)
    with set_recurrent_mode(True):
        out = net.operator(seq.clone())
    torch.testing.assert_close(out["logits"], torch.stack(step_logits, 1), rtol=1e-4, atol=1e-5)


def test_bad_config_messages():
    with pytest.raises(ValueError, match=r"policy.variant='bogus' unknown; allowed: height, prism, oracle"):
        HeightConfig(variant="bogus")
    with pytest.raises(ValueError, match="policy.action_head"):
        HeightConfig(action_head="gaussian")
    with pytest.raises(ValueError, match="policy.gru_hidden"):
        HeightConfig(gru_hidden=-3)
    with pytest.raises(ValueError, match="unknown field"):
        HeightConfig.from_dict({"variant": "height", "hiden": 3})
    from torchrl.data import Categorical

    with pytest.raises(ValueError, match="num_actions=9"):
        HeightActorCritic(HeightConfig(), action_spec=Categorical(5))


def test_policy_yaml_names_its_schema_and_holds_only_the_variant():
    """The defaults live in HeightConfig (Hydra's schema/policy); tests/train/test_config_schema.py checks
    what the policy files compose to."""
    yaml = pytest.importorskip("yaml")
    conf = Path(__file__).resolve().parents[2] / "conf" / "policy"
    base = yaml.safe_load((conf / "height.yaml").read_text())
    assert base.pop("defaults") == [{"optional /schema@_here_": "policy"}, "_self_"]
    assert base == {"variant": "height"} and HeightConfig.from_dict(base).to_dict() == HeightConfig().to_dict()
    for variant in ("prism", "oracle"):
        extra = yaml.safe_load((conf / f"{variant}.yaml").read_text())
        assert extra["defaults"] == ["height", "_self_"]
        assert {k: v for k, v in extra.items() if k != "defaults"} == {"variant": variant}


@pytest.mark.parametrize("variant", VARIANTS)
def test_outputs_do_not_depend_on_batch_neighbours(variant):
    """Env 0 alone (3 visible humans) equals env 0 batched with an env that sees all 14."""
    net = build(variant)
    td = make_td()
    full, full_v = logits_and_value(net, td)
    alone, alone_v = logits_and_value(net, td[:1])
    torch.testing.assert_close(alone, full[:1], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(alone_v, full_v[:1], rtol=1e-5, atol=1e-6)


def _crowd_reference(emb, r, rows, valid):
    """The crowd vector through ``nn.MultiheadAttention`` on every padded row (the reference computation)."""
    m, k = valid.reshape(-1, valid.shape[-1]).shape
    h = emb.human_embed(rows).reshape(m, k, -1)
    valid_flat = valid.reshape(m, k)
    pad = ~valid_flat & valid_flat.any(-1, keepdim=True)
    h, _ = emb.human_attn(h, h, h, key_padding_mask=pad, need_weights=False)
    h = torch.where(valid_flat.unsqueeze(-1), emb.human_out(h), 0.0)
    q = emb.query(r).reshape(m, 1, -1)
    scores = ((q * emb.key(h)).sum(-1) / math.sqrt(emb.config.attn_dim)).masked_fill(~valid_flat, -3.0e38)
    return ((torch.softmax(scores, -1) * valid_flat).unsqueeze(-1) * h).sum(-2)


def test_packed_crowd_attention_equals_padded_multihead_attention():
    """The row-wise layers run on valid rows only (packed); the crowd vector and its gradients are
    those of ``nn.MultiheadAttention`` over the padded rows."""
    net = build("height")
    net.train()
    emb = net.embedding
    td = make_td(6, visible=(3, 0, 14, 7, 1, 2))
    valid = td[keys.OBS_HUMAN_MASK]
    r = emb.robot_embed(emb.robot_node(td[keys.OBS_ROBOT], td[keys.OBS_ROBOT_VELOCITY]))
    rows = emb.human_rows(td[keys.OBS_HUMANS], valid, ())
    ours, ref = emb._crowd(r, rows, valid), _crowd_reference(emb, r, rows, valid)
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-6)
    assert (ours[1] == 0).all()  # no visible human: a zero crowd vector
    params = list(emb.parameters())
    grads = [torch.autograd.grad(out.square().sum(), params, allow_unused=True, retain_graph=True)
             for out in (emb._crowd(r, rows, valid), _crowd_reference(emb, r, rows, valid))]
    for a, b in zip(*grads):
        torch.testing.assert_close(torch.zeros(()) if a is None else a, torch.zeros(()) if b is None else b,
                                   rtol=1e-4, atol=1e-6)
