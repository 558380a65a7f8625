"""The ``Examples:`` blocks of the transforms and the encoder run."""

import doctest
import importlib

import pytest

MODULES = ["prism_rl.transforms", "prism_rl.transforms.history", "prism_rl.transforms.style",
           "prism_rl.transforms.confidence", "prism_rl.transforms.edits", "prism_rl.models.encoder"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
