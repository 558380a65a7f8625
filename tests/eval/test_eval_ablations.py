"""Closed-loop ablation transforms: what each one does to z / alpha, and nothing else."""

from __future__ import annotations

import doctest
import importlib

import pytest
import torch
from tensordict import TensorDict

from prism_rl import keys
from prism_rl.eval.ablations import ConstantAlpha, ConstantZ, ShuffleZ, make_ablation
from prism_rl.eval.config import AblationConfig

N, A, D = 3, 6, 4


def _td(ids=None, valid=None):
    z = torch.arange(N * A * D, dtype=torch.float32).reshape(N, A, D)
    if valid is None:
        valid = torch.tensor([[1, 1, 1, 1, 0, 0], [1, 1, 1, 1, 1, 1], [1, 1, 0, 0, 0, 0]], dtype=torch.bool)
    if ids is None:
        ids = torch.arange(N * A).reshape(N, A)
    return TensorDict({keys.PRISM_Z: z, keys.PRISM_ALPHA: torch.rand(N, A), keys.AGENTS_VALID: valid,
                       keys.AGENTS_ID: ids}, batch_size=[N])


def test_constant_inputs():
    td = _td()
    out = ConstantAlpha(0.0)(td.clone())
    assert torch.equal(out[keys.PRISM_ALPHA], torch.zeros(N, A))
    assert torch.equal(out[keys.PRISM_Z], td[keys.PRISM_Z])  # z untouched
    out = ConstantZ(0.0)(td.clone())
    assert torch.equal(out[keys.PRISM_Z], torch.zeros(N, A, D))
    assert torch.equal(out[keys.PRISM_ALPHA], td[keys.PRISM_ALPHA])  # alpha untouched
    assert torch.equal(ConstantAlpha(0.5)(td.clone())[keys.PRISM_ALPHA], torch.full((N, A), 0.5))


def test_shuffle_permutes_present_humans_only():
    td = _td()
    z = td[keys.PRISM_Z].clone()
    out = ShuffleZ(seed=0)(td.clone())[keys.PRISM_Z]
    valid = td[keys.AGENTS_VALID]
    changed = False
    for i in range(N):
        assert torch.equal(out[i, 0], z[i, 0])  # the robot keeps its row
        for j in range(A):
            if not valid[i, j]:
                assert torch.equal(out[i, j], z[i, j])  # absent slots keep theirs
        humans = [j for j in range(1, A) if valid[i, j]]
        rows_in = sorted(tuple(z[i, j].tolist()) for j in humans)
        rows_out = sorted(tuple(out[i, j].tolist()) for j in humans)
        assert rows_in == rows_out  # the same z values, among the same humans
        changed |= not torch.equal(out[i, humans], z[i, humans])
    assert changed
    assert torch.equal(out[2], z[2])  # one human: nothing to shuffle


def test_shuffle_is_fixed_within_an_episode_and_redrawn_for_a_new_one():
    t = ShuffleZ(seed=3)
    td = _td()
    first = t(td.clone())[keys.PRISM_Z]
    again = t(td.clone())[keys.PRISM_Z]  # same ids: same episode, same permutation
    assert torch.equal(first, again)
    ids = td[keys.AGENTS_ID].clone()
    ids[1] += 100  # env 1 starts a new episode
    perms = set()
    for k in range(6):
        ids[1] += 100
        out = t(_td(ids=ids.clone()))[keys.PRISM_Z]
        assert torch.equal(out[0], first[0])  # env 0 still plays its episode
        perms.add(tuple(out[1, :, 0].tolist()))
    assert len(perms) > 1
    # seeded: a fresh transform with the same seed reproduces the first permutation
    assert torch.equal(ShuffleZ(seed=3)(td.clone())[keys.PRISM_Z], first)


def test_missing_keys_and_names():
    with pytest.raises(KeyError, match="append this transform after the PRISM transforms"):
        ConstantAlpha()(TensorDict({}, batch_size=[2]))
    assert make_ablation("none") is None
    assert isinstance(make_ablation("z_shuffled", AblationConfig(shuffle_seed=2)), ShuffleZ)
    assert make_ablation("alpha_removed", AblationConfig(alpha_value=1.0)).value == 1.0
    with pytest.raises(ValueError, match="ablation='z_noise' unknown; allowed: none, alpha_removed, z_shuffled, z_zeroed"):
        make_ablation("z_noise")


@pytest.mark.parametrize("name", ["prism_rl.eval.ablations", "prism_rl.eval.stats"])
def test_docstring_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
