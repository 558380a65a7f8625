"""Top-down episode video: frames, GIF, TensorBoard image summary."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from prism_rl.envs import make_env
from prism_rl.eval.config import RenderConfig
from prism_rl.eval.episodes import make_eval_scenarios
from prism_rl.eval.policies import GoalSeekingPolicy
from prism_rl.eval.render import add_gif_to_tensorboard, gif_bytes, render_episode, write_gif
from prism_rl.sim import make_config


@pytest.fixture(scope="module")
def episode():
    cfg = make_config("train", time_limit=1.0)
    env = make_env({"setting": "train", "time_limit": 1.0}, num_envs=1, seed=0,
                   scenarios=make_eval_scenarios(cfg, 1, 3))
    try:
        return render_episode(env, GoalSeekingPolicy(cfg), RenderConfig(every=4, width=96, height=80, dpi=16),
                              title="test")
    finally:
        env.close()


def test_frames_and_path(episode):
    # 10 steps: the reset frame, steps 4 and 8, and the final frame
    assert episode.frames.shape == (4, 80, 96, 3) and episode.frames.dtype == np.uint8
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
        assert im.n_frames == 4 and im.size == (96, 80)
        assert im.info["duration"] == 200  # 0.4 s of simulation per frame at 2x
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
