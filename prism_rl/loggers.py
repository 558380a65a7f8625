"""Run loggers: TorchRL's :func:`~torchrl.record.loggers.get_logger` behind the ``logger`` option
of ``prism-train`` and ``prism-eval``, and the one metric naming scheme both write.

``logger``: ``tensorboard`` (the default; ``<dir>/tb/<name>``), ``csv`` (``<dir>/csv/<name>``:
``scalars/<tag>.csv`` rows ``step,value``, ``texts/``, ``videos/``; no extra install) or ``none``.
The project needs no account-bound logger (no wandb).

Names (:func:`eval_tag`): a held-out evaluation, the trainer's periodic one or a ``prism-eval`` job,
logs ``eval/<setting>/<metric>`` with Table 2's metric names (``success``, ``collision``,
``collision_human``, ``collision_obstacle``, ``timeout``, ``nav_time``, ``path_length``,
``min_human_distance``, ``intrusion_ratio``, ``return``, ``episodes``); both write the
hyperparameters with the metrics :data:`HPARAM_METRICS` (``hparams/success``,
``hparams/collision``, ``hparams/timeout``: the final held-out evaluation of a training run, the
summary of an evaluation job) into the same run, so TensorBoard's HParams tab sorts a sweep of
training and evaluation runs by one set of columns.

Resume (``resume_step``): what a killed run logged after its checkpoint is replaced, nothing before
it is lost: TensorBoard's writer purges the events after that step, and the CSV files drop their
rows after it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["LOGGERS", "LOG_DIRS", "HPARAM_METRICS", "make_logger", "eval_tag", "eval_scalars", "log_hparams",
           "log_hparam_metrics", "log_video", "close_logger"]

#: ``logger`` values.
LOGGERS = ("tensorboard", "csv", "none")
#: each logger's folder inside the run (or job) directory.
LOG_DIRS = {"tensorboard": "tb", "csv": "csv"}
#: the HParams tab's metric columns, for training and evaluation runs alike.
HPARAM_METRICS = ("hparams/success", "hparams/collision", "hparams/timeout")

#: the trainer's rate names (``EpisodeWindow.summary``) -> Table 2's names
_RATE_SUFFIX = "_rate"


def _canonical(name: str) -> str:
    return name[: -len(_RATE_SUFFIX)] if name.endswith(_RATE_SUFFIX) else name


def eval_tag(setting: str, name: str) -> str:
    """The tag of a held-out evaluation metric: ``eval/<setting>/<Table 2 name>``.

    Examples:
        >>> eval_tag("train", "success_rate"), eval_tag("train", "success"), eval_tag("more_crowded", "nav_time")
        ('eval/train/success', 'eval/train/success', 'eval/more_crowded/nav_time')
    """
    return f"eval/{setting}/{_canonical(name)}"


def eval_scalars(setting: str, metrics: Mapping[str, Any]) -> dict[str, float]:
    """``metrics`` (the trainer's or ``prism-eval``'s names) under :func:`eval_tag` names, finite numbers only."""
    out = {}
    for name, value in metrics.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value == value and abs(value) != float("inf"):
            out[eval_tag(setting, name)] = float(value)
    return out


def hparam_metric_values(metrics: Mapping[str, Any]) -> dict[str, float]:
    """The :data:`HPARAM_METRICS` values from an evaluation's metrics (either naming)."""
    named = {_canonical(k): v for k, v in metrics.items()}
    return {tag: float(named[tag.split("/", 1)[1]]) for tag in HPARAM_METRICS
            if isinstance(named.get(tag.split("/", 1)[1]), (int, float))}


def _truncate_csv(exp_dir: Path, step: int) -> None:
    """Drop the rows after ``step`` from every ``scalars/*.csv`` of a CSV experiment (atomic rewrites)."""
    from prism_rl.io import atomic_write_text

    scalars = exp_dir / "scalars"
    if not scalars.is_dir():
        return
    for path in sorted(scalars.rglob("*.csv")):
        kept = []
        for line in path.read_text().splitlines():
            head = line.split(",", 1)[0]
            try:
                if int(float(head)) <= step:
                    kept.append(line)
            except ValueError:  # a torn last line
                continue
        atomic_write_text(path, "".join(f"{line}\n" for line in kept))


def make_logger(kind: str, directory: str | os.PathLike, name: str | None, *, resume_step: int | None = None,
                field: str = "logger"):
    """The TorchRL logger of ``kind`` writing to ``<directory>/<LOG_DIRS[kind]>/<name>`` (``name`` None:
    ``<directory>/<LOG_DIRS[kind]>``), or None for ``none``.

    ``resume_step``: the step of the checkpoint a run continues from; points logged after it by the
    killed run are replaced (TensorBoard: ``purge_step``; CSV: rows dropped), none before it lost.
    Bad ``kind``: a :class:`~prism_rl.validation.ConfigError` naming ``field`` and the allowed values.
    """
    from prism_rl.validation import ConfigError

    if kind not in LOGGERS:
        raise ConfigError(f"{field}={kind!r} unknown; allowed: {', '.join(LOGGERS)}")
    if kind == "none":
        return None
    from torchrl.record.loggers import get_logger

    log_dir = Path(directory) / LOG_DIRS[kind]
    if name is None:  # TorchRL's loggers write to <logger_name>/<experiment_name>
        log_dir, name = Path(directory), LOG_DIRS[kind]
    if kind == "csv" and resume_step is not None:
        _truncate_csv(log_dir / name, resume_step)
    earlier = set((log_dir / name).glob("events.out.tfevents.*"))
    logger = get_logger(kind, logger_name=str(log_dir), experiment_name=name)
    if kind == "tensorboard" and resume_step is not None:
        from torch.utils.tensorboard import SummaryWriter

        # the same run folder, with a writer that purges the events after the checkpoint's step (the
        # event file get_logger's writer has just opened holds nothing yet: it is removed)
        run_dir = Path(logger.experiment.log_dir)
        before = set(run_dir.glob("events.out.tfevents.*"))
        logger.experiment.close()
        for path in before - earlier:
            path.unlink(missing_ok=True)
        logger.experiment = SummaryWriter(log_dir=str(run_dir), purge_step=resume_step + 1)
    if kind == "csv":
        import importlib.util

        # get_logger asks for mp4 videos (torchcodec); without it, videos are saved as tensors
        if importlib.util.find_spec("torchcodec") is None:
            logger.experiment.video_format = "pt"
    return logger


def log_hparams(logger, hparams: Mapping[str, Any], metrics: Sequence[str] = HPARAM_METRICS) -> None:
    """The run's hyperparameters, in the run itself: TensorBoard's HParams tab lists the run with
    the ``metrics`` columns (their values: :func:`log_hparam_metrics`); CSV: ``texts/hparams``."""
    if logger is None:
        return
    from torchrl.record.loggers import TensorboardLogger

    values = {k: (v if isinstance(v, (int, float, str, bool)) else str(v)) for k, v in hparams.items()}
    if isinstance(logger, TensorboardLogger):
        from torch.utils.tensorboard.summary import hparams as hparams_summary

        experiment, session_start, _ = hparams_summary(values, {m: 0.0 for m in metrics})
        writer = logger.experiment
        writer.file_writer.add_summary(experiment)
        writer.file_writer.add_summary(session_start)
        writer.flush()
    else:
        logger.log_hparams(values)


def log_hparam_metrics(logger, metrics: Mapping[str, Any], step: int) -> dict[str, float]:
    """Log the :data:`HPARAM_METRICS` values of ``metrics`` (an evaluation's, either naming) at ``step``;
    returns what was logged."""
    values = hparam_metric_values(metrics)
    if logger is None:
        return values
    for tag, value in values.items():
        logger.log_scalar(tag, value, step=step)
    from torchrl.record.loggers import TensorboardLogger

    if isinstance(logger, TensorboardLogger):
        logger.experiment.flush()
    return values


def _gif(frames, fps: float) -> bytes:
    import io

    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=max(int(round(1000 / fps)), 20), loop=0)
    return buf.getvalue()


def log_video(logger, tag: str, frames, step: int, *, gif: bytes | None = None, fps: float = 10.0) -> None:
    """One video into the run's logger: ``frames`` ``[T, H, W, 3]`` uint8. TensorBoard: an animated
    image summary of ``gif`` (the encoded GIF, or ``frames`` at ``fps`` encoded here; TensorBoard's
    image dashboard plays it, no video encoder needed); another TorchRL logger:
    :meth:`~torchrl.record.loggers.Logger.log_video` (CSV: ``videos/<tag>_<step>.pt``, or ``.mp4``
    with torchcodec installed)."""
    if logger is None:
        return
    import numpy as np
    import torch
    from torchrl.record.loggers import TensorboardLogger

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be [T, H, W, 3] uint8, got {list(frames.shape)} {frames.dtype}")
    if isinstance(logger, TensorboardLogger):
        gif = gif if gif is not None else _gif(frames, fps)
        from tensorboard.compat.proto.summary_pb2 import Summary

        _, h, w, c = frames.shape
        image = Summary.Image(height=h, width=w, colorspace=c, encoded_image_string=gif)
        logger.experiment.file_writer.add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
        logger.experiment.flush()
        return
    video = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2)[None]  # [1, T, 3, H, W]
    logger.log_video(tag, video, step=step)


def close_logger(logger) -> None:
    """Flush and close a logger's files (None: nothing)."""
    if logger is None:
        return
    experiment = logger.experiment
    if hasattr(experiment, "flush"):
        experiment.flush()
    if hasattr(experiment, "close"):
        experiment.close()
    for f in getattr(experiment, "files", {}).values():  # CSVExperiment's open files
        f.close()
