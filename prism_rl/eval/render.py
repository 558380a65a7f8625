"""Top-down episode videos: the PyBullet camera image (humans coloured by mu, blue = aggressive
mu 0 -> red = cautious mu 1) with the robot's path, start and goal drawn over it by matplotlib,
written as a GIF and added to TensorBoard as an animated image.

The camera looks straight down from far away (``World.render``): image right is +x, image up is
+y, and the image spans ``+-(arena_size / 2 + wall_thickness)`` metres, so arena coordinates are
drawn with that ``extent``.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prism_rl import keys
from prism_rl.eval.config import RenderConfig
from prism_rl.io import atomic_write_bytes

__all__ = ["RenderedEpisode", "render_episode", "gif_bytes", "write_gif", "add_gif_to_tensorboard"]


@dataclass
class RenderedEpisode:
    """Frames ``[F, H, W, 3]`` uint8 of one episode and what happened in it.

    Attributes:
        frames: the composed frames (camera image + path), one every ``RenderConfig.every`` steps and the last.
        path: ``[T + 1, 2]`` robot positions (arena frame, metres), reset position first.
        outcome: the episode's outcome flag name; stats: its final ``("episode", name)`` values.
        frame_dt: simulated seconds between consecutive frames.
    """

    frames: np.ndarray
    path: np.ndarray
    outcome: str
    stats: dict = field(default_factory=dict)
    frame_dt: float = 0.1


class _Composer:
    """One reused matplotlib figure: camera image + robot path + start / goal markers + caption."""

    def __init__(self, cfg: RenderConfig, half_extent: float):
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.fig = Figure(figsize=(cfg.width / cfg.dpi, cfg.height / cfg.dpi), dpi=cfg.dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self.ax.set_axis_off()
        h = half_extent
        self.extent = (-h, h, -h, h)
        self.image = None
        (self.line,) = self.ax.plot([], [], color="limegreen", linewidth=2.0)
        (self.robot,) = self.ax.plot([], [], "o", color="limegreen", markeredgecolor="black", markersize=6)
        (self.start,) = self.ax.plot([], [], "s", color="white", markeredgecolor="black", markersize=6)
        (self.goal,) = self.ax.plot([], [], "*", color="gold", markeredgecolor="black", markersize=12)
        self.text = self.ax.text(0.02, 0.98, "", transform=self.ax.transAxes, va="top", ha="left", fontsize=7,
                                 color="white", bbox={"facecolor": "black", "alpha": 0.6, "pad": 2})
        self.ax.set_xlim(-h, h)
        self.ax.set_ylim(-h, h)

    def compose(self, camera: np.ndarray, path: np.ndarray, goal: np.ndarray, caption: str) -> np.ndarray:
        if self.image is None:
            self.image = self.ax.imshow(camera, extent=self.extent, origin="upper", interpolation="nearest")
        else:
            self.image.set_data(camera)
        self.line.set_data(path[:, 0], path[:, 1])
        self.robot.set_data(path[-1:, 0], path[-1:, 1])
        self.start.set_data(path[:1, 0], path[:1, 1])
        self.goal.set_data([goal[0]], [goal[1]])
        self.text.set_text(caption)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


@torch.no_grad()
def render_episode(env, policy: Callable, cfg: RenderConfig | None = None, *, deterministic: bool = True,
                   title: str = "") -> RenderedEpisode:
    """Run the first episode of the 1-env ``env`` with ``policy`` and compose its frames.

    ``env`` is a :class:`~prism_rl.envs.CrowdNavEnv` with ``num_envs=1`` (or a TransformedEnv over
    one), typically replaying a single evaluation scenario, so the video is that evaluation episode.
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    cfg = cfg or RenderConfig()
    base = env
    while hasattr(base, "base_env"):
        base = base.base_env
    if int(env.batch_size[0]) != 1:
        raise ValueError(f"render_episode needs a 1-env env, got batch {list(env.batch_size)}")
    sim = base.config
    composer = _Composer(cfg, sim.arena_size / 2 + sim.wall_thickness)
    td = env.reset()
    robot = td.get(keys.OBS_ROBOT)[0].cpu().numpy()
    goal = robot[2:4].copy()
    path = [robot[:2].copy()]
    frames = []

    def frame(step: int, note: str = "") -> None:
        caption = f"{title}  t={step * sim.dt:4.1f}s {note}".strip()
        camera = base.render(0, cfg.width, cfg.height)
        frames.append(composer.compose(camera, np.asarray(path), goal, caption))

    frame(0)
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    stats: dict[str, Any] = {}
    outcome = "none"
    with set_exploration_type(mode):
        for step in range(1, sim.max_steps + 2):
            td = policy(td)
            td = env.step(td)
            nxt = td.get("next")
            path.append(nxt.get(keys.OBS_ROBOT)[0, :2].cpu().numpy().copy())
            if bool(nxt.get(keys.DONE).reshape(-1)[0]):
                stats = {name: float(nxt.get((keys.EPISODE, name)).reshape(-1)[0]) for name in keys.EPISODE_STATS}
                outcome = next((name for name in keys.EPISODE_OUTCOMES if stats[name]), "none")
                frame(step, outcome)
                break
            if step % cfg.every == 0:
                frame(step)
            td = step_mdp(td)
    return RenderedEpisode(np.stack(frames), np.asarray(path), outcome, stats, sim.dt * cfg.every)


def gif_bytes(frames: np.ndarray, frame_seconds: float) -> bytes:
    """An endlessly looping GIF of ``frames`` ``[F, H, W, 3]`` uint8, ``frame_seconds`` per frame."""
    from PIL import Image

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be [F, H, W, 3] uint8, got {list(frames.shape)} {frames.dtype}")
    images = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=max(int(round(frame_seconds * 1000)), 20), loop=0)
    return buf.getvalue()


def write_gif(path: str | os.PathLike, episode: RenderedEpisode, playback_speed: float = 1.0) -> Path:
    """Atomically write ``episode`` as a GIF at ``playback_speed`` x real time."""
    return atomic_write_bytes(path, gif_bytes(episode.frames, episode.frame_dt / playback_speed))


def add_gif_to_tensorboard(writer, tag: str, episode: RenderedEpisode, step: int = 0,
                           playback_speed: float = 1.0) -> None:
    """Add ``episode`` to a ``torch.utils.tensorboard.SummaryWriter`` as an animated image summary
    (TensorBoard's image dashboard plays GIFs; no video encoder is needed)."""
    from tensorboard.compat.proto.summary_pb2 import Summary

    data = gif_bytes(episode.frames, episode.frame_dt / playback_speed)
    _, h, w, c = episode.frames.shape
    image = Summary.Image(height=h, width=w, colorspace=c, encoded_image_string=data)
    writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
