"""Top-down episode video: frames, overlays (robot heading, human velocities, mu colour bar,
outcome), GIF, TensorBoard image summary."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("matplotlib")

from prism_rl.envs import CrowdNavEnv, make_env
from prism_rl.eval.config import RenderConfig
from prism_rl.eval.episodes import make_eval_scenarios
from prism_rl.eval.policies import GoalSeekingPolicy
from prism_rl.eval.render import add_gif_to_tensorboard, gif_bytes, render_episode, write_gif
from prism_rl.sim import Scenario, make_config

SMALL = RenderConfig(every=4, width=96, height=80, legend_height=20, dpi=16, final_frame_seconds=1.5)


@pytest.fixture(scope="module")
def episode():
    cfg = make_config("train", time_limit=1.0)
    env = make_env({"setting": "train", "time_limit": 1.0}, num_envs=1, seed=0,
                   scenarios=make_eval_scenarios(cfg, 1, 3))
    try:
        return render_episode(env, GoalSeekingPolicy(cfg), SMALL, title="test")
    finally:
        env.close()


def test_frames_and_path(episode):
    # 10 steps: the reset frame, steps 4 and 8, and the final frame; the colour bar strip below the arena
    assert episode.frames.shape == (4, 100, 96, 3) and episode.frames.dtype == np.uint8
    assert episode.path.shape == (11, 2)
    assert episode.outcome in ("success", "collision_human", "collision_obstacle", "timeout")
    assert episode.stats["nav_time"] == pytest.approx(1.0) or episode.outcome != "timeout"
    assert episode.frame_dt == pytest.approx(0.4)
    assert np.abs(episode.path).max() < 4.5  # inside the arena


def test_gif_and_tensorboard(episode, tmp_path):
    path = write_gif(tmp_path / "videos" / "e.gif", episode, playback_speed=2.0)
    data = path.read_bytes()
    assert data[:6] == b"GIF89a"
    from PIL import Image

    with Image.open(path) as im:
        assert im.n_frames == 4 and im.size == (96, 100)
        assert im.info["duration"] == 200  # 0.4 s of simulation per frame at 2x
        im.seek(3)
        assert im.info["duration"] == 1500  # the outcome frame is held for final_frame_seconds
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(tmp_path / "tb"))
    add_gif_to_tensorboard(writer, "video/test", episode, step=5)
    writer.close()
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    assert acc.Tags()["images"] == ["video/test"]
    img = acc.Images("video/test")[0]
    assert img.step == 5 and img.encoded_image_string[:6] == b"GIF89a"


def test_bad_frames():
    with pytest.raises(ValueError, match=r"frames must be \[F, H, W, 3\] uint8"):
        gif_bytes(np.zeros((2, 4, 4), np.uint8), 0.1)


# ------------------------------------------------------------------ overlays on a pinned scenario
PINNED = RenderConfig(every=2, width=160, height=160, legend_height=40, dpi=50)
HALF = 4.7  # arena_size / 2 + wall_thickness: the camera image spans +-HALF m


def _pinned(heading: float) -> Scenario:
    """The robot stands still at the origin facing ``heading``; one blind human walks south at x = -2."""
    return Scenario(robot_position=(0.0, 0.0), robot_heading=heading, robot_goal=(3.5, 3.5),
                    human_positions=np.array([[-2.0, 1.0]]), human_goals=np.array([[-2.0, -4.0]]),
                    human_stiffness=np.array([1.0]), boxes=np.zeros((0, 4)), human_sees_robot=np.array([False]))


def _stand_still(td):
    return td.set("action", torch.full(td.batch_size, 4, dtype=torch.int64))  # keep (v, omega) = (0, 0)


def _render(heading: float):
    env = CrowdNavEnv(num_envs=1, scenarios=[_pinned(heading)], time_limit=0.6)
    try:
        return render_episode(env, _stand_still, PINNED)
    finally:
        env.close()


def _rgb(frame, x: float, y: float) -> np.ndarray:
    """The pixel of arena point (x, y) (the arena view is the top ``PINNED.height`` rows)."""
    col = int(round((x + HALF) / (2 * HALF) * PINNED.width))
    row = int(round((HALF - y) / (2 * HALF) * PINNED.height))
    return frame[row, col].astype(int)


def _green(rgb) -> bool:
    return rgb[1] > 150 and rgb[0] < 120 and rgb[2] < 120


def _dark(rgb) -> bool:
    return rgb.max() < 90


@pytest.fixture(scope="module")
def pinned():
    return {"east": _render(0.0), "north": _render(np.pi / 2)}


def test_robot_heading_arrow_points_along_the_heading(pinned):
    east, north = pinned["east"].frames[0], pinned["north"].frames[0]
    assert _green(_rgb(east, 0.45, 0.0)) and not _green(_rgb(east, 0.0, 0.45))
    assert _green(_rgb(north, 0.0, 0.45)) and not _green(_rgb(north, 0.45, 0.0))
    assert not _green(_rgb(east, -0.45, 0.0))  # an arrow, not a line through the robot


def test_human_velocity_arrow_appears_once_the_human_moves(pinned):
    ep = pinned["east"]
    # reset frame: velocity 0, no arrow; two steps later the human walks south at ~0.5 m/s
    x, y = -2.0, 1.0  # the human's start
    assert not _dark(_rgb(ep.frames[0], x, y - 0.55))
    moved = 1.0 - 2 * 0.1 * 0.5  # the human's y two steps later
    assert _dark(_rgb(ep.frames[1], x, moved - 0.55)), "no velocity arrow ahead of the walking human"
    assert not _dark(_rgb(ep.frames[1], x, moved + 0.55)), "the arrow must point along the velocity"


def test_colour_bar_runs_from_blue_to_red(pinned):
    frame = pinned["east"].frames[0]
    row = PINNED.height + int(round(PINNED.legend_height * 0.3))  # the bar's centre line in the strip
    left, right = frame[row, int(0.31 * PINNED.width)].astype(int), frame[row, int(0.69 * PINNED.width)].astype(int)
    assert left[2] > 200 and left[0] < 60, left  # mu = 0: blue (aggressive)
    assert right[0] > 200 and right[2] < 60, right  # mu = 1: red (cautious)


def test_final_frame_shows_the_outcome(pinned):
    ep = pinned["east"]
    assert ep.outcome == "timeout"
    frames = ep.frames[:, : PINNED.height].astype(int)
    orange = (np.abs(frames - np.array([255, 140, 0])).max(-1) < 40).sum(axis=(1, 2))  # the timeout box
    assert orange[-1] > 200 and (orange[:-1] < 10).all(), orange  # (the gold goal star has an orange-ish pixel)
