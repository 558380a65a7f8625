"""Nested configs flattened for TensorBoard hparams (which rejects nested, list and None values)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["flatten_hparams"]


def flatten_hparams(cfg: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}, "c": [1, 2], "d": None} -> {"a.b": 1, "c": "[1, 2]", "d": "None"}``.

    Examples:
        >>> flatten_hparams({"a": {"b": 1}, "c": [1, 2], "d": None})
        {'a.b': 1, 'c': '[1, 2]', 'd': 'None'}
    """
    flat: dict[str, Any] = {}
    for k, v in cfg.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            flat.update(flatten_hparams(v, f"{name}."))
        elif isinstance(v, (bool, int, float, str)):
            flat[name] = v
        else:
            flat[name] = str(v)
    return flat
