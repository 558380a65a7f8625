"""The collector of a training run (``collector=`` in ``conf/train.yaml``): where the envs run.

Every mode hands the trainer batches of ``ppo.frames_per_batch = ppo.num_envs x ppo.rollout_steps``
frames shaped ``[num_envs, T]`` (env rows, time last), so PPO is the same algorithm in all of them:

- ``sync``: one TorchRL :class:`~torchrl.collectors.Collector` in this process over the training env;
  collect, then optimise. The only bitwise-deterministic mode (same seed, same weights).
- ``async``: :class:`~torchrl.collectors.MultiAsyncCollector` with ``collector_workers`` worker
  processes, each a batched env of ``ppo.num_envs`` envs; the learner trains on whichever batch is
  ready while the workers collect the next ones, with a policy up to ``collector_workers`` updates
  old (PPO's stored behaviour log-probs account for it; ``policy_lag`` is logged).
- ``multi``: :class:`~torchrl.collectors.MultiSyncCollector`: ``collector_workers`` worker
  processes share the ``ppo.num_envs`` envs (``num_envs / collector_workers`` each); an update waits
  for every worker's rollout, all collected by the current policy (on-policy, as ``sync``).
- ``ray``: TorchRL's :class:`~torchrl.collectors.distributed.RayCollector` (synchronous, like
  ``multi``): ``collector_workers`` Ray actors, each a ``Collector`` over ``num_envs / collector_workers``
  envs. ``ray_address=null`` starts a local Ray instance bound to 127.0.0.1; ``ray_address=auto``
  joins the cluster of this node (``ray start --head`` / ``ray start --address=<head>:6379`` ran
  here), ``ray_address=ray://<head>:10001`` a remote one through Ray Client. ``ray`` is an optional
  dependency (``pip install -e ".[distributed]"``), imported only here.

Workers build their envs themselves (:func:`prism_rl.train.rollout.worker_env`, with the frozen encoder
for ``policy=prism``) from seeds derived from the run's env seed, so ``async``, ``multi`` and ``ray``
play other scenarios than ``sync`` and are not bitwise deterministic (process scheduling decides
which batch arrives first, and when weights reach the workers).

:func:`check_collector` runs before anything is built: it refuses ``collector=ray`` without ray and
more local worker processes than CPU cores unless ``collector_oversubscribe=true``.
"""

from __future__ import annotations

import functools
import importlib.util
import os
from typing import Any

import numpy as np

from prism_rl.train.config import TrainConfig

__all__ = ["check_collector", "local_processes", "worker_seeds", "make_collector", "as_env_rows", "push_weights",
           "shutdown"]


def local_processes(cfg: TrainConfig) -> int:
    """Busy processes (or the learner's threads) the run keeps on this machine at once: the
    learner's update uses ``learner_threads`` (else one); ``async`` runs its workers *and* the
    learner at once; ``multi`` and a local ``ray`` run the workers while the learner waits, then the
    update; a ``ray`` cluster (``ray_address`` set) runs no worker here."""
    learner = max(1, cfg.learner_threads)
    if cfg.collector == "sync" or (cfg.collector == "ray" and cfg.ray_address is not None):
        return learner
    if cfg.collector == "async":
        return cfg.collector_workers + learner
    return max(cfg.collector_workers, learner)


def check_collector(cfg: TrainConfig) -> None:
    """Refuse a collector this machine cannot run, before any env or network is built.

    Raises:
        ValueError: ``collector=ray`` without the ``ray`` package, or more busy local processes
            than CPU cores (``os.cpu_count()``) without ``collector_oversubscribe=true``.
    """
    if cfg.collector == "ray" and importlib.util.find_spec("ray") is None:
        raise ValueError("collector=ray needs the ray package, which is not installed: "
                         "pip install -e \".[distributed]\" (or choose collector=sync, async or multi)")
    cores = os.cpu_count() or 1
    busy = local_processes(cfg)
    if busy > cores and not cfg.collector_oversubscribe:
        raise ValueError(
            f"collector={cfg.collector} with collector_workers={cfg.collector_workers} and learner_threads="
            f"{cfg.learner_threads} runs {busy} busy processes or threads on this machine's {cores} CPU cores "
            "(os.cpu_count()); lower collector_workers or learner_threads, or set collector_oversubscribe=true "
            "to run them anyway")


def worker_seeds(seed: int, workers: int) -> list[int]:
    """The env seed of each worker: ``[seed]`` for one worker (``collector=async`` as before), else
    one seed per worker derived from ``(seed, worker)``."""
    if workers == 1:
        return [int(seed)]
    return [int(np.random.SeedSequence([int(seed), i]).generate_state(1)[0]) for i in range(workers)]


def _env_fns(cfg: TrainConfig, envs_per_worker: int, seed: int, encoder, env_factory) -> list:
    from prism_rl.train.rollout import worker_env

    values = cfg.to_dict()
    return [functools.partial(worker_env, values, envs_per_worker, s, encoder, env_factory)
            for s in worker_seeds(seed, cfg.collector_workers)]


def make_collector(cfg: TrainConfig, policy, env, env_seed: int, encoder, env_factory, total_frames: int,
                   device) -> Any:
    """The collector of ``cfg.collector`` for ``total_frames`` frames (see the module docstring).

    Args:
        policy: the collection policy (the actor-critic operator; its weights are copied to workers).
        env: the training env (``sync`` only; ``None`` otherwise: workers build their own).
        env_seed: the run's env seed (worker seeds derive from it).
        encoder: the frozen PRISM encoder (``policy=prism``) the workers' envs need, else ``None``.
        env_factory: the trainer's env factory (``None``: :class:`~prism_rl.envs.CrowdNavEnv`).
    """
    from torchrl.collectors import Collector, MultiSyncCollector

    ppo, workers = cfg.ppo, cfg.collector_workers
    common = dict(frames_per_batch=ppo.frames_per_batch, total_frames=total_frames,
                  auto_register_policy_transforms=False)
    if cfg.collector == "sync":
        return Collector(env, policy, device=device, **common)
    if cfg.collector == "async":
        fns = _env_fns(cfg, ppo.num_envs, env_seed, encoder, env_factory)
        return Collector(fns, policy, num_collectors=workers, sync=False, track_policy_version=True,
                         device=device, **common)
    fns = _env_fns(cfg, ppo.num_envs // workers, env_seed, encoder, env_factory)
    if cfg.collector == "multi":
        # cat_results=0: the workers' [num_envs / W, T] rollouts side by side -> [num_envs, T]
        return MultiSyncCollector(fns, policy, cat_results=0, device=device, **common)
    from torchrl.collectors.distributed import RayCollector

    if cfg.ray_address is None:
        init = {"num_cpus": workers, "include_dashboard": False, "_node_ip_address": "127.0.0.1",
                "log_to_driver": False}
    else:
        init = {"address": cfg.ray_address}
    collector = RayCollector(
        fns, policy, sync=True, num_collectors=workers, ray_init_config=init,
        remote_configs={"num_cpus": cfg.ray_worker_cpus}, collector_class=Collector,
        collector_kwargs=[{"auto_register_policy_transforms": False} for _ in fns],
        frames_per_batch=ppo.frames_per_batch, total_frames=total_frames)
    collector.update_policy_weights_(policy)  # starts the weight sync from this policy
    return collector


def push_weights(collector, cfg: TrainConfig, policy) -> None:
    """Send the learner's weights to the workers after an update (``sync``: nothing to do)."""
    if cfg.collector == "ray":
        collector.update_policy_weights_(policy)
    elif cfg.collector != "sync":
        collector.update_policy_weights_()


def shutdown(collector, cfg: TrainConfig) -> None:
    """Stop the collector and the envs its workers own (``ray``: its actors; the Ray instance stays
    up for the process, as ``ray.init`` left it)."""
    if cfg.collector == "ray":
        collector.shutdown()
    else:
        collector.shutdown(close_env=cfg.collector != "sync")


def as_env_rows(data, cfg: TrainConfig):
    """A batch as ``[num_envs, T]``: a ``ray`` batch stacks the workers' ``[W, n, T]`` rollouts."""
    if data.ndim == 3:
        return data.reshape(-1, data.shape[-1])
    return data
