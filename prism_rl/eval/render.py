"""Top-down episode videos: the PyBullet camera image (humans coloured by mu) with, drawn over it
by matplotlib, the robot's path, start, goal and heading arrow, each human's velocity arrow, a
colour bar for mu (blue = aggressive mu 0 -> red = cautious mu 1) below the arena, and on the
final frame the episode's outcome; written as a GIF and added to TensorBoard as an animated image.

The camera looks straight down from far away (``World.render``): image right is +x, image up is
+y, and the image spans ``+-(arena_size / 2 + wall_thickness)`` metres, so arena coordinates are
drawn with that ``extent``.
"""

from __future__ import annotations

import io
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prism_rl import keys
from prism_rl.eval.config import RenderConfig
from prism_rl.io import atomic_write_bytes
from prism_rl.sim.world import stiffness_colour

__all__ = ["OUTCOME_STYLE", "RenderedEpisode", "render_episode", "gif_bytes", "write_gif", "add_gif_to_tensorboard",
           "log_episode_video"]

#: What the final frame says for each outcome, and the colour of its box.
OUTCOME_STYLE = {
    "success": ("SUCCESS", "forestgreen"),
    "collision_human": ("COLLISION: HUMAN", "crimson"),
    "collision_obstacle": ("COLLISION: OBSTACLE", "crimson"),
    "timeout": ("TIMEOUT", "darkorange"),
    "none": ("NOT FINISHED", "dimgray"),
}
_ROBOT_COLOUR, _HUMAN_ARROW_COLOUR = "limegreen", "black"


@dataclass
class RenderedEpisode:
    """Frames ``[F, H, W, 3]`` uint8 of one episode and what happened in it.

    Attributes:
        frames: the composed frames (camera image + overlays + colour bar), one every
            ``RenderConfig.every`` steps and the last (which carries the outcome).
        path: ``[T + 1, 2]`` robot positions (arena frame, metres), reset position first.
        outcome: the episode's outcome flag name; stats: its final ``("episode", name)`` values.
        frame_dt: simulated seconds between consecutive frames.
        final_frame_seconds: how long a GIF shows the last frame (wall-clock seconds).
    """

    frames: np.ndarray
    path: np.ndarray
    outcome: str
    stats: dict = field(default_factory=dict)
    frame_dt: float = 0.1
    final_frame_seconds: float = 0.0


@dataclass
class _State:
    """What one frame draws over the camera image (arena frame, metres)."""

    path: np.ndarray  # [T, 2]
    goal: np.ndarray  # [2]
    heading: float  # rad
    humans: np.ndarray  # [H, 2] positions of the present humans
    velocities: np.ndarray  # [H, 2]
    caption: str = ""
    outcome: str | None = None  # set on the final frame
    outcome_note: str = ""


class _Composer:
    """The overlays drawn by one reused, transparent matplotlib figure and blended over the camera
    image with numpy (cheaper than drawing the image through matplotlib every frame); the colour-bar
    strip is drawn once and stacked below."""

    def __init__(self, cfg: RenderConfig, half_extent: float):
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.cfg = cfg
        self.fig = Figure(figsize=(cfg.width / cfg.dpi, cfg.height / cfg.dpi), dpi=cfg.dpi)
        self.fig.patch.set_alpha(0.0)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self.ax.set_axis_off()
        self.ax.patch.set_alpha(0.0)
        h = half_extent
        self.arrows: list = []
        (self.line,) = self.ax.plot([], [], color=_ROBOT_COLOUR, linewidth=2.0)
        (self.robot,) = self.ax.plot([], [], "o", color=_ROBOT_COLOUR, markeredgecolor="black", markersize=6)
        (self.start,) = self.ax.plot([], [], "s", color="white", markeredgecolor="black", markersize=6)
        (self.goal,) = self.ax.plot([], [], "*", color="gold", markeredgecolor="black", markersize=12)
        self.text = self.ax.text(0.02, 0.98, "", transform=self.ax.transAxes, va="top", ha="left", fontsize=7,
                                 color="white", bbox={"facecolor": "black", "alpha": 0.6, "pad": 2})
        self.banner = self.ax.text(0.5, 0.8, "", transform=self.ax.transAxes, va="center", ha="center",
                                   fontsize=14, fontweight="bold", color="white", visible=False)
        self.ax.set_xlim(-h, h)
        self.ax.set_ylim(-h, h)
        self.legend = self._legend() if cfg.legend_height > 0 else None

    def _legend(self) -> np.ndarray:
        """``[legend_height, width, 3]``: the mu colour bar and what the arrows mean, on white."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.colorbar import ColorbarBase
        from matplotlib.colors import ListedColormap, Normalize
        from matplotlib.figure import Figure

        cfg = self.cfg
        fig = Figure(figsize=(cfg.width / cfg.dpi, cfg.legend_height / cfg.dpi), dpi=cfg.dpi)
        fig.patch.set_facecolor("white")
        canvas = FigureCanvasAgg(fig)
        cax = fig.add_axes((0.3, 0.55, 0.4, 0.3))
        cmap = ListedColormap([stiffness_colour(mu)[:3] for mu in np.linspace(0.0, 1.0, 256)])
        bar = ColorbarBase(cax, cmap=cmap, norm=Normalize(0.0, 1.0), orientation="horizontal")
        bar.set_ticks([])
        bar.outline.set_linewidth(0.5)
        fig.text(0.28, 0.7, "mu 0 aggressive", ha="right", va="center", fontsize=6)
        fig.text(0.72, 0.7, "1 cautious", ha="left", va="center", fontsize=6)
        fig.text(0.5, 0.2, "human velocity: black arrows; robot heading: green arrow", ha="center", va="center",
                 fontsize=5)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def _arrows(self, x, y, u, v, colour: str) -> None:
        if len(x):
            self.arrows.append(self.ax.quiver(x, y, u, v, angles="xy", scale_units="xy", scale=1.0, color=colour,
                                              width=0.008, headwidth=3.5, headlength=4, minlength=0.0, zorder=3))

    def compose(self, camera: np.ndarray, state: _State) -> np.ndarray:
        """``[height + legend_height, width, 3]`` uint8: ``camera`` ``[height, width, 3]`` with the overlays."""
        cfg = self.cfg
        for arrow in self.arrows:
            arrow.remove()
        self.arrows = []
        path = state.path
        self.line.set_data(path[:, 0], path[:, 1])
        self.robot.set_data(path[-1:, 0], path[-1:, 1])
        self.start.set_data(path[:1, 0], path[:1, 1])
        self.goal.set_data([state.goal[0]], [state.goal[1]])
        moving = np.linalg.norm(state.velocities, axis=-1) > 0
        xy, vel = state.humans[moving], state.velocities[moving] * cfg.velocity_seconds
        self._arrows(xy[:, 0], xy[:, 1], vel[:, 0], vel[:, 1], _HUMAN_ARROW_COLOUR)
        d = cfg.heading_length * np.array([np.cos(state.heading), np.sin(state.heading)])
        self._arrows(path[-1:, 0], path[-1:, 1], d[:1], d[1:], _ROBOT_COLOUR)
        self.text.set_text(state.caption)
        if state.outcome is not None:
            label, colour = OUTCOME_STYLE.get(state.outcome, OUTCOME_STYLE["none"])
            self.banner.set_text(f"{label}\n{state.outcome_note}".strip())
            self.banner.set_bbox({"facecolor": colour, "alpha": 0.85, "pad": 4, "edgecolor": "black"})
        self.banner.set_visible(state.outcome is not None)
        self.canvas.draw()
        overlay = np.asarray(self.canvas.buffer_rgba()).astype(np.float32)  # straight (not premultiplied) alpha
        alpha = overlay[..., 3:] / 255.0
        frame = (camera.astype(np.float32) * (1.0 - alpha) + overlay[..., :3] * alpha + 0.5).astype(np.uint8)
        return frame if self.legend is None else np.concatenate([frame, self.legend], axis=0)


@torch.no_grad()
def render_episode(env, policy: Callable, cfg: RenderConfig | None = None, *, deterministic: bool = True,
                   title: str = "", progress: str | None = None) -> RenderedEpisode:
    """Run the first episode of the 1-env ``env`` with ``policy`` and compose its frames.

    ``env`` is a :class:`~prism_rl.envs.CrowdNavEnv` with ``num_envs=1`` (or a TransformedEnv over
    one), typically replaying a single evaluation scenario, so the video is that evaluation episode.
    Overlays are read from the env's keys: ``OBS_ROBOT`` (position, goal, heading) and
    ``AGENTS_POSITION`` / ``AGENTS_VELOCITY`` / ``AGENTS_VALID`` (the humans' arrows).
    ``progress``: a label for a tqdm bar of simulated steps on stderr (None: silent).
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp
    from tqdm import tqdm

    cfg = cfg or RenderConfig()
    base = env
    while hasattr(base, "base_env"):
        base = base.base_env
    if int(env.batch_size[0]) != 1:
        raise ValueError(f"render_episode needs a 1-env env, got batch {list(env.batch_size)}")
    sim = base.config
    composer = _Composer(cfg, sim.arena_size / 2 + sim.wall_thickness)
    td = env.reset()
    goal = td.get(keys.OBS_ROBOT)[0, 2:4].cpu().numpy().copy()
    path = []
    frames = []

    def observe(obs) -> None:
        path.append(obs.get(keys.OBS_ROBOT)[0, :2].cpu().numpy().copy())

    def frame(obs, step: int, outcome: str | None = None, note: str = "") -> None:
        robot = obs.get(keys.OBS_ROBOT)[0].cpu().numpy()
        valid = obs.get(keys.AGENTS_VALID)[0, 1:].cpu().numpy()
        humans = obs.get(keys.AGENTS_POSITION)[0, 1:].cpu().numpy()[valid]
        velocities = obs.get(keys.AGENTS_VELOCITY)[0, 1:].cpu().numpy()[valid]
        state = _State(np.asarray(path), goal, float(robot[4]), humans, velocities,
                       f"{title}  t={step * sim.dt:4.1f}s".strip(), outcome, note)
        frames.append(composer.compose(base.render(0, cfg.width, cfg.height), state))

    observe(td)
    frame(td, 0)
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    stats: dict[str, Any] = {}
    outcome = "none"
    with set_exploration_type(mode), tqdm(total=sim.max_steps, desc=progress, unit="step", file=sys.stderr,
                                          disable=progress is None, dynamic_ncols=True) as bar:
        for step in range(1, sim.max_steps + 2):
            td = policy(td)
            td = env.step(td)
            nxt = td.get("next")
            observe(nxt)
            bar.update(1)
            if bool(nxt.get(keys.DONE).reshape(-1)[0]):
                stats = {name: float(nxt.get((keys.EPISODE, name)).reshape(-1)[0]) for name in keys.EPISODE_STATS}
                outcome = next((name for name in keys.EPISODE_OUTCOMES if stats[name]), "none")
                frame(nxt, step, outcome, f"{stats['nav_time']:.1f} s, path {stats['path_length']:.1f} m")
                break
            if step % cfg.every == 0:
                frame(nxt, step)
            td = step_mdp(td)
    return RenderedEpisode(np.stack(frames), np.asarray(path), outcome, stats, sim.dt * cfg.every,
                           cfg.final_frame_seconds)


def gif_bytes(frames: np.ndarray, frame_seconds: float, last_frame_seconds: float | None = None) -> bytes:
    """An endlessly looping GIF of ``frames`` ``[F, H, W, 3]`` uint8, ``frame_seconds`` per frame
    (the last one ``last_frame_seconds`` when given)."""
    from PIL import Image

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be [F, H, W, 3] uint8, got {list(frames.shape)} {frames.dtype}")
    images = [Image.fromarray(f) for f in frames]
    durations = [max(int(round(frame_seconds * 1000)), 20)] * len(images)
    if last_frame_seconds is not None:
        durations[-1] = max(int(round(last_frame_seconds * 1000)), durations[-1])
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0)
    return buf.getvalue()


def _episode_gif(episode: RenderedEpisode, playback_speed: float) -> bytes:
    return gif_bytes(episode.frames, episode.frame_dt / playback_speed, episode.final_frame_seconds or None)


def write_gif(path: str | os.PathLike, episode: RenderedEpisode, playback_speed: float = 1.0) -> Path:
    """Atomically write ``episode`` as a GIF at ``playback_speed`` x real time (the final frame held
    for ``episode.final_frame_seconds``)."""
    return atomic_write_bytes(path, _episode_gif(episode, playback_speed))


def add_gif_to_tensorboard(writer, tag: str, episode: RenderedEpisode, step: int = 0,
                           playback_speed: float = 1.0) -> None:
    """Add ``episode`` to a ``torch.utils.tensorboard.SummaryWriter`` as an animated image summary
    (TensorBoard's image dashboard plays GIFs; no video encoder is needed)."""
    from tensorboard.compat.proto.summary_pb2 import Summary

    data = _episode_gif(episode, playback_speed)
    _, h, w, c = episode.frames.shape
    image = Summary.Image(height=h, width=w, colorspace=c, encoded_image_string=data)
    writer.file_writer.add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)


def log_episode_video(logger, tag: str, episode: RenderedEpisode, step: int = 0, playback_speed: float = 1.0) -> None:
    """Record ``episode`` into a TorchRL logger (:func:`prism_rl.loggers.log_video`: TensorBoard gets
    the animated GIF, the CSV logger the frames); None: nothing."""
    from prism_rl.loggers import log_video

    if logger is not None:
        log_video(logger, tag, episode.frames, step, gif=_episode_gif(episode, playback_speed))
