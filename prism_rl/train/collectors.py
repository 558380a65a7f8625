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
  envs. ``ray_address=null`` starts a local Ray instance bound to 127.0.0.1 with
  ``collector_workers x ray_worker_cpus`` CPUs (so every actor gets its reservation); ``ray_address=auto``
  joins the cluster of this node (``RAY_ADDRESS``, or ``ray start --head`` / ``ray start
  --address=<head>:6379`` ran here), ``<head>:6379`` a cluster's head, ``ray://<head>:10001`` a remote
  one through Ray Client. ``ray`` is an optional dependency (``pip install -e ".[distributed]"``),
  imported only here.

Workers build their envs themselves (:func:`prism_rl.train.rollout.worker_env`, with the frozen encoder
for ``policy=prism``) from seeds derived from the run's env seed, so ``async``, ``multi`` and ``ray``
play other scenarios than ``sync`` and are not bitwise deterministic (process scheduling decides
which batch arrives first, and when weights reach the workers).

:func:`check_collector` runs before anything is built: it refuses more local worker processes than CPU
cores (and, for a local Ray instance, more reserved CPUs than cores) unless
``collector_oversubscribe=true``, ``collector=ray`` without ray, and a ``ray_address`` where nothing
answers within ``ray_connect_timeout`` seconds (``auto``: no cluster on this node). A collector that
fails to start later leaves nothing behind: the trainer removes what the run wrote, as for any failure
before its first checkpoint.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import socket
from pathlib import Path
from typing import Any

import numpy as np

from prism_rl.train.config import TrainConfig

__all__ = ["check_collector", "check_ray_address", "local_processes", "worker_seeds", "make_collector", "as_env_rows",
           "push_weights", "shutdown"]

#: where ``ray start`` records the address of the cluster this node joined (what ``address="auto"`` reads)
RAY_CURRENT_CLUSTER = Path("/tmp/ray/ray_current_cluster")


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
        ValueError: more busy local processes than CPU cores (``os.cpu_count()``), or a local Ray
            instance reserving more CPUs than that, without ``collector_oversubscribe=true``;
            ``collector=ray`` without the ``ray`` package; a ``ray_address`` nothing answers at.
    """
    cores = os.cpu_count() or 1
    busy = local_processes(cfg)
    if busy > cores and not cfg.collector_oversubscribe:
        raise ValueError(
            f"collector={cfg.collector} with collector_workers={cfg.collector_workers} and learner_threads="
            f"{cfg.learner_threads} runs {busy} busy processes or threads on this machine's {cores} CPU cores "
            "(os.cpu_count()); lower collector_workers or learner_threads, or set collector_oversubscribe=true "
            "to run them anyway")
    if cfg.collector != "ray":
        return
    reserved = cfg.collector_workers * cfg.ray_worker_cpus
    if cfg.ray_address is None and reserved > cores and not cfg.collector_oversubscribe:
        raise ValueError(
            f"ray_worker_cpus={cfg.ray_worker_cpus}: collector=ray with collector_workers={cfg.collector_workers} "
            f"reserves {reserved} CPUs of the local Ray instance on this machine's {cores} CPU cores; lower "
            "ray_worker_cpus or collector_workers, set collector_oversubscribe=true, or give ray_address=<a cluster>")
    if importlib.util.find_spec("ray") is None:
        raise ValueError("collector=ray needs the ray package, which is not installed: "
                         "pip install -e \".[distributed]\" (or choose collector=sync, async or multi)")
    if cfg.ray_address is not None:
        check_ray_address(cfg.ray_address, cfg.ray_connect_timeout)


def _auto_address() -> str | None:
    """The address ``ray.init(address="auto")`` would join: ``RAY_ADDRESS``, else the one ``ray start``
    recorded on this node; None when there is neither."""
    env = os.environ.get("RAY_ADDRESS")
    if env and env != "auto":
        return env
    if RAY_CURRENT_CLUSTER.is_file():
        text = RAY_CURRENT_CLUSTER.read_text().strip()
        return text or None
    return None


def check_ray_address(address: str, timeout: float = 10.0) -> None:
    """Refuse a ``ray_address`` nothing answers at within ``timeout`` seconds (a TCP connection to the
    head), before Ray retries for minutes; ``auto``: refuse when this node belongs to no cluster.

    Raises:
        ValueError: naming ``ray_address`` and what to do.
    """
    from prism_rl.train.config import parse_ray_address

    if address == "auto":
        found = _auto_address()
        if found is None:
            raise ValueError(
                "ray_address=auto: this node belongs to no Ray cluster (no RAY_ADDRESS, no "
                f"{RAY_CURRENT_CLUSTER}); run `ray start --head` (or `ray start --address=<head>:6379`) here, "
                "give ray_address=<head>:<port>, or ray_address=null for a local Ray instance")
        shown = f"ray_address=auto ({found})"
        try:
            target = parse_ray_address(found)
        except ValueError:
            raise ValueError(f"{shown}: the recorded address is not <host>:<port>") from None
    else:
        shown = f"ray_address={address}"
        target = parse_ray_address(address)
    host, port = target
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as err:
        raise ValueError(
            f"{shown}: nothing answers at {host}:{port} within ray_connect_timeout={timeout:g} s ({err.strerror or err}); "
            "start the Ray head there (`ray start --head --port=<port>`), correct the address, or give "
            "ray_address=null for a local Ray instance") from None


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
        # every actor reserves ray_worker_cpus: a local instance with fewer CPUs would wait forever
        init = {"num_cpus": workers * cfg.ray_worker_cpus, "include_dashboard": False,
                "_node_ip_address": "127.0.0.1", "log_to_driver": False}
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
