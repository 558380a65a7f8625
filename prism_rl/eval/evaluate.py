"""One evaluation job: a policy x a setting x the evaluation scenario list -> files in a job directory.

``<out_dir>/records.csv`` (one row per episode, :data:`~prism_rl.eval.episodes.RECORD_FIELDS`),
``summary.json`` (Table 2 metrics, the resolved config, provenance, wall time, and ``job``: what
identifies the job, see :func:`job_identity`), the logger's folder (``tb/`` for TensorBoard,
``csv/`` for CSV, :mod:`prism_rl.loggers`: the summary as ``eval/<setting>/<metric>`` scalars, the
config as hyperparameters with the ``hparams/*`` metrics, videos) and ``videos/episode_<k>.gif`` when
rendering.

One process at a time writes a job directory: :func:`evaluate` holds its lock
(:class:`prism_rl.runlock.RunLock`, ``<out_dir>/.lock``) and a second ``prism-eval`` of the same
directory is refused before it writes anything. A job directory is never overwritten by another job: :func:`check_job_dir` refuses a directory whose
results came from another checkpoint (or policy, seed, episodes, evaluation seed, env) unless
``overwrite=true``; re-running the same job replaces its files.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from prism_rl.eval.ablations import make_ablation
from prism_rl.eval.config import CHECKPOINT_VARIANTS, EvaluateConfig, check
from prism_rl.eval.episodes import make_eval_scenarios, run_episodes, summarize, write_json, write_records_csv
from prism_rl.eval.policies import PolicyBundle, load_checkpoint_policy, merge_env_config, reference_policy
from prism_rl.io import file_sha256
from prism_rl.runlock import RunLock, check_unlocked

__all__ = ["evaluate", "build_bundle", "job_identity", "check_job_dir", "check_checkpoint"]

log = logging.getLogger(__name__)

#: the files of a job (replaced together)
JOB_FILES = ("records.csv", "summary.json", "tb", "csv", "videos")


def job_identity(cfg: EvaluateConfig) -> dict[str, Any]:
    """What makes two jobs the same: method, training seed, evaluation seed and episodes, actions,
    env overrides and the sha256 of the checkpoint file (``None`` for reference policies)."""
    identity = {
        "policy": cfg.method, "seed": cfg.seed, "eval_seed": cfg.eval_seed, "episodes": cfg.episodes,
        "deterministic": cfg.deterministic, "env": {k: v for k, v in dict(cfg.env).items() if k != "name"},
        "checkpoint_sha256": file_sha256(cfg.checkpoint) if cfg.checkpoint else None,
    }
    return json.loads(json.dumps(identity))  # as summary.json stores it (tuples become lists)


def _short(identity: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(identity)
    if out.get("checkpoint_sha256"):
        out["checkpoint_sha256"] = out["checkpoint_sha256"][:12]
    return out


def check_job_dir(cfg: EvaluateConfig, out_dir: str | Path) -> dict[str, Any]:
    """Refuse to write into ``out_dir`` if it holds another job's results; returns :func:`job_identity`.

    Raises:
        RunDirLocked: another live process (``prism-eval``) is writing ``out_dir``.
        FileExistsError: ``out_dir`` holds ``records.csv`` / ``summary.json`` of a job with another
            identity (the message names what differs), or ones without a readable identity, and
            ``cfg.overwrite`` is false.
    """
    out_dir = Path(out_dir)
    check_unlocked(out_dir, _LOCKED_HINT)
    identity = job_identity(cfg)
    present = [name for name in ("records.csv", "summary.json") if (out_dir / name).exists()]
    if not present or cfg.overwrite:
        return identity
    try:
        previous = json.loads((out_dir / "summary.json").read_text()).get("job")
    except (OSError, ValueError, AttributeError):
        previous = None
    if previous == identity:
        return identity
    if not isinstance(previous, Mapping):
        what = "results of an unknown job (no summary.json with a 'job' entry)"
    else:
        diff = sorted(k for k in set(identity) | set(previous) if identity.get(k) != previous.get(k))
        what = ("results of another job: " + "; ".join(
            f"{k} {_short(previous).get(k)!r} there, {_short(identity).get(k)!r} now" for k in diff))
    raise FileExistsError(
        f"{out_dir} already holds {what}. Nothing was overwritten: pass overwrite=true to replace them, or "
        "write elsewhere (sweep_name=<name> or hydra.run.dir=<dir>)")


_LOCKED_HINT = "write elsewhere (sweep_name=<name> or hydra.run.dir=<dir>)"


def _clear_job_files(out_dir: Path) -> None:
    for name in JOB_FILES:
        path = out_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def check_checkpoint(cfg: EvaluateConfig) -> None:
    """What :func:`build_bundle` checks of a checkpoint, on the CPU, before any work: the file loads
    (:class:`~prism_rl.train.checkpoint.CheckpointError` otherwise), holds a ``cfg.variant`` policy
    trained with ``cfg.seed``, fits the evaluation env, and (``prism``) its encoder matches. Nothing
    for reference policies. Whether ``cfg.device`` exists is the job's check (on its machine)."""
    import dataclasses

    if cfg.variant in CHECKPOINT_VARIANTS and cfg.checkpoint:
        bundle = build_bundle(dataclasses.replace(cfg, device="cpu"))
        del bundle


def build_bundle(cfg: EvaluateConfig) -> PolicyBundle:
    """The policy of ``cfg`` (checkpoint or reference) with its env factory."""
    if cfg.variant in CHECKPOINT_VARIANTS:
        bundle = load_checkpoint_policy(cfg.checkpoint, cfg.env, device=cfg.device, eval_seed=cfg.eval_seed,
                                        encoder_checkpoint=cfg.encoder_checkpoint)
        check(bundle.variant == cfg.variant,
              f"variant={cfg.variant} but checkpoint {cfg.checkpoint} holds a {bundle.variant!r} policy")
        check(bundle.train_seed == cfg.seed,
              f"seed={cfg.seed} but checkpoint {cfg.checkpoint} was trained with seed={bundle.train_seed}")
        held_out = {bundle.train_seed, bundle.info.get("train_eval_seed")}
        check(cfg.eval_seed not in held_out,
              f"eval_seed={cfg.eval_seed} must differ from the checkpoint's training seeds {sorted(held_out)}")
        return bundle
    return reference_policy(cfg.variant, cfg.env, device=cfg.device, eval_seed=cfg.eval_seed, seed=cfg.seed,
                            goal_config=cfg.goal_policy)


def evaluate(cfg: EvaluateConfig | Mapping[str, Any], out_dir: str | Path, *, bundle: PolicyBundle | None = None,
             progress: bool = False) -> dict[str, Any]:
    """Run ``cfg.episodes`` deterministic episodes of ``cfg.env`` and write the job files.

    Args:
        cfg: a validated :class:`EvaluateConfig` or a mapping of its fields (validated here, before any work).
        out_dir: the job directory.
        bundle: an already built policy (tests; default: :func:`build_bundle`).
        progress: tqdm bars on stderr while the episodes (episodes done, ETA, success so far) and
            the videos (simulated steps) run, and one line when done (stdout; inside a Hydra job
            through :mod:`logging`, so the job's log holds it too).

    Returns:
        the summary dict (also in ``summary.json``).
    """
    cfg = cfg if isinstance(cfg, EvaluateConfig) else EvaluateConfig.from_dict(cfg)
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    lock = RunLock(out_dir, "prism-eval", _LOCKED_HINT).acquire()  # one process per job directory
    try:
        return _evaluate(cfg, out_dir, bundle, progress)
    finally:
        lock.release()
        if created and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()


def _evaluate(cfg: EvaluateConfig, out_dir: Path, bundle: PolicyBundle | None, progress: bool) -> dict[str, Any]:
    from prism_rl.sim import make_config
    from prism_rl.validation import check_device

    check_device(cfg.device)  # this machine's check (MachineError: one line, no traceback)
    identity = check_job_dir(cfg, out_dir)
    t0 = time.perf_counter()
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    bundle = bundle or build_bundle(cfg)
    env_cfg = merge_env_config(bundle.info.get("train_env"), cfg.env)
    values = {k: v for k, v in env_cfg.items() if k not in ("setting", "name")}
    sim_config = make_config(env_cfg["setting"], **values)
    scenarios = make_eval_scenarios(sim_config, cfg.episodes, cfg.eval_seed)
    num_envs = min(cfg.num_envs, cfg.episodes)
    env = bundle.make_env(num_envs, scenarios)
    ablation = make_ablation(cfg.ablation, cfg.ablation_options)
    if ablation is not None:
        env.append_transform(ablation)
    meta = {"setting": sim_config.setting, "policy": cfg.method, "seed": cfg.seed, "eval_seed": cfg.eval_seed}
    label = f"{cfg.method} seed={cfg.seed} {sim_config.setting}" if progress else None
    try:
        t_run = time.perf_counter()
        records = run_episodes(env, bundle.policy, cfg.episodes, deterministic=cfg.deterministic,
                               max_batched_steps=cfg.max_batched_steps, metadata=meta, progress=label)
        run_seconds = time.perf_counter() - t_run
    finally:
        env.close()
    summary = summarize(records)
    _clear_job_files(out_dir)  # the same job's earlier files, or another's with overwrite=true
    write_records_csv(out_dir / "records.csv", records)
    result = {
        **meta, "regime": sim_config.regime, "metrics": summary, "num_envs": num_envs, "episodes": cfg.episodes,
        "run_seconds": run_seconds, "policy_info": bundle.info, "config": cfg.to_dict(), "job": identity,
    }
    logger = None
    try:
        from prism_rl.hparams import flatten_hparams
        from prism_rl.loggers import eval_scalars, log_hparam_metrics, log_hparams, make_logger

        logger = make_logger(cfg.logger_kind, out_dir, None)
        step = int(bundle.info.get("frames", 0))
        if logger is not None:
            job = {"method": cfg.method, "setting": sim_config.setting, "regime": sim_config.regime,
                   "train_frames": step, **flatten_hparams({k: v for k, v in cfg.to_dict().items()
                                                            if k not in ("render_options", "checkpoint_template")})}
            log_hparams(logger, job)
            for tag, value in eval_scalars(sim_config.setting, summary).items():
                logger.log_scalar(tag, value, step=step)
            log_hparam_metrics(logger, summary, step)
        if cfg.render:
            result["videos"] = _render(cfg, bundle, scenarios, out_dir, logger, label)
    finally:
        from prism_rl.loggers import close_logger

        close_logger(logger)
    result["wall_seconds"] = time.perf_counter() - t0
    write_json(out_dir / "summary.json", result)
    if progress:
        rates = ", ".join(f"{k} {summary[k]:.3f}" for k in ("success", "collision", "timeout"))
        _say(f"[prism-eval] {cfg.method} seed={cfg.seed} {sim_config.setting}: {cfg.episodes} episodes in "
             f"{run_seconds:.1f} s ({num_envs} envs): {rates} -> {out_dir}")
    return result


def _say(line: str) -> None:
    """The job's one line when done: logged inside a Hydra job (its console and ``<job dir>/cli.log``),
    printed to stdout when :func:`evaluate` is called from Python."""
    try:
        from hydra.core.hydra_config import HydraConfig

        in_job = HydraConfig.initialized()
    except ImportError:
        in_job = False
    if in_job:
        log.info("%s", line)
    else:
        print(line, flush=True)


def _render(cfg: EvaluateConfig, bundle: PolicyBundle, scenarios, out_dir: Path, logger,
            label: str | None) -> list[dict[str, Any]]:
    from prism_rl.eval.render import log_episode_video, render_episode, write_gif

    videos = []
    for k in range(min(cfg.render_options.episodes, len(scenarios))):
        env = bundle.make_env(1, [scenarios[k]])
        ablation = make_ablation(cfg.ablation, cfg.ablation_options)
        if ablation is not None:
            env.append_transform(ablation)
        try:
            title = f"{cfg.method} seed {cfg.seed} | {scenarios[k].num_humans} humans | episode {k}"
            episode = render_episode(env, bundle.policy, cfg.render_options, deterministic=cfg.deterministic,
                                     title=title, progress=label and f"{label} video {k}")
        finally:
            env.close()
        entry = {"episode": k, "outcome": episode.outcome, "frames": int(episode.frames.shape[0])}
        if cfg.render_options.gif:
            path = write_gif(out_dir / "videos" / f"episode_{k}.gif", episode, cfg.render_options.playback_speed)
            entry["gif"] = str(path)
        if logger is not None and cfg.render_options.tensorboard:
            log_episode_video(logger, f"video/{cfg.method}/episode_{k}", episode,
                              int(bundle.info.get("frames", 0)), cfg.render_options.playback_speed)
        videos.append(entry)
    return videos

