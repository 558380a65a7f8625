"""Copies of the PRISM transforms are independent and never copy the env; keys are checked when
attached."""

from __future__ import annotations

import copy

import pytest
import torch
from torchrl.envs import TransformedEnv
from transforms_toy_envs import LineCrowdEnv

from prism_rl.models import PrismEncoder
from prism_rl.transforms import TrajectoryHistory, prism_transforms


def stack(seed=0):
    encoder = PrismEncoder(d_model=16, heads=2, T=6, D=8, ffn_dim=32, head_hidden=16)
    return TransformedEnv(LineCrowdEnv((4,), 5, episode_len=50, seed=seed), prism_transforms(encoder, every=2))


def states(compose):
    return [{name: getattr(t, name).clone() for name in t._state_names} for t in compose]


def run(env, steps):
    td = env.reset()
    for _ in range(steps):
        td["action"] = torch.zeros(env.batch_size + (1,))
        td = env.step_and_maybe_reset(td)[1]
    return td


@pytest.mark.parametrize("how", ["clone", "deepcopy"])
def test_a_copy_of_a_used_transform_is_independent(how):
    env = stack()
    run(env, 7)
    before = states(env.transform)
    twin = env.transform.clone() if how == "clone" else copy.deepcopy(env.transform)
    assert all(all(torch.equal(a[k], b[k]) for k in a)  # the state is copied, not reset
               for a, b in zip(states(twin), before))
    for t, u in zip(env.transform, twin):
        for name in t._state_names:
            assert getattr(t, name).data_ptr() != getattr(u, name).data_ptr(), name
    other = TransformedEnv(LineCrowdEnv((4,), 5, episode_len=50, seed=9), twin)
    run(other, 11)  # stepping the copy in another env ...
    for a, b in zip(states(env.transform), before):  # ... leaves every buffer of the original as it was
        for name in a:
            assert torch.equal(a[name], b[name]), name
    run(env, 3)  # and the original still steps
    env.close()
    other.close()


class NoCopy:
    def __deepcopy__(self, memo):
        raise TypeError("cannot deep-copy a simulator")


def test_deepcopy_of_an_attached_transform_does_not_copy_the_env():
    env = stack()
    run(env, 2)
    env.base_env.__dict__["simulator"] = NoCopy()  # like the RVO simulator of CrowdNavEnv
    history = env.transform[0]
    twin = copy.deepcopy(history)
    assert twin.parent is None and history.parent is not None
    assert torch.equal(twin._frames, history._frames) and twin._frames.data_ptr() != history._frames.data_ptr()
    env.close()


def test_deepcopy_of_a_whole_env_links_the_transforms_to_the_copy():
    env = TransformedEnv(LineCrowdEnv((2,), 3, seed=0), TrajectoryHistory(T=4))
    run(env, 3)
    twin = copy.deepcopy(env)
    assert twin.transform.parent is not None
    assert twin.transform.container is twin and env.transform.container is env
    run(twin, 2)
    env.close()
    twin.close()


def test_a_reset_key_the_env_does_not_have_is_refused_when_attached():
    env = TransformedEnv(LineCrowdEnv((2,), 3, seed=0), TrajectoryHistory(T=4, reset_key="_restart"))
    with pytest.raises(ValueError, match=r'TrajectoryHistory: reset_key="_restart" is not a reset key of the env '
                                         r'\(its reset keys: "_reset"\)'):
        env.observation_spec
    ok = TransformedEnv(LineCrowdEnv((2,), 3, seed=0), TrajectoryHistory(T=4, reset_key="_reset"))
    run(ok, 2)


def test_heading_index_out_of_range_is_refused_when_attached():
    from prism_rl.envs import CrowdNavEnv

    base = CrowdNavEnv(num_envs=1, seed=0)  # ("observation", "robot") is [N, 5]: heading at index 4
    bad = TransformedEnv(base, TrajectoryHistory(T=4, heading_key=("observation", "robot"), heading_index=7))
    with pytest.raises(ValueError, match=r"heading_index=7 out of range for heading_key=\(\"observation\", "
                                         r"\"robot\"\) of shape \[1, 5\] in the observation spec \(allowed: -5 to 4\)"):
        bad.observation_spec
    base.close()
