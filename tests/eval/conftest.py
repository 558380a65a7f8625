"""Shared helpers of the evaluation tests: hand-made episode records."""

from __future__ import annotations

import pytest


def make_record(episode: int, outcome: str, nav_time: float = 10.0, path_length: float = 5.0, *,
                setting: str = "train", policy: str = "height", seed: int = 0, scenario_seed: int | None = None,
                min_human_distance: float = 0.5, intrusion_ratio: float = 0.0, ret: float = 0.0) -> dict:
    flags = {name: int(name == outcome) for name in ("success", "collision_human", "collision_obstacle", "timeout")}
    return {"setting": setting, "policy": policy, "seed": seed, "eval_seed": 7, "episode": episode,
            "scenario_seed": 1000 + episode if scenario_seed is None else scenario_seed, "num_humans": 5,
            "num_boxes": 8, "outcome": outcome, **flags, "nav_time": nav_time, "path_length": path_length,
            "min_human_distance": min_human_distance, "intrusion_ratio": intrusion_ratio, "return": ret}


@pytest.fixture
def record():
    return make_record
