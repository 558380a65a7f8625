"""The ``Examples:`` blocks in docstrings run."""

import doctest
import importlib

import pytest

MODULES = ["prism_rl.sim", "prism_rl.envs.crowd_nav", "prism_rl.gym_env", "prism_rl.hparams", "prism_rl.validation"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
