"""The compiled CPU kernels (``backend="numba"``) against the torch code (``backend="torch"``):
the same outputs on the same streams, with resets, slot re-use, finite-difference velocities,
heading keys, a robot that waits, batch shapes of any rank and both history outputs."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv

from prism_rl import keys
from prism_rl.models import PrismEncoder
from prism_rl.transforms import BACKENDS, StyleConfidence, StyleEncoder, TrajectoryHistory, prism_transforms

from transforms_helpers import partial_reset, walk
from transforms_toy_envs import LineCrowdEnv, ScriptedEnv


def small_encoder(T: int = 5) -> PrismEncoder:
    torch.manual_seed(0)
    return PrismEncoder(d_model=16, heads=2, T=T).eval()


def assert_same(a, b, where: str) -> None:
    assert set(a.keys(True, True)) == set(b.keys(True, True)), where
    for key in a.keys(True, True):
        x, y = a.get(key), b.get(key)
        if x.is_floating_point():
            torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-5, equal_nan=True,
                                       msg=lambda m: f"{where} {key}: {m}")
        else:
            assert torch.equal(x, y), f"{where} {key}"


def play(make_env, steps: int, resets: dict, T: int = 5, **kw) -> None:
    """Step a torch-backend and a numba-backend copy of the same env with the same actions;
    ``resets`` maps a step to the envs reset after it."""
    kw = {"every": 3, **kw}
    envs = [TransformedEnv(make_env(), prism_transforms(small_encoder(T), T=T, backend=b, **kw))
            for b in ("torch", "numba")]
    tds = [env.reset() for env in envs]
    assert_same(*tds, "reset")
    fresh = 0
    for step in range(steps):
        action = envs[0].action_spec.rand()
        tds = [env.step(td.set("action", action.clone()))["next"] for env, td in zip(envs, tds)]
        assert_same(*tds, f"step {step}")
        fresh += int(tds[0][keys.PRISM_FRESH].sum())
        if step in resets:
            tds = [partial_reset(env, td, resets[step]) for env, td in zip(envs, tds)]
            assert_same(*tds, f"reset after step {step}")
    assert fresh > 0  # the encoder ran: z, alpha and the gate were compared too


@pytest.mark.parametrize("history_output", ["when_encoding", "every_step"])
@pytest.mark.parametrize("batch", [(4,), (2, 3)])
def test_kernels_match_torch_with_resets_and_slot_reuse(batch, history_output):
    mask = torch.zeros(batch, dtype=torch.bool)
    mask.view(-1)[::2] = True
    play(lambda: LineCrowdEnv(batch, 5, num_valid=4, respawn_every=4), 24, {9: mask, 15: ~mask},
         T=5, history_output=history_output)


@pytest.mark.parametrize("T", [1, 2])
def test_kernels_match_torch_on_an_unbatched_env_and_the_shortest_windows(T):
    play(lambda: LineCrowdEnv((), 4, respawn_every=3), 10, {5: torch.tensor(True)}, T=T, every=1,
         velocity_key=None, history_output="every_step")


def test_kernels_match_torch_with_finite_differences_and_heading():
    make = lambda: LineCrowdEnv((3,), 4, velocity_key=None, heading_key=("agents", "heading"),  # noqa: E731
                                respawn_every=5)
    play(make, 20, {11: torch.tensor([True, False, True])}, T=5, velocity_key=None,
         heading_key=("agents", "heading"), history_output="every_step")


def test_kernels_match_torch_when_the_robot_waits_or_is_absent():
    positions = walk(16, (3,), 4, seed=2, robot_still=9)  # rules 3 and 4 of the local frame
    valid = torch.ones(17, 3, 4, dtype=torch.bool)
    valid[:6, 1, 0] = False  # env 1: no robot for the first frames
    valid[4:8, 2, 2] = False  # env 2: a human leaves and comes back
    play(lambda: ScriptedEnv(positions, valid), 16, {}, T=5, id_key=None, velocity_key=None,
         history_output="every_step")


def test_kernels_match_torch_on_the_crowd_env():
    from prism_rl.envs import CrowdNavEnv

    envs = [TransformedEnv(CrowdNavEnv(num_envs=6, setting="more_crowded", seed=1),
                           prism_transforms(small_encoder(30), backend=b, history_output="every_step"))
            for b in ("torch", "numba")]
    tds = [env.reset() for env in envs]
    fresh = 0
    for step in range(70):  # auto-resets of finished episodes, as collectors step
        action = envs[0].action_spec.rand()
        outs = []
        for i, env in enumerate(envs):
            out, tds[i] = env.step_and_maybe_reset(tds[i].set("action", action.clone()))
            outs.append(out)
        assert_same(*outs, f"step {step}")
        assert_same(*tds, f"step {step} (after auto-reset)")
        fresh += int(outs[0]["next", *keys.PRISM_FRESH].sum())
    assert fresh > 0


def test_auto_uses_the_kernels_on_cpu_float_and_torch_elsewhere():
    history = TrajectoryHistory(4, velocity_key=None, id_key=None)
    assert history.backend == "auto" and history._use_kernels(torch.zeros(1))
    assert not history._use_kernels(torch.zeros(1, dtype=torch.bfloat16))
    assert not TrajectoryHistory(4, backend="torch")._use_kernels(torch.zeros(1))


@pytest.mark.parametrize("make", [
    lambda b: TrajectoryHistory(4, backend=b),
    lambda b: StyleEncoder(small_encoder(), backend=b),
    lambda b: StyleConfidence(backend=b),
    lambda b: prism_transforms(small_encoder(), backend=b),
])
def test_bad_backend_names_the_field_and_the_choices(make):
    with pytest.raises(ValueError, match=r"backend='cuda' unknown; allowed: auto, torch, numba"):
        make("cuda")
    assert BACKENDS == ("auto", "torch", "numba")


def test_numba_backend_refuses_state_it_cannot_run_on():
    env = TransformedEnv(LineCrowdEnv((2,), 3), TrajectoryHistory(4, backend="numba"))
    env.transform.transform_observation_spec(env.base_env.observation_spec.clone())
    td = env.base_env.reset()
    td = td.apply(lambda x: x.to(torch.bfloat16) if x.is_floating_point() else x)
    with pytest.raises(ValueError, match=r"TrajectoryHistory: backend='numba' runs on float32 / float64 "
                                         r"CPU tensors only, the state is torch.bfloat16 on cpu"):
        env.transform._reset(td, td)
