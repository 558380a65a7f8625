"""Fixtures for the transform tests.

The toy envs and helpers live beside this file in ``transforms_toy_envs.py`` and
``transforms_helpers.py`` (unique module names, since ``tests/`` has no packages).
"""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _deterministic():
    torch.manual_seed(0)
    yield
